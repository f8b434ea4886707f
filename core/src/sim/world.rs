//! The simulated world and its clock (highway-env `Road.act`, `Road.step`,
//! `AbstractEnv.step`/`_simulate`).
//!
//! One policy step is `simulation_frequency / policy_frequency` frames
//! (15 by default). The ego's meta-action is applied on the first frame
//! only; every frame then runs, in this order: every vehicle decides
//! (`Road.act`, in list order, each seeing the decisions already taken
//! this frame), every vehicle moves (`Vehicle.step`), then every pair
//! `(i, j > i)` and every vehicle–object pair is tested for collision
//! (`Road.step`).

use super::aggression::{CutIn, CutInParams};
use super::behavior::{IdmParams, Scene};
use super::collision::{Body, diagonal, is_colliding, is_colliding_from};
use super::controller::{TargetSpeeds, apply_meta_action, controlled_act};
use super::kinematics::{
    Driver, IdmState, LENGTH, MdpState, OBSTACLE_SIZE, Obstacle, Vehicle, WIDTH,
};
use super::regulation::Regulation;
use super::reward::{self, Rules};
use super::road::{LaneIndex, LaneOccupancy, Others, RoadNetwork, Route};
use super::{SimError, Vec2};
use serde::{Deserialize, Serialize};

use crate::Action;

/// Most static objects a world holds.
pub const MAX_OBJECTS: usize = 4;

/// How the world is simulated (the `AbstractEnv` config keys it uses).
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
pub struct SimConfig {
    /// Frames per second (Hz) (`simulation_frequency`, 15).
    pub simulation_frequency: u16,
    /// Decisions per second (Hz) (`policy_frequency`, 1).
    pub policy_frequency: u16,
    /// The ego's target speeds (`DiscreteMetaAction.target_speeds`).
    pub target_speeds: TargetSpeeds,
    /// IDM and MOBIL constants of the other vehicles.
    pub idm: IdmParams,
    /// `neighbour_vehicles_connected_lanes` (false on highway-v0).
    pub neighbour_vehicles_connected_lanes: bool,
    /// How aggressive vehicles cut in ([`aggression`](super::aggression));
    /// `None`, highway-env's traffic, leaves every vehicle calm.
    #[serde(default)]
    pub cut_in: Option<CutInParams>,
}

impl Default for SimConfig {
    fn default() -> Self {
        Self {
            simulation_frequency: 15,
            policy_frequency: 1,
            target_speeds: TargetSpeeds::HIGHWAY,
            idm: IdmParams::HIGHWAY,
            neighbour_vehicles_connected_lanes: false,
            cut_in: None,
        }
    }
}

impl SimConfig {
    /// Frames per policy step (`simulation_frequency // policy_frequency`).
    #[must_use]
    pub fn frames_per_step(&self) -> u16 {
        self.simulation_frequency
            .checked_div(self.policy_frequency)
            .unwrap_or(0)
    }
}

/// A vehicle to place in a world, in highway-env's terms (SPEC §10
/// `sim_trace` input).
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
pub struct VehicleInit {
    /// Caller's identifier.
    pub id: u32,
    /// Centre (m).
    pub position: Vec2,
    /// Heading (rad).
    pub heading: f32,
    /// Speed (m/s).
    pub speed: f32,
    /// Current lane (`lane_index`).
    pub lane: LaneIndex,
    /// Followed lane (`target_lane_index`).
    pub target_lane: LaneIndex,
    /// Tracked speed (m/s) (`target_speed`).
    pub target_speed: f32,
    /// Planned route (empty for none).
    pub route: Route,
    /// `None` for the ego (`MDPVehicle`), else the IDM state.
    pub idm: Option<IdmState>,
    /// Already crashed (states recorded mid-episode).
    pub crashed: bool,
    /// Pending collision displacement (m), applied at the next step.
    pub impact: Option<Vec2>,
}

/// What one policy step produced.
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
pub struct StepOutcome {
    /// The scenario's reward, normalised and clamped to `[0, 1]`
    /// (SPEC §8 needs step rewards in `[0, 1]`).
    pub reward: f32,
    /// highway-env's own reward value (normalised as the env does, not clamped).
    pub raw_reward: f32,
    /// The episode ended (`_is_terminated`): a crash, or the scenario's goal.
    pub terminated: bool,
    /// The time limit was reached (`_is_truncated`).
    pub truncated: bool,
    /// The ego has crashed.
    pub crashed: bool,
    /// The ego is on its lane (`on_road`).
    pub on_road: bool,
}

impl StepOutcome {
    /// Whether the episode ends after this step (SPEC §9.1): the ego
    /// crashed or left the road, or the scenario ended it (its goal, its
    /// time). Every loop that drives an episode (in-process, a controller
    /// over IPC) stops on this.
    #[must_use]
    pub const fn ends_episode(&self) -> bool {
        self.terminated || self.truncated || self.crashed || !self.on_road
    }
}

