//! The whole planner under arbitrary input (proptest): any observation of
//! any scenario — lanes the road lacks, repeated ids, vehicles on top of
//! each other or kilometres away, extreme but finite numbers — and any
//! reply text give either a typed error or a legal plan, over several
//! cycles of recall, plan and update; never a panic, and never a NaN in
//! what it reports. Non-finite and out-of-range numbers are always refused
//! ([`Observation::validate`]).

use ctrail_core::observation::{Observation, RoadObservation, Scenario, VehicleObservation};
use ctrail_core::parse::{Reply, parse_reply};
use ctrail_core::planner::{Ablation, PlanError, Planner};
use ctrail_core::sim::World;
use ctrail_core::validate::Problem;
use ctrail_core::{Action, Config};
use proptest::prelude::*;

fn coordinate() -> impl Strategy<Value = f32> + Clone {
    prop_oneof![
        8 => -50.0f32..450.0,
        1 => -1.0e5f32..1.0e5,
        1 => Just(0.0f32),
        1 => -1.0e6f32..1.0e6,
    ]
}

fn speed() -> impl Strategy<Value = f32> + Clone {
    prop_oneof![8 => 0.0f32..40.0, 1 => -100.0f32..100.0, 1 => Just(1.0e5f32)]
}

/// A lane: mostly one the road has (`lanes` of them), else any.
fn lane(lanes: u8) -> impl Strategy<Value = i32> + Clone {
    prop_oneof![6 => 0..i32::from(lanes.max(1)), 1 => -3i32..10]
}

fn vehicle(id: impl Strategy<Value = u32>, lanes: u8) -> impl Strategy<Value = VehicleObservation> {
    (
        id,
        (coordinate(), -10.0f32..30.0, -7.0f32..7.0),
        (speed(), -20.0f32..20.0, speed()),
        (lane(lanes), lane(lanes)),
    )
        .prop_map(
            |(id, (x, y, heading), (speed, accel, target_speed), (lane, target_lane))| {
                VehicleObservation {
                    id,
                    x,
                    y,
                    heading,
                    speed,
                    accel,
                    lane,
                    target_lane,
                    target_speed,
                }
            },
        )
}

fn observation() -> impl Strategy<Value = Observation<8>> {
    (
        prop_oneof![3 => Just(Scenario::Highway), 2 => prop::sample::select(Scenario::ALL.to_vec())],
        prop_oneof![6 => 1u8..6, 1 => Just(0u8), 1 => 6u8..40],
    )
        .prop_flat_map(|(scenario, lanes)| {
            (
                Just(scenario),
                Just(lanes),
                (0.0f32..60.0, 0.0f32..2000.0),
                vehicle(Just(659), lanes),
                prop::collection::vec(
                    vehicle(prop_oneof![8 => 1u32..40, 1 => Just(659)], lanes),
                    0..8,
                ),
            )
        })
        .prop_map(|(scenario, lanes, (speed_limit, length), ego, others)| {
            let mut neighbours = heapless::Vec::new();
            for o in others {
                let _ = neighbours.push(o);
            }
            Observation {
                sequence: 0,
                time: 0.0,
                road: RoadObservation {
                    scenario,
                    lanes,
                    speed_limit,
                    length,
                },
                ego,
                neighbours,
            }
        })
}

/// Reply-shaped text: labels, names, tuples and noise.
fn reply_text() -> impl Strategy<Value = String> {
    prop::collection::vec(
        prop_oneof![
            Just("Action: ".to_owned()),
            Just("Relation: [".to_owned()),
            Just("]".to_owned()),
            Just("(659, ".to_owned()),
            (1u32..14).prop_map(|id| format!("{id}, ")),
            prop::sample::select(vec![
                "Ahead",
                "Back",
                "LeftAhead",
                "RightBack",
                "Left",
                "Right",
                "TopLeft",
            ])
            .prop_map(|r| format!("{r}), ")),
            prop::sample::select(vec![
                "Faster",
                "Slower",
                "IDLE",
                "Turn-Left",
                "Turn-Right",
                "Fly"
            ])
            .prop_map(str::to_owned),
            "[ -~]{0,12}",
            Just("\n".to_owned()),
        ],
        0..24,
    )
    .prop_map(|pieces| pieces.concat())
}

