//! The OpenAI-compatible backend against a real small LLM: SmolLM2-135M-
//! Instruct served by llama-cpp-python on 127.0.0.1 (`.ci/llm-server.sh`).
//!
//! The base URL comes from `CTRAIL_LLM_URL` (e.g. `http://127.0.0.1:8765/v1`);
//! without it these tests say so and pass, so `cargo test` stays offline.
//!
//! ```text
//! export CTRAIL_LLM_URL=$(bash .ci/llm-server.sh start)
//! cargo test -p ctrail-host --test llm_smollm2 -- --nocapture
//! cargo test --release -p ctrail-host --test llm_smollm2 -- --ignored --nocapture   # 50 replies
//! ```
//!
//! The ignored survey takes `CTRAIL_LLM_REPLIES` replies (default 50) and
//! prints the latency and how the replies fell into parse outcomes; with
//! `CTRAIL_LLM_DUMP=FILE` it also writes every reply and its outcome as JSON.
//! `CTRAIL_LLM_CONSTRAIN=off|grammar|json-schema` sets the constraint
//! (default `auto`).

// Test code: a failed unwrap or index is a failed test (clippy.toml allows
// these in `#[test]` functions only, not in their helpers).
#![allow(clippy::unwrap_used, clippy::indexing_slicing)]

mod common;

use ctrail_core::observation::Observation;
use ctrail_core::parse::{ParseConfig, Reply, parse_reply};
use ctrail_core::relation::RelationConfig;
use ctrail_core::{Relation, VehicleId};
use ctrail_host::llm::constrain::ConstrainMode;
use ctrail_host::llm::openai::{OpenAiBackend, OpenAiConfig};
use ctrail_host::llm::{LlmAnswer, LlmBackend, LlmRequest};
use ctrail_host::prompt::{commonsense_prompt, paper_example};
use std::collections::BTreeMap;
use std::time::Duration;

const EGO: VehicleId = 659;
/// The paper's example scene: 992 ahead on the right, 712 ahead.
const NEIGHBOURS: [(VehicleId, Relation); 2] =
    [(992, Relation::RightAhead), (712, Relation::Ahead)];

/// The paper's commonsense graph prompt for its example scene.
fn prompt() -> String {
    commonsense_prompt(&paper_example(), &RelationConfig::default())
}

/// `CTRAIL_LLM_CONSTRAIN` (`auto`, the default, `grammar`, `json-schema`
/// or `off`): the constraint the survey runs under.
fn constrain() -> ConstrainMode {
    match std::env::var("CTRAIL_LLM_CONSTRAIN").as_deref() {
        Ok("off") => ConstrainMode::Off,
        Ok("grammar") => ConstrainMode::Grammar,
        Ok("json-schema") => ConstrainMode::JsonSchema,
        _ => ConstrainMode::Auto,
    }
}

fn backend(url: String) -> OpenAiBackend {
    // llama-cpp-python answers one request at a time: M queued requests of
    // up to 128 tokens at ~30 tokens/s need a generous deadline.
    let config = OpenAiConfig {
        base_url: url,
        max_tokens: 128,
        request_timeout: Some(Duration::from_secs(60)),
        cycle_deadline: Some(Duration::from_secs(120)),
        constrain: constrain(),
        ..OpenAiConfig::default()
    };
    OpenAiBackend::new(config).unwrap()
}

fn request<'a>(
    prompt: &'a str,
    samples: usize,
    cycle: u64,
    observation: &'a Observation,
) -> LlmRequest<'a> {
    LlmRequest {
        prompt,
        samples,
        temperature: 0.7,
        max_tokens: 128,
        cycle,
        observation,
    }
}

fn parse(text: &str) -> Result<Reply, ctrail_core::parse::ReplyError> {
    let ids: Vec<VehicleId> = NEIGHBOURS.iter().map(|(id, _)| *id).collect();
    parse_reply(text.as_bytes(), EGO, &ids, &ParseConfig::default())
}

/// Parse outcomes of many replies, one count per class.
#[derive(Default)]
struct Tally {
    replies: usize,
    faults: BTreeMap<String, usize>,
    counts: BTreeMap<String, usize>,
    tuple_errors: BTreeMap<&'static str, usize>,
    pairs: usize,
    pairs_right: usize,
}

impl Tally {
    fn count(&mut self, class: String) {
        *self.counts.entry(class).or_default() += 1;
    }

    /// Adds one answer; returns its outcome as one line for the dump.
    fn add(&mut self, answer: &LlmAnswer) -> String {
        self.replies += 1;
        let text = match &answer.text {
            Ok(text) => text,
            Err(fault) => {
                *self.faults.entry(fault.name().to_string()).or_default() += 1;
                return format!("fault: {fault}");
            }
        };
        let reply = match parse(text) {
            Ok(reply) => reply,
            Err(e) => {
                self.count(format!("reply {}", e.name()));
                return format!("reply_error: {}", e.name());
            }
        };
        if reply.is_clean() {
            self.count("clean".into());
        }
        let action = match reply.action {
            Ok(a) => format!("action ok ({})", a.name()),
            Err(e) => format!("action {}", e.name()),
        };
        self.count(match reply.action {
            Ok(_) => "action ok".into(),
            Err(e) => format!("action {}", e.name()),
        });
        let relation = match &reply.relations {
            Ok(_) => "relation field ok".to_string(),
            Err(e) => format!("relation {}", e.name()),
        };
        self.count(relation.clone());
        if reply.issues.is_empty() && reply.relations.is_ok() {
            self.count("relation no tuple error".into());
        }
        for issue in &reply.issues {
            *self.tuple_errors.entry(issue.error.name()).or_default() += 1;
        }
        for pair in reply.pairs() {
            self.pairs += 1;
            if NEIGHBOURS
                .iter()
                .any(|(id, r)| *id == pair.vehicle && *r == pair.relation)
            {
                self.pairs_right += 1;
            }
        }
        let issues: Vec<&str> = reply.issues.iter().map(|i| i.error.name()).collect();
        format!(
            "{action}; {relation}; {} pairs; tuple errors {issues:?}",
            reply.pairs().len()
        )
    }