/// The world: road network, up to `N` vehicles (the ego among them), up
/// to [`MAX_OBJECTS`] obstacles, the clock, and the scenario's reward rules.
/// [`Clone::clone_from`] forks a world by copying only its occupied slots,
/// in place; a returned [`Clone::clone`] is built apart and moved, all its
/// capacity with it (`size_of`, see the `memory_cost` test).
#[derive(Debug, PartialEq, Serialize, Deserialize)]
pub struct World<const N: usize = 32, const L: usize = 32> {
    config: SimConfig,
    road: RoadNetwork<L>,
    vehicles: heapless::Vec<Vehicle, N>,
    objects: heapless::Vec<Obstacle, MAX_OBJECTS>,
    ego: Option<u8>,
    /// Policy time since the start (s) (`AbstractEnv.time`).
    time: f32,
    /// Frames simulated since the start (`AbstractEnv.steps`).
    frames: u32,
    rules: Rules,
    /// Right-of-way rules, on a `RegulatedRoad` (intersection-v0).
    regulation: Option<Regulation>,
    /// The lane index a step builds and reads: in the world's memory, not
    /// on the step's stack (issue 14's stack bound).
    #[serde(skip)]
    lanes: LaneScratch<L>,
}

/// A step's lane index, kept with the world (6.5 kB at `L = 32`). Scratch,
/// not state: every step starts it afresh, so it compares equal in every
/// world, is never serialised, and [`Clone::clone_from`] leaves it alone.
#[derive(Clone, Default)]
struct LaneScratch<const L: usize>(LaneOccupancy<L>);

impl<const L: usize> PartialEq for LaneScratch<L> {
    fn eq(&self, _: &Self) -> bool {
        true
    }
}

impl<const L: usize> core::fmt::Debug for LaneScratch<L> {
    fn fmt(&self, f: &mut core::fmt::Formatter<'_>) -> core::fmt::Result {
        f.write_str("LaneScratch")
    }
}

impl<const N: usize, const L: usize> Clone for World<N, L> {
    fn clone(&self) -> Self {
        Self {
            config: self.config,
            road: self.road.clone(),
            vehicles: self.vehicles.clone(),
            objects: self.objects.clone(),
            ego: self.ego,
            time: self.time,
            frames: self.frames,
            rules: self.rules,
            regulation: self.regulation,
            lanes: LaneScratch::default(),
        }
    }

    /// Forks `source` into `self`, copying only the occupied slots: a search
    /// that keeps one scratch world per simulation forks it this way.
    fn clone_from(&mut self, source: &Self) {
        self.config = source.config;
        self.road.clone_from(&source.road);
        self.vehicles.clear();
        // Same capacity on both sides: the copy always fits.
        let _ = self.vehicles.extend_from_slice(&source.vehicles);
        self.objects.clear();
        let _ = self.objects.extend_from_slice(&source.objects);
        self.ego = source.ego;
        self.time = source.time;
        self.frames = source.frames;
        self.rules = source.rules;
        self.regulation = source.regulation;
    }
}

impl<const N: usize, const L: usize> World<N, L> {
    /// An empty world on `road`. Fails on a zero frequency or a policy
    /// frequency above the simulation's.
    pub fn new(config: SimConfig, road: RoadNetwork<L>, rules: Rules) -> Result<Self, SimError> {
        let mut world = Self::blank();
        world.reset(config, road, rules)?;
        Ok(world)
    }

    /// No road, no vehicle, the default configuration and highway rules:
    /// memory for a world that [`World::reset`] or [`Clone::clone_from`]
    /// then fills in place (a planner keeps its worlds so, instead of
    /// building them on the stack).
    #[must_use]
    #[inline(always)]
    pub fn blank() -> Self {
        Self {
            config: SimConfig::default(),
            road: RoadNetwork::new(),
            vehicles: heapless::Vec::new(),
            objects: heapless::Vec::new(),
            ego: None,
            time: 0.0,
            frames: 0,
            rules: Rules::Highway(super::reward::HighwayRules::default()),
            regulation: None,
            lanes: LaneScratch::default(),
        }
    }

    /// Makes this world what [`World::new`] makes, in place. Fails as
    /// `new` does, and then leaves the world as it was.
    pub fn reset(
        &mut self,
        config: SimConfig,
        road: RoadNetwork<L>,
        rules: Rules,
    ) -> Result<(), SimError> {
        self.reset_with_road(config, rules, |net| {
            *net = road;
            Ok(())
        })
    }

    /// [`World::reset`] with the road built in place by `build` (on the
    /// world's own network, emptied), so that no network is built on the
    /// stack. An invalid `config` leaves the world as it was; a failed
    /// `build` leaves it on a part of its road.
    pub fn reset_with_road(
        &mut self,
        config: SimConfig,
        rules: Rules,
        build: impl FnOnce(&mut RoadNetwork<L>) -> Result<(), SimError>,
    ) -> Result<(), SimError> {
        if config.policy_frequency == 0 || config.frames_per_step() == 0 {
            return Err(SimError::InvalidParameter);
        }
        if !config.idm.acc_max.is_finite() || !config.idm.lane_change_delay.is_finite() {
            return Err(SimError::NonFinite);
        }
        if config.cut_in.is_some_and(|c| !c.is_valid()) {
            return Err(SimError::InvalidParameter);
        }
        self.config = config;
        self.road.clear();
        build(&mut self.road)?;
        self.vehicles.clear();
        self.objects.clear();
        self.ego = None;
        self.time = 0.0;
        self.frames = 0;
        self.rules = rules;
        self.regulation = None;
        Ok(())
    }