/// A valid highway observation ([`Observation::validate`]): one the
/// planner must always plan on.
fn well_formed_highway(obs: &Observation<8>) -> bool {
    obs.road.scenario == Scenario::Highway && obs.validate().is_ok()
}

fn config() -> Config {
    let mut c = Config::default();
    c.search.simulations = 6;
    c.search.depth = 4;
    c
}

proptest! {
    #![proptest_config(ProptestConfig::with_cases(64))]

    #[test]
    fn any_observation_and_reply_give_a_typed_error_or_a_legal_plan(
        first in observation(),
        second in observation(),
        texts in prop::collection::vec(reply_text(), 0..5),
        reward in -1.0f32..2.0,
        seed in any::<u64>(),
        ablation in (any::<bool>(), any::<bool>(), any::<bool>()),
    ) {
        let ablation = Ablation {
            without_trust: ablation.0,
            without_dirichlet: ablation.1,
            without_adaptive_update: ablation.2,
        };
        let mut planner: Planner<World, 8> = Planner::new(config(), ablation, seed);
        for obs in [&first, &second, &first] {
            let ids: Vec<u32> = obs.neighbours.iter().map(|n| n.id).collect();
            let answers: Vec<Option<Reply>> = texts
                .iter()
                .map(|t| parse_reply(t.as_bytes(), obs.ego.id, &ids, &config().parse).ok())
                .collect();
            match planner.recall(obs, &answers) {
                Ok(report) => {
                    prop_assert!((0.0..=1.0).contains(&report.c_t), "{report:?}");
                    prop_assert!((0.0..=1.0).contains(&report.c_kin), "{report:?}");
                }
                // A lane the road lacks or a repeated id is a typed error;
                // a well-formed highway observation never is one.
                Err(e) => {
                    prop_assert!(!well_formed_highway(obs), "recall: {e} on {obs:?}");
                    continue;
                }
            }
            let plan = planner.plan(seed % 3 == 0);
            let plan = match plan {
                Ok(p) => p,
                Err(e) => return Err(TestCaseError::fail(format!("plan: {e}"))),
            };
            prop_assert!(Action::ALL.contains(&plan.action));
            prop_assert!(plan.c_t.is_finite());
            prop_assert!(plan.root.iter().all(|r| r.q.is_finite() && r.prior.is_finite()), "{plan:?}");
            if let Err(e) = planner.update(obs, reward) {
                let valid_reward = (0.0..=1.0).contains(&reward);
                prop_assert!(!well_formed_highway(obs) || !valid_reward, "update: {e} on {obs:?}");
            }
        }
    }

    #[test]
    fn a_non_finite_observation_is_refused_and_changes_nothing(
        obs in observation(),
        which in 0usize..6,
        bad in prop_oneof![Just(f32::NAN), Just(f32::INFINITY), Just(f32::NEG_INFINITY)],
    ) {
        let mut planner: Planner<World, 8> = Planner::new(config(), Ablation::default(), 1);
        let before = planner.trust_table().clone();
        let mut broken = obs.clone();
        match which {
            0 => broken.ego.x = bad,
            1 => broken.ego.speed = bad,
            2 => broken.ego.heading = bad,
            3 => broken.time = bad,
            4 => broken.road.speed_limit = bad,
            _ => match broken.neighbours.first_mut() {
                Some(n) => n.accel = bad,
                None => broken.ego.target_speed = bad,
            },
        }
        let answers: Vec<Option<Reply>> = Vec::new();
        let refused = planner.recall(&broken, &answers).err();
        prop_assert!(matches!(refused, Some(PlanError::Invalid(_))), "{refused:?}");
        // Where nothing else was wrong, the error names the broken number.
        if obs.validate().is_ok() {
            prop_assert_eq!(refused, Some(PlanError::Invalid(broken.validate().unwrap_err())));
            if let Some(PlanError::Invalid(e)) = refused {
                prop_assert_eq!(e.problem, Problem::NonFinite);
            }
        }
        prop_assert!(matches!(planner.update(&broken, 0.5), Err(PlanError::Invalid(_))));
        prop_assert_eq!(planner.trust_table(), &before);
        prop_assert_eq!(planner.cycle(), 0);
    }
}
