//! Regressions of the hostile-input issue (issue 15) in the core: each
//! test is one defect found by fuzzing or by hand, and failed (or
//! panicked) before the fix.

// Helpers outside `#[test]` functions fail the test the same way.
#![allow(clippy::unwrap_used)]

use ctrail_core::Config;
use ctrail_core::observation::{Observation, RoadObservation, Scenario, VehicleObservation};
use ctrail_core::parse::Reply;
use ctrail_core::planner::{Ablation, PlanError, Planner};
use ctrail_core::sim::World;
use ctrail_core::validate::{ObservationError, ObservationField, Problem, VehicleField};

fn car(id: u32, x: f32) -> VehicleObservation {
    VehicleObservation {
        id,
        x,
        y: 4.0,
        heading: 0.0,
        speed: 25.0,
        accel: 0.0,
        lane: 1,
        target_lane: 1,
        target_speed: 25.0,
    }
}

/// The reproducer: a highway with one neighbour.
fn reproducer(speed_limit: f32) -> Observation {
    let mut neighbours = heapless::Vec::new();
    neighbours.push(car(1, 150.0)).unwrap();
    Observation {
        sequence: 0,
        time: 0.0,
        road: RoadObservation {
            scenario: Scenario::Highway,
            lanes: 4,
            speed_limit,
            length: 1000.0,
        },
        ego: car(0, 100.0),
        neighbours,
    }
}

/// Defect 1: a speed limit below 0 made `target.clamp(0.0, limit)` panic
/// inside the simulator (`sim/behavior.rs`) during the search.
#[test]
fn a_negative_speed_limit_is_a_typed_error_not_a_panic() {
    let mut planner: Planner<World> = Planner::new(Config::default(), Ablation::default(), 1);
    let answers: [Option<Reply>; 0] = [];
    let refused = planner.recall(&reproducer(-1.0), &answers).err();
    assert_eq!(
        refused,
        Some(PlanError::Invalid(ObservationError {
            field: ObservationField::SpeedLimit,
            problem: Problem::BelowRange,
        }))
    );
    assert_eq!(
        planner.plan(false).err(),
        Some(PlanError::NoRecall),
        "a refused recall leaves no cycle to plan"
    );
    // The same scene with a legal limit plans.
    planner.recall(&reproducer(30.0), &answers).unwrap();
    assert!(planner.plan(false).is_ok());
}

/// Defect 3's input: speeds of ±1e30 and positions of 5.6e22 were finite,
/// so they were searched (ten times slower than their seed); now they are
/// refused before any work, naming the first field out of range.
#[test]
fn absurd_but_finite_states_are_refused() {
    let mut obs = reproducer(30.0);
    obs.neighbours[0].speed = -1e30;
    obs.neighbours[0].x = 5.6e22;
    let mut planner: Planner<World> = Planner::new(Config::default(), Ablation::default(), 1);
    let answers: [Option<Reply>; 0] = [];
    assert_eq!(
        planner.recall(&obs, &answers).err(),
        Some(PlanError::Invalid(ObservationError {
            field: ObservationField::Neighbour {
                index: 0,
                field: VehicleField::X
            },
            problem: Problem::AboveRange,
        }))
    );
}

/// Defect 5, first half: a reward of 1e308 (infinite as `f32`) was
/// reported as "observation holds non-finite numbers"; it is the reward
/// that is wrong, and the error says so.
#[test]
fn a_bad_reward_is_named_as_the_reward() {
    let mut planner: Planner<World> = Planner::new(Config::default(), Ablation::default(), 1);
    let e = planner
        .update(&reproducer(30.0), 1e308_f64 as f32)
        .unwrap_err();
    assert_eq!(
        e,
        PlanError::Invalid(ObservationError {
            field: ObservationField::Reward,
            problem: Problem::NonFinite,
        })
    );
    assert_eq!(e.to_string(), "invalid input: reward is not finite");
    let e = planner.update(&reproducer(30.0), 2.0).unwrap_err();
    assert_eq!(
        e.to_string(),
        "invalid input: reward is above its range [0, 1]"
    );
}
