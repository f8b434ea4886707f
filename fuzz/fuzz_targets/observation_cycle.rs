//! Bytes → postcard `Observation` (plus raw replies, reward and deadline
//! flag: `ctrail_host::cycle_input`) → recall, plan, update. Never a
//! panic; a refused observation changes nothing; one the planner accepts
//! always plans, with trust in [0, 1] and finite statistics.
#![no_main]

use ctrail_core::Config;
use ctrail_core::planner::{Ablation, PlanError, Planner};
use ctrail_host::cycle_input::CycleInput;
use ctrail_host::episode::EpisodeWorld;
use libfuzzer_sys::fuzz_target;

/// A cheap search, so that the fuzzer runs many cycles: the work per
/// cycle is what `host/examples/cycle_cost.rs` measures, at the defaults.
fn config() -> Config {
    let mut c = Config::default();
    c.search.simulations = 6;
    c.search.depth = 4;
    c
}

fuzz_target!(|data: &[u8]| {
    let Some(input) = CycleInput::decode(data) else {
        return;
    };
    let config = config();
    let answers = input.answers(&config);
    let mut planner: Planner<EpisodeWorld> = Planner::new(config, Ablation::default(), 7);
    let valid = input.observation.validate();
    let report = match planner.recall(&input.observation, &answers) {
        Ok(report) => report,
        Err(e) => {
            if let Err(v) = valid {
                assert_eq!(e, PlanError::Invalid(v));
            }
            assert!(
                planner.trust_table().is_empty(),
                "a refusal changed the table"
            );
            assert_eq!(planner.plan(false).err(), Some(PlanError::NoRecall));
            return;
        }
    };
    assert!(valid.is_ok(), "recall accepted an invalid observation");
    assert!((0.0..=1.0).contains(&report.c_t) && (0.0..=1.0).contains(&report.c_kin));
    let plan = planner
        .plan(input.deadline_missed)
        .expect("an accepted recall plans");
    assert!(plan.c_t.is_finite());
    assert!(
        plan.root
            .iter()
            .all(|r| r.q.is_finite() && r.prior.is_finite())
    );
    if let Some(reward) = input.reward {
        let updated = planner.update(&input.observation, reward);
        assert_eq!(
            updated.is_ok(),
            (0.0..=1.0).contains(&reward),
            "{updated:?}"
        );
    }
});
