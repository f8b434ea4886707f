//! The OpenAI-compatible backend against a misbehaving server: a tiny HTTP
//! server on 127.0.0.1 (an ephemeral port) that the test starts, scripted
//! per request. Every loop and wait is bounded; nothing leaves the machine.

// The test server's helpers are test code too (clippy.toml allows these in
// `#[test]` functions only): a failed unwrap there is a failed test.
#![allow(clippy::unwrap_used, clippy::indexing_slicing)]

use ctrail_core::observation::Observation;
use ctrail_host::llm::cache::CachedBackend;
use ctrail_host::llm::constrain::{ConstrainMode, Constraint, SchemaField};
use ctrail_host::llm::openai::{ApiKey, OpenAiBackend, OpenAiConfig};
use ctrail_host::llm::{LlmBackend, LlmCycle, LlmFault, LlmRequest};
use ctrail_host::prompt::paper_example;
use serde_json::{Value, json};
use std::io::{ErrorKind, Read, Write};
use std::net::{SocketAddr, TcpListener, TcpStream};
use std::sync::atomic::{AtomicBool, AtomicUsize, Ordering};
use std::sync::{Arc, Mutex};
use std::thread;
use std::time::{Duration, Instant};

/// Longest a test server lives, whatever the test does.
const SERVER_LIFETIME: Duration = Duration::from_secs(60);
/// Most connections a test server accepts.
const MAX_CONNECTIONS: usize = 64;
/// How late after the deadline a cycle may return.
const EPSILON: Duration = Duration::from_millis(150);

/// What the server sends back for one request.
struct Reply {
    status: u16,
    body: Vec<u8>,
    delay: Duration,
    /// A `Content-Length` other than the body's (to cut a body short).
    claimed_length: Option<usize>,
    headers: Vec<(&'static str, String)>,
}

impl Reply {
    fn ok(body: Vec<u8>) -> Self {
        Reply {
            status: 200,
            body,
            delay: Duration::ZERO,
            claimed_length: None,
            headers: Vec::new(),
        }
    }

    fn status(status: u16) -> Self {
        Reply {
            status,
            body: br#"{"error":"scripted"}"#.to_vec(),
            ..Reply::ok(Vec::new())
        }
    }

    fn after(mut self, delay: Duration) -> Self {
        self.delay = delay;
        self
    }
}

/// A request as the server saw it.
struct Seen {
    body: Value,
    authorization: Option<String>,
}

type Handler = dyn Fn(usize, &Value) -> Reply + Send + Sync;

struct Server {
    addr: SocketAddr,
    seen: Arc<Mutex<Vec<Seen>>>,
    stop: Arc<AtomicBool>,
}

impl Server {
    fn start(handler: impl Fn(usize, &Value) -> Reply + Send + Sync + 'static) -> Server {
        let listener = TcpListener::bind("127.0.0.1:0").unwrap();
        listener.set_nonblocking(true).unwrap();
        let addr = listener.local_addr().unwrap();
        let seen = Arc::new(Mutex::new(Vec::new()));
        let stop = Arc::new(AtomicBool::new(false));
        let handler: Arc<Handler> = Arc::new(handler);
        let (seen2, stop2) = (Arc::clone(&seen), Arc::clone(&stop));
        thread::spawn(move || {
            let born = Instant::now();
            let count = Arc::new(AtomicUsize::new(0));
            let mut accepted = 0;
            while !stop2.load(Ordering::Relaxed)
                && born.elapsed() < SERVER_LIFETIME
                && accepted < MAX_CONNECTIONS
            {
                match listener.accept() {
                    Ok((stream, _)) => {
                        accepted += 1;
                        let (handler, seen, stop, count) = (
                            Arc::clone(&handler),
                            Arc::clone(&seen2),
                            Arc::clone(&stop2),
                            Arc::clone(&count),
                        );
                        thread::spawn(move || serve_one(stream, &*handler, &seen, &stop, &count));
                    }
                    Err(e) if e.kind() == ErrorKind::WouldBlock => {
                        thread::sleep(Duration::from_millis(2))
                    }
                    Err(_) => break,
                }
            }
        });
        Server { addr, seen, stop }
    }

