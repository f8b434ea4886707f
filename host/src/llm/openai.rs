//! OpenAI-compatible chat completions over HTTP (rustls, no OpenSSL).
//!
//! One cycle: `POST {base_url}/chat/completions` with the prompt as the one
//! user message and `n = samples`. Servers that ignore `n` (llama.cpp's
//! Python server, Ollama) send back fewer choices; the rest are asked for
//! as concurrent `n = 1` requests, and once a server has been seen doing so
//! the backend sends every later cycle as `samples` concurrent `n = 1`
//! requests from the start, which saves a round trip.
//!
//! With [`OpenAiConfig::constrain`] the replies are constrained
//! ([`super::constrain`]): a GBNF grammar or a JSON schema generated from
//! each prompt's observation goes with every request, and `max_tokens` is
//! the longest reply it allows. `auto` probes the server once
//! ([`super::probe`]), which also tells whether it honours `n`.
//!
//! Time is bounded twice: every request by [`OpenAiConfig::request_timeout`]
//! ([`LlmFault::Timeout`]) and the whole cycle by
//! [`OpenAiConfig::cycle_deadline`]: answers not in by then are
//! [`LlmFault::DeadlineMissed`], and the call returns at the deadline.
//! Either left unset is sized from the prompt's length ([`super::limits`]).
//! A batched `n = M` request that fails on time makes the back-end ask
//! `M` concurrent `n = 1` requests from then on.
//! 429 and 5xx are retried with exponential back-off (honouring
//! `Retry-After`) while the retry can still start before the deadline.
//!
//! The API key comes from `CTRAIL_API_KEY` (or [`ApiKey::new`]) and is sent
//! as a bearer token. It is never printed: [`ApiKey`] and [`OpenAiBackend`]
//! redact it in `Debug`, neither has `Display`, and the header value is
//! marked sensitive.

use super::constrain::{ConstrainMode, Constraint, ReplyShape, SchemaField};
use super::limits::CycleLimits;
use super::probe::{self, Question};
use super::{LlmAnswer, LlmBackend, LlmCycle, LlmFault, LlmRequest};
use reqwest::header::{AUTHORIZATION, CONTENT_TYPE, HeaderMap, HeaderValue, RETRY_AFTER};
use serde::{Deserialize, Serialize};
use std::collections::HashMap;
use std::fmt;
use std::sync::atomic::{AtomicU32, Ordering};
use std::sync::{Arc, Mutex, PoisonError};
use std::time::{Duration, Instant};
use tokio::task::{Id, JoinSet};

/// The environment variable the API key is read from.
pub const API_KEY_ENV: &str = "CTRAIL_API_KEY";

/// Settings of the OpenAI-compatible backend. Durations are seconds (a
/// float) in configuration files.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct OpenAiConfig {
    /// Base URL of the API, up to and including the version
    /// (`http://127.0.0.1:8765/v1`); `/chat/completions` is appended.
    pub base_url: String,
    /// Model name sent in every request.
    pub model: String,
    /// Temperature used when the request's is not a finite number ≥ 0
    /// (default 0.7).
    pub temperature: f32,
    /// Longest answer in tokens, used when the request asks for 0
    /// (default 256).
    pub max_tokens: u32,
    /// Longest one HTTP request may take, body included; unset (the
    /// default), the cycle's deadline.
    #[serde(with = "opt_secs")]
    pub request_timeout: Option<Duration>,
    /// Longest one cycle's query may take, all samples and retries
    /// included; unset (the default), sized from the prompt's length, `M`
    /// and `max_tokens` ([`super::limits::sized`]).
    #[serde(with = "opt_secs")]
    pub cycle_deadline: Option<Duration>,
    /// Which constraint to send (default `auto`).
    pub constrain: ConstrainMode,
    /// Retries after the first attempt, on 429 and 5xx only (default 3).
    pub max_retries: u32,
    /// First back-off; it doubles at every retry (default 0.2 s).
    #[serde(with = "secs")]
    pub backoff_base: Duration,
}

impl Default for OpenAiConfig {
    fn default() -> Self {
        OpenAiConfig {
            base_url: "http://127.0.0.1:8765/v1".into(),
            model: "smollm2-135m-instruct".into(),
            temperature: 0.7,
            max_tokens: 256,
            request_timeout: None,
            cycle_deadline: None,
            constrain: ConstrainMode::Auto,
            max_retries: 3,
            backoff_base: Duration::from_millis(200),
        }
    }
}

