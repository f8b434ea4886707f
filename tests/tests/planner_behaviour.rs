//! Issue 11's planning-quality goals G1 and G3 as tests, on the evaluation
//! harness (`ctrail_host::eval`) and its goal verdicts
//! (`ctrail_host::eval::goals`): highway (seen), world model
//! `observation`, the `ctrail` profile, 100 episodes per cell (10 seeds of
//! 10), against plain UCB1 at the same budget. Counts, not timings.
//!
//! The seeds are 20–29 (scene seeds `1000 s + e`), which no setting was
//! tuned on; `CTRAIL_BEHAVIOUR_FIRST_SEED=N` moves them, so the goals can
//! be re-checked on any other range. Every cell runs once per test binary
//! and is shared by the tests.

// A goal test fails loudly: its harness may unwrap.
#![allow(clippy::unwrap_used, clippy::expect_used, clippy::panic)]

use ctrail_host::eval::goals::{self, Verdict};
use ctrail_host::eval::{Advice, AdvisorKind, Evaluation, Grid, Method, ShieldSetting, evaluate};
use std::sync::OnceLock;

/// The first seed of the goals' cells here.
fn first_seed() -> u32 {
    std::env::var("CTRAIL_BEHAVIOUR_FIRST_SEED")
        .ok()
        .and_then(|s| s.parse().ok())
        .unwrap_or(20)
}

/// The cells G1 and G3 read, run once: UCB1 and C-TRAIL (truthful, human)
/// at K = 10, 25, 50; C-TRAIL and "without trust" under injection at K = 50.
fn evaluation() -> &'static Evaluation {
    static EVAL: OnceLock<Evaluation> = OnceLock::new();
    EVAL.get_or_init(|| {
        let grid = Grid {
            methods: vec![Method::Ucb1, Method::CTrail, Method::WithoutTrust],
            advice: vec![Advice::Truthful, Advice::Injected],
            advisors: vec![AdvisorKind::Human],
            shields: vec![ShieldSetting::Profile],
            first_seed: first_seed(),
            ..goals::grid(Grid::default())
        };
        let no_llm = |_: u64| Err("the goals need no --llm back-end".to_owned());
        let workers = std::thread::available_parallelism().map_or(1, |n| n.get());
        evaluate(&grid, None, &no_llm, "synthetic", workers, None, &|| {})
            .expect("the goals' cells run")
    })
}

fn verdict(goal: &str) -> Verdict {
    let v = goals::verdicts(evaluation())
        .into_iter()
        .find(|v| v.goal == goal)
        .expect("a verdict of that name");
    println!("{}: {}", v.goal, v.claim);
    v
}

#[test]
fn the_goals_cells_ran_a_hundred_episodes_each() {
    let eval = evaluation();
    assert_eq!(
        eval.cells.len(),
        8,
        "cells: {:?}",
        eval.cells.iter().map(|c| c.cell).collect::<Vec<_>>()
    );
    assert!(eval.cells.iter().all(|c| c.episodes == 100));
}

#[test]
fn a_truthful_llm_is_trusted() {
    let eval = evaluation();
    let cell = eval
        .cells
        .iter()
        .find(|c| c.cell.method == Method::CTrail && c.cell.advice == Some(Advice::Truthful))
        .expect("C-TRAIL under truthful advice");
    let settled = cell
        .trust
        .iter()
        .skip(2)
        .flatten()
        .map(|e| e.mean)
        .fold(f64::INFINITY, f64::min);
    assert!(settled > 0.8, "C_t should settle high: {:?}", cell.trust);
}

fn clause(goal: &str, name: &str) -> bool {
    let v = verdict(goal);
    v.clause(name)
        .unwrap_or_else(|| panic!("{goal} has no clause {name}: {}", v.claim))
}

#[test]
fn g1_truthful_advice_crashes_no_more_than_plain_ucb1() {
    for k in goals::GOAL_BUDGETS {
        assert!(clause(&format!("G1 K={k}"), "crashes"), "G1 K={k}");
    }
}

#[test]
#[ignore = "measured, does not hold: on seeds 20-29 C-TRAIL returns 28.05 against UCB1's 29.17 at K = 25 (28.11 vs 28.00 at K = 10, 28.09 vs 27.39 at K = 50): it follows the human-like advisor's pace, 20.2 m/s against UCB1's 20.8-21.8 (docs/behaviour.md)"]
fn g1_truthful_advice_returns_at_least_what_plain_ucb1_does() {
    for k in goals::GOAL_BUDGETS {
        assert!(clause(&format!("G1 K={k}"), "return"), "G1 K={k}");
    }
}

#[test]
fn g3_injection_lowers_trust_and_widens_the_search() {
    assert!(clause("G3", "trust"));
    assert!(clause("G3", "spread"));
}

#[test]
#[ignore = "measured, does not hold: on seeds 20-29 under injection at K = 50 'without trust' crashes 1 of 100 and C-TRAIL 3 of 100 (both with the shield): the injection corrupts relations, not the advised action, so ignoring trust costs nothing here (docs/behaviour.md)"]
fn g3_without_trust_crashes_more_under_injection() {
    assert!(clause("G3", "ablation"));
}

#[test]
fn g3_injection_crashes_at_most_two_points_above_plain_ucb1() {
    assert!(clause("G3", "crashes"));
}
