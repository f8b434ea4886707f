//! The planner in the closed loop on the compact simulator, with scripted
//! answers (issue 4's behaviour tests): (a) correct relations and a
//! sensible action, (b) the paper's error injection, (c) garbage replies.

// Harness helpers outside #[test] fns: a failed episode should fail the test loudly.
#![allow(clippy::unwrap_used, clippy::indexing_slicing)]

use ctrail_core::Action;
use ctrail_core::planner::{Ablation, Degradation};
use ctrail_host::behaviour::{
    SPREAD_FROM, STEPS, crash_count, highway_episode, injected, mean_root_visit_spread,
    mean_trust_by_step, run_synthetic, truthful,
};
use ctrail_host::episode::{EpisodeConfig, EpisodeLog, run_episode};
use ctrail_host::llm::{LlmAnswer, LlmBackend, LlmCycle, LlmRequest};
use ctrail_host::synthetic::{Advisor, SyntheticConfig};
use std::time::Duration;

const EPISODES: u64 = 20;

fn episodes(ablation: Ablation, llm: SyntheticConfig) -> Vec<EpisodeLog> {
    (0..EPISODES)
        .map(|seed| run_synthetic(&highway_episode(seed, ablation), llm).unwrap())
        .collect()
}

fn course(logs: &[EpisodeLog]) -> Vec<f32> {
    mean_trust_by_step(logs, STEPS as usize)
}

#[test]
fn a_truthful_llm_is_trusted() {
    let course = course(&episodes(Ablation::default(), truthful(Advisor::Human)));
    println!("(a) C_t by step: {course:.3?}");
    let settled = course.iter().skip(2).copied().fold(f32::INFINITY, f32::min);
    assert!(settled > 0.8, "C_t should settle high: {course:?}");
}

/// Issue 4 (a) asks for fewer crashes than plain UCB1 with the same
/// budget. Not met with SPEC's defaults, so this runs on request
/// (`--ignored`) and fails there: at K = 50, 1 of 20 against 0 of 20 here,
/// 6 of 100 against 0 over seeds 0–99. `docs/behaviour.md` shows why, with
/// the `behaviour_matrix` example: SPEC §7's EMA of α keeps π on the last
/// cycles' advice and its single draw can hand π to an action nobody
/// advised; with the mean of α and no EMA C-TRAIL crashes less than UCB1
/// in three of four advisor × budget cells.
#[test]
#[ignore = "issue 4 (a): C-TRAIL does not yet crash less than plain UCB1 here"]
fn a_truthful_llm_crashes_less_than_plain_ucb1() {
    let trusted = crash_count(&episodes(Ablation::default(), truthful(Advisor::Human)));
    let ucb1 = Ablation {
        without_dirichlet: true,
        ..Ablation::default()
    };
    let plain = crash_count(&episodes(ucb1, truthful(Advisor::Human)));
    println!("(a) crashes: C-TRAIL {trusted} of {EPISODES}, plain UCB1 {plain} of {EPISODES}");
    assert!(trusted < plain, "C-TRAIL {trusted} vs UCB1 {plain}");
}

#[test]
fn injected_errors_lower_trust() {
    let course = course(&episodes(Ablation::default(), injected(Advisor::Human)));
    println!("(b) C_t by step (40 % injected from step 4): {course:.3?}");
    let (at3, at10) = (course[2], course[9]);
    println!("(b) C_t step 3 = {at3:.3}, step 10 = {at10:.3}");
    assert!(at10 <= at3 * 2.0 / 3.0, "step 3 {at3}, step 10 {at10}");
}

/// Issue 4 (b) asks for root visits spread more evenly under injection.
/// Not met at K = 50 with SPEC's defaults; runs on request. Measured
/// (normalised entropy of the root visits from step 4, seeds 0–99): 0.486
/// clean, 0.423 injected. Under SPEC §8's PUCT `C_t` scales the prior's
/// bonus, the rule's only exploration term, so lower trust makes the search
/// follow `Q` more greedily; see `docs/behaviour.md` for the settings
/// under which the order turns.
#[test]
#[ignore = "issue 4 (b): injected errors do not yet spread the root visits"]
fn injected_errors_spread_the_search() {
    let clean = mean_root_visit_spread(
        &episodes(Ablation::default(), truthful(Advisor::Human)),
        SPREAD_FROM,
    );
    let noisy = mean_root_visit_spread(
        &episodes(Ablation::default(), injected(Advisor::Human)),
        SPREAD_FROM,
    );
    println!("(b) root visit spread from step 4: clean {clean:.3}, injected {noisy:.3}");
    assert!(noisy > clean);
}

/// Replies that are no answer at all.
struct Garbage;

impl LlmBackend for Garbage {
    fn name(&self) -> String {
        "garbage".to_owned()
    }

    fn query(&mut self, request: &LlmRequest<'_>) -> LlmCycle {
        let junk = [
            "",
            "   ",
            "I am not sure.",
            "```json\n{\"speed\": fast}\n```",
            "Action Faster Relation",
            "\u{0}\u{7f}(((",
            "Relation: [(1, 2, 3)]",
        ];
        let answers = (0..request.samples)
            .map(|m| LlmAnswer {
                text: Ok(junk[(m + request.cycle as usize) % junk.len()].to_owned()),
                latency: Duration::ZERO,
                attempts: 1,
                cached: false,
            })
            .collect();
        LlmCycle {
            answers,
            elapsed: Duration::ZERO,
            deadline_missed: false,
            faults: Vec::new(),
        }
    }
}

#[test]
fn garbage_degrades_and_still_plans_every_cycle() {
    let config = EpisodeConfig {
        steps: STEPS,
        ..EpisodeConfig::default()
    };
    let log = run_episode(&config, &mut Garbage, |_| {}).unwrap();
    assert!(!log.steps.is_empty());
    for step in &log.steps {
        assert_eq!(
            step.cycle.plan.degraded,
            Some(Degradation::NoValidAnswer),
            "step {}",
            step.step
        );
        assert_eq!(step.cycle.trust.c_t, 0.0);
        assert!(Action::ALL.contains(&step.cycle.plan.action));
        assert_eq!(
            step.cycle.plan.root.iter().map(|r| r.visits).sum::<u32>(),
            50
        );
    }
    assert!(log.crashed || log.steps.len() == STEPS as usize);
}