/// An API key. Its text is reachable only by the backend that sends it.
#[derive(Clone, PartialEq, Eq)]
pub struct ApiKey(String);

impl ApiKey {
    /// Wraps a key.
    #[must_use]
    pub fn new(key: impl Into<String>) -> Self {
        ApiKey(key.into())
    }

    /// The key in [`API_KEY_ENV`], if set and not blank.
    #[must_use]
    pub fn from_env() -> Option<Self> {
        std::env::var(API_KEY_ENV)
            .ok()
            .filter(|k| !k.trim().is_empty())
            .map(ApiKey)
    }
}

impl fmt::Debug for ApiKey {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        f.write_str("ApiKey(<redacted>)")
    }
}

/// The OpenAI-compatible backend. It owns a small tokio runtime, so
/// [`LlmBackend::query`] is an ordinary blocking call; it must not be called
/// from inside another tokio runtime (it then answers
/// [`LlmFault::Setup`] rather than panic).
pub struct OpenAiBackend {
    config: OpenAiConfig,
    endpoint: reqwest::Url,
    auth: Option<HeaderValue>,
    client: reqwest::Client,
    runtime: Option<tokio::runtime::Runtime>,
    honours_n: Option<bool>,
    /// The constraint sent, once `auto` (or the schema's spelling) is known.
    constraint: Option<Constraint>,
    /// The limits of the last cycle.
    last_limits: Option<CycleLimits>,
}

impl fmt::Debug for OpenAiBackend {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        f.debug_struct("OpenAiBackend")
            .field("config", &self.config)
            .field("endpoint", &self.endpoint.as_str())
            .field("api_key", &self.auth.as_ref().map(|_| "<redacted>"))
            .field("honours_n", &self.honours_n)
            .field("constraint", &self.constraint)
            .finish_non_exhaustive()
    }
}

impl OpenAiBackend {
    /// A backend with the API key from [`API_KEY_ENV`] (none when unset).
    ///
    /// # Errors
    /// [`LlmFault::Setup`] when the base URL is not an http(s) URL, the key
    /// cannot be a header, or the HTTP client or runtime cannot be built.
    pub fn new(config: OpenAiConfig) -> Result<Self, LlmFault> {
        Self::with_api_key(config, ApiKey::from_env())
    }

    /// A backend with an explicit API key (or none).
    ///
    /// # Errors
    /// As [`OpenAiBackend::new`].
    pub fn with_api_key(config: OpenAiConfig, key: Option<ApiKey>) -> Result<Self, LlmFault> {
        let endpoint = endpoint(&config.base_url)?;
        let auth = match key {
            Some(ApiKey(key)) => {
                let mut value = HeaderValue::from_str(&format!("Bearer {key}")).map_err(|_| {
                    LlmFault::Setup("the API key is not a valid header value".into())
                })?;
                value.set_sensitive(true);
                Some(value)
            }
            None => None,
        };
        let client = reqwest::Client::builder()
            .connect_timeout(
                config
                    .request_timeout
                    .unwrap_or(Duration::MAX)
                    .min(Duration::from_secs(10)),
            )
            .build()
            .map_err(|e| LlmFault::Setup(format!("HTTP client: {}", error_chain(&e))))?;
        // One worker keeps the connection pool's tasks running between
        // cycles (a current-thread runtime would leave closed connections
        // undetected until the next request tripped on them).
        let runtime = tokio::runtime::Builder::new_multi_thread()
            .worker_threads(1)
            .thread_name("ctrail-llm")
            .enable_all()
            .build()
            .map_err(|e| LlmFault::Setup(format!("tokio runtime: {e}")))?;
        Ok(OpenAiBackend {
            config,
            endpoint,
            auth,
            client,
            runtime: Some(runtime),
            honours_n: None,
            constraint: None,
            last_limits: None,
        })
    }

    /// The configuration.
    #[must_use]
    pub fn config(&self) -> &OpenAiConfig {
        &self.config
    }

    /// The full URL requests go to.
    #[must_use]
    pub fn endpoint(&self) -> &str {
        self.endpoint.as_str()
    }

