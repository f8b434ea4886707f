//! Shared by the tests that talk to a real LLM server.

/// Where `.ci/llm-server.sh start` says the server is.
pub const URL_ENV: &str = "CTRAIL_LLM_URL";

/// The server's base URL, or `None` (and a message) to skip. CI starts the
/// server (`.ci/run`); there a missing URL is a failure, not a skip.
pub fn llm_url() -> Option<String> {
    let url = std::env::var(URL_ENV).ok().filter(|u| !u.trim().is_empty());
    if url.is_none() {
        assert!(
            std::env::var("CI").as_deref() != Ok("true"),
            "{URL_ENV} must be set in CI"
        );
        println!(
            "{URL_ENV} is not set: skipping (start the server with `bash .ci/llm-server.sh start`)"
        );
    }
    url
}
