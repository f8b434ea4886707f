//! The simulator as the planner's world model (SPEC §6.5, §8): a [`World`]
//! built from an [`Observation`], stepped by the search, and read back as
//! an observation for the next cycle.
//!
//! What an observation cannot tell (the others' IDM exponent `DELTA`, their
//! lane-change timers, routes) takes highway-env's defaults: `DELTA = 4`,
//! the timer of a freshly created `IDMVehicle`, no route. A vehicle's lane
//! is its lane index on a highway, and the closest lane to its pose on the
//! other scenarios' networks.

use super::behavior::DELTA;
use super::kinematics::{IdmState, Vehicle};
use super::regulation::Regulation;
use super::reward::{MergeRules, RoundaboutRules, Rules};
use super::road::{LaneId, LaneIndex, Route};
use super::scenario::{
    self, HIGHWAY_NODES, HighwayConfig, highway_road_into, initial_timer, intersection_road_into,
    intersection_rules, merge_road_into, roundabout_road_into,
};
use super::setup::{ROUNDABOUT_DURATION, sim_config};
use super::{SimError, StepOutcome, Vec2, VehicleInit, World};
use crate::VehicleId;
use crate::mcts::{Rollout, Transition, WorldModel};
use crate::observation::{Observation, RoadObservation, Scenario, VehicleObservation};
use crate::planner::PlanningModel;
use crate::relation::Pose;
use crate::rss::RssState;
use crate::shield::RssView;
use crate::trust::KinematicState;
use crate::{Action, ActionSet};

/// An empty world (road, rules, obstacles; no vehicle) of a scenario,
/// configured as highway-env's environment of that name.
pub fn empty_world<const N: usize, const L: usize>(
    road: &RoadObservation,
) -> Result<World<N, L>, SimError> {
    let mut world = World::blank();
    empty_world_into(&mut world, road)?;
    Ok(world)
}

/// [`empty_world`] into `world`, reusing its memory (no world is built on
/// the stack). On an error `world` holds a part of it.
pub fn empty_world_into<const N: usize, const L: usize>(
    world: &mut World<N, L>,
    road: &RoadObservation,
) -> Result<(), SimError> {
    empty_world_with(world, road, sim_config(road.scenario)?)
}

/// [`empty_world_into`] simulated with `sim` instead of the scenario's own
/// settings (log replay gives the ego a target-speed grid of its own).
pub fn empty_world_with<const N: usize, const L: usize>(
    world: &mut World<N, L>,
    road: &RoadObservation,
    sim: super::SimConfig,
) -> Result<(), SimError> {
    match road.scenario {
        Scenario::Highway => {
            let config = HighwayConfig {
                lanes_count: road.lanes,
                speed_limit: road.speed_limit,
                road_length: road.length,
                ..HighwayConfig::default()
            };
            world.reset_with_road(sim, Rules::Highway(config.rules), |net| {
                highway_road_into(
                    net,
                    config.lanes_count,
                    config.road_length,
                    config.speed_limit,
                )
            })
        }
        Scenario::Merge => {
            let rules = Rules::Merge(MergeRules {
                merge_lane: LaneIndex {
                    from: scenario::merge_nodes::B,
                    to: scenario::merge_nodes::C,
                    id: 2,
                },
                end_x: 370.0,
            });
            let mut obstacle = Vec2::default();
            world.reset_with_road(sim, rules, |net| {
                obstacle = merge_road_into(net)?;
                Ok(())
            })?;
            world.push_obstacle(obstacle, 0.0)?;
            Ok(())
        }
        Scenario::Roundabout => world.reset_with_road(
            sim,
            Rules::Roundabout(RoundaboutRules {
                duration: ROUNDABOUT_DURATION,
            }),
            roundabout_road_into,
        ),
        Scenario::Intersection => {
            world.reset_with_road(
                sim,
                Rules::Intersection(intersection_rules()),
                intersection_road_into,
            )?;
            world.set_regulation(Some(Regulation::default()));
            Ok(())
        }
    }
}

/// The world an observation describes: its road, then the ego (as
/// highway-env's `MDPVehicle`) and every neighbour (as an `IDMVehicle`).
pub fn world_from_observation<const N: usize, const L: usize, const K: usize>(
    observation: &Observation<K>,
) -> Result<World<N, L>, SimError> {
    let mut world = World::blank();
    world_from_observation_into(&mut world, observation)?;
    Ok(world)
}