    /// What the backend has learned about `n`: `Some(false)` once the server
    /// returned fewer choices than asked, `Some(true)` once it returned all.
    #[must_use]
    pub fn server_honours_n(&self) -> Option<bool> {
        self.honours_n
    }

    /// The constraint the back-end sends, finding it out first if it must
    /// (`auto` probes the server, `json-schema` the spelling it takes),
    /// with a one-line notice when the answer is not what was asked for.
    /// Called by the first query when not called before.
    pub fn resolve_constraint(&mut self) -> (Constraint, Option<String>) {
        if let Some(c) = self.constraint {
            return (c, None);
        }
        let question = match self.config.constrain {
            ConstrainMode::Off => return self.settle(Constraint::Off, None),
            ConstrainMode::Grammar => return self.settle(Constraint::Grammar, None),
            ConstrainMode::Auto => Question::Any,
            ConstrainMode::JsonSchema => Question::Schema,
        };
        let Some(runtime) = self.runtime.as_ref() else {
            return (Constraint::Off, None);
        };
        if tokio::runtime::Handle::try_current().is_ok() {
            return (Constraint::Off, None);
        }
        let target = probe::Target {
            client: &self.client,
            endpoint: &self.endpoint,
            auth: self.auth.as_ref(),
            model: &self.config.model,
            timeout: self
                .config
                .request_timeout
                .or(self.config.cycle_deadline)
                .unwrap_or(PROBE_TIMEOUT)
                .min(PROBE_TIMEOUT),
        };
        let url = &self.config.base_url;
        match runtime.block_on(probe::capabilities(&target, question)) {
            Err(fault) => {
                // Settled for this back-end only: the process's cache keeps
                // no answer, so the next back-end asks again.
                let notice = format!(
                    "--constrain {}: could not probe {url} ({fault}); replies are unconstrained",
                    self.config.constrain.name()
                );
                self.settle(Constraint::Off, Some(notice))
            }
            Ok(found) => {
                if found.honours_n.is_some() {
                    self.honours_n = found.honours_n;
                }
                match (self.config.constrain, found) {
                    (ConstrainMode::Auto, f) if f.grammar => self.settle(Constraint::Grammar, None),
                    (
                        _,
                        probe::Capabilities {
                            schema: Some(field),
                            ..
                        },
                    ) => self.settle(Constraint::JsonSchema(field), None),
                    (ConstrainMode::JsonSchema, _) => self.settle(
                        Constraint::JsonSchema(SchemaField::JsonSchema),
                        Some(format!(
                            "--constrain json-schema: {url} applied no JSON schema to a probe; \
                             sending OpenAI's response_format anyway"
                        )),
                    ),
                    _ => self.settle(
                        Constraint::Off,
                        Some(format!(
                            "--constrain auto: {url} takes neither a GBNF grammar nor a JSON \
                             schema; replies are unconstrained (--constrain off)"
                        )),
                    ),
                }
            }
        }
    }

    fn settle(
        &mut self,
        constraint: Constraint,
        notice: Option<String>,
    ) -> (Constraint, Option<String>) {
        self.constraint = Some(constraint);
        (constraint, notice)
    }

    /// The limits the last cycle ran under.
    #[must_use]
    pub fn last_limits(&self) -> Option<CycleLimits> {
        self.last_limits
    }
}

/// Longest a probe request may take.
const PROBE_TIMEOUT: Duration = Duration::from_secs(60);

impl Drop for OpenAiBackend {
    fn drop(&mut self) {
        // Never blocks, so dropping the backend is safe anywhere, even
        // inside another runtime.
        if let Some(runtime) = self.runtime.take() {
            runtime.shutdown_background();
        }
    }
}

impl LlmBackend for OpenAiBackend {
    fn name(&self) -> String {
        let constraint = match self.constraint {
            Some(c) => c.name(),
            None => self.config.constrain.name(),
        };
        format!(
            "openai:{}@{} constrain={constraint}",
            self.config.model, self.config.base_url
        )
    }

    fn limit_hint(&self, fault: &LlmFault) -> Option<String> {
        let limits = self.last_limits?;
        match fault {
            LlmFault::Timeout => Some(format!(
                "an LLM request hit its timeout of {:.0} s ({}); raise it with \
                 --request-timeout SECONDS (or request_timeout under [openai] in the --config file)",
                limits.request_timeout.as_secs_f64(),
                limits.request_source.describe()
            )),
            LlmFault::DeadlineMissed => Some(format!(
                "a step's answers were not all in by the cycle deadline of {:.0} s ({}); raise it \
                 with --deadline SECONDS (or cycle_deadline under [openai] in the --config file)",
                limits.cycle_deadline.as_secs_f64(),
                limits.deadline_source.describe()
            )),
            _ => None,
        }
    }