    /// Adds a vehicle at the end of the list (`road.vehicles.append`) and
    /// returns its rank; an ego (`init.idm == None`) becomes *the* ego.
    pub fn push_vehicle(&mut self, init: VehicleInit) -> Result<usize, SimError> {
        let lane = self.road.id(init.lane).ok_or(SimError::UnknownLane)?;
        let target_lane = self
            .road
            .id(init.target_lane)
            .ok_or(SimError::UnknownLane)?;
        for step in init.route.iter() {
            let n = self.road.lanes_on_road(step.from, step.to);
            if n == 0 || step.id.is_some_and(|k| k >= n) {
                return Err(SimError::UnknownLane);
            }
        }
        let driver = match init.idm {
            None => Driver::Mdp(MdpState {
                speed_index: self.config.target_speeds.index_of(init.target_speed),
            }),
            Some(s) => Driver::Idm(s),
        };
        let v = Vehicle {
            id: init.id,
            position: init.position,
            position_carry: Vec2::default(),
            heading: init.heading,
            direction: Vec2::from_angle(init.heading),
            speed: init.speed,
            lane,
            target_lane,
            target_speed: init.target_speed,
            route: init.route,
            action: super::kinematics::Control::default(),
            crashed: init.crashed,
            impact: init.impact,
            driver,
        };
        if !v.is_finite() {
            return Err(SimError::NonFinite);
        }
        let rank = self.vehicles.len();
        if init.idm.is_none() && self.ego.is_some() {
            return Err(SimError::InvalidParameter);
        }
        self.vehicles.push(v).map_err(|_| SimError::CapacityFull)?;
        if init.idm.is_none() {
            self.ego = u8::try_from(rank).ok();
        }
        Ok(rank)
    }

    /// Adds a static obstacle (`road.objects.append(Obstacle(...))`).
    pub fn push_obstacle(&mut self, position: Vec2, heading: f32) -> Result<usize, SimError> {
        let o = Obstacle::new(position, heading, &self.road)?;
        let rank = self.objects.len();
        self.objects.push(o).map_err(|_| SimError::CapacityFull)?;
        Ok(rank)
    }

    /// The simulation settings.
    #[must_use]
    pub fn config(&self) -> &SimConfig {
        &self.config
    }

    /// The road network.
    #[must_use]
    pub fn road(&self) -> &RoadNetwork<L> {
        &self.road
    }

    /// The vehicles, in `road.vehicles` order.
    #[must_use]
    pub fn vehicles(&self) -> &[Vehicle] {
        &self.vehicles
    }

    /// The static objects.
    #[must_use]
    pub fn objects(&self) -> &[Obstacle] {
        &self.objects
    }

    /// The ego vehicle's rank in [`World::vehicles`].
    #[must_use]
    pub fn ego_index(&self) -> Option<usize> {
        self.ego.map(usize::from)
    }

    /// The ego vehicle.
    #[must_use]
    pub fn ego(&self) -> Option<&Vehicle> {
        self.vehicles.get(self.ego_index()?)
    }

    /// Policy time since the start (s).
    #[must_use]
    pub fn time(&self) -> f32 {
        self.time
    }

    /// Frames simulated since the start.
    #[must_use]
    pub fn frames(&self) -> u32 {
        self.frames
    }

    /// The reward and termination rules.
    #[must_use]
    pub fn rules(&self) -> &Rules {
        &self.rules
    }

    /// The intersection's right-of-way state, if the road is regulated.
    #[must_use]
    pub fn regulation(&self) -> Option<&Regulation> {
        self.regulation.as_ref()
    }

    /// Makes the road a `RegulatedRoad` (or a plain one with `None`).
    pub fn set_regulation(&mut self, regulation: Option<Regulation>) {
        self.regulation = regulation;
    }

    /// Sets how aggressive vehicles cut in (`None`: none does).
    pub fn set_cut_in(&mut self, cut_in: Option<CutInParams>) -> Result<(), SimError> {
        if cut_in.is_some_and(|c| !c.is_valid()) {
            return Err(SimError::InvalidParameter);
        }
        self.config.cut_in = cut_in;
        Ok(())
    }

    /// Makes IDM vehicle `k` aggressive ([`CutIn::Armed`]). Fails for the
    /// ego or a rank out of range.
    pub fn arm_cut_in(&mut self, k: usize) -> Result<(), SimError> {
        match self.vehicles.get_mut(k).map(|v| &mut v.driver) {
            Some(Driver::Idm(s)) => {
                s.cut_in = CutIn::Armed;
                Ok(())
            }
            _ => Err(SimError::InvalidParameter),
        }
    }

    /// The same world with the ego alone, at rank 0 (no vehicle when it
    /// has no ego): what removing every other vehicle with
    /// [`World::remove_vehicle`] leaves, without shifting the list once per
    /// removal.
    #[must_use]
    pub fn ego_alone(&self) -> Self {
        let mut alone = Self::blank();
        alone.become_ego_alone_of(self);
        alone
    }

    /// Makes this world [`World::ego_alone`] of `source`, in place.
    pub fn become_ego_alone_of(&mut self, source: &Self) {
        self.clone_from(source);
        self.vehicles.clear();
        if let Some(&ego) = source.ego() {
            let _ = self.vehicles.push(ego);
        }
        self.ego = (!self.vehicles.is_empty()).then_some(0);
    }