    fn url(&self) -> String {
        format!("http://{}/v1", self.addr)
    }

    fn requests(&self) -> usize {
        self.seen.lock().unwrap().len()
    }

    fn n_values(&self) -> Vec<u64> {
        self.seen
            .lock()
            .unwrap()
            .iter()
            .map(|s| s.body["n"].as_u64().unwrap_or(0))
            .collect()
    }
}

impl Drop for Server {
    fn drop(&mut self) {
        self.stop.store(true, Ordering::Relaxed);
    }
}

fn serve_one(
    mut stream: TcpStream,
    handler: &Handler,
    seen: &Mutex<Vec<Seen>>,
    stop: &AtomicBool,
    count: &AtomicUsize,
) {
    stream.set_nonblocking(false).unwrap();
    stream
        .set_read_timeout(Some(Duration::from_secs(5)))
        .unwrap();
    let mut data = Vec::new();
    let mut buf = [0u8; 4096];
    let header_end = loop {
        if let Some(at) = data.windows(4).position(|w| w == b"\r\n\r\n") {
            break at + 4;
        }
        match stream.read(&mut buf) {
            Ok(0) | Err(_) => return,
            Ok(k) => data.extend_from_slice(&buf[..k]),
        }
        if data.len() > 1 << 20 {
            return;
        }
    };
    let head = String::from_utf8_lossy(&data[..header_end]).to_string();
    let header = |name: &str| {
        head.lines().find_map(|l| {
            let (k, v) = l.split_once(':')?;
            k.trim()
                .eq_ignore_ascii_case(name)
                .then(|| v.trim().to_string())
        })
    };
    let length: usize = header("content-length")
        .and_then(|v| v.parse().ok())
        .unwrap_or(0);
    while data.len() < header_end + length {
        match stream.read(&mut buf) {
            Ok(0) | Err(_) => return,
            Ok(k) => data.extend_from_slice(&buf[..k]),
        }
    }
    let body: Value =
        serde_json::from_slice(&data[header_end..header_end + length]).unwrap_or(Value::Null);
    let index = count.fetch_add(1, Ordering::SeqCst);
    let reply = handler(index, &body);
    seen.lock().unwrap().push(Seen {
        body,
        authorization: header("authorization"),
    });
    let wake = Instant::now() + reply.delay;
    while Instant::now() < wake && !stop.load(Ordering::Relaxed) {
        thread::sleep(Duration::from_millis(5));
    }
    let mut out = format!(
        "HTTP/1.1 {} Scripted\r\nContent-Type: application/json\r\nContent-Length: {}\r\nConnection: close\r\n",
        reply.status,
        reply.claimed_length.unwrap_or(reply.body.len())
    );
    for (k, v) in &reply.headers {
        out.push_str(&format!("{k}: {v}\r\n"));
    }
    out.push_str("\r\n");
    let _ = stream.write_all(out.as_bytes());
    let _ = stream.write_all(&reply.body);
    let _ = stream.flush();
}

/// A chat-completion body with these choice texts.
fn chat(texts: &[String]) -> Vec<u8> {
    let choices: Vec<Value> = texts
        .iter()
        .enumerate()
        .map(|(i, t)| json!({"index": i, "message": {"role": "assistant", "content": t}, "finish_reason": "stop"}))
        .collect();
    serde_json::to_vec(&json!({"id": "x", "object": "chat.completion", "choices": choices}))
        .unwrap()
}

/// A body with as many choices as the request's `n`.
fn honest(body: &Value, tag: &str) -> Vec<u8> {
    let n = body["n"].as_u64().unwrap_or(1) as usize;
    chat(
        &(0..n)
            .map(|k| format!("Action: IDLE {tag}{k}"))
            .collect::<Vec<_>>(),
    )
}

fn config(url: String) -> OpenAiConfig {
    OpenAiConfig {
        base_url: url,
        model: "test-model".into(),
        max_tokens: 64,
        request_timeout: Some(Duration::from_secs(5)),
        cycle_deadline: Some(Duration::from_secs(5)),
        max_retries: 3,
        backoff_base: Duration::from_millis(20),
        // Unconstrained, so the scripted servers see only the cycle's requests.
        constrain: ConstrainMode::Off,
        ..OpenAiConfig::default()
    }
}

fn backend(config: OpenAiConfig) -> OpenAiBackend {
    OpenAiBackend::with_api_key(config, None).unwrap()
}

fn ask(backend: &mut impl LlmBackend, samples: usize) -> LlmCycle {
    let cycle = ask_about(backend, samples, &Observation::default());
    assert_eq!(cycle.answers.len(), samples, "{cycle:?}");
    cycle
}

/// One cycle's question about `observation`.
fn ask_about(backend: &mut impl LlmBackend, samples: usize, observation: &Observation) -> LlmCycle {
    let request = LlmRequest {
        prompt: "Which action?",
        samples,
        temperature: 0.7,
        max_tokens: 64,
        cycle: 0,
        observation,
    };
    backend.query(&request)
}

fn texts(cycle: &LlmCycle) -> Vec<String> {
    cycle
        .answers
        .iter()
        .map(|a| a.text.clone().unwrap())
        .collect()
}

#[test]
fn a_normal_reply_gives_n_answers_from_one_request() {
    let server = Server::start(|_, body| Reply::ok(honest(body, "s")));
    let secret = "sk-test-secret-42";
    let mut b =
        OpenAiBackend::with_api_key(config(server.url()), Some(ApiKey::new(secret))).unwrap();
    assert!(!format!("{b:?}").contains(secret));
    let cycle = ask(&mut b, 5);
    assert_eq!(
        texts(&cycle),
        (0..5)
            .map(|k| format!("Action: IDLE s{k}"))
            .collect::<Vec<_>>()
    );
    assert!(cycle.faults.is_empty() && !cycle.deadline_missed);
    assert!(
        cycle
            .answers
            .iter()
            .all(|a| a.attempts == 1 && !a.cached && a.latency > Duration::ZERO)
    );
    assert_eq!(server.n_values(), vec![5]);
    let seen = server.seen.lock().unwrap();
    let body = &seen[0].body;
    assert_eq!(body["model"], "test-model");
    assert_eq!(
        body["messages"],
        json!([{"role": "user", "content": "Which action?"}])
    );
    assert_eq!(body["max_tokens"], 64);
    assert!((body["temperature"].as_f64().unwrap() - 0.7).abs() < 1e-6);
    assert_eq!(
        seen[0].authorization.as_deref(),
        Some("Bearer sk-test-secret-42")
    );
    drop(seen);
    assert_eq!(b.server_honours_n(), Some(true));
}

#[test]
fn a_server_that_ignores_n_gets_the_rest_as_concurrent_requests() {
    let delay = Duration::from_millis(300);
    let server =
        Server::start(move |i, _| Reply::ok(chat(&[format!("Action: IDLE r{i}")])).after(delay));
    let mut b = backend(config(server.url()));
    let cycle = ask(&mut b, 5);
    let mut got = texts(&cycle);
    got.sort();
    assert_eq!(
        got,
        (0..5)
            .map(|i| format!("Action: IDLE r{i}"))
            .collect::<Vec<_>>()
    );
    assert_eq!(server.n_values(), vec![5, 1, 1, 1, 1]);
    // One round trip for the batch, one for the four concurrent singles.
    assert!(cycle.elapsed < delay * 3, "{:?}", cycle.elapsed);
    assert!(cycle.faults.is_empty());
    assert_eq!(b.server_honours_n(), Some(false));

    // Learned: the next cycle sends five concurrent singles at once.
    let next = ask(&mut b, 5);
    assert!(next.answers.iter().all(|a| a.text.is_ok()));
    assert_eq!(server.n_values()[5..], [1, 1, 1, 1, 1]);
    assert!(next.elapsed < delay * 2, "{:?}", next.elapsed);
}

#[test]
fn a_reply_slower_than_the_deadline_is_cut_off_at_the_deadline() {
    let server =
        Server::start(|_, body| Reply::ok(honest(body, "late")).after(Duration::from_secs(3)));
    let deadline = Duration::from_millis(400);
    let mut b = backend(OpenAiConfig {
        cycle_deadline: Some(deadline),
        ..config(server.url())
    });
    let started = Instant::now();
    let cycle = ask(&mut b, 5);
    let took = started.elapsed();
    assert!(took >= deadline && took < deadline + EPSILON, "{took:?}");
    assert!(cycle.deadline_missed);
    assert!(
        cycle
            .answers
            .iter()
            .all(|a| a.text == Err(LlmFault::DeadlineMissed))
    );
    assert!(
        cycle
            .answers
            .iter()
            .all(|a| a.attempts == 1 && a.latency >= deadline - Duration::from_millis(50))
    );
    assert_eq!(cycle.faults, vec![LlmFault::DeadlineMissed; 5]);
}

#[test]
fn a_request_timeout_clipped_to_the_deadline_is_the_deadline_missed() {
    // `--deadline` clips the request timeout to the cycle's deadline: both
    // timers then fire together, and either way round the answers missed
    // the deadline (a busy machine once woke the request's timer first).
    let server =
        Server::start(|_, body| Reply::ok(honest(body, "late")).after(Duration::from_secs(3)));
    let deadline = Duration::from_millis(300);
    for _ in 0..5 {
        let mut b = backend(OpenAiConfig {
            cycle_deadline: Some(deadline),
            request_timeout: Some(deadline),
            ..config(server.url())
        });
        let cycle = ask(&mut b, 2);
        assert!(cycle.deadline_missed, "{cycle:?}");
        assert!(
            cycle
                .answers
                .iter()
                .all(|a| a.text == Err(LlmFault::DeadlineMissed)),
            "{cycle:?}"
        );
        assert!(!cycle.faults.contains(&LlmFault::Timeout), "{cycle:?}");
    }
}

#[test]
fn answers_in_by_the_deadline_are_kept_and_the_rest_missed() {
    // Ignores n; the first single is fast, the others too slow.
    let server = Server::start(|i, _| {
        let reply = Reply::ok(chat(&[format!("Action: IDLE r{i}")]));
        if i <= 1 {
            reply
        } else {
            reply.after(Duration::from_secs(3))
        }
    });
    let deadline = Duration::from_millis(500);
    let mut b = backend(OpenAiConfig {
        cycle_deadline: Some(deadline),
        ..config(server.url())
    });
    let cycle = ask(&mut b, 3);
    assert!(cycle.elapsed < deadline + EPSILON, "{:?}", cycle.elapsed);
    assert_eq!(cycle.answers[0].text, Ok("Action: IDLE r0".into()));
    let ok = cycle.answers.iter().filter(|a| a.text.is_ok()).count();
    let missed = cycle
        .answers
        .iter()
        .filter(|a| a.text == Err(LlmFault::DeadlineMissed))
        .count();
    assert_eq!((ok, missed), (2, 1), "{cycle:?}");
    assert!(cycle.deadline_missed);
}

#[test]
fn a_500_is_retried_and_recorded() {
    let server = Server::start(|i, body| {
        if i == 0 {
            Reply::status(500)
        } else {
            Reply::ok(honest(body, "s"))
        }
    });
    let mut b = backend(config(server.url()));
    let cycle = ask(&mut b, 5);
    assert_eq!(texts(&cycle).len(), 5);
    assert_eq!(cycle.faults, vec![LlmFault::Http { status: 500 }]);
    assert!(cycle.answers.iter().all(|a| a.attempts == 2));
    assert!(!cycle.deadline_missed);
}

#[test]
fn a_429_is_retried_after_its_retry_after() {
    let server = Server::start(|i, body| {
        if i == 0 {
            let mut r = Reply::status(429);
            r.headers.push(("Retry-After", "0.3".into()));
            r
        } else {
            Reply::ok(honest(body, "s"))
        }
    });
    let mut b = backend(config(server.url()));
    let cycle = ask(&mut b, 2);
    assert_eq!(texts(&cycle).len(), 2);
    assert_eq!(cycle.faults, vec![LlmFault::RateLimited]);
    assert!(
        cycle.elapsed >= Duration::from_millis(300),
        "{:?}",
        cycle.elapsed
    );
}

#[test]
fn retries_stop_at_max_retries() {
    let server = Server::start(|_, _| Reply::status(503));
    let mut b = backend(OpenAiConfig {
        max_retries: 2,
        ..config(server.url())
    });
    let cycle = ask(&mut b, 3);
    assert!(
        cycle
            .answers
            .iter()
            .all(|a| a.text == Err(LlmFault::Http { status: 503 }) && a.attempts == 3)
    );
    assert_eq!(cycle.faults, vec![LlmFault::Http { status: 503 }; 3]);
    assert_eq!(server.requests(), 3);
}

#[test]
fn retries_stop_at_the_deadline() {
    let server = Server::start(|_, _| Reply::status(502));
    let deadline = Duration::from_millis(500);
    let mut b = backend(OpenAiConfig {
        max_retries: 100,
        backoff_base: Duration::from_millis(40),
        cycle_deadline: Some(deadline),
        ..config(server.url())
    });
    let cycle = ask(&mut b, 2);
    assert!(cycle.elapsed < deadline + EPSILON, "{:?}", cycle.elapsed);
    // 40, 80, 160 ms back-off fit; the next (320 ms) would pass the deadline.
    assert!(
        cycle
            .answers
            .iter()
            .all(|a| a.text == Err(LlmFault::Http { status: 502 })),
        "{cycle:?}"
    );
    assert!((2..=5).contains(&cycle.faults.len()), "{:?}", cycle.faults);
    assert!(
        cycle
            .faults
            .iter()
            .all(|f| *f == LlmFault::Http { status: 502 })
    );
}

#[test]
fn client_errors_are_not_retried() {
    let server = Server::start(|_, _| Reply::status(404));
    let mut b = backend(config(server.url()));
    let cycle = ask(&mut b, 2);
    assert!(
        cycle
            .answers
            .iter()
            .all(|a| a.text == Err(LlmFault::Http { status: 404 }) && a.attempts == 1)
    );
    assert_eq!(cycle.faults, vec![LlmFault::Http { status: 404 }]);
}

#[test]
fn truncated_json_is_malformed() {
    let server = Server::start(|_, _| {
        Reply::ok(
            br#"{"choices":[{"index":0,"message":{"role":"assistant","content":"Act"#.to_vec(),
        )
    });
    let mut b = backend(config(server.url()));
    let cycle = ask(&mut b, 2);
    assert!(
        cycle
            .answers
            .iter()
            .all(|a| matches!(a.text, Err(LlmFault::Malformed(_)))),
        "{cycle:?}"
    );
    assert_eq!(cycle.faults.len(), 1);
    assert!(!cycle.deadline_missed);
}

#[test]
fn a_body_cut_short_is_malformed() {
    let server = Server::start(|_, body| {
        let mut r = Reply::ok(honest(body, "s"));
        r.claimed_length = Some(r.body.len() + 100);
        r.body.truncate(r.body.len() / 2);
        r
    });
    let mut b = backend(config(server.url()));
    let cycle = ask(&mut b, 2);
    assert!(
        cycle
            .answers
            .iter()
            .all(|a| matches!(a.text, Err(LlmFault::Malformed(_)))),
        "{cycle:?}"
    );
}

#[test]
fn a_body_that_is_no_json_is_malformed() {
    let server = Server::start(|_, _| Reply::ok(b"<html>503 upstream busy</html>".to_vec()));
    let mut b = backend(config(server.url()));
    let cycle = ask(&mut b, 1);
    assert!(
        matches!(cycle.answers[0].text, Err(LlmFault::Malformed(_))),
        "{cycle:?}"
    );
}

#[test]
fn empty_choices_are_their_own_fault() {
    let server = Server::start(|_, _| Reply::ok(br#"{"id":"x","choices":[]}"#.to_vec()));
    let mut b = backend(config(server.url()));
    let cycle = ask(&mut b, 3);
    assert!(
        cycle
            .answers
            .iter()
            .all(|a| a.text == Err(LlmFault::EmptyChoices))
    );
    assert_eq!(cycle.faults, vec![LlmFault::EmptyChoices]);
}

#[test]
fn connection_refused_is_a_connection_fault() {
    // A port that was just free: nothing listens on it.
    let port = TcpListener::bind("127.0.0.1:0")
        .unwrap()
        .local_addr()
        .unwrap()
        .port();
    let mut b = backend(config(format!("http://127.0.0.1:{port}/v1")));
    let cycle = ask(&mut b, 5);
    assert!(
        cycle
            .answers
            .iter()
            .all(|a| matches!(a.text, Err(LlmFault::Connection(_)))),
        "{cycle:?}"
    );
    assert_eq!(cycle.faults.len(), 1);
    assert!(
        cycle.elapsed < Duration::from_secs(2),
        "{:?}",
        cycle.elapsed
    );
}

#[test]
fn a_request_over_its_timeout_is_a_timeout() {
    let server =
        Server::start(|_, body| Reply::ok(honest(body, "s")).after(Duration::from_millis(1500)));
    let mut b = backend(OpenAiConfig {
        request_timeout: Some(Duration::from_millis(200)),
        cycle_deadline: Some(Duration::from_secs(3)),
        ..config(server.url())
    });
    let cycle = ask(&mut b, 2);
    assert!(
        cycle
            .answers
            .iter()
            .all(|a| a.text == Err(LlmFault::Timeout)),
        "{cycle:?}"
    );
    assert!(!cycle.deadline_missed);
    assert!(
        cycle.elapsed < Duration::from_secs(1),
        "{:?}",
        cycle.elapsed
    );
}

#[test]
fn zero_samples_sends_nothing() {
    let server = Server::start(|_, body| Reply::ok(honest(body, "s")));
    let mut b = backend(config(server.url()));
    let cycle = ask(&mut b, 0);
    assert!(cycle.faults.is_empty());
    assert_eq!(server.requests(), 0);
}

#[test]
fn the_cache_replays_answers_without_the_server() {
    let server = Server::start(|i, _| Reply::ok(chat(&[format!("Action: IDLE r{i}")])));
    let dir = std::env::temp_dir().join(format!("ctrail-llm-faults-cache-{}", std::process::id()));
    let _ = std::fs::remove_dir_all(&dir);
    let mut b = CachedBackend::new(backend(config(server.url())), &dir).unwrap();
    let first = ask(&mut b, 3);
    let sent = server.requests();
    assert_eq!(sent, 3);
    let second = ask(&mut b, 3);
    assert_eq!(server.requests(), sent);
    assert!(second.answers.iter().all(|a| a.cached));
    assert_eq!(texts(&first), texts(&second));
    let _ = std::fs::remove_dir_all(&dir);
}

#[test]
fn a_choice_without_text_is_malformed_and_counted() {
    let server = Server::start(|_, _| {
        Reply::ok(
            br#"{"choices":[{"index":0,"message":{"content":"Action: IDLE"}},{"index":1,"message":{"content":null}}]}"#
                .to_vec(),
        )
    });
    let mut b = backend(config(server.url()));
    let cycle = ask(&mut b, 2);
    assert_eq!(cycle.answers[0].text, Ok("Action: IDLE".into()));
    assert!(matches!(cycle.answers[1].text, Err(LlmFault::Malformed(_))));
    assert_eq!(cycle.faults.len(), 1);
    assert!(matches!(cycle.faults[0], LlmFault::Malformed(_)));
}

/// Every fault above, met by the whole loop: each cycle still yields a
/// legal plan, flagged degraded, and the run log records the fault.
#[test]
fn the_closed_loop_degrades_on_every_fault_and_logs_it() {
    use ctrail_host::episode::{EpisodeConfig, run_episode};
    type Script = fn(usize, &Value) -> Reply;
    let slow: Script =
        |_, _| Reply::ok(chat(&["Action: IDLE".to_owned()])).after(Duration::from_secs(2));
    let error_500: Script = |_, _| Reply::status(500);
    let error_429: Script = |_, _| Reply::status(429);
    let truncated: Script = |_, _| {
        Reply::ok(
            br#"{"choices":[{"index":0,"message":{"role":"assistant","content":"Act"#.to_vec(),
        )
    };
    let no_choices: Script = |_, _| Reply::ok(br#"{"choices":[]}"#.to_vec());
    let cases: [(&str, Option<Script>); 6] = [
        ("slower than the deadline", Some(slow)),
        ("500", Some(error_500)),
        ("429", Some(error_429)),
        ("truncated JSON", Some(truncated)),
        ("empty choices", Some(no_choices)),
        ("connection refused", None),
    ];
    for (name, script) in cases {
        let server = script.map(Server::start);
        let url = server
            .as_ref()
            .map_or_else(|| format!("http://{}/v1", unused_port()), Server::url);
        let mut config = config(url);
        config.cycle_deadline = Some(Duration::from_millis(600));
        config.request_timeout = Some(Duration::from_millis(600));
        let mut llm = backend(config);
        let episode = EpisodeConfig {
            steps: 2,
            ..EpisodeConfig::default()
        };
        let log = run_episode(&episode, &mut llm, |_| {}).unwrap();
        assert!(!log.steps.is_empty(), "{name}");
        for step in &log.steps {
            assert!(
                step.cycle.plan.degraded.is_some(),
                "{name}: step {} not degraded",
                step.step
            );
            assert!(
                !step.cycle.faults.is_empty(),
                "{name}: step {} logged no fault",
                step.step
            );
            assert_eq!(
                step.cycle.plan.root.iter().map(|r| r.visits).sum::<u32>(),
                50,
                "{name}"
            );
        }
        let json = serde_json::to_string(&log).unwrap();
        assert!(
            json.contains("\"faults\":[{"),
            "{name}: the run log records the faults"
        );
    }
}

/// A port on 127.0.0.1 that nothing listens on (bound, then released).
fn unused_port() -> SocketAddr {
    TcpListener::bind("127.0.0.1:0")
        .unwrap()
        .local_addr()
        .unwrap()
}

/// Asks with the paper's example scene (ego 659; 992 and 712).
fn ask_scene(backend: &mut impl LlmBackend, samples: usize) -> LlmCycle {
    ask_about(backend, samples, &paper_example())
}

/// A llama.cpp-like server: applies `grammar` (answers the probe's forced
/// shape), ignores `n`, refuses OpenAI's `json_schema` with a 500.
fn grammar_server() -> Server {
    Server::start(|_, body| {
        if body["response_format"]["type"] == "json_schema" {
            return Reply::status(500);
        }
        match body["grammar"].as_str() {
            Some(g) if g.contains("ctrail-") => Reply::ok(chat(&["ctrail-042".to_owned()])),
            Some(_) => Reply::ok(chat(&[
                "Action: Faster\nRelation: [(659, 992, RightAhead), (659, 712, Ahead)]".to_owned(),
            ])),
            None => Reply::ok(chat(&["Sure! I think we should go.".to_owned()])),
        }
    })
}

#[test]
fn auto_probes_once_then_sends_this_scenes_grammar_and_its_max_tokens() {
    let server = grammar_server();
    let url = server.url();
    let mut b = backend(OpenAiConfig {
        constrain: ConstrainMode::Auto,
        ..config(url.clone())
    });
    let (constraint, notice) = b.resolve_constraint();
    assert_eq!(constraint, Constraint::Grammar);
    assert_eq!(notice, None);
    // The probe asked n = 2 and got one choice: n is ignored.
    assert_eq!(b.server_honours_n(), Some(false));
    assert!(b.name().ends_with("constrain=grammar"), "{}", b.name());
    let cycle = ask_scene(&mut b, 3);
    assert!(cycle.answers.iter().all(|a| a.text.is_ok()), "{cycle:?}");
    let seen = server.seen.lock().unwrap();
    // One probe, then three concurrent n = 1 requests (n is known ignored).
    assert_eq!(seen.len(), 4);
    let body = &seen[1].body;
    assert_eq!(body["n"], 1);
    let grammar = body["grammar"].as_str().unwrap();
    assert!(grammar.contains(r#""(659, 992, " rel ")""#), "{grammar}");
    assert!(grammar.contains(r#""(659, 712, " rel ")""#), "{grammar}");
    // The longest reply the grammar allows, not the request's 64.
    assert_eq!(body["max_tokens"], 79);
    drop(seen);

    // A second back-end for the same URL and model asks no probe again.
    let mut again = backend(OpenAiConfig {
        constrain: ConstrainMode::Auto,
        ..config(url)
    });
    assert_eq!(again.resolve_constraint().0, Constraint::Grammar);
    assert_eq!(server.requests(), 4);
}

#[test]
fn json_schema_finds_the_spelling_the_server_takes() {
    let server = Server::start(|_, body| {
        let format = &body["response_format"];
        if format["type"] == "json_schema" {
            return Reply::status(500);
        }
        if format["type"] == "json_object" && format["schema"].is_object() {
            let text = if format["schema"]["properties"]["ctrail"].is_object() {
                r#"{"ctrail": 4711}"#
            } else {
                r#"{"Action": "Slower", "Relation": [[659, 712, "Ahead"]]}"#
            };
            return Reply::ok(chat(&[text.to_owned(), text.to_owned()]));
        }
        Reply::status(400)
    });
    let mut b = backend(OpenAiConfig {
        constrain: ConstrainMode::JsonSchema,
        model: "schema-model".into(),
        ..config(server.url())
    });
    assert_eq!(
        b.resolve_constraint().0,
        Constraint::JsonSchema(SchemaField::JsonObject)
    );
    assert_eq!(b.server_honours_n(), Some(true));
    let cycle = ask_scene(&mut b, 2);
    assert_eq!(
        texts(&cycle),
        [r#"{"Action": "Slower", "Relation": [[659, 712, "Ahead"]]}"#; 2]
    );
    let seen = server.seen.lock().unwrap();
    let last = &seen.last().unwrap().body;
    assert_eq!(last["n"], 2);
    let schema = &last["response_format"]["schema"];
    assert_eq!(
        schema["properties"]["Relation"]["items"]["prefixItems"][1],
        json!({"enum": [992, 712]})
    );
    assert!(last.get("grammar").is_none());
}

#[test]
fn auto_falls_back_to_off_with_a_notice_when_nothing_is_taken() {
    // Takes any field and ignores it: the probe's forced shapes never come back.
    let server = Server::start(|_, _| Reply::ok(chat(&["Hello there!".to_owned()])));
    let mut b = backend(OpenAiConfig {
        constrain: ConstrainMode::Auto,
        model: "plain-model".into(),
        ..config(server.url())
    });
    let (constraint, notice) = b.resolve_constraint();
    assert_eq!(constraint, Constraint::Off);
    let notice = notice.unwrap();
    assert!(
        notice.contains("unconstrained") && !notice.contains('\n'),
        "{notice}"
    );
    let probes = server.requests();
    assert_eq!(probes, 3, "grammar, then both schema spellings");
    ask_scene(&mut b, 1);
    let seen = server.seen.lock().unwrap();
    let body = &seen.last().unwrap().body;
    assert!(body.get("grammar").is_none() && body.get("response_format").is_none());
    assert_eq!(body["max_tokens"], 64);
}

#[test]
fn a_batch_that_times_out_makes_later_cycles_ask_singles() {
    let server = Server::start(|_, body| {
        let reply = Reply::ok(honest(body, "t"));
        if body["n"].as_u64() == Some(3) {
            reply.after(Duration::from_secs(2))
        } else {
            reply
        }
    });
    let mut b = backend(OpenAiConfig {
        request_timeout: Some(Duration::from_millis(200)),
        cycle_deadline: Some(Duration::from_secs(1)),
        ..config(server.url())
    });
    let first = ask(&mut b, 3);
    assert!(first.answers.iter().all(|a| a.text.is_err()));
    assert_eq!(b.server_honours_n(), Some(false));
    let hint = b.limit_hint(&LlmFault::Timeout).unwrap();
    assert!(
        hint.contains("--request-timeout") && hint.contains("as set"),
        "{hint}"
    );
    let second = ask(&mut b, 3);
    assert_eq!(texts(&second).len(), 3);
    assert_eq!(server.n_values(), vec![3, 1, 1, 1]);
}