/// [`world_from_observation`] into `world`, reusing its memory (no world
/// is built on the stack). On an error `world` holds a part of it.
pub fn world_from_observation_into<const N: usize, const L: usize, const K: usize>(
    world: &mut World<N, L>,
    observation: &Observation<K>,
) -> Result<(), SimError> {
    world_from_observation_with(world, observation, sim_config(observation.road.scenario)?)
}

/// [`world_from_observation_into`] simulated with `sim`: the ego's target
/// speed snaps to `sim.target_speeds` instead of the scenario's grid.
pub fn world_from_observation_with<const N: usize, const L: usize, const K: usize>(
    world: &mut World<N, L>,
    observation: &Observation<K>,
    sim: super::SimConfig,
) -> Result<(), SimError> {
    if !observation.is_finite() {
        return Err(SimError::NonFinite);
    }
    empty_world_with(world, &observation.road, sim)?;
    let ego = vehicle_init(world, &observation.ego, None)?;
    world.push_vehicle(ego)?;
    let delay = world.config().idm.lane_change_delay;
    for other in &observation.neighbours {
        let timer = initial_timer(Vec2::new(other.x, other.y), delay);
        let init = vehicle_init(world, other, Some(IdmState::new(timer, DELTA)))?;
        world.push_vehicle(init)?;
    }
    Ok(())
}

/// The reference driver of SPEC §9 in simulation: the same world with the
/// ego handed to highway-env's human-like driver (`IDMVehicle` with MOBIL,
/// as `IDMVehicle.create_from(ego)` makes it, keeping its target speed).
/// Step it with [`reference_step`].
pub fn reference_world<const N: usize, const L: usize>(
    world: &World<N, L>,
) -> Result<World<N, L>, SimError> {
    world.ego_index().ok_or(SimError::NoEgo)?;
    let mut rebuilt: World<N, L> =
        World::new(*world.config(), world.road().clone(), *world.rules())?;
    if let Some(r) = world.regulation() {
        rebuilt.set_regulation(Some(*r));
    }
    for o in world.objects() {
        rebuilt.push_obstacle(o.position, o.heading)?;
    }
    let delay = world.config().idm.lane_change_delay;
    let road = world.road();
    for v in world.vehicles() {
        let idm = match v.driver {
            super::kinematics::Driver::Idm(state) => state,
            super::kinematics::Driver::Mdp(_) => {
                IdmState::new(initial_timer(v.position, delay), DELTA)
            }
        };
        rebuilt.push_vehicle(VehicleInit {
            id: v.id,
            position: v.position,
            heading: v.heading,
            speed: v.speed,
            lane: road.index(v.lane).ok_or(SimError::UnknownLane)?,
            target_lane: road.index(v.target_lane).ok_or(SimError::UnknownLane)?,
            target_speed: v.target_speed,
            route: v.route,
            idm: Some(idm),
            crashed: v.crashed,
            impact: v.impact,
        })?;
    }
    Ok(rebuilt)
}

/// One policy step of a [`reference_world`] (every vehicle on IDM).
pub fn reference_step<const N: usize, const L: usize>(world: &mut World<N, L>) {
    reference_step_watched(world, |_| {});
}

/// [`reference_step`] that shows `after_frame` every vehicle after each
/// frame (the evaluation measures the reference driver's progress so).
pub fn reference_step_watched<const N: usize, const L: usize>(
    world: &mut World<N, L>,
    mut after_frame: impl FnMut(&[Vehicle]),
) {
    for _ in 0..world.config().frames_per_step() {
        world.idle_frame();
        after_frame(world.vehicles());
    }
}

fn vehicle_init<const N: usize, const L: usize>(
    world: &World<N, L>,
    v: &VehicleObservation,
    idm: Option<IdmState>,
) -> Result<VehicleInit, SimError> {
    let road = world.road();
    let position = Vec2::new(v.x, v.y);
    let lane = if world.rules().is_highway() {
        let (from, to) = HIGHWAY_NODES;
        let id = u8::try_from(v.lane).map_err(|_| SimError::UnknownLane)?;
        road.id_on_road(from, to, id)
            .and_then(|l| road.index(l))
            .ok_or(SimError::UnknownLane)?
    } else {
        road.closest_lane(position, v.heading)
            .and_then(|l| road.index(l))
            .ok_or(SimError::UnknownLane)?
    };
    let target_lane = u8::try_from(v.target_lane)
        .ok()
        .and_then(|id| road.id_on_road(lane.from, lane.to, id))
        .and_then(|l| road.index(l))
        .unwrap_or(lane);
    let target_speed = match idm {
        None => {
            let speeds = world.config().target_speeds;
            speeds.speed(speeds.index_of(v.target_speed))
        }
        Some(_) => v.target_speed,
    };
    Ok(VehicleInit {
        id: v.id,
        position,
        heading: v.heading,
        speed: v.speed,
        lane,
        target_lane,
        target_speed,
        route: Route::empty(),
        idm,
        crashed: false,
        impact: None,
    })
}