    fn query(&mut self, request: &LlmRequest<'_>) -> LlmCycle {
        let started = Instant::now();
        let samples = request.samples;
        let fail_all = |fault: LlmFault| LlmCycle {
            answers: vec![LlmAnswer::failed(fault.clone(), Duration::ZERO, 0); samples],
            elapsed: started.elapsed(),
            deadline_missed: false,
            faults: vec![fault],
        };
        if samples == 0 {
            return LlmCycle {
                answers: Vec::new(),
                elapsed: started.elapsed(),
                deadline_missed: false,
                faults: Vec::new(),
            };
        }
        if tokio::runtime::Handle::try_current().is_ok() {
            return fail_all(LlmFault::Setup(
                "query called from inside a tokio runtime".into(),
            ));
        }
        if self.runtime.is_none() {
            return fail_all(LlmFault::Setup("no runtime".into()));
        }
        let constraint = match self.constraint {
            Some(c) => c,
            None => {
                let (c, notice) = self.resolve_constraint();
                if let Some(notice) = notice {
                    eprintln!("ctrail: {notice}");
                }
                c
            }
        };
        let Some(runtime) = self.runtime.as_ref() else {
            return fail_all(LlmFault::Setup("no runtime".into()));
        };
        let shape = ReplyShape::of(request.observation);
        let grammar = (constraint == Constraint::Grammar).then(|| shape.gbnf());
        let response_format = match constraint {
            Constraint::JsonSchema(field) => Some(field.response_format(&shape.json_schema())),
            _ => None,
        };
        let temperature = if request.temperature.is_finite() && request.temperature >= 0.0 {
            request.temperature
        } else {
            self.config.temperature
        };
        let max_tokens = match shape.max_tokens(constraint) {
            Some(longest) => longest,
            None if request.max_tokens == 0 => self.config.max_tokens,
            None => request.max_tokens,
        };
        let body = |n: usize| {
            serde_json::to_vec(&ChatRequest {
                model: &self.config.model,
                messages: [Message {
                    role: "user",
                    content: request.prompt,
                }],
                n,
                temperature,
                max_tokens,
                grammar: grammar.as_deref(),
                response_format: response_format.as_ref(),
            })
            .map_err(|e| LlmFault::Setup(format!("request body: {e}")))
        };
        let (batch_body, single_body) = match (body(samples), body(1)) {
            (Ok(b), Ok(s)) => (b, s),
            (Err(fault), _) | (_, Err(fault)) => return fail_all(fault),
        };
        let limits = CycleLimits::resolve(
            self.config.request_timeout,
            self.config.cycle_deadline,
            request.prompt.len(),
            samples,
            max_tokens,
        );
        self.last_limits = Some(limits);
        // A deadline too far to represent is no deadline.
        let deadline = started
            .checked_add(limits.cycle_deadline)
            .or_else(|| started.checked_add(Duration::from_secs(86_400 * 365)))
            .unwrap_or(started);
        let shared = Arc::new(Shared {
            client: self.client.clone(),
            endpoint: self.endpoint.clone(),
            auth: self.auth.clone(),
            request_timeout: limits.request_timeout,
            max_retries: self.config.max_retries,
            backoff_base: self.config.backoff_base,
            deadline,
            faults: Mutex::new(Vec::new()),
        });
        let plan = Plan {
            samples,
            batch: samples > 1 && self.honours_n != Some(false),
            batch_body,
            single_body,
        };
        let (slots, learned) = runtime.block_on(run_cycle(Arc::clone(&shared), plan));
        if learned.is_some() {
            self.honours_n = learned;
        }
        let mut faults =
            std::mem::take(&mut *shared.faults.lock().unwrap_or_else(PoisonError::into_inner));
        let answers: Vec<LlmAnswer> = slots
            .into_iter()
            .map(|slot| {
                slot.unwrap_or_else(|| {
                    // Unreachable by construction: every slot is filled or missed.
                    let fault = LlmFault::Setup("an answer was lost".into());
                    faults.push(fault.clone());
                    LlmAnswer::failed(fault, started.elapsed(), 0)
                })
            })
            .collect();
        let deadline_missed = answers
            .iter()
            .any(|a| a.text == Err(LlmFault::DeadlineMissed));
        LlmCycle {
            answers,
            elapsed: started.elapsed(),
            deadline_missed,
            faults,
        }
    }
}

