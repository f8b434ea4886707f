//! Whatever bytes a peer writes into a message's code and count fields,
//! reading it back is a value or a typed error, never a panic; and a
//! valid value read back writes the same message again.

use ctrail_core::observation::Observation;
use ctrail_core::planner::Plan;
use ctrail_ipc::msg::{NEIGHBOURS, PREDICTED};
use ctrail_ipc::{MsgError, ObservationMsg, PlanMsg};
use proptest::prelude::*;
use std::time::Duration;

fn plan_template() -> PlanMsg {
    let plan = Plan {
        cycle: 1,
        observation: 2,
        action: ctrail_core::Action::Faster,
        c_t: 0.5,
        rule: ctrail_core::mcts::SelectionRule::TrustPuct,
        degraded: None,
        prior: [0.2; 5],
        root: Default::default(),
        predicted: Default::default(),
        refused_expansions: 0,
        simulations: 3,
    };
    PlanMsg::new(&plan, 4, Duration::from_nanos(5), false)
}

proptest! {
    #[test]
    fn any_observation_codes_read_as_a_value_or_a_typed_error(
        scenario: u8, lanes: u8, count: u8, has_reward: u8, reward: f32, x: f32,
    ) {
        let mut m = ObservationMsg::new(&Observation::default(), 7, None);
        m.road.scenario = scenario;
        m.road.lanes = lanes;
        m.neighbour_count = count;
        m.has_reward = has_reward;
        m.reward = reward;
        m.ego.x = x;
        match m.observation() {
            Ok(o) => {
                prop_assert!(usize::from(count) <= NEIGHBOURS && scenario < 4);
                let again = ObservationMsg::new(&o, m.timestamp_ns, m.previous_reward().ok().flatten());
                prop_assert_eq!(again.neighbour_count, count);
                prop_assert_eq!(again.road.scenario, scenario);
                prop_assert_eq!(again.ego.x.to_bits(), x.to_bits());
            }
            Err(MsgError::Scenario(s)) => prop_assert_eq!(s, scenario),
            Err(MsgError::NeighbourCount(n)) => prop_assert_eq!(n, count),
            Err(e) => prop_assert!(false, "unexpected {e}"),
        }
        prop_assert_eq!(m.previous_reward().is_ok(), has_reward <= 1);
    }

    #[test]
    fn any_plan_codes_read_as_a_value_or_a_typed_error(
        action: u8, rule: u8, degraded: u8, count: u8, pose_action: u8, in_tree: u8, missed: u8,
    ) {
        let mut m = plan_template();
        m.action = action;
        m.rule = rule;
        m.degraded = degraded;
        m.predicted_count = count;
        for p in &mut m.predicted {
            p.action = pose_action;
            p.in_tree = in_tree;
        }
        m.deadline_missed = missed;
        let valid = action < 5
            && rule < 2
            && degraded < 4
            && usize::from(count) <= PREDICTED
            && (count == 0 || (pose_action < 5 && in_tree < 2));
        match m.plan() {
            Ok(p) => {
                prop_assert!(valid);
                let again = PlanMsg::new(&p, m.sequence, m.planning_time(), missed == 1);
                prop_assert_eq!(again.action, action);
                prop_assert_eq!(again.predicted_count, count);
            }
            Err(_) => prop_assert!(!valid),
        }
        prop_assert_eq!(m.llm_deadline_missed().is_ok(), missed <= 1);
    }
}