    /// Removes vehicle `k`, keeping the others' order (`road.vehicles.remove`).
    /// The ego cannot be removed.
    pub fn remove_vehicle(&mut self, k: usize) -> Result<Vehicle, SimError> {
        let ego = self.ego_index();
        if ego == Some(k) || k >= self.vehicles.len() {
            return Err(SimError::InvalidParameter);
        }
        let v = self.vehicles.remove(k);
        if let Some(e) = ego
            && e > k
        {
            self.ego = u8::try_from(e - 1).ok();
        }
        Ok(v)
    }

    /// `AbstractEnv.step(action)`: one policy step, then the scenario's
    /// reward and end conditions for the ego.
    pub fn step(&mut self, action: Action) -> Result<StepOutcome, SimError> {
        let (frames, clock) = (self.config.frames_per_step(), self.clock());
        self.step_action(action, frames, clock)
    }

    /// One policy step whose meta-actions come from a controller that
    /// commands at its own rate: before each frame `command(frame)` may
    /// give a meta-action, applied at that frame as
    /// `DiscreteMetaAction.act`; the frames between commands track the
    /// last targets (MDPVehicle's speed and steering controllers). The
    /// reward sees the last meta-action given, `IDLE` if none was.
    /// [`World::step`] is this with its action at frame 0 only.
    pub fn step_commanded(
        &mut self,
        command: impl FnMut(u16) -> Option<Action>,
    ) -> Result<StepOutcome, SimError> {
        let (frames, clock) = (self.config.frames_per_step(), self.clock());
        self.step_frames(frames, clock, command, |_, _| {})
    }

    /// [`World::step`] that shows `after_frame` every vehicle after each
    /// frame (with the frame's index, 0 first), so that what the world does
    /// not hold can be checked against it frame by frame (log replay checks
    /// the ego against the logged vehicles so). The step is the same, bit
    /// for bit.
    pub fn step_watched(
        &mut self,
        action: Action,
        after_frame: impl FnMut(u16, &[Vehicle]),
    ) -> Result<StepOutcome, SimError> {
        let (frames, clock) = (self.config.frames_per_step(), self.clock());
        self.step_frames(
            frames,
            clock,
            |frame| (frame == 0).then_some(action),
            after_frame,
        )
    }

    /// [`World::step`] integrated in `frames` frames of
    /// `1 / (frames · policy_frequency)` s instead of the configuration's
    /// `simulation_frequency / policy_frequency` frames: the same policy
    /// step (the same time passes, the same rewards and end conditions),
    /// cheaper and less exact — what a coarse rollout of the search steps
    /// (issue 14, [`crate::mcts::select::Rollout::Coarse`]). `frames` at or
    /// above the configuration's own (or 0) is [`World::step`] itself.
    pub fn step_coarse(&mut self, action: Action, frames: u16) -> Result<StepOutcome, SimError> {
        let exact = self.config.frames_per_step();
        if frames == 0 || frames >= exact {
            return self.step(action);
        }
        let hz = frames.saturating_mul(self.config.policy_frequency);
        let clock = Clock {
            dt: 1.0 / f32::from(hz),
            dt64: 1.0 / f64::from(hz),
        };
        self.step_action(action, frames, clock)
    }

    /// `action` at frame 0 of a step of `frames` frames, each `clock`
    /// long. [`World::step`] and [`World::step_coarse`] share this one
    /// instance of [`World::step_frames`], so that the frame stays inlined
    /// into it: a second instance put the frame out of line, 1 % more
    /// instructions per exact cycle on a Cortex-M4F.
    fn step_action(
        &mut self,
        action: Action,
        frames: u16,
        clock: Clock,
    ) -> Result<StepOutcome, SimError> {
        self.step_frames(
            frames,
            clock,
            |frame| (frame == 0).then_some(action),
            |_, _| {},
        )
    }

    /// One policy step of `frames` frames, each `clock` long.
    fn step_frames(
        &mut self,
        frames: u16,
        clock: Clock,
        mut command: impl FnMut(u16) -> Option<Action>,
        mut after_frame: impl FnMut(u16, &[Vehicle]),
    ) -> Result<StepOutcome, SimError> {
        let ego = self.ego_index().ok_or(SimError::NoEgo)?;
        self.time += 1.0 / f32::from(self.config.policy_frequency);
        let occupancy = &mut self.lanes.0;
        occupancy.clear();
        // The road stays as it is for the whole step.
        occupancy.keep_geometry();
        // Only IDM decisions read who is on which lane. Without an IDM
        // vehicle (the ego alone, as SPEC §6.5 predicts it) every frame
        // re-assigns the lanes and nothing else.
        let read = self
            .vehicles
            .iter()
            .any(|v| matches!(v.driver, Driver::Idm(_)));
        if read {
            occupancy.rebuild(&self.road, &self.vehicles, &self.objects);
        }
        let mut action = Action::Idle;
        for frame in 0..frames {
            let meta = command(frame);
            if let Some(a) = meta {
                action = a;
            }
            let more = read && frame + 1 < frames;
            self.frame_with(clock, Some(ego), meta, more);
            after_frame(frame, &self.vehicles);
        }
        let outcome = reward::evaluate(self, action);
        if let Rules::Intersection(r) = self.rules {
            self.clear_leaving(&r);
        }
        Ok(outcome)
    }