fn endpoint(base_url: &str) -> Result<reqwest::Url, LlmFault> {
    let url = format!("{}/chat/completions", base_url.trim_end_matches('/'));
    let parsed = reqwest::Url::parse(&url)
        .map_err(|e| LlmFault::Setup(format!("base URL {base_url:?}: {e}")))?;
    match parsed.scheme() {
        "http" | "https" => Ok(parsed),
        other => Err(LlmFault::Setup(format!(
            "base URL scheme {other:?} is not http or https"
        ))),
    }
}

#[derive(Serialize)]
struct ChatRequest<'a> {
    model: &'a str,
    messages: [Message<'a>; 1],
    n: usize,
    temperature: f32,
    max_tokens: u32,
    #[serde(skip_serializing_if = "Option::is_none")]
    grammar: Option<&'a str>,
    #[serde(skip_serializing_if = "Option::is_none")]
    response_format: Option<&'a serde_json::Value>,
}

#[derive(Serialize)]
struct Message<'a> {
    role: &'a str,
    content: &'a str,
}

#[derive(Deserialize)]
struct ChatResponse {
    choices: Vec<Choice>,
}

#[derive(Deserialize)]
struct Choice {
    #[serde(default)]
    index: Option<usize>,
    #[serde(default)]
    message: Option<ChoiceMessage>,
    /// Legacy completions put the text here.
    #[serde(default)]
    text: Option<String>,
}

#[derive(Deserialize)]
struct ChoiceMessage {
    #[serde(default)]
    content: Option<String>,
}

/// The choices of one reply in index order, each a text or why not.
type Choices = Vec<Result<String, LlmFault>>;

fn parse_choices(body: &[u8]) -> Result<Choices, LlmFault> {
    let reply: ChatResponse = serde_json::from_slice(body)
        .map_err(|e| LlmFault::Malformed(format!("not a chat completion: {e}")))?;
    if reply.choices.is_empty() {
        return Err(LlmFault::EmptyChoices);
    }
    let mut choices: Vec<(usize, Result<String, LlmFault>)> = reply
        .choices
        .into_iter()
        .enumerate()
        .map(|(position, choice)| {
            let text = choice
                .message
                .and_then(|m| m.content)
                .or(choice.text)
                .ok_or_else(|| LlmFault::Malformed("a choice without message content".into()));
            (choice.index.unwrap_or(position), text)
        })
        .collect();
    choices.sort_by_key(|(index, _)| *index);
    Ok(choices.into_iter().map(|(_, text)| text).collect())
}

/// What every request task of one cycle shares.
struct Shared {
    client: reqwest::Client,
    endpoint: reqwest::Url,
    auth: Option<HeaderValue>,
    request_timeout: Duration,
    max_retries: u32,
    backoff_base: Duration,
    deadline: Instant,
    /// Every fault as it happens, so those of tasks cut off at the deadline
    /// are kept too.
    faults: Mutex<Vec<LlmFault>>,
}

impl Shared {
    fn record(&self, fault: &LlmFault) {
        self.faults
            .lock()
            .unwrap_or_else(PoisonError::into_inner)
            .push(fault.clone());
    }
}

struct Plan {
    samples: usize,
    batch: bool,
    batch_body: Vec<u8>,
    single_body: Vec<u8>,
}

/// Which samples a request task fills.
#[derive(Clone, Copy)]
enum Job {
    /// The one `n = samples` request: fills samples from 0 on.
    Batch,
    /// An `n = 1` request for one sample.
    Single(usize),
}

/// A request task's final outcome.
struct Outcome {
    choices: Result<Choices, LlmFault>,
    attempts: u32,
    latency: Duration,
}

struct Pending {
    job: Job,
    started: Instant,
    attempts: Arc<AtomicU32>,
}

