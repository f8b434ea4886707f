//! Scenes by scenario: the seeded initial worlds of highway-env's four
//! environments with the paper's *seen* and *unseen* settings.

use super::aggression::{AggressiveConfig, make_aggressive};
use super::scenario::{
    HighwayConfig, spawn_highway, spawn_intersection, spawn_merge, spawn_roundabout,
};
use super::{IdmParams, SimConfig, SimError, TargetSpeeds, World};

/// roundabout-v0's `duration`, s.
pub const ROUNDABOUT_DURATION: f32 = 11.0;
use crate::observation::Scenario;
use crate::rng::{Pcg32, uniform01};
use serde::{Deserialize, Serialize};

/// How dense and wide a scene is. `lanes` and `density` apply to the
/// highway (highway-env fixes the other scenarios' geometry).
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
#[serde(default)]
pub struct SceneConfig {
    /// Lanes of the highway.
    pub lanes: u8,
    /// Other vehicles on the highway.
    pub vehicles: u16,
    /// highway-env's `vehicles_density`.
    pub density: f32,
    /// The robustness test's aggressive NPCs, in any scenario; `None`
    /// (both paper settings) is highway-env's traffic.
    pub aggressive: Option<AggressiveConfig>,
}

impl SceneConfig {
    /// The paper's *seen* setting: 4 lanes, density 2.0.
    pub const SEEN: SceneConfig = SceneConfig {
        lanes: 4,
        vehicles: 15,
        density: 2.0,
        aggressive: None,
    };
    /// The paper's *unseen* setting: 5 lanes, density 3.0.
    pub const UNSEEN: SceneConfig = SceneConfig {
        lanes: 5,
        vehicles: 20,
        density: 3.0,
        aggressive: None,
    };

    /// This setting with `share` of the NPCs aggressive (the paper's
    /// robustness test: [`AggressiveConfig::PAPER`], 30 %).
    #[must_use]
    pub const fn with_aggressive(self, share: f32) -> Self {
        Self {
            aggressive: Some(AggressiveConfig::with_share(share)),
            ..self
        }
    }
}

impl Default for SceneConfig {
    fn default() -> Self {
        SceneConfig::SEEN
    }
}

/// highway-env's simulation settings of a scenario: the ego's target
/// speeds (`[20, 25, 30]`, roundabout `[0, 8, 16]`, intersection
/// `[0, 4.5, 9]`) and the intersection's IDM constants.
pub fn sim_config(scenario: Scenario) -> Result<SimConfig, SimError> {
    Ok(match scenario {
        Scenario::Highway | Scenario::Merge => SimConfig::default(),
        Scenario::Roundabout => SimConfig {
            target_speeds: TargetSpeeds::new(&[0.0, 8.0, 16.0])?,
            ..SimConfig::default()
        },
        Scenario::Intersection => SimConfig {
            target_speeds: TargetSpeeds::new(&[0.0, 4.5, 9.0])?,
            idm: IdmParams::INTERSECTION,
            ..SimConfig::default()
        },
    })
}

/// The initial world of `scenario` drawn with `seed` (PCG32 on stream 54).
/// With [`SceneConfig::aggressive`], the aggressive vehicles are then drawn
/// from stream 55 of the same seed, so the traffic itself is the same
/// with and without them.
pub fn spawn_scene<const N: usize, const L: usize>(
    scenario: Scenario,
    scene: &SceneConfig,
    seed: u64,
) -> Result<World<N, L>, SimError> {
    let mut world = spawn_traffic(scenario, scene, seed)?;
    if let Some(aggressive) = &scene.aggressive {
        let mut rng = Pcg32::new(seed, 55);
        let mut uniform = move || uniform01(&mut rng);
        make_aggressive(&mut world, aggressive, &mut uniform)?;
    }
    Ok(world)
}

/// [`spawn_scene`] without the aggressive vehicles.
fn spawn_traffic<const N: usize, const L: usize>(
    scenario: Scenario,
    scene: &SceneConfig,
    seed: u64,
) -> Result<World<N, L>, SimError> {
    let mut rng = Pcg32::new(seed, 54);
    let mut uniform = move || uniform01(&mut rng);
    let sim = sim_config(scenario)?;
    match scenario {
        Scenario::Highway => {
            let config = HighwayConfig {
                lanes_count: scene.lanes,
                vehicles_count: scene.vehicles,
                vehicles_density: scene.density,
                ..HighwayConfig::default()
            };
            spawn_highway(&config, sim, &mut uniform)
        }
        Scenario::Merge => spawn_merge(sim, &mut uniform),
        Scenario::Roundabout => spawn_roundabout(sim, ROUNDABOUT_DURATION, &mut uniform),
        Scenario::Intersection => spawn_intersection(sim, &mut uniform),
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn every_scenario_spawns_and_steps() {
        for scenario in Scenario::ALL {
            let mut world: World = spawn_scene(scenario, &SceneConfig::SEEN, 1).unwrap();
            assert!(world.ego().is_some(), "{scenario:?}");
            assert!(world.step(crate::Action::Idle).is_ok(), "{scenario:?}");
        }
    }

    #[test]
    fn a_seed_fixes_the_scene() {
        let a: World = spawn_scene(Scenario::Highway, &SceneConfig::UNSEEN, 9).unwrap();
        let b: World = spawn_scene(Scenario::Highway, &SceneConfig::UNSEEN, 9).unwrap();
        assert_eq!(a, b);
        assert_eq!(a.vehicles().len(), 21);
    }
}