fn lane_rank<const N: usize, const L: usize>(world: &World<N, L>, lane: LaneId) -> i32 {
    world.road().index(lane).map_or(0, |i| i32::from(i.id))
}

fn observe_vehicle<const N: usize, const L: usize>(
    world: &World<N, L>,
    v: &Vehicle,
) -> VehicleObservation {
    VehicleObservation {
        id: v.id,
        x: v.position.x,
        y: v.position.y,
        heading: v.heading,
        speed: v.speed,
        accel: v.action.acceleration,
        lane: lane_rank(world, v.lane),
        target_lane: lane_rank(world, v.target_lane),
        target_speed: v.target_speed,
    }
}

/// The meta-actions highway-env's environment of `scenario` offers the
/// ego: intersection-v0 is longitudinal only, the others have all five.
#[must_use]
pub const fn actions_of(scenario: Scenario) -> ActionSet {
    match scenario {
        Scenario::Intersection => ActionSet::LONGITUDINAL,
        _ => ActionSet::ALL,
    }
}

/// The scenario a world's rules belong to.
#[must_use]
pub fn scenario_of(rules: &Rules) -> Scenario {
    match rules {
        Rules::Highway(_) => Scenario::Highway,
        Rules::Merge(_) => Scenario::Merge,
        Rules::Roundabout(_) => Scenario::Roundabout,
        Rules::Intersection(_) => Scenario::Intersection,
    }
}

/// What the ego sees of a world: itself and its `K` nearest neighbours
/// (nearest first when more are on the road), with the road's description.
pub fn observe<const N: usize, const L: usize, const K: usize>(
    world: &World<N, L>,
    sequence: u64,
) -> Result<Observation<K>, SimError> {
    let ego = world.ego().ok_or(SimError::NoEgo)?;
    let ego_rank = world.ego_index();
    let mut order: heapless::Vec<(f32, usize), N> = heapless::Vec::new();
    for (k, v) in world
        .vehicles()
        .iter()
        .enumerate()
        .filter(|(k, _)| Some(*k) != ego_rank)
    {
        let d = v.position - ego.position;
        let _ = order.push((d.dot(d), k));
    }
    order.sort_unstable_by(|a, b| a.0.total_cmp(&b.0).then(a.1.cmp(&b.1)));
    let mut chosen: heapless::Vec<usize, K> = order.iter().take(K).map(|(_, k)| *k).collect();
    chosen.sort_unstable();
    let neighbours = chosen
        .iter()
        .filter_map(|&k| world.vehicles().get(k))
        .map(|v| observe_vehicle(world, v))
        .collect();
    let ego_lane = world.road().lane(ego.lane);
    let lanes = world
        .road()
        .index(ego.lane)
        .map_or(0, |i| world.road().lanes_on_road(i.from, i.to));
    Ok(Observation {
        sequence,
        time: world.time(),
        road: RoadObservation {
            scenario: scenario_of(world.rules()),
            lanes,
            speed_limit: ego_lane.map_or(0.0, |l| l.speed_limit),
            length: ego_lane.map_or(0.0, super::lane::Lane::length),
        },
        ego: observe_vehicle(world, ego),
        neighbours,
    })
}

fn kinematic<const N: usize, const L: usize>(world: &World<N, L>, v: &Vehicle) -> KinematicState {
    KinematicState {
        speed: v.speed,
        accel: v.action.acceleration,
        heading: v.heading,
        lane: lane_rank(world, v.lane),
    }
}

/// The search's view of a simulator step; a simulator error ends the
/// simulation with reward 0. SPEC §8: off road ends a simulation in every
/// scenario, even where the episode itself goes on (highway-env's
/// `offroad_terminal` is false): the search must not value a future beyond
/// leaving the road.
fn transition(step: Result<StepOutcome, SimError>) -> Transition {
    match step {
        Ok(out) => Transition {
            reward: out.reward,
            terminal: out.ends_episode(),
        },
        Err(_) => Transition {
            reward: 0.0,
            terminal: true,
        },
    }
}

