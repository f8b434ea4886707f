//! The LLM side of the Recall stage (SPEC §3): a backend takes one prompt
//! and returns `M` sampled answers per cycle, each a text or a typed
//! [`LlmFault`], never a panic.
//!
//! - [`LlmBackend`]: the one trait every backend implements.
//! - [`openai`]: OpenAI-compatible chat completions over HTTP (rustls).
//! - [`constrain`]: the grammar and JSON schema every reply to a prompt
//!   must follow (constrained decoding).
//! - [`probe`]: what a server accepts, asked once per URL.
//! - [`limits`]: timeouts sized from the prompt when none is set;
//!   [`hints`] says which one a timeout hit and how to raise it.
//! - [`quality`]: clean share and raw and trusted RPA of a cycle's answers.
//! - [`cache`]: an opt-in on-disk response cache around any backend.
//! - [`deadline`]: any backend on a thread of its own, cut off at a
//!   deadline, for a planner that must not wait.
//!
//! A backend always answers: a cycle holds exactly `samples` answers, the
//! failed ones carry their fault, and [`LlmCycle::faults`] lists every fault
//! seen on the way, retried ones included, so a run log can count them.

pub mod cache;
pub mod constrain;
pub mod deadline;
pub mod hints;
pub mod limits;
pub mod openai;
pub mod probe;
pub mod quality;

use ctrail_core::observation::Observation;
use serde::{Deserialize, Serialize};
use std::fmt;
use std::time::Duration;

/// One cycle's question to a backend.
#[derive(Clone, Copy, Debug)]
pub struct LlmRequest<'a> {
    /// The prompt text, sent as the one user message.
    pub prompt: &'a str,
    /// How many independent answers to sample (`M`, SPEC §3).
    pub samples: usize,
    /// Sampling temperature. A backend may substitute its configured default
    /// when this is not a finite number ≥ 0.
    pub temperature: f32,
    /// Longest answer, in tokens. A backend may substitute its configured
    /// default when this is 0.
    pub max_tokens: u32,
    /// The planning cycle this request belongs to.
    pub cycle: u64,
    /// The observation the prompt was built from (offline backends read it;
    /// HTTP backends ignore it).
    pub observation: &'a Observation,
}

/// Why one answer (or one attempt at it) failed.
#[derive(Clone, Debug, PartialEq, Eq, Serialize, Deserialize)]
#[serde(tag = "kind", content = "detail", rename_all = "snake_case")]
pub enum LlmFault {
    /// The request took longer than the per-request timeout.
    Timeout,
    /// The answer was not in by the cycle's deadline.
    DeadlineMissed,
    /// No connection, or the connection broke before a status came back.
    Connection(String),
    /// The server answered with a status that is an error (not 429).
    Http {
        /// The HTTP status code.
        status: u16,
    },
    /// The server answered 429 Too Many Requests.
    RateLimited,
    /// The body was not a chat-completion reply (truncated or invalid JSON,
    /// a choice without text).
    Malformed(String),
    /// The reply parsed but held no choice.
    EmptyChoices,
    /// The backend could not be used at all (bad configuration, no runtime).
    Setup(String),
}

impl LlmFault {
    /// A stable lower-case name for counting in logs (`timeout`, `http`, …).
    #[must_use]
    pub const fn name(&self) -> &'static str {
        match self {
            LlmFault::Timeout => "timeout",
            LlmFault::DeadlineMissed => "deadline_missed",
            LlmFault::Connection(_) => "connection",
            LlmFault::Http { .. } => "http",
            LlmFault::RateLimited => "rate_limited",
            LlmFault::Malformed(_) => "malformed",
            LlmFault::EmptyChoices => "empty_choices",
            LlmFault::Setup(_) => "setup",
        }
    }

    /// Whether the same request may succeed when sent again (429 and 5xx).
    #[must_use]
    pub const fn is_retryable(&self) -> bool {
        match self {
            LlmFault::RateLimited => true,
            LlmFault::Http { status } => *status >= 500 && *status <= 599,
            _ => false,
        }
    }
}

impl fmt::Display for LlmFault {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        match self {
            LlmFault::Timeout => f.write_str("request timed out"),
            LlmFault::DeadlineMissed => f.write_str("answer missed the cycle deadline"),
            LlmFault::Connection(why) => write!(f, "connection failed: {why}"),
            LlmFault::Http { status } => write!(f, "HTTP status {status}"),
            LlmFault::RateLimited => f.write_str("rate limited (HTTP 429)"),
            LlmFault::Malformed(why) => write!(f, "malformed reply: {why}"),
            LlmFault::EmptyChoices => f.write_str("reply held no choices"),
            LlmFault::Setup(why) => write!(f, "backend not usable: {why}"),
        }
    }
}

impl std::error::Error for LlmFault {}

/// One sampled answer.
#[derive(Clone, Debug, PartialEq, Serialize)]
pub struct LlmAnswer {
    /// The reply text, or why there is none.
    pub text: Result<String, LlmFault>,
    /// From sending the answer's request to its final outcome, retries and
    /// back-off included (for a missed deadline: until the deadline).
    pub latency: Duration,
    /// HTTP attempts made for this answer (0 for a cache hit).
    pub attempts: u32,
    /// Whether the answer came from the response cache.
    pub cached: bool,
}

impl LlmAnswer {
    /// An answer that failed without any attempt (setup errors, deadline).
    #[must_use]
    pub fn failed(fault: LlmFault, latency: Duration, attempts: u32) -> Self {
        LlmAnswer {
            text: Err(fault),
            latency,
            attempts,
            cached: false,
        }
    }
}

/// Everything one cycle's query produced.
#[derive(Clone, Debug, PartialEq, Serialize)]
pub struct LlmCycle {
    /// Exactly [`LlmRequest::samples`] answers, sample `k` at index `k`.
    pub answers: Vec<LlmAnswer>,
    /// Wall time of the whole query.
    pub elapsed: Duration,
    /// Whether at least one answer was cut off by the cycle deadline.
    pub deadline_missed: bool,
    /// Every fault seen, in the order seen, including those of attempts that
    /// a retry later made good.
    pub faults: Vec<LlmFault>,
}

impl LlmCycle {
    /// The texts of the answers that have one, in sample order.
    pub fn texts(&self) -> impl Iterator<Item = &str> {
        self.answers.iter().filter_map(|a| a.text.as_deref().ok())
    }
}

/// A source of sampled LLM answers. Implementations never panic on any
/// input or server behaviour: every failure is an [`LlmFault`] in the cycle.
pub trait LlmBackend {
    /// A name that identifies the backend and its model (used in logs and as
    /// the model part of cache keys).
    fn name(&self) -> String;

    /// Samples `request.samples` answers to `request.prompt`.
    fn query(&mut self, request: &LlmRequest<'_>) -> LlmCycle;

    /// For a timeout or a missed deadline of the last cycle: which limit it
    /// hit, its value and how to raise it (one line), if the backend knows.
    fn limit_hint(&self, _fault: &LlmFault) -> Option<String> {
        None
    }
}

impl<B: LlmBackend + ?Sized> LlmBackend for Box<B> {
    fn name(&self) -> String {
        (**self).name()
    }

    fn query(&mut self, request: &LlmRequest<'_>) -> LlmCycle {
        (**self).query(request)
    }

    fn limit_hint(&self, fault: &LlmFault) -> Option<String> {
        (**self).limit_hint(fault)
    }
}
