//! How long one cycle's LLM query may take, when the user did not say: a
//! per-request timeout and a cycle deadline sized from the prompt's length,
//! the reply's longest length and `M`, so that a first run against a small
//! local model on a small CPU works (`docs/llm.md`, "Timeouts").
//!
//! The sizing assumes a slow server on purpose: llama.cpp's Python server
//! on two loaded cores evaluated a 1 280-token prompt in 35 s (37 tokens/s)
//! and wrote about 29 tokens/s (issue 13, `/work/shared/CRATES.md`). It also
//! assumes the `M` requests run one after another (that server serves one
//! at a time) and that only the first evaluates the whole prompt (its
//! prompt cache keeps the rest). A limit is a ceiling, not a forecast: a
//! fast server simply answers sooner.

use serde::Serialize;
use std::time::Duration;

/// Prompt tokens a slow server evaluates per second (assumed).
pub const ASSUMED_PROMPT_TOKENS_PER_S: f64 = 25.0;
/// Reply tokens a slow server writes per second (assumed).
pub const ASSUMED_REPLY_TOKENS_PER_S: f64 = 15.0;
/// Prompt bytes per token, low on purpose (English runs about 4).
pub const BYTES_PER_TOKEN: f64 = 3.0;
/// No sized limit is shorter than this.
pub const FLOOR: Duration = Duration::from_secs(30);
/// No sized limit is longer than this.
pub const CEILING: Duration = Duration::from_secs(600);

/// Where a limit came from.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize)]
#[serde(rename_all = "snake_case")]
pub enum LimitSource {
    /// Given on the command line or in the configuration file.
    Set,
    /// Sized from the prompt ([`sized`]).
    Sized,
}

impl LimitSource {
    /// A few words for messages.
    #[must_use]
    pub const fn describe(self) -> &'static str {
        match self {
            LimitSource::Set => "as set",
            LimitSource::Sized => "sized from the prompt's length",
        }
    }
}

/// The limits one cycle ran under.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize)]
pub struct CycleLimits {
    /// Longest one HTTP request may take.
    pub request_timeout: Duration,
    /// Where it came from.
    pub request_source: LimitSource,
    /// Longest the whole cycle may take.
    pub cycle_deadline: Duration,
    /// Where it came from.
    pub deadline_source: LimitSource,
}

impl CycleLimits {
    /// The limits for a cycle: the ones set, the others sized; a request
    /// never waits longer than the cycle (`--deadline` raises both unless
    /// `--request-timeout` is set too).
    #[must_use]
    pub fn resolve(
        request_timeout: Option<Duration>,
        cycle_deadline: Option<Duration>,
        prompt_bytes: usize,
        samples: usize,
        max_tokens: u32,
    ) -> Self {
        let (cycle_deadline, deadline_source) = match cycle_deadline {
            Some(d) => (d, LimitSource::Set),
            None => (sized(prompt_bytes, samples, max_tokens), LimitSource::Sized),
        };
        let (request_timeout, request_source) = match request_timeout {
            Some(t) => (t, LimitSource::Set),
            None => (cycle_deadline, deadline_source),
        };
        CycleLimits {
            request_timeout,
            request_source,
            cycle_deadline,
            deadline_source,
        }
    }
}

/// A cycle deadline for a prompt of `prompt_bytes`, `samples` answers of at
/// most `max_tokens` each, on a slow server that answers one request at a
/// time: the prompt evaluated once, every reply written in full, in
/// [`FLOOR`, `CEILING`].
#[must_use]
pub fn sized(prompt_bytes: usize, samples: usize, max_tokens: u32) -> Duration {
    // Counts far below 2^52: exact in f64.
    #[allow(clippy::cast_precision_loss)]
    let prompt_tokens = prompt_bytes as f64 / BYTES_PER_TOKEN;
    #[allow(clippy::cast_precision_loss)]
    let reply_tokens = samples.max(1) as f64 * f64::from(max_tokens);
    let secs = FLOOR.as_secs_f64()
        + prompt_tokens / ASSUMED_PROMPT_TOKENS_PER_S
        + reply_tokens / ASSUMED_REPLY_TOKENS_PER_S;
    Duration::try_from_secs_f64(secs)
        .unwrap_or(CEILING)
        .clamp(FLOOR, CEILING)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_long_prompt_gets_a_long_deadline_and_a_set_limit_wins() {
        // Highway seed 0's prompt: about 4 KB, 15 neighbours; the grammar
        // bounds a reply at about 420 bytes.
        let long = sized(4_000, 5, 420);
        assert!(long > Duration::from_secs(150), "{long:?}");
        assert!(long <= CEILING);
        assert_eq!(sized(0, 1, 0), FLOOR);
        assert_eq!(sized(usize::MAX, 64, u32::MAX), CEILING);
        let l = CycleLimits::resolve(None, None, 4_000, 5, 420);
        assert_eq!(l.request_timeout, l.cycle_deadline);
        assert_eq!(l.request_source, LimitSource::Sized);
        let set = CycleLimits::resolve(None, Some(Duration::from_secs(200)), 4_000, 5, 420);
        assert_eq!(set.request_timeout, Duration::from_secs(200));
        assert_eq!(set.request_source, LimitSource::Set);
        let both = CycleLimits::resolve(
            Some(Duration::from_secs(5)),
            Some(Duration::from_secs(200)),
            1,
            1,
            1,
        );
        assert_eq!(both.request_timeout, Duration::from_secs(5));
    }
}