impl<const N: usize, const L: usize> WorldModel for World<N, L> {
    /// highway-env's intersection-v0 offers no lane change
    /// (`DiscreteMetaAction(lateral=False)`); the other scenarios all five.
    fn actions(&self) -> ActionSet {
        actions_of(scenario_of(self.rules()))
    }

    /// One policy step; a simulator error ends the simulation with reward 0.
    fn step(&mut self, action: Action) -> Transition {
        transition(World::step(self, action))
    }

    /// A coarse rollout step is [`World::step_coarse`]; an exact one
    /// [`WorldModel::step`].
    fn rollout_step(&mut self, action: Action, rollout: Rollout) -> Transition {
        match rollout {
            Rollout::Exact => WorldModel::step(self, action),
            Rollout::Coarse { frames } => transition(World::step_coarse(self, action, frames)),
        }
    }

    fn ego_pose(&self) -> Pose {
        self.ego().map_or(Pose::default(), |e| Pose {
            x: e.position.x,
            y: e.position.y,
            heading: e.heading,
        })
    }
}

fn rss_state(v: &Vehicle) -> RssState {
    RssState {
        x: v.position.x,
        y: v.position.y,
        heading: v.heading,
        speed: v.speed,
    }
}

/// Every vehicle of the road, crashed ones too (they stand where they hit);
/// static obstacles are not vehicles and are left to the search.
impl<const N: usize, const L: usize> RssView for World<N, L> {
    fn ego_rss(&self) -> RssState {
        self.ego().map_or(RssState::default(), rss_state)
    }

    fn for_each_other_rss<F: FnMut(VehicleId, RssState)>(&self, mut visit: F) {
        let ego = self.ego_index();
        for (k, v) in self.vehicles().iter().enumerate() {
            if Some(k) != ego {
                visit(v.id, rss_state(v));
            }
        }
    }

    /// Of the crashed others, the nearest to the crashed ego (`None` when
    /// the ego has not crashed, or hit no vehicle: an obstacle, a wall).
    fn ego_collided_with(&self) -> Option<VehicleId> {
        let ego = self.ego().filter(|e| e.crashed)?;
        self.vehicles()
            .iter()
            .filter(|v| v.crashed && v.id != ego.id)
            .map(|v| ((v.position - ego.position).norm(), v.id))
            .min_by(|a, b| a.0.total_cmp(&b.0))
            .map(|(_, id)| id)
    }
}

impl<const N: usize, const L: usize> PlanningModel for World<N, L> {
    type Error = SimError;

    fn from_observation<const K: usize>(observation: &Observation<K>) -> Result<Self, SimError> {
        world_from_observation(observation)
    }

    fn without_traffic(&self) -> Self {
        self.ego_alone()
    }

    fn blank() -> Self {
        World::blank()
    }

    fn rebuild_from<const K: usize>(
        &mut self,
        observation: &Observation<K>,
    ) -> Result<(), SimError> {
        world_from_observation_into(self, observation)
    }

    fn become_alone_of(&mut self, source: &Self) {
        self.become_ego_alone_of(source);
    }

    fn ego_state(&self) -> KinematicState {
        self.ego()
            .map_or(KinematicState::default(), |e| kinematic(self, e))
    }