    fn print(&self) {
        println!("parse outcomes over {} replies:", self.replies);
        for (fault, n) in &self.faults {
            println!("  backend fault {fault:<22} {n:>4}");
        }
        for (class, n) in &self.counts {
            println!("  {class:<36} {n:>4}");
        }
        for (class, n) in &self.tuple_errors {
            println!("  tuple error {class:<24} {n:>4}");
        }
        println!(
            "  valid pairs {:>4}, of which match the scene {:>4} (scene: 992 RightAhead, 712 Ahead)",
            self.pairs, self.pairs_right
        );
    }
}

fn median(values: &mut [Duration]) -> Duration {
    values.sort();
    values.get(values.len() / 2).copied().unwrap_or_default()
}

#[test]
fn smollm2_answers_a_driving_prompt_with_five_samples() {
    let Some(url) = common::llm_url() else { return };
    let mut backend = backend(url);
    let observation = paper_example();
    let prompt = prompt();
    let cycle = backend.query(&request(&prompt, 5, 0, &observation));
    assert_eq!(cycle.answers.len(), 5, "{cycle:?}");
    let mut tally = Tally::default();
    for (k, answer) in cycle.answers.iter().enumerate() {
        match &answer.text {
            Ok(text) => {
                assert!(!text.trim().is_empty(), "sample {k} is empty");
                assert!(
                    answer.latency > Duration::ZERO && answer.attempts >= 1,
                    "{answer:?}"
                );
            }
            Err(fault) => println!("sample {k}: fault {fault}"),
        }
        let outcome = tally.add(answer);
        println!(
            "--- sample {k} ({:?}, {} attempt(s)): {outcome}",
            answer.latency, answer.attempts
        );
        if let Ok(text) = &answer.text {
            println!("{text}");
        }
    }
    println!(
        "cycle: {:?}, deadline missed: {}, faults: {:?}, server honours n: {:?}",
        cycle.elapsed,
        cycle.deadline_missed,
        cycle.faults,
        backend.server_honours_n()
    );
    tally.print();
    assert!(
        cycle.texts().count() >= 1,
        "no sample came back: {:?}",
        cycle.faults
    );
}

/// The survey behind the closing note: per-reply latency (one sample per
/// request, so no queueing) over the first ten, then `CTRAIL_LLM_REPLIES`
/// replies in cycles of M = 5 classified by the parser.
#[test]
#[ignore = "needs the SmolLM2 server; takes a few minutes"]
fn smollm2_parse_outcomes_survey() {
    let Some(url) = common::llm_url() else { return };
    let wanted: usize = std::env::var("CTRAIL_LLM_REPLIES")
        .ok()
        .and_then(|v| v.parse().ok())
        .unwrap_or(50);
    let mut backend = backend(url);
    let (constraint, notice) = backend.resolve_constraint();
    println!(
        "constraint {} {}",
        constraint.name(),
        notice.unwrap_or_default()
    );
    let observation = paper_example();
    let prompt = prompt();

    let mut single = Vec::new();
    for cycle in 0..10 {
        let answer = backend
            .query(&request(&prompt, 1, cycle, &observation))
            .answers
            .remove(0);
        if answer.text.is_ok() {
            single.push(answer.latency);
        }
    }
    let fastest = single.iter().min().copied().unwrap_or_default();
    let slowest = single.iter().max().copied().unwrap_or_default();
    println!(
        "one sample per request: {} replies, median {:?} (min {fastest:?}, max {slowest:?})",
        single.len(),
        median(&mut single)
    );

    let mut tally = Tally::default();
    let mut dump = Vec::new();
    let (mut latencies, mut cycles) = (Vec::new(), Vec::new());
    let mut cycle = 100;
    // Bounded: at most twice the cycles needed, whatever comes back.
    while tally.replies < wanted && cycle < 100 + 2 * wanted.div_ceil(5) as u64 {
        let result = backend.query(&request(&prompt, 5, cycle, &observation));
        cycles.push(result.elapsed);
        for answer in result.answers.iter().take(wanted - tally.replies) {
            latencies.push(answer.latency);
            let outcome = tally.add(answer);
            dump.push(serde_json::json!({
                "cycle": cycle,
                "text": answer.text.as_ref().ok(),
                "fault": answer.text.as_ref().err().map(ToString::to_string),
                "latency_s": answer.latency.as_secs_f64(),
                "outcome": outcome,
            }));
        }
        cycle += 1;
    }
    println!(
        "M = 5 cycles: {} cycles, median cycle {:?}, median answer latency (queueing included) {:?}",
        cycles.len(),
        median(&mut cycles),
        median(&mut latencies)
    );
    tally.print();
    if let Ok(path) = std::env::var("CTRAIL_LLM_DUMP") {
        std::fs::write(&path, serde_json::to_vec_pretty(&dump).unwrap()).unwrap();
        println!("replies written to {path}");
    }
    assert_eq!(tally.replies, wanted);
}
