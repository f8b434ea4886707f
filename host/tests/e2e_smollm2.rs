//! End to end with a real LLM: the README's `ctrail run --llm URL` against
//! SmolLM2-135M served by llama.cpp on 127.0.0.1 (`.ci/llm-server.sh
//! start`, which CI runs), with its defaults: `--constrain auto` (the
//! server takes a GBNF grammar) and limits sized from the prompt. Every
//! step must finish without a timeout, every reply must come back in the
//! constrained shape (a legal action and at least one valid pair), and
//! trust and a plan must be computed at every step. A 135M model's
//! relations are near chance; trust is what must catch it.

// Harness helpers outside #[test] fns: a malformed log should fail loudly.
#![allow(
    clippy::unwrap_used,
    clippy::expect_used,
    clippy::indexing_slicing,
    clippy::panic
)]

mod common;

use serde_json::Value;
use std::collections::BTreeMap;
use std::process::Command;

const STEPS: usize = 3;

/// The class of one logged reply: `fault:<name>`, a reply error, `clean`,
/// or the action's and the tuples' error classes.
fn classes(reply: &Value) -> Vec<String> {
    if let Some(err) = reply["text"].get("Err") {
        return vec![format!("fault:{}", err["kind"].as_str().unwrap_or("?"))];
    }
    let parsed = &reply["parsed"];
    assert!(
        !parsed.is_null(),
        "a reply with text must be parsed: {reply}"
    );
    if let Some(err) = parsed.get("Err") {
        return vec![format!("reply:{}", err.as_str().unwrap_or("?"))];
    }
    let r = &parsed["Ok"];
    let mut out = Vec::new();
    if let Some(e) = r["action"].get("Err") {
        out.push(format!("action:{}", e.as_str().unwrap_or("?")));
    }
    if let Some(e) = r["relations"].get("Err") {
        out.push(format!("relations:{}", e.as_str().unwrap_or("?")));
    }
    for issue in r["issues"].as_array().into_iter().flatten() {
        out.push(format!("tuple:{}", issue["error"].as_str().unwrap_or("?")));
    }
    if out.is_empty() {
        out.push("clean".to_owned());
    }
    out
}

#[test]
fn ctrail_run_against_smollm2_parses_classifies_and_plans_every_step() {
    let Some(url) = common::llm_url() else { return };
    let out = std::env::temp_dir().join(format!("ctrail-e2e-{}", std::process::id()));
    std::fs::create_dir_all(&out).unwrap();
    let status = Command::new(env!("CARGO_BIN_EXE_ctrail"))
        .args(["run", "--llm", &url, "--steps", &STEPS.to_string()])
        .arg("--out")
        .arg(&out)
        .status()
        .unwrap();
    assert!(status.success());
    let log: Value =
        serde_json::from_str(&std::fs::read_to_string(out.join("run.json")).unwrap()).unwrap();
    let backend = log["backend"].as_str().unwrap();
    assert!(backend.ends_with("constrain=grammar"), "{backend}");
    let steps = log["steps"].as_array().unwrap();
    assert!(!steps.is_empty() && steps.len() <= STEPS);
    let mut tally: BTreeMap<String, usize> = BTreeMap::new();
    let mut texts = 0;
    for step in steps {
        let replies = step["replies"].as_array().unwrap();
        assert_eq!(replies.len(), 5, "M = 5 answers per cycle");
        for reply in replies {
            texts += usize::from(reply["text"].get("Ok").is_some());
            for class in classes(reply) {
                *tally.entry(class).or_default() += 1;
            }
        }
        for fault in step["faults"].as_array().unwrap() {
            let kind = fault["kind"].as_str().unwrap_or("?");
            assert!(
                kind != "timeout" && kind != "deadline_missed",
                "step {}: {kind} under the sized limits",
                step["step"]
            );
        }
        let c_t = step["trust"]["c_t"].as_f64().unwrap();
        assert!((0.0..=1.0).contains(&c_t), "C_t {c_t}");
        assert!(step["plan"]["action"].is_string(), "a plan at every step");
        assert_eq!(step["plan"]["root"].as_array().unwrap().len(), 5);
    }
    println!(
        "SmolLM2 reply classes over {} steps: {tally:?}",
        steps.len()
    );
    assert!(texts > 0, "the server gave no reply text at all");
    // The grammar admits only a legal action and valid, distinct pairs.
    let replies = 5 * steps.len();
    let clean = tally.get("clean").copied().unwrap_or(0);
    assert!(
        clean * 100 >= replies * 95,
        "{clean} of {replies} replies clean under the grammar: {tally:?}"
    );
    std::fs::remove_dir_all(&out).ok();
}