    /// `IntersectionEnv._clear_vehicles`: every vehicle but the ego that is
    /// within 4 lengths of the end of an exit lane (`il* → o*`) leaves.
    fn clear_leaving(&mut self, r: &super::reward::IntersectionRules) {
        let ego = self.ego_index();
        let mut k = 0;
        while k < self.vehicles.len() {
            let leaving = self.vehicles.get(k).is_some_and(|v| {
                let (Some(i), Some(l)) = (self.road.index(v.lane), self.road.lane(v.lane)) else {
                    return false;
                };
                r.is_exit(i) && l.local_coordinates(v.point()).0 >= l.length() - 4.0 * LENGTH
            });
            if leaving && ego != Some(k) && self.remove_vehicle(k).is_ok() {
                continue;
            }
            k += 1;
        }
    }

    /// One frame without a meta-action and without requiring an ego (the
    /// pre-simulation of intersection-v0's reset).
    pub fn idle_frame(&mut self) {
        self.lanes.0.clear();
        self.lanes
            .0
            .rebuild(&self.road, &self.vehicles, &self.objects);
        self.frame_with(self.clock(), None, None, false);
    }

    /// One frame: the meta-action (first frame only, `DiscreteMetaAction.act`),
    /// `Road.act()`, then `Road.step(1 / simulation_frequency)`.
    pub fn frame(&mut self, meta: Option<Action>) -> Result<(), SimError> {
        let ego = self.ego_index().ok_or(SimError::NoEgo)?;
        self.lanes.0.clear();
        self.lanes
            .0
            .rebuild(&self.road, &self.vehicles, &self.objects);
        self.frame_with(self.clock(), Some(ego), meta, false);
        Ok(())
    }

    /// [`World::frame`] with the lane index (`self.lanes`) of the current
    /// positions, which it leaves indexing the new ones when another frame
    /// follows (`more`), and stale otherwise.
    fn frame_with(&mut self, clock: Clock, ego: Option<usize>, meta: Option<Action>, more: bool) {
        let Clock { dt, dt64 } = clock;
        if let (Some(a), Some(v)) = (meta, ego.and_then(|e| self.vehicles.get_mut(e))) {
            apply_meta_action(v, a, &self.config.target_speeds, &self.road);
        }
        self.act();
        if let Some(r) = &mut self.regulation {
            r.step(dt64, &self.road, &mut self.vehicles);
        }
        for v in &mut self.vehicles {
            v.integrate(dt, dt64);
        }
        if more {
            self.lanes
                .0
                .update(&self.road, &mut self.vehicles, &self.objects);
        } else {
            self.lanes
                .0
                .assign_lanes(&self.road, &mut self.vehicles, &self.objects);
        }
        self.collide(dt);
        self.frames = self.frames.wrapping_add(1);
    }

    /// One frame's duration, `1 / simulation_frequency`.
    fn clock(&self) -> Clock {
        let hz = self.config.simulation_frequency;
        Clock {
            dt: 1.0 / f32::from(hz),
            dt64: 1.0 / f64::from(hz),
        }
    }

    /// `Road.act()`: each vehicle decides in list order, seeing the others
    /// as they are, decisions of this frame included.
    fn act(&mut self) {
        let Self {
            vehicles,
            road,
            objects,
            config,
            lanes,
            ..
        } = self;
        let occupancy = &lanes.0;
        // What every IDM decision of the frame shares; each gets its others.
        let shared = Scene {
            net: road,
            others: Others::around(&[], &[]),
            objects,
            params: &config.idm,
            connected: config.neighbour_vehicles_connected_lanes,
            occupancy,
            cut_in: config.cut_in.as_ref(),
            gap_scale: Scene::<L>::gap_scale_of(&config.idm),
        };
        for k in 0..vehicles.len() {
            let Some((before, rest)) = vehicles.split_at_mut_checked(k) else {
                continue;
            };
            let Some((me, after)) = rest.split_first_mut() else {
                continue;
            };
            match me.driver {
                Driver::Mdp(_) => controlled_act(me, road),
                Driver::Idm(_) => {
                    let scene = Scene {
                        others: Others::around(before, after),
                        ..shared
                    };
                    scene.idm_act(me);
                }
            }
        }
    }