async fn run_cycle(shared: Arc<Shared>, plan: Plan) -> (Vec<Option<LlmAnswer>>, Option<bool>) {
    let mut slots: Vec<Option<LlmAnswer>> = vec![None; plan.samples];
    let mut learned = None;
    let mut tasks = JoinSet::new();
    let mut pending: HashMap<Id, Pending> = HashMap::new();
    if plan.batch {
        spawn(&mut tasks, &mut pending, &shared, &plan, Job::Batch);
    } else {
        for k in 0..plan.samples {
            spawn(&mut tasks, &mut pending, &shared, &plan, Job::Single(k));
        }
    }
    let deadline = tokio::time::sleep_until(tokio::time::Instant::from_std(shared.deadline));
    tokio::pin!(deadline);
    loop {
        // The deadline first: an answer that lands in the same wake-up as
        // the deadline is already late.
        let joined = tokio::select! {
            biased;
            () = &mut deadline => break,
            joined = tasks.join_next_with_id() => joined,
        };
        let (id, outcome) = match joined {
            None => break,
            Some(Ok((id, outcome))) => (id, outcome),
            Some(Err(error)) => {
                let fault = LlmFault::Setup(format!("request task failed: {error}"));
                shared.record(&fault);
                let attempts = pending
                    .get(&error.id())
                    .map_or(0, |p| p.attempts.load(Ordering::Relaxed));
                let outcome = Outcome {
                    choices: Err(fault),
                    attempts,
                    latency: Duration::ZERO,
                };
                (error.id(), outcome)
            }
        };
        let Some(done) = pending.remove(&id) else {
            continue;
        };
        match (done.job, outcome.choices) {
            (Job::Batch, Ok(choices)) => {
                let got = choices.len().min(plan.samples);
                learned = Some(got >= plan.samples);
                for (slot, text) in slots.iter_mut().zip(choices) {
                    *slot = Some(LlmAnswer {
                        text,
                        latency: outcome.latency,
                        attempts: outcome.attempts,
                        cached: false,
                    });
                }
                for k in got..plan.samples {
                    spawn(&mut tasks, &mut pending, &shared, &plan, Job::Single(k));
                }
            }
            (Job::Batch, Err(fault)) => {
                if matches!(fault, LlmFault::Timeout | LlmFault::DeadlineMissed) {
                    // Nothing was learned of `n`; `n = 1` requests work on
                    // every server, so ask that way from now on.
                    learned = Some(false);
                }
                for slot in &mut slots {
                    *slot = Some(LlmAnswer::failed(
                        fault.clone(),
                        outcome.latency,
                        outcome.attempts,
                    ));
                }
            }
            (Job::Single(k), choices) => {
                let text = choices
                    .and_then(|c| c.into_iter().next().unwrap_or(Err(LlmFault::EmptyChoices)));
                if let Some(slot) = slots.get_mut(k) {
                    *slot = Some(LlmAnswer {
                        text,
                        latency: outcome.latency,
                        attempts: outcome.attempts,
                        cached: false,
                    });
                }
            }
        }
    }
    tasks.abort_all();
    if learned.is_none() && pending.values().any(|p| matches!(p.job, Job::Batch)) {
        learned = Some(false);
    }
    // What is still pending missed the deadline; say how long it waited.
    let now = Instant::now();
    for missed in pending.values() {
        let answer = LlmAnswer::failed(
            LlmFault::DeadlineMissed,
            now.saturating_duration_since(missed.started),
            missed.attempts.load(Ordering::Relaxed),
        );
        let fill = |slot: &mut Option<LlmAnswer>| {
            if slot.is_none() {
                shared.record(&LlmFault::DeadlineMissed);
                *slot = Some(answer.clone());
            }
        };
        match missed.job {
            Job::Batch => slots.iter_mut().for_each(fill),
            Job::Single(k) => slots.get_mut(k).into_iter().for_each(fill),
        }
    }
    (slots, learned)
}

fn spawn(
    tasks: &mut JoinSet<Outcome>,
    pending: &mut HashMap<Id, Pending>,
    shared: &Arc<Shared>,
    plan: &Plan,
    job: Job,
) {
    let body = match job {
        Job::Batch => plan.batch_body.clone(),
        Job::Single(_) => plan.single_body.clone(),
    };
    let attempts = Arc::new(AtomicU32::new(0));
    let handle = tasks.spawn(send(Arc::clone(shared), body, Arc::clone(&attempts)));
    pending.insert(
        handle.id(),
        Pending {
            job,
            started: Instant::now(),
            attempts,
        },
    );
}

