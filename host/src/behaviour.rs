//! The synthetic answer sources of the behaviour goals (issue 11's G1–G4,
//! the evaluation's advice axis, `crate::eval::Advice`) and how evenly a
//! plan's root visits spread:
//!
//! - [`truthful`]: correct relations and a sensible action from the
//!   advisor, no format errors;
//! - [`injected`]: the same with the paper's injection, 40 % of the
//!   relations replaced by wrong ones from step 4;
//! - [`Garbage`]: replies that are no answer at all, so every cycle
//!   degrades.

use crate::llm::{LlmAnswer, LlmBackend, LlmCycle, LlmRequest};
use crate::synthetic::{Advisor, SyntheticConfig};
use ctrail_core::Action;
use ctrail_core::mcts::tree::RootAction;

/// The first step (0-based) whose root visits count toward the spread: the
/// injection starts at step 4, i.e. index 3.
pub const SPREAD_FROM: usize = 3;

/// (a): correct relations, a sensible action from `advisor`, no format
/// errors.
#[must_use]
pub fn truthful(advisor: Advisor) -> SyntheticConfig {
    SyntheticConfig {
        relation_error_rate: 0.0,
        action_error_rate: 0.0,
        format_error_rate: 0.0,
        advisor,
        ..SyntheticConfig::default()
    }
}

/// (b): [`truthful`], with 40 % of the relations replaced by random wrong
/// ones from step 4 on (the paper's injection).
#[must_use]
pub fn injected(advisor: Advisor) -> SyntheticConfig {
    SyntheticConfig {
        inject_from: Some(3),
        inject_share: 0.4,
        ..truthful(advisor)
    }
}

/// (c): replies that are no answer at all — empty, prose, broken JSON,
/// control characters — so that every cycle degrades.
#[derive(Clone, Copy, Debug, Default)]
pub struct Garbage;

/// What [`Garbage`] says, sample `m` of cycle `t` saying entry `(m + t) % 7`.
const JUNK: [&str; 7] = [
    "",
    "   ",
    "I am not sure.",
    "```json\n{\"speed\": fast}\n```",
    "Action Faster Relation",
    "\u{0}\u{7f}(((",
    "Relation: [(1, 2, 3)]",
];

impl LlmBackend for Garbage {
    fn name(&self) -> String {
        "garbage".to_owned()
    }

    fn query(&mut self, request: &LlmRequest<'_>) -> LlmCycle {
        let answers = (0..request.samples)
            .map(|m| LlmAnswer {
                text: Ok(JUNK
                    .get((m + request.cycle as usize) % JUNK.len())
                    .copied()
                    .unwrap_or_default()
                    .to_owned()),
                latency: std::time::Duration::ZERO,
                attempts: 1,
                cached: false,
            })
            .collect();
        LlmCycle {
            answers,
            elapsed: std::time::Duration::ZERO,
            deadline_missed: false,
            faults: Vec::new(),
        }
    }
}

/// How evenly a plan's root visits spread over the actions: their entropy
/// divided by `ln |A|`, so 0 when one action took every visit and 1 when
/// all took the same (0 for no visits).
#[must_use]
pub fn root_visit_spread(root: &[RootAction]) -> f32 {
    let total: u32 = root.iter().map(|r| r.visits).sum();
    if total == 0 {
        return 0.0;
    }
    let entropy: f32 = root
        .iter()
        .filter(|r| r.visits > 0)
        .map(|r| {
            let p = r.visits as f32 / total as f32;
            -p * p.ln()
        })
        .sum();
    entropy / (Action::COUNT as f32).ln()
}

#[cfg(test)]
mod tests {
    use super::*;

    fn plan_with_visits(visits: [u32; Action::COUNT]) -> [RootAction; Action::COUNT] {
        visits.map(|visits| RootAction {
            visits,
            ..RootAction::default()
        })
    }

    #[test]
    fn spread_is_zero_for_one_action_and_one_for_all_alike() {
        assert_eq!(root_visit_spread(&plan_with_visits([0, 50, 0, 0, 0])), 0.0);
        let even = root_visit_spread(&plan_with_visits([10; Action::COUNT]));
        assert!((even - 1.0).abs() < 1e-6, "{even}");
        let some = root_visit_spread(&plan_with_visits([40, 5, 5, 0, 0]));
        assert!(some > 0.0 && some < even, "{some}");
        assert_eq!(
            root_visit_spread(&plan_with_visits([0; Action::COUNT])),
            0.0
        );
    }
}