    /// The collision half of `Road.step`: `handle_collisions` for every
    /// pair `(i, j > i)`, then every vehicle–object pair of `i`, in that
    /// order. A predicted contact sets the impacts (half each between
    /// vehicles, all of it against an object, overwriting earlier ones); an
    /// actual overlap marks both crashed.
    ///
    /// A sweep over the vehicles sorted by `x` first drops the pairs too far
    /// apart along `x` to pass even the circle pre-check, noting each
    /// vehicle's remaining partners as bits; the pairs then run in
    /// highway-env's order, so the outcome is the same as testing all pairs
    /// (which beyond 64 vehicles it does).
    fn collide(&mut self, dt: f32) {
        let n = self.vehicles.len();
        let mut by_x: heapless::Vec<(f32, u8), N> = heapless::Vec::new();
        let mut vmax = 0.0f32;
        for (v, k) in self.vehicles.iter().zip(0u8..) {
            // Never full: one entry per vehicle.
            let _ = by_x.push((v.position.x, k));
            vmax = crate::math::max(vmax, v.speed);
        }
        // Pre-check radius for two vehicles: (d_a + d_b)/2 + a.speed dt, plus
        // slack for the compensated positions' carry.
        let reach = diagonal(LENGTH, WIDTH) + vmax * dt + 0.01;
        let mut partners = [0u64; N];
        let swept = n <= 64;
        if swept {
            let by_x = by_x.as_mut_slice();
            // Insertion sort: vehicles are mostly listed in x order already
            // (highway-env spawns each ahead of the previous), so this is ~linear.
            for i in 1..by_x.len() {
                let mut j = i;
                while let (Some(&(xa, _)), Some(&(xb, _))) =
                    (by_x.get(j.wrapping_sub(1)), by_x.get(j))
                {
                    if xa <= xb {
                        break;
                    }
                    by_x.swap(j - 1, j);
                    j -= 1;
                }
            }
            let mut rest = &*by_x;
            while let Some((&(xa, a), after)) = rest.split_first() {
                for &(xb, b) in after {
                    if xb - xa > reach {
                        break;
                    }
                    if let Some(m) = partners.get_mut(usize::from(a.min(b))) {
                        *m |= 1u64 << a.max(b);
                    }
                }
                rest = after;
            }
        }
        for i in 0..n {
            let mut m = partners.get(i).copied().unwrap_or(0);
            if swept && m == 0 && self.objects.is_empty() {
                continue;
            }
            let Some((head, tail)) = self.vehicles.split_at_mut_checked(i + 1) else {
                continue;
            };
            let Some(a) = head.last_mut() else { continue };
            let a_body = vehicle_body(a, Vec2::default());
            let a_corners = a_body.corners();
            if swept {
                while m != 0 {
                    let j = m.trailing_zeros() as usize;
                    m &= m - 1;
                    if let Some(b) = tail.get_mut(j.wrapping_sub(i + 1)) {
                        vehicle_pair(a, &a_body, &a_corners, b, dt);
                    }
                }
            } else {
                for b in tail.iter_mut() {
                    vehicle_pair(a, &a_body, &a_corners, b, dt);
                }
            }
            for o in &mut self.objects {
                let at = (o.position - a.position) + a.position_carry;
                let ob = Body {
                    position: at,
                    direction: o.direction(),
                    speed: 0.0,
                    length: OBSTACLE_SIZE,
                    width: OBSTACLE_SIZE,
                };
                let c = is_colliding(&a_body, &ob, dt);
                if c.will_intersect {
                    a.impact = Some(c.translation);
                }
                if c.intersecting {
                    a.crashed = true;
                    o.crashed = true;
                }
            }
        }
    }
}

/// A frame's duration (s), in `f32` for the motion and in `f64` for the
/// lane-change timers (see the [module docs](super)). Computed once per
/// policy step: an `f64` division costs hundreds of instructions where the
/// FPU has no double precision.
#[derive(Clone, Copy)]
struct Clock {
    dt: f32,
    dt64: f64,
}

/// A vehicle's rectangle placed at `at`. Tests run in a frame centred on
/// the first vehicle of the pair, the other placed by its compensated
/// offset: separating-axis distances then resolve ~1e-6 m, not the
/// ~3e-5 m of raw coordinates of a few hundred metres.
fn vehicle_body(v: &Vehicle, at: Vec2) -> Body {
    Body {
        position: at,
        direction: v.direction(),
        speed: v.speed,
        length: LENGTH,
        width: WIDTH,
    }
}

