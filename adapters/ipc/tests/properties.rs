//! Whatever bytes a peer writes into a message's code, count and flag
//! fields, reading it back is a value or a typed refusal or error, never a
//! panic; and a valid value read back writes the same message again.

use ctrail_core::observation::Observation;
use ctrail_core::planner::Plan;
use ctrail_ipc::msg::{NEIGHBOURS, PREDICTED};
use ctrail_ipc::{Field, ObservationMsg, PlanMsg, Problem, Reason, Refusal};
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
        shield: None,
    };
    PlanMsg::planned(9, &plan, 4, Duration::from_nanos(5), false)
}

proptest! {
    #[test]
    fn any_observation_codes_read_as_a_value_or_a_typed_refusal(
        scenario: u8, lanes: u8, count: u8, has_reward: u8, reward: f32, x: f32,
        reserved: u8,
    ) {
        let mut m = ObservationMsg::new(3, &Observation::default(), 7, None).unwrap();
        m.road.scenario = scenario;
        m.road.lanes = lanes;
        m.neighbour_count = count;
        m.has_reward = has_reward;
        m.reward = reward;
        m.ego.x = x;
        m.reserved[0] = reserved;
        let reward_ok = has_reward == 0 || (has_reward == 1 && (0.0..=1.0).contains(&reward));
        let valid = usize::from(count) <= NEIGHBOURS && scenario < 4 && reward_ok && reserved == 0;
        match m.read() {
            Ok((o, r)) => {
                prop_assert!(valid);
                let again = ObservationMsg::new(m.episode, &o, m.timestamp_ns, r).unwrap();
                prop_assert_eq!(again.neighbour_count, count);
                prop_assert_eq!(again.road.scenario, scenario);
                prop_assert_eq!(again.ego.x.to_bits(), x.to_bits());
                prop_assert!(again.same_as(&m) || has_reward == 0);
            }
            Err(Refusal { reason, field, .. }) => {
                prop_assert!(!valid);
                let expected = match field {
                    Field::Reserved => reserved != 0,
                    Field::RoadScenario => scenario >= 4 && reason == Reason::UnknownCode,
                    Field::NeighbourCount => usize::from(count) > NEIGHBOURS,
                    Field::HasReward => has_reward > 1,
                    Field::Reward => has_reward == 1 && !reward_ok,
                    _ => false,
                };
                prop_assert!(expected, "{reason:?} about {field}");
            }
        }
    }

    #[test]
    fn any_plan_codes_read_as_a_value_or_a_typed_error(
        action: u8, rule: u8, degraded: u8, count: u8, pose_action: u8, in_tree: u8, missed: u8,
        status: u8, reason: u8, problem: u8, field: u8, index: u8,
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
        m.status = status;
        m.reason = reason;
        m.problem = problem;
        m.field = field;
        m.index = index;
        let valid_status = status < 2
            || (status == 2 && Reason::from_code(reason).is_some()
                && (problem == 0 || Problem::from_code(problem).is_some())
                && Field::from_code(field, index).is_some());
        prop_assert_eq!(m.status().is_ok(), valid_status);
        let valid = status < 2
            && action < 5
            && rule < 2
            && degraded < 4
            && usize::from(count) <= PREDICTED
            && (count == 0 || (pose_action < 5 && in_tree < 2));
        match m.plan() {
            Ok(p) => {
                prop_assert!(valid);
                let again = PlanMsg::planned(m.episode, &p, m.sequence, m.planning_time(), missed == 1);
                prop_assert_eq!(again.action, action);
                prop_assert_eq!(again.predicted_count, count);
            }
            Err(_) => prop_assert!(!valid),
        }
        prop_assert_eq!(m.llm_deadline_missed().is_ok(), missed <= 1);
    }

    #[test]
    fn any_veto_codes_read_as_a_value_or_a_typed_error(
        shield: u8, count: u8, veto_action: u8, reason: u8, gap: f32,
    ) {
        let mut m = plan_template();
        m.shield = shield;
        m.veto_count = count;
        for v in &mut m.vetoes {
            v.action = veto_action;
            v.reason = reason;
            v.gap_lon = gap;
        }
        let vetoes_ok = usize::from(count) <= ctrail_core::Action::COUNT
            && (count == 0 || (veto_action < 5 && reason < 2));
        let valid = match shield {
            0 => count == 0,
            1 | 2 => vetoes_ok,
            _ => false,
        };
        match m.plan() {
            Ok(p) => {
                prop_assert!(valid);
                prop_assert_eq!(p.shield.is_some(), shield > 0);
                let again = PlanMsg::planned(m.episode, &p, m.sequence, m.planning_time(), false);
                prop_assert_eq!((again.shield, again.veto_count), (shield, count));
                if count > 0 {
                    prop_assert_eq!(again.vetoes[0].gap_lon.to_bits(), gap.to_bits());
                }
            }
            Err(_) => prop_assert!(!valid),
        }
    }
}