/// One request with its retries.
async fn send(shared: Arc<Shared>, body: Vec<u8>, attempts: Arc<AtomicU32>) -> Outcome {
    let started = Instant::now();
    let mut made = 0u32;
    loop {
        made = made.saturating_add(1);
        attempts.store(made, Ordering::Relaxed);
        let fault = match attempt(&shared, body.clone()).await {
            Ok(choices) => {
                for fault in choices.iter().filter_map(|c| c.as_ref().err()) {
                    shared.record(fault);
                }
                return Outcome {
                    choices: Ok(choices),
                    attempts: made,
                    latency: started.elapsed(),
                };
            }
            Err((fault, retry_after)) => {
                // The request's timeout is clipped to the cycle's deadline
                // (`--deadline`), so a timeout at or past the deadline is
                // the deadline missed, whichever timer the runtime woke first.
                let fault = if fault == LlmFault::Timeout && Instant::now() >= shared.deadline {
                    LlmFault::DeadlineMissed
                } else {
                    fault
                };
                shared.record(&fault);
                if !fault.is_retryable() || made > shared.max_retries {
                    fault
                } else {
                    let shift = made.saturating_sub(1).min(16);
                    let delay = shared
                        .backoff_base
                        .saturating_mul(1u32 << shift)
                        .max(retry_after.unwrap_or_default());
                    if Instant::now()
                        .checked_add(delay)
                        .is_none_or(|at| at >= shared.deadline)
                    {
                        fault
                    } else {
                        tokio::time::sleep(delay).await;
                        continue;
                    }
                }
            }
        };
        return Outcome {
            choices: Err(fault),
            attempts: made,
            latency: started.elapsed(),
        };
    }
}

/// One HTTP attempt; on failure, the fault and the server's `Retry-After`.
async fn attempt(shared: &Shared, body: Vec<u8>) -> Result<Choices, (LlmFault, Option<Duration>)> {
    let mut request = shared
        .client
        .post(shared.endpoint.clone())
        .header(CONTENT_TYPE, "application/json")
        .timeout(shared.request_timeout)
        .body(body);
    if let Some(auth) = &shared.auth {
        request = request.header(AUTHORIZATION, auth.clone());
    }
    let response = request.send().await.map_err(|e| (send_fault(&e), None))?;
    let status = response.status();
    if status == reqwest::StatusCode::TOO_MANY_REQUESTS {
        return Err((LlmFault::RateLimited, retry_after(response.headers())));
    }
    if !status.is_success() {
        return Err((
            LlmFault::Http {
                status: status.as_u16(),
            },
            retry_after(response.headers()),
        ));
    }
    let bytes = response.bytes().await.map_err(|e| {
        let fault = if e.is_timeout() {
            LlmFault::Timeout
        } else {
            LlmFault::Malformed(format!("body cut short: {}", error_chain(&e)))
        };
        (fault, None)
    })?;
    parse_choices(&bytes).map_err(|fault| (fault, None))
}

/// The fault of a request that got no status (or whose body broke off).
pub(super) fn send_fault(error: &reqwest::Error) -> LlmFault {
    if error.is_timeout() {
        LlmFault::Timeout
    } else if error.is_builder() {
        LlmFault::Setup(error_chain(error))
    } else {
        LlmFault::Connection(error_chain(error))
    }
}

/// `Retry-After` in seconds (the HTTP-date form is ignored), capped at a
/// minute: the deadline caps it further.
fn retry_after(headers: &HeaderMap) -> Option<Duration> {
    let seconds: f64 = headers
        .get(RETRY_AFTER)?
        .to_str()
        .ok()?
        .trim()
        .parse()
        .ok()?;
    Duration::try_from_secs_f64(seconds.min(60.0)).ok()
}

/// An error and its sources on one line (reqwest's top-level message alone
/// rarely says what went wrong). Holds no header, so never the API key.
fn error_chain(error: &dyn std::error::Error) -> String {
    let mut text = error.to_string();
    let mut source = error.source();
    while let Some(cause) = source {
        let cause_text = cause.to_string();
        if !text.contains(&cause_text) {
            text.push_str(": ");
            text.push_str(&cause_text);
        }
        source = cause.source();
    }
    text
}