    fn vehicle_state(&self, id: VehicleId) -> Option<KinematicState> {
        self.vehicles()
            .iter()
            .find(|v| v.id == id)
            .map(|v| kinematic(self, v))
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::sim::SimConfig;
    use crate::sim::scenario::spawn_highway;

    fn seeded() -> impl FnMut() -> f32 {
        let mut rng = crate::rng::Pcg32::new(3, 54);
        move || crate::rng::uniform01(&mut rng)
    }

    #[test]
    fn the_planner_over_the_default_world_has_the_documented_size() {
        // README, "The core in numbers": update it when this changes.
        let size = core::mem::size_of::<crate::planner::Planner<World>>();
        // Two worlds (the model and the search's scratch) since issue 14.
        assert_eq!(size, 43_792, "Planner<World> is {size} bytes");
    }
    #[test]
    fn a_world_survives_the_round_trip_through_an_observation() {
        let config = HighwayConfig {
            vehicles_count: 12,
            ..HighwayConfig::default()
        };
        let world: World = spawn_highway(&config, SimConfig::default(), &mut seeded()).unwrap();
        let obs: Observation = observe(&world, 7).unwrap();
        assert_eq!(obs.neighbours.len(), 12);
        assert_eq!(obs.road.lanes, 4);
        let rebuilt: World = world_from_observation(&obs).unwrap();
        assert_eq!(rebuilt.vehicles().len(), world.vehicles().len());
        for (a, b) in rebuilt.vehicles().iter().zip(world.vehicles()) {
            assert_eq!(
                (a.id, a.position, a.speed, a.lane),
                (b.id, b.position, b.speed, b.lane)
            );
        }
    }

    #[test]
    fn without_traffic_keeps_only_the_ego() {
        let config = HighwayConfig {
            vehicles_count: 5,
            ..HighwayConfig::default()
        };
        let world: World = spawn_highway(&config, SimConfig::default(), &mut seeded()).unwrap();
        let alone = world.without_traffic();
        assert_eq!(alone.vehicles().len(), 1);
        assert_eq!(alone.ego().map(|e| e.id), world.ego().map(|e| e.id));
    }

    #[test]
    fn an_observation_keeps_the_nearest_neighbours() {
        let config = HighwayConfig {
            vehicles_count: 12,
            ..HighwayConfig::default()
        };
        let world: World = spawn_highway(&config, SimConfig::default(), &mut seeded()).unwrap();
        let obs: Observation<4> = observe(&world, 0).unwrap();
        assert_eq!(obs.neighbours.len(), 4);
        let ego = world.ego().unwrap().position;
        let farthest_kept = obs
            .neighbours
            .iter()
            .map(|n| (Vec2::new(n.x, n.y) - ego).norm())
            .fold(0.0, f32::max);
        let closer_left_out = world
            .vehicles()
            .iter()
            .filter(|v| v.id != obs.ego.id && obs.neighbour(v.id).is_none())
            .any(|v| (v.position - ego).norm() < farthest_kept);
        assert!(!closer_left_out);
    }

    #[test]
    fn the_reference_driver_drives_the_ego_by_idm() {
        let config = HighwayConfig {
            vehicles_count: 6,
            ..HighwayConfig::default()
        };
        let world: World = spawn_highway(&config, SimConfig::default(), &mut seeded()).unwrap();
        let mut reference = reference_world(&world).unwrap();
        assert_eq!(reference.ego_index(), None);
        assert_eq!(reference.vehicles().len(), world.vehicles().len());
        let ego = world.ego().unwrap();
        let start = reference
            .vehicles()
            .iter()
            .find(|v| v.id == ego.id)
            .unwrap()
            .position;
        reference_step(&mut reference);
        let moved = reference
            .vehicles()
            .iter()
            .find(|v| v.id == ego.id)
            .unwrap()
            .position;
        assert!(moved.x - start.x > 10.0, "{start:?} -> {moved:?}");
    }

    #[test]
    fn a_negative_speed_limit_steps_without_a_panic() {
        // Issue 14: `f32::clamp(0, limit)` asserted `0 <= limit` in the IDM's
        // free-road term, so a finite negative limit reached a panic.
        let config = HighwayConfig {
            vehicles_count: 6,
            ..HighwayConfig::default()
        };
        let world: World = spawn_highway(&config, SimConfig::default(), &mut seeded()).unwrap();
        let mut obs: Observation = observe(&world, 0).unwrap();
        obs.road.speed_limit = -5.0;
        let mut w: World = world_from_observation(&obs).unwrap();
        for action in Action::ALL {
            let transition = WorldModel::step(&mut w, action);
            assert!((0.0..=1.0).contains(&transition.reward));
        }
        assert!(w.vehicles().iter().all(|v| v.position.is_finite()));
    }

    #[test]
    fn non_finite_observations_are_refused() {
        let config = HighwayConfig {
            vehicles_count: 2,
            ..HighwayConfig::default()
        };
        let world: World = spawn_highway(&config, SimConfig::default(), &mut seeded()).unwrap();
        let mut obs: Observation = observe(&world, 0).unwrap();
        obs.ego.speed = f32::NAN;
        assert_eq!(
            world_from_observation::<32, 32, 32>(&obs).err(),
            Some(SimError::NonFinite)
        );
    }
}