/// `a.handle_collisions(b)` for two vehicles, `a`'s rectangle and its
/// corners already placed.
fn vehicle_pair(a: &mut Vehicle, a_body: &Body, a_corners: &[Vec2; 4], b: &mut Vehicle, dt: f32) {
    let c = is_colliding_from(a_body, a_corners, &vehicle_body(b, b.offset_from(a)), dt);
    if c.will_intersect {
        a.impact = Some(c.translation * 0.5);
        b.impact = Some(c.translation * -0.5);
    }
    if c.intersecting {
        a.crashed = true;
        b.crashed = true;
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::sim::scenario::{
        HIGHWAY_NODES, HighwayConfig, highway_world, spawn_highway, spawn_merge, spawn_roundabout,
    };

    fn rng(seed: u64) -> impl FnMut() -> f32 {
        let mut s = seed.max(1);
        move || {
            s ^= s << 13;
            s ^= s >> 7;
            s ^= s << 17;
            (s >> 40) as f32 / (1u64 << 24) as f32
        }
    }

    fn init(id: u32, x: f32, lane: u8, speed: f32, idm: bool) -> VehicleInit {
        let (from, to) = HIGHWAY_NODES;
        let l = LaneIndex { from, to, id: lane };
        VehicleInit {
            id,
            position: Vec2::new(x, 4.0 * f32::from(lane)),
            heading: 0.0,
            speed,
            lane: l,
            target_lane: l,
            target_speed: speed,
            route: Route::empty(),
            idm: idm.then_some(IdmState::new(0.5, 4.0)),
            crashed: false,
            impact: None,
        }
    }

    #[test]
    fn memory_cost() {
        // The documented figures: update the docs when these change.
        assert_eq!(core::mem::size_of::<Vehicle>(), 136);
        // The world holds its step's lane index (6 544 bytes at L = 32),
        // so that a step needs no big stack frame (issue 14).
        assert_eq!(core::mem::size_of::<LaneOccupancy<32>>(), 6544);
        assert_eq!(core::mem::size_of::<World>(), 6944 + 6544);
        assert_eq!(
            core::mem::size_of::<World<16, 8>>(),
            3040 + core::mem::size_of::<LaneOccupancy<8>>()
        );
    }

    #[test]
    fn the_ego_alone_is_what_removing_every_other_vehicle_leaves() {
        let cfg = HighwayConfig {
            lanes_count: 3,
            ..HighwayConfig::default()
        };
        for ego in 0..4u32 {
            let mut w: World<8, 4> = highway_world(&cfg, SimConfig::default()).unwrap();
            for k in 0..4u32 {
                let lane = u8::try_from(k % 3).unwrap();
                w.push_vehicle(init(k, 20.0 * k as f32, lane, 25.0, k != ego))
                    .unwrap();
            }
            w.step(Action::Faster).unwrap();
            let mut removed = w.clone();
            while let Some(k) =
                (0..removed.vehicles().len()).find(|&k| Some(k) != removed.ego_index())
            {
                removed.remove_vehicle(k).unwrap();
            }
            assert_eq!(w.ego_alone(), removed);
            assert_eq!(w.ego_alone().ego().map(|e| e.id), Some(ego));
        }
        let empty: World<8, 4> = highway_world(&cfg, SimConfig::default()).unwrap();
        assert_eq!(empty.ego_alone(), empty);
    }

    #[test]
    fn typed_errors_not_panics() {
        let cfg = HighwayConfig {
            lanes_count: 2,
            ..HighwayConfig::default()
        };
        let mut w: World<2, 4> = highway_world(&cfg, SimConfig::default()).unwrap();
        assert_eq!(w.step(Action::Idle), Err(SimError::NoEgo));
        let mut bad = init(0, 10.0, 5, 25.0, false);
        assert_eq!(w.push_vehicle(bad), Err(SimError::UnknownLane));
        bad = init(0, f32::NAN, 0, 25.0, false);
        assert_eq!(w.push_vehicle(bad), Err(SimError::NonFinite));
        w.push_vehicle(init(0, 10.0, 0, 25.0, false)).unwrap();
        assert_eq!(
            w.push_vehicle(init(1, 30.0, 0, 25.0, false)),
            Err(SimError::InvalidParameter)
        );
        w.push_vehicle(init(1, 30.0, 1, 25.0, true)).unwrap();
        assert_eq!(
            w.push_vehicle(init(2, 50.0, 1, 25.0, true)),
            Err(SimError::CapacityFull)
        );
        let zero = SimConfig {
            policy_frequency: 0,
            ..SimConfig::default()
        };
        assert!(highway_world::<2, 4>(&cfg, zero).is_err());
    }

    #[test]
    fn rear_end_crash_stops_episode() {
        let cfg = HighwayConfig {
            lanes_count: 2,
            ..HighwayConfig::default()
        };
        let mut w: World<4, 4> = highway_world(&cfg, SimConfig::default()).unwrap();
        w.push_vehicle(init(0, 10.0, 0, 30.0, false)).unwrap();
        let mut slow = init(1, 25.0, 0, 0.0, true);
        slow.target_speed = 0.0;
        w.push_vehicle(slow).unwrap();
        let mut ended = false;
        for _ in 0..3 {
            let out = w.step(Action::Faster).unwrap();
            if out.terminated {
                assert!(out.crashed && w.vehicles().iter().all(|v| v.crashed));
                assert!(out.reward <= 0.1 + 1e-6);
                ended = true;
                break;
            }
        }
        assert!(ended);
    }

    #[test]
    fn seeded_spawns_are_deterministic_and_step() {
        let cfg = HighwayConfig {
            vehicles_count: 20,
            ..HighwayConfig::default()
        };
        let a: World = spawn_highway(&cfg, SimConfig::default(), &mut rng(3)).unwrap();
        let b: World = spawn_highway(&cfg, SimConfig::default(), &mut rng(3)).unwrap();
        assert_eq!(a, b);
        let too_many = HighwayConfig {
            vehicles_count: 50,
            ..HighwayConfig::default()
        };
        assert_eq!(
            spawn_highway::<32, 8>(&too_many, SimConfig::default(), &mut rng(3)),
            Err(SimError::CapacityFull)
        );
        let (mut a, mut b) = (a, b);
        for k in 0..10 {
            let act = Action::ALL[k % 5];
            assert_eq!(a.step(act), b.step(act));
        }
        assert_eq!(a, b);
        assert!(a.vehicles().iter().all(Vehicle::is_finite));
        assert!((a.time() - 10.0).abs() < 1e-5);
        assert_eq!(a.frames(), 150);
    }

    #[test]
    fn a_coarse_step_is_the_same_policy_step_in_fewer_frames() {
        let cfg = HighwayConfig {
            vehicles_count: 20,
            ..HighwayConfig::default()
        };
        let start: World = spawn_highway(&cfg, SimConfig::default(), &mut rng(5)).unwrap();
        // 0 frames, the configured 15 or more: the exact step, bit for bit.
        for frames in [0, 15, 30] {
            let (mut exact, mut coarse) = (start.clone(), start.clone());
            for k in 0..4 {
                let act = Action::ALL[k % 5];
                assert_eq!(exact.step(act), coarse.step_coarse(act, frames));
            }
            assert_eq!(exact, coarse, "{frames} frames");
        }
        let (mut exact, mut coarse) = (start.clone(), start);
        for _ in 0..3 {
            let (e, c) = (
                exact.step(Action::Faster).unwrap(),
                coarse.step_coarse(Action::Faster, 5).unwrap(),
            );
            assert_eq!((e.crashed, e.on_road), (c.crashed, c.on_road));
        }
        // The same time passed in a third of the frames ...
        assert_eq!(coarse.frames(), 15);
        assert_eq!(exact.frames(), 45);
        assert_eq!(coarse.time().to_bits(), exact.time().to_bits());
        // ... to nearly the same place, by a different integration.
        let (e, c) = (exact.ego().unwrap(), coarse.ego().unwrap());
        assert!((e.position.x - c.position.x).abs() < 1.0, "{e:?} vs {c:?}");
        assert!((e.speed - c.speed).abs() < 0.5, "{e:?} vs {c:?}");
        assert_ne!(e.position.x.to_bits(), c.position.x.to_bits());
    }

    #[test]
    fn a_command_at_frame_zero_is_a_policy_step_and_a_later_one_is_not() {
        let cfg = HighwayConfig {
            vehicles_count: 20,
            ..HighwayConfig::default()
        };
        let start: World = spawn_highway(&cfg, SimConfig::default(), &mut rng(4)).unwrap();
        let (mut stepped, mut commanded, mut late) = (start.clone(), start.clone(), start);
        for k in 0..6 {
            let act = Action::ALL[k % 5];
            let a = stepped.step(act).unwrap();
            let b = commanded
                .step_commanded(|f| (f == 0).then_some(act))
                .unwrap();
            assert_eq!(a, b);
        }
        assert_eq!(stepped, commanded);
        // The same commands two frames late change the path, not the targets.
        for k in 0..6 {
            let act = Action::ALL[k % 5];
            late.step_commanded(|f| (f == 2).then_some(act)).unwrap();
        }
        let (s, l) = (stepped.ego().unwrap(), late.ego().unwrap());
        assert_eq!(s.target_speed, l.target_speed);
        assert_ne!(s.position, l.position);
    }

    #[test]
    fn a_watched_step_is_the_same_step_and_shows_every_frame() {
        let cfg = HighwayConfig {
            vehicles_count: 20,
            ..HighwayConfig::default()
        };
        let start: World = spawn_highway(&cfg, SimConfig::default(), &mut rng(5)).unwrap();
        let (mut plain, mut watched) = (start.clone(), start);
        let mut seen: heapless::Vec<(u16, f32), 16> = heapless::Vec::new();
        let ego = watched.ego_index().unwrap();
        for k in 0..4 {
            let act = Action::ALL[k % 5];
            seen.clear();
            let a = plain.step(act).unwrap();
            let b = watched
                .step_watched(act, |f, vehicles| {
                    let _ = seen.push((f, vehicles.get(ego).unwrap().position.x));
                })
                .unwrap();
            assert_eq!(a, b);
            assert_eq!(plain, watched);
            // Frames 0..15 in order, the last one where the step ends.
            let frames: heapless::Vec<u16, 16> = seen.iter().map(|(f, _)| *f).collect();
            assert_eq!(
                frames.as_slice(),
                &(0..15).collect::<heapless::Vec<u16, 16>>()[..]
            );
            assert!(seen.windows(2).all(|w| w[0].1 < w[1].1), "{seen:?}");
            assert_eq!(seen.last().unwrap().1, watched.ego().unwrap().position.x);
        }
    }

    #[test]
    fn merge_and_roundabout_spawn_and_step() {
        let mut m: World<8, 16> = spawn_merge(SimConfig::default(), &mut rng(5)).unwrap();
        assert_eq!((m.vehicles().len(), m.objects().len()), (5, 1));
        for _ in 0..5 {
            let out = m.step(Action::Idle).unwrap();
            assert!((0.0..=1.0).contains(&out.reward));
        }
        let sim = SimConfig {
            target_speeds: TargetSpeeds::new(&[0.0, 8.0, 16.0]).unwrap(),
            ..SimConfig::default()
        };
        let mut r: World<8, 32> = spawn_roundabout(sim, 11.0, &mut rng(7)).unwrap();
        assert_eq!(r.vehicles().len(), 5);
        assert!(r.ego().is_some_and(|e| e.route.len() >= 5));
        let mut truncated = false;
        for _ in 0..11 {
            let out = r.step(Action::Idle).unwrap();
            truncated |= out.truncated;
            if out.terminated {
                break;
            }
        }
        assert!(truncated || r.ego().is_some_and(|e| e.crashed));
        assert!(r.vehicles().iter().all(Vehicle::is_finite));
    }

    #[test]
    fn lane_change_reaches_the_next_lane() {
        let cfg = HighwayConfig {
            lanes_count: 3,
            ..HighwayConfig::default()
        };
        let mut w: World<2, 4> = highway_world(&cfg, SimConfig::default()).unwrap();
        w.push_vehicle(init(0, 10.0, 1, 25.0, false)).unwrap();
        w.step(Action::LaneRight).unwrap();
        for _ in 0..3 {
            w.step(Action::Idle).unwrap();
        }
        let ego = w.ego().unwrap();
        assert_eq!(w.road().index(ego.lane).unwrap().id, 2);
        assert!((ego.position.y - 8.0).abs() < 0.05, "{}", ego.position.y);
        // At the right edge, LANE_RIGHT is a no-op.
        w.step(Action::LaneRight).unwrap();
        assert_eq!(w.road().index(w.ego().unwrap().target_lane).unwrap().id, 2);
    }
}