/// Optional durations as seconds (a float) in configuration files.
mod opt_secs {
    use serde::{Deserialize, Deserializer, Serializer, de::Error};
    use std::time::Duration;

    // serde's `with` hands the field by reference.
    #[allow(clippy::ref_option)]
    pub fn serialize<S: Serializer>(
        value: &Option<Duration>,
        serializer: S,
    ) -> Result<S::Ok, S::Error> {
        match value {
            Some(d) => serializer.serialize_some(&d.as_secs_f64()),
            None => serializer.serialize_none(),
        }
    }

    pub fn deserialize<'de, D: Deserializer<'de>>(
        deserializer: D,
    ) -> Result<Option<Duration>, D::Error> {
        match Option::<f64>::deserialize(deserializer)? {
            Some(seconds) => Duration::try_from_secs_f64(seconds)
                .map(Some)
                .map_err(D::Error::custom),
            None => Ok(None),
        }
    }
}

/// Durations as seconds (a float) in configuration files.
mod secs {
    use serde::{Deserialize, Deserializer, Serializer, de::Error};
    use std::time::Duration;

    pub fn serialize<S: Serializer>(value: &Duration, serializer: S) -> Result<S::Ok, S::Error> {
        serializer.serialize_f64(value.as_secs_f64())
    }

    pub fn deserialize<'de, D: Deserializer<'de>>(deserializer: D) -> Result<Duration, D::Error> {
        let seconds = f64::deserialize(deserializer)?;
        Duration::try_from_secs_f64(seconds).map_err(D::Error::custom)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn choices_are_read_in_index_order() {
        let body = br#"{"choices":[{"index":1,"message":{"content":"b"}},{"index":0,"message":{"content":"a"}}]}"#;
        let choices = parse_choices(body).unwrap();
        assert_eq!(choices, vec![Ok("a".to_string()), Ok("b".to_string())]);
    }

    #[test]
    fn bad_bodies_are_typed_faults() {
        assert_eq!(
            parse_choices(br#"{"choices":[]}"#),
            Err(LlmFault::EmptyChoices)
        );
        assert!(matches!(
            parse_choices(br#"{"choices":[{"message":{"con"#),
            Err(LlmFault::Malformed(_))
        ));
        assert!(matches!(
            parse_choices(b"<html>busy</html>"),
            Err(LlmFault::Malformed(_))
        ));
        assert!(matches!(
            parse_choices(br#"{"id":"x"}"#),
            Err(LlmFault::Malformed(_))
        ));
        let no_content = parse_choices(br#"{"choices":[{"message":{"content":null}}]}"#).unwrap();
        assert!(matches!(
            no_content.first(),
            Some(Err(LlmFault::Malformed(_)))
        ));
    }

    #[test]
    fn the_key_never_shows_in_debug() {
        let key = ApiKey::new("sk-very-secret");
        assert!(!format!("{key:?}").contains("very-secret"));
        let backend = OpenAiBackend::with_api_key(OpenAiConfig::default(), Some(key)).unwrap();
        let shown = format!("{backend:?}");
        assert!(!shown.contains("very-secret"), "{shown}");
        assert!(shown.contains("<redacted>"), "{shown}");
    }

    #[test]
    fn bad_base_urls_are_setup_faults() {
        for url in ["not a url", "ftp://127.0.0.1/v1"] {
            let config = OpenAiConfig {
                base_url: url.into(),
                ..OpenAiConfig::default()
            };
            assert!(
                matches!(
                    OpenAiBackend::with_api_key(config, None),
                    Err(LlmFault::Setup(_))
                ),
                "{url}"
            );
        }
    }

    #[test]
    fn the_config_reads_durations_as_seconds() {
        let config: OpenAiConfig =
            serde_json::from_str(r#"{"cycle_deadline": 1.5, "model": "m"}"#).unwrap();
        assert_eq!(config.cycle_deadline, Some(Duration::from_millis(1500)));
        assert_eq!(config.request_timeout, None);
        assert_eq!(config.constrain, ConstrainMode::Auto);
        let off: OpenAiConfig = serde_json::from_str(r#"{"constrain": "json-schema"}"#).unwrap();
        assert_eq!(off.constrain, ConstrainMode::JsonSchema);
        assert_eq!(config.temperature, 0.7);
        assert!(serde_json::from_str::<OpenAiConfig>(r#"{"cycle_deadline": -1}"#).is_err());
    }
}
