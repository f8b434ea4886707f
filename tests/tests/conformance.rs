//! The conformance runner over the committed fixtures, and over broken
//! fixtures that it must fail.

use ctrail_host::conform::{Report, run_fixture, run_paths};
use ctrail_tests::fixtures_dir;
use serde_json::{Value, json};
use std::path::Path;

/// SPEC §10's kinds (less `sim_trace`, which arrives with the simulator)
/// and ctrail's `parse`.
const KINDS: [&str; 10] = [
    "relation",
    "commonsense_trust",
    "kinematic_trust",
    "gate",
    "trust_update",
    "dirichlet",
    "puct",
    "metrics",
    "parse",
    "rss",
];

#[test]
fn every_committed_fixture_passes() {
    let report = run_paths(&[fixtures_dir()]);
    println!("{report}");
    for (kind, n) in &report.per_kind {
        println!("{kind}: {n}");
    }
    assert!(report.ok(), "{report}");
    for kind in KINDS {
        let n = report
            .per_kind
            .iter()
            .find(|(k, _)| k == kind)
            .map_or(0, |(_, n)| *n);
        assert!(n >= 15, "only {n} fixtures of kind {kind}");
    }
}

fn run_one(fixture: Value) -> Report {
    let mut report = Report::default();
    run_fixture(Path::new("inline.json"), &fixture, &mut report);
    report
}

fn gate(expected: Value) -> Value {
    json!({ "kind": "gate", "input": { "c_llm": 1.0, "c_kin": 1.0 }, "expected": expected })
}

#[test]
fn a_right_fixture_passes_and_a_wrong_one_fails() {
    let right = 1.0 / (1.0 + (-20.0f64 * 0.2).exp());
    assert!(run_one(gate(json!({ "c": right }))).ok());
    let wrong = run_one(gate(json!({ "c": right + 1e-3 })));
    assert_eq!((wrong.passed, wrong.failed), (0, 1));
    assert_eq!(wrong.failures[0].field, "expected.c");
}

#[test]
fn the_fixtures_tolerance_is_used() {
    let right = 1.0 / (1.0 + (-20.0f64 * 0.2).exp());
    let mut loose = gate(json!({ "c": right + 1e-3 }));
    loose["tolerance"] = json!(1e-2);
    assert!(run_one(loose).ok());
}

#[test]
fn problems_are_failures_not_skips() {
    let cases = [
        json!({ "kind": "no_such_kind", "input": {}, "expected": { "x": 1 } }),
        json!({ "input": {}, "expected": { "c": 1 } }),
        json!({ "kind": "gate", "input": { "c_llm": 1.0 }, "expected": { "c": 1 } }),
        json!({ "kind": "gate", "input": { "c_llm": "high", "c_kin": 1.0 }, "expected": { "c": 1 } }),
        gate(json!({ "c": 0.98, "unchecked_field": 1 })),
        gate(json!({})),
        json!({ "kind": "relation", "input": { "ego": { "x": 0, "y": 0, "heading": 0 }, "other": { "x": 9, "y": 0 } },
                "expected": { "relation": "TopLeft" } }),
    ];
    for case in cases {
        let report = run_one(case.clone());
        assert_eq!(report.failed, 1, "{case} should fail: {report}");
        assert!(!report.failures.is_empty());
    }
}

#[test]
fn unreadable_paths_and_bad_json_fail() {
    let dir = std::env::temp_dir().join(format!("ctrail-conform-{}", std::process::id()));
    std::fs::create_dir_all(&dir).unwrap();
    std::fs::write(dir.join("broken.json"), "{ not json").unwrap();
    let report = run_paths(&[dir.clone(), dir.join("missing.json")]);
    assert_eq!((report.passed, report.failed), (0, 2), "{report}");
    assert!(report.to_string().ends_with("0 passed, 2 failed"));
    std::fs::remove_dir_all(&dir).unwrap();
}

#[test]
fn a_wrong_parse_expectation_names_its_field() {
    let fixture = json!({ "kind": "parse",
        "input": { "reply": "Action: Faster\nRelation: [(659, 992, Ahead)]", "ego": 659, "neighbours": [992] },
        "expected": { "action": "Slower", "relations": [[992, "Back"]], "tuple_errors": [] } });
    let report = run_one(fixture);
    let fields: Vec<&str> = report.failures.iter().map(|f| f.field.as_str()).collect();
    assert_eq!(fields, ["expected.action", "expected.relations"]);
}

#[test]
fn a_wrong_rss_verdict_fails_on_its_field() {
    // Both standing, 0.2 m apart: d_lon 0.3333 m (SPEC §11 defaults), dangerous.
    let fixture = |dangerous: bool| {
        json!({ "kind": "rss", "tolerance": 1e-5,
            "input": { "ego": { "x": 10.0, "y": 0.0, "heading": 0.0, "speed": 0.0 },
                       "other": { "x": 15.2, "y": 0.0, "heading": 0.0, "speed": 0.0 } },
            "expected": { "d_lon": 0.25 + 1.0 / 12.0, "gap_lon": 0.2, "dangerous": dangerous } })
    };
    assert!(run_one(fixture(true)).ok());
    let wrong = run_one(fixture(false));
    let fields: Vec<&str> = wrong.failures.iter().map(|f| f.field.as_str()).collect();
    assert_eq!(fields, ["expected.dangerous"]);
}
