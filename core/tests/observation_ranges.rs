//! The ranges of `ctrail_core::validate` admit every scene the compact
//! simulator produces: every scenario, the paper's seen and unseen
//! settings and the aggressive-NPC robustness setting, over many seeds and
//! whole episodes of random meta-actions, observed at every step as the
//! planner sees them (`observe`, nearest 32 neighbours).

use ctrail_core::Action;
use ctrail_core::observation::{Observation, Scenario};
use ctrail_core::rng::Pcg32;
use ctrail_core::sim::World;
use ctrail_core::sim::planning::observe;
use ctrail_core::sim::setup::{SceneConfig, spawn_scene};
use rand_core::Rng;

/// Seeds not used when the ranges were chosen (those were 0..300).
const SEEDS: std::ops::Range<u64> = 5_000..5_120;

#[test]
fn every_simulated_scene_is_a_valid_observation() {
    let settings = [
        SceneConfig::SEEN,
        SceneConfig::UNSEEN,
        SceneConfig::SEEN.with_aggressive(0.3),
    ];
    let mut checked = 0u32;
    for scenario in Scenario::ALL {
        for scene in &settings {
            for seed in SEEDS {
                let mut world: World = spawn_scene(scenario, scene, seed).unwrap();
                let mut rng = Pcg32::new(seed, 7);
                for step in 0..45u64 {
                    let obs: Observation = observe(&world, step).unwrap();
                    if let Err(e) = obs.validate() {
                        panic!("{scenario:?} {scene:?} seed {seed} step {step}: {e}\n{obs:?}");
                    }
                    checked += 1;
                    let action = Action::ALL[(rng.next_u32() % 5) as usize];
                    let out = world.step(action).unwrap();
                    if out.terminated || out.truncated {
                        break;
                    }
                }
            }
        }
    }
    // Every scenario's episodes are at least 11 steps long unless they crash.
    assert!(checked > 4 * 3 * 120 * 5, "only {checked} observations");
}

/// A controller may run the simulator past the scenario's end (the soak
/// test does, `ctrail-controller --run-past-end`): 150 steps of every
/// scenario stay valid too, the roundabout's ego circling included.
#[test]
fn episodes_run_past_their_end_stay_valid() {
    let mut max_heading = 0.0f32;
    for scenario in Scenario::ALL {
        for seed in SEEDS.take(6) {
            let mut world: World = spawn_scene(scenario, &SceneConfig::SEEN, seed).unwrap();
            for step in 0..150u64 {
                let obs: Observation = observe(&world, step).unwrap();
                if let Err(e) = obs.validate() {
                    panic!("{scenario:?} seed {seed} step {step}: {e}");
                }
                max_heading = max_heading.max(obs.ego.heading.abs());
                world.step(Action::Idle).unwrap();
            }
        }
    }
    println!("largest |ego heading| seen: {max_heading} rad");
    assert!(max_heading > 0.0);
}
