//! `adapters/highway_env/drive.py` lets ctrail (`ctrail bridge`) drive the
//! real Python highway-env. Skipped where highway-env is not installed,
//! except in CI (`.ci/run` installs it), where that is a failure.

// Helpers outside `#[test]` functions fail the test the same way.
#![allow(clippy::unwrap_used, clippy::indexing_slicing, clippy::panic)]

use ctrail_core::Action;
use serde_json::Value;
use std::path::{Path, PathBuf};
use std::process::Command;

fn highway_env_installed() -> bool {
    let ok = Command::new("python3")
        .args(["-c", "import highway_env"])
        .output()
        .is_ok_and(|o| o.status.success());
    if !ok {
        assert!(
            std::env::var("CI").as_deref() != Ok("true"),
            "highway-env must be installed in CI"
        );
        println!("highway-env is not installed: skipping (pip install highway-env==1.12.2)");
    }
    ok
}

fn drive(name: &str, extra: &[&str]) -> Value {
    let root = Path::new(env!("CARGO_MANIFEST_DIR")).join("..");
    let out: PathBuf =
        std::env::temp_dir().join(format!("ctrail-hwe-{}-{name}", std::process::id()));
    let _ = std::fs::remove_dir_all(&out);
    let result = Command::new("python3")
        .arg(root.join("adapters/highway_env/drive.py"))
        .args(["--ctrail", env!("CARGO_BIN_EXE_ctrail"), "--seed", "1"])
        .arg("--out")
        .arg(&out)
        .args(extra)
        .output()
        .unwrap();
    let stdout = String::from_utf8_lossy(&result.stdout);
    let stderr = String::from_utf8_lossy(&result.stderr);
    assert!(result.status.success(), "{stdout}\n{stderr}");
    assert!(stdout.contains("ADE "), "{stdout}");
    let text = std::fs::read_to_string(out.join("drive.json")).unwrap();
    let _ = std::fs::remove_dir_all(&out);
    serde_json::from_str(&text).unwrap()
}

#[test]
fn ctrail_drives_the_real_highway_env_step_by_step() {
    if !highway_env_installed() {
        return;
    }
    let log = drive("plain", &["--steps", "3"]);
    assert_eq!(log["env"], "highway-v0");
    let steps = log["steps"].as_array().unwrap();
    assert!(!steps.is_empty() && steps.len() <= 3, "{log}");
    let mut last_x = f64::NEG_INFINITY;
    for (k, s) in steps.iter().enumerate() {
        assert_eq!(s["observation"]["sequence"], k as u64);
        let ok = &s["answer"]["ok"];
        let planned = ok["action"].as_str().unwrap();
        assert!(Action::from_name(planned).is_some(), "{ok}");
        assert_eq!(s["executed"], planned);
        // The synthetic LLM's seeded answers parse: no step degrades.
        assert!(ok["degraded"].is_null(), "{ok}");
        let x = s["ego"][0].as_f64().unwrap();
        assert!(x.is_finite() && x > last_x, "{s}");
        last_x = x;
        assert!(s["reference"][0].as_f64().unwrap().is_finite());
        // What ctrail observed is highway-env's road: its lanes and ego.
        assert_eq!(s["observation"]["road"]["lanes"], 4);
        assert!(
            !s["observation"]["neighbours"]
                .as_array()
                .unwrap()
                .is_empty()
        );
    }
    assert!(log["ade"].as_f64().unwrap() >= 0.0);
    assert!(
        log["bridge"]
            .as_str()
            .unwrap()
            .contains(&format!("{} answered, 0 refused", steps.len())),
        "{}",
        log["bridge"]
    );
}

#[test]
fn a_dead_llm_degrades_every_step_and_the_episode_still_runs() {
    if !highway_env_installed() {
        return;
    }
    let log = drive(
        "dead",
        &[
            "--steps",
            "2",
            "--",
            "--llm",
            "http://127.0.0.1:1/v1",
            "--deadline",
            "1",
        ],
    );
    let steps = log["steps"].as_array().unwrap();
    assert!(!steps.is_empty());
    for s in steps {
        let ok = &s["answer"]["ok"];
        assert_eq!(ok["degraded"], "no_valid_answer", "{ok}");
        assert!(Action::from_name(ok["action"].as_str().unwrap()).is_some());
    }
}

#[test]
fn ctrail_eval_runs_its_methods_in_the_real_highway_env_too() {
    if !highway_env_installed() {
        return;
    }
    let out = std::env::temp_dir().join(format!("ctrail-hwe-eval-{}", std::process::id()));
    let _ = std::fs::remove_dir_all(&out);
    let result = Command::new(env!("CARGO_BIN_EXE_ctrail"))
        .args([
            "eval",
            "--highway-env",
            "--scenarios",
            "highway",
            "--settings",
            "seen",
            "--methods",
            "ctrail,without-dirichlet",
            "--seeds",
            "1",
            "--episodes",
            "1",
            "--steps",
            "2",
            "--no-highd",
        ])
        .arg("--out")
        .arg(&out)
        .current_dir(Path::new(env!("CARGO_MANIFEST_DIR")).join(".."))
        .output()
        .unwrap();
    let stdout = String::from_utf8_lossy(&result.stdout);
    assert!(
        result.status.success(),
        "{stdout}\n{}",
        String::from_utf8_lossy(&result.stderr)
    );
    assert!(
        stdout.contains("| highway-env:highway/seen | ADE (m)"),
        "{stdout}"
    );
    // Each method reached the bridge: C-TRAIL searched with its prior, the
    // ablation with UCB1, in highway-env itself.
    for (method, rule) in [("ctrail", "TrustPuct"), ("without-dirichlet", "Ucb1")] {
        let path = out.join(format!("highway-env/highway-seen-{method}-0/drive.json"));
        let log: Value = serde_json::from_str(&std::fs::read_to_string(&path).unwrap()).unwrap();
        for s in log["steps"].as_array().unwrap() {
            assert_eq!(s["answer"]["ok"]["cycle"]["plan"]["rule"], rule, "{method}");
        }
    }
    let _ = std::fs::remove_dir_all(&out);
}

#[test]
fn a_bridge_that_cannot_start_or_stops_answering_is_a_clear_failure() {
    if !highway_env_installed() {
        return;
    }
    let script = Path::new(env!("CARGO_MANIFEST_DIR")).join("../adapters/highway_env/drive.py");
    let out = std::env::temp_dir().join(format!("ctrail-hwe-dead-{}", std::process::id()));
    for (ctrail, code, says) in [
        ("/nonexistent/ctrail", 2, "cannot start"),
        ("/bin/true", 1, "stopped"),
    ] {
        let result = Command::new("python3")
            .arg(&script)
            .args(["--ctrail", ctrail, "--steps", "2", "--out"])
            .arg(&out)
            .output()
            .unwrap();
        let stderr = String::from_utf8_lossy(&result.stderr);
        assert_eq!(result.status.code(), Some(code), "{ctrail}: {stderr}");
        assert!(stderr.contains(says), "{ctrail}: {stderr}");
        assert!(!out.join("drive.json").exists(), "{ctrail}");
    }
}
