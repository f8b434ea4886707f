//! Log replay on a highD recording: C-TRAIL drives one logged vehicle (the
//! ego) from its logged state while every other vehicle moves as it was
//! logged, and the ego's path is scored against the path its human driver
//! took (SPEC §9: for highD and rounD the reference is the logged human
//! trajectory).
//!
//! Each policy step (1 s):
//! 1. the observation is the ego's state and the logged vehicles of its
//!    carriageway within [`ReplayConfig::view`] at this step's frame,
//!    mapped into the planner's road frame ([`HighwayFrame`]);
//! 2. recall and plan run exactly as in `ctrail run` with the world model
//!    rebuilt from that observation ([`crate::episode::plan_cycle`]; the
//!    logged drivers' internals are unknown, so the search lets them drive
//!    as highway-env's IDM with MOBIL);
//! 3. the ego executes the plan: one step of the compact simulator in the
//!    world that observation describes, whose others start from their
//!    logged states (the ego's target speeds: [`anchored_target_speeds`],
//!    a grid around its logged speed, since highD cars drive 20–40 m/s and
//!    highway-env's grid is 20, 25, 30);
//! 4. the ego's new state meets the others where the log has them at the
//!    next step's frame: its 5 m × 2 m box (highway-env's vehicle) touching
//!    a logged vehicle's box (its logged size) is a collision, as is one
//!    in the simulated step; a collision ends the replay and sets that
//!    step's reward to 0;
//! 5. `update` sees the next observation and the step's reward.
//!
//! Scored as SPEC §9 says ([`crate::metrics`]), in the dataset's metres:
//! closed loop, the ego's progress against the logged driver's over the
//! same frames; open loop, each cycle's plan against the logged positions
//! of the next `H` steps (cut where the log ends). The ego's driver is the
//! planner or a baseline ([`EgoDriver`]): constant velocity, or
//! highway-env's IDM with MOBIL in the ego's place. rounD has no lane layout in its CSV files (its geometry is a
//! map of its own), so only highD recordings replay; rounD ones load
//! ([`crate::dataset::round`]) for other uses.

use crate::dataset::{Layout, Recording, Track, TrackState};
use crate::episode::{
    CycleRecord, EgoDriver, EpisodeConfig, EpisodeError, EpisodeWorld, plan_cycle,
    reference_forecast,
};
use crate::llm::LlmBackend;
use crate::metrics::{
    EpisodeScore, EpisodeScorer, Estimate, Odometer, Path, constant_velocity, planned_path,
};
use ctrail_core::Action;
use ctrail_core::observation::{Observation, RoadObservation, Scenario, VehicleObservation};
use ctrail_core::planner::{Planner, UpdateReport};
use ctrail_core::sim::collision::{Body, is_colliding};
use ctrail_core::sim::kinematics::{LENGTH, WIDTH};
use ctrail_core::sim::planning::{
    observe, reference_step_watched, reference_world, world_from_observation_with,
};
use ctrail_core::sim::reward;
use ctrail_core::sim::setup::sim_config;
use ctrail_core::sim::{SimConfig, SimError, StepOutcome, TargetSpeeds, Vec2};
use serde::Serialize;
use std::f32::consts::PI;
use std::fmt;

/// Width of a lane in the planner's road frame (highway-env's
/// `StraightLane.DEFAULT_WIDTH`), m.
pub const SIM_LANE_WIDTH: f32 = 4.0;

/// The speed limit the planner's road gets where a recording has none
/// (highway-env's highway: 30 m/s).
pub const DEFAULT_SPEED_LIMIT: f32 = 30.0;

/// Road length beyond the recorded stretch, so that the ego is not off the
/// road the moment it passes the recording's end, m.
const ROAD_MARGIN: f32 = 200.0;

/// What a replay runs.
#[derive(Clone, Debug, Serialize)]
pub struct ReplayConfig {
    /// The planner, its LLM sampling and the number of steps (`scenario`,
    /// `scene` and `world_model` are not used: the log is the scene, and
    /// the world model is rebuilt from each observation).
    pub episode: EpisodeConfig,
    /// The track the planner drives.
    pub ego: u32,
    /// The frame the replay starts at.
    pub start_frame: u32,
    /// Logged vehicles within this distance of the ego are observed, m.
    pub view: f32,
}

impl ReplayConfig {
    /// A replay of `ego` from `start_frame` with 100 m of view.
    #[must_use]
    pub fn new(episode: EpisodeConfig, ego: u32, start_frame: u32) -> Self {
        ReplayConfig {
            episode,
            ego,
            start_frame,
            view: 100.0,
        }
    }
}

/// The simulator's settings on a highway (its policy step is the replay's).
fn highway_sim() -> SimConfig {
    sim_config(Scenario::Highway).unwrap_or_default()
}

/// Spacing of the replayed ego's target speeds: highway-env's (20, 25,
/// 30 m/s), m/s.
pub const TARGET_SPEED_SPACING: f32 = 5.0;

/// The replayed ego's target speeds: `logged` (its speed where the replay
/// starts) and up to two steps of [`TARGET_SPEED_SPACING`] below it (none
/// below 0) and two above — so `IDLE` keeps the logged speed and
/// `FASTER`/`SLOWER` move by highway-env's step from there. highway-env's
/// own grid, 20, 25 and 30 m/s, would make a driver logged at 35 m/s brake
/// to 30 at the first step.
///
/// # Errors
/// When `logged` is not finite.
pub fn anchored_target_speeds(logged: f32) -> Result<TargetSpeeds, SimError> {
    if !logged.is_finite() {
        return Err(SimError::NonFinite);
    }
    let logged = logged.max(0.0);
    let below = (logged / TARGET_SPEED_SPACING).floor().clamp(0.0, 2.0) as i32;
    let values: heapless::Vec<f32, 5> = (-below..=2)
        .map(|k| logged + k as f32 * TARGET_SPEED_SPACING)
        .collect();
    TargetSpeeds::new(&values)
}

/// The recording's frame `seconds` after `frame`.
fn frame_after(recording: &Recording, frame: u32, seconds: f32) -> u32 {
    let frames = (recording.frame_rate * seconds).round();
    let frames = if frames.is_finite() && frames >= 0.0 {
        frames as u32
    } else {
        0
    };
    frame.saturating_add(frames)
}

/// Frames of the recording per policy step (at least 1).
#[must_use]
pub fn frames_per_step(recording: &Recording) -> u32 {
    let sim = highway_sim();
    frame_after(recording, 0, 1.0 / f32::from(sim.policy_frequency.max(1))).max(1)
}

/// Why a replay could not run.
#[derive(Debug)]
pub enum ReplayError {
    /// The recording has no lane layout (rounD).
    NoLanes,
    /// No track with this id.
    NoTrack(u32),
    /// The ego has no driving direction (not a highD track).
    NoDirection(u32),
    /// The ego is not tracked at the frame the replay starts at.
    NotAtStart {
        /// The ego.
        ego: u32,
        /// The frame.
        frame: u32,
    },
    /// The simulator refused a world.
    Sim(SimError),
    /// The planner refused its input.
    Planner(String),
}

impl fmt::Display for ReplayError {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        match self {
            ReplayError::NoLanes => f.write_str(
                "the recording has no lane layout (rounD keeps its geometry outside the CSV files); \
                 only highD recordings replay",
            ),
            ReplayError::NoTrack(id) => write!(f, "no track {id} in the recording"),
            ReplayError::NoDirection(id) => write!(f, "track {id} has no driving direction"),
            ReplayError::NotAtStart { ego, frame } => {
                write!(f, "track {ego} is not tracked at frame {frame}")
            }
            ReplayError::Sim(e) => write!(f, "simulator: {e}"),
            ReplayError::Planner(e) => write!(f, "planner: {e}"),
        }
    }
}

impl std::error::Error for ReplayError {}

impl From<SimError> for ReplayError {
    fn from(e: SimError) -> Self {
        ReplayError::Sim(e)
    }
}

impl From<EpisodeError> for ReplayError {
    fn from(e: EpisodeError) -> Self {
        match e {
            EpisodeError::Sim(e) => ReplayError::Sim(e),
            EpisodeError::Planner(e) => ReplayError::Planner(e),
            e @ EpisodeError::Driver(_) => ReplayError::Planner(e.to_string()),
        }
    }
}

/// One carriageway of a highD recording as the planner's road: `x` along
/// the direction of travel, `y` to the driver's right with lane `k`'s
/// centre at `4k` m (highway-env's lanes), lane 0 the one next to the
/// median. Within a lane the lateral position scales linearly between its
/// markings, so lane changes keep their shape; beyond the outer markings
/// the outer lanes' widths extend.
#[derive(Clone, Debug, PartialEq, Serialize)]
pub struct HighwayFrame {
    /// 1: towards −x (upper carriageway); 2: towards +x.
    pub direction: u8,
    /// Each marking's distance to the driver's right of the leftmost one,
    /// m (0 first, increasing).
    offsets: Vec<f32>,
    /// The leftmost marking's dataset `y`.
    left: f32,
    /// The dataset `x` the road starts at (direction 1: the largest `x`).
    origin: f32,
    /// The road's length, m.
    pub length: f32,
}

impl HighwayFrame {
    /// The frame of the carriageway that `direction` drives on; the road
    /// spans `[0, x_max]` of the dataset (plus a margin).
    ///
    /// # Errors
    /// When the layout has no lanes, or `direction` is neither 1 nor 2.
    pub fn new(layout: &Layout, direction: u8, x_max: f32) -> Result<Self, ReplayError> {
        let Layout::Highway { upper, lower } = layout else {
            return Err(ReplayError::NoLanes);
        };
        // Markings top to bottom; the upper carriageway's driver has the
        // median (its largest y) on the left, the lower one's its smallest.
        let (markings, sign): (Vec<f32>, f32) = match direction {
            1 => (upper.iter().rev().copied().collect(), -1.0),
            2 => (lower.clone(), 1.0),
            _ => return Err(ReplayError::NoLanes),
        };
        let left = *markings.first().ok_or(ReplayError::NoLanes)?;
        let offsets: Vec<f32> = markings.iter().map(|m| sign * (m - left)).collect();
        if offsets.len() < 2 {
            return Err(ReplayError::NoLanes);
        }
        let origin = if direction == 1 { x_max } else { 0.0 };
        Ok(HighwayFrame {
            direction,
            offsets,
            left,
            origin,
            length: x_max + ROAD_MARGIN,
        })
    }

    /// Lanes of the carriageway.
    #[must_use]
    pub fn lanes(&self) -> usize {
        self.offsets.len().saturating_sub(1)
    }

    fn sign(&self) -> f32 {
        if self.direction == 1 { -1.0 } else { 1.0 }
    }

    /// The lateral offsets of lane `k`'s two markings.
    fn markings_of(&self, k: usize) -> (f32, f32) {
        let lo = self.offsets.get(k).copied().unwrap_or(0.0);
        let hi = self
            .offsets
            .get(k + 1)
            .copied()
            .unwrap_or(lo + SIM_LANE_WIDTH);
        (lo, hi)
    }

    /// The lane `k` whose markings bound lateral offset `d` (clamped to the
    /// road's lanes) and those markings.
    fn lane_of_offset(&self, d: f32) -> (usize, f32, f32) {
        let last = self.lanes().saturating_sub(1);
        let k = self
            .offsets
            .windows(2)
            .position(|w| matches!(w, [_, hi] if d < *hi))
            .unwrap_or(last)
            .min(last);
        let (lo, hi) = self.markings_of(k);
        (k, lo, hi)
    }

    /// A dataset position in the road frame, with its lane.
    #[must_use]
    pub fn to_road(&self, x: f32, y: f32) -> (f32, f32, usize) {
        let s = self.sign() * (x - self.origin);
        let d = self.sign() * (y - self.left);
        let (k, lo, hi) = self.lane_of_offset(d);
        let width = (hi - lo).max(f32::EPSILON);
        let lateral = SIM_LANE_WIDTH * (k as f32 + (d - lo) / width) - SIM_LANE_WIDTH / 2.0;
        (s, lateral, k)
    }

    /// A road-frame position in the dataset.
    #[must_use]
    pub fn to_dataset(&self, s: f32, lateral: f32) -> (f32, f32) {
        let last = self.lanes().saturating_sub(1);
        let k = ((lateral + SIM_LANE_WIDTH / 2.0) / SIM_LANE_WIDTH).floor();
        let k = if k.is_finite() && k > 0.0 {
            (k as usize).min(last)
        } else {
            0
        };
        let (lo, hi) = self.markings_of(k);
        let d = lo + (hi - lo) * ((lateral + SIM_LANE_WIDTH / 2.0) / SIM_LANE_WIDTH - k as f32);
        (self.origin + self.sign() * s, self.left + self.sign() * d)
    }

    /// A dataset heading in the road frame (the upper carriageway's frame
    /// is the dataset's turned by π), in `[-π, π)`.
    #[must_use]
    pub fn heading(&self, heading: f32) -> f32 {
        let h = if self.direction == 1 {
            heading - PI
        } else {
            heading
        };
        (h + PI).rem_euclid(2.0 * PI) - PI
    }

    /// A road-frame heading in the dataset, in `[-π, π)`.
    #[must_use]
    pub fn heading_to_dataset(&self, heading: f32) -> f32 {
        let h = if self.direction == 1 {
            heading + PI
        } else {
            heading
        };
        (h + PI).rem_euclid(2.0 * PI) - PI
    }

    /// A logged state as the planner observes it.
    #[must_use]
    pub fn observe(&self, id: u32, state: &TrackState) -> VehicleObservation {
        let (x, y, lane) = self.to_road(state.x, state.y);
        let lane = i32::try_from(lane).unwrap_or(0);
        VehicleObservation {
            id,
            x,
            y,
            heading: self.heading(state.heading),
            speed: state.speed(),
            accel: state.longitudinal_accel(),
            lane,
            target_lane: lane,
            target_speed: state.speed(),
        }
    }
}

/// One step of a replay.
#[derive(Clone, Debug, Serialize)]
pub struct ReplayStep {
    /// The step.
    pub step: u32,
    /// The recording's frame the step starts at.
    pub frame: u32,
    /// What the planner observed (road frame).
    pub observation: Observation,
    /// The cycle's recall and plan (its fields stand in the step's own
    /// JSON object).
    #[serde(flatten)]
    pub cycle: CycleRecord,
    /// The step's reward in `[0, 1]` (0 after a collision).
    pub reward: f32,
    /// What `update` found.
    pub update: UpdateReport,
    /// Whether the ego collided in this step (simulated or with the log).
    pub crashed: bool,
    /// The logged vehicle the ego's box touched at the next frame.
    pub collided_with: Option<u32>,
    /// Whether the ego is on the road after the step.
    pub on_road: bool,
    /// The ego's position after the step (dataset metres).
    pub ego: [f32; 2],
    /// The logged ego's position at the same frame.
    pub logged: [f32; 2],
}

/// A whole replay.
#[derive(Clone, Debug, Serialize)]
pub struct ReplayLog {
    /// What ran.
    pub config: ReplayConfig,
    /// The recording's id.
    pub recording: u32,
    /// The LLM back-end.
    pub backend: String,
    /// The carriageway's frame.
    pub frame: HighwayFrame,
    /// Every step.
    pub steps: Vec<ReplayStep>,
    /// Whether the ego collided.
    pub crashed: bool,
    /// Whether the ego left the road.
    pub off_road: bool,
    /// The ego's target speeds ([`anchored_target_speeds`]), m/s.
    pub target_speeds: Vec<f32>,
    /// Its closed- and open-loop figures against the logged driver
    /// (SPEC §9).
    pub score: EpisodeScore,
}

/// The observation of `ego` (already in the road frame) among the logged
/// vehicles of its carriageway at `frame` within `view` m, nearest first
/// when more than fit.
fn observation(
    recording: &Recording,
    frame_map: &HighwayFrame,
    config: &ReplayConfig,
    ego: VehicleObservation,
    frame: u32,
    sequence: u64,
) -> Observation {
    let mut near: Vec<(f32, VehicleObservation)> = recording
        .at_frame(frame)
        .filter(|(t, _)| {
            t.id != config.ego
                && t.class.is_motor_vehicle()
                && t.driving_direction == Some(frame_map.direction)
        })
        .map(|(t, s)| frame_map.observe(t.id, s))
        .map(|v| ((v.x - ego.x).hypot(v.y - ego.y), v))
        .filter(|(d, _)| *d <= config.view)
        .collect();
    near.sort_by(|a, b| a.0.total_cmp(&b.0).then(a.1.id.cmp(&b.1.id)));
    let mut neighbours: heapless::Vec<VehicleObservation, 32> = heapless::Vec::new();
    for (_, v) in near {
        if neighbours.push(v).is_err() {
            break;
        }
    }
    neighbours.sort_unstable_by_key(|v| v.id);
    Observation {
        sequence,
        time: sequence as f32 / f32::from(highway_sim().policy_frequency.max(1)),
        road: RoadObservation {
            scenario: Scenario::Highway,
            lanes: u8::try_from(frame_map.lanes()).unwrap_or(u8::MAX),
            speed_limit: recording.speed_limit.unwrap_or(DEFAULT_SPEED_LIMIT),
            length: frame_map.length,
        },
        ego,
        neighbours,
    }
}

/// The logged vehicle (of the ego's carriageway) whose box the ego's box
/// at dataset position `at` with `heading` touches at `frame`.
fn log_collision(
    recording: &Recording,
    config: &ReplayConfig,
    direction: u8,
    at: (f32, f32),
    heading: f32,
    frame: u32,
) -> Option<u32> {
    let ego = Body {
        position: Vec2::new(at.0, at.1),
        direction: Vec2::new(heading.cos(), heading.sin()),
        speed: 0.0,
        length: LENGTH,
        width: WIDTH,
    };
    recording
        .at_frame(frame)
        .filter(|(t, _)| t.id != config.ego && t.driving_direction == Some(direction))
        .find(|(t, s)| {
            let other = Body {
                position: Vec2::new(s.x, s.y),
                direction: Vec2::new(s.heading.cos(), s.heading.sin()),
                speed: 0.0,
                length: t.length,
                width: t.width,
            };
            is_colliding(&ego, &other, 0.0).intersecting
        })
        .map(|(t, _)| t.id)
}

/// The largest dataset `x` of any state: the recorded stretch's end.
fn x_extent(recording: &Recording) -> f32 {
    recording
        .tracks
        .iter()
        .flat_map(|t| t.states.iter().map(|s| s.x + t.length))
        .fold(0.0, f32::max)
}

/// The logged positions of `track` at `frame`, `frame + per_step`, … —
/// `steps` of them at most, fewer where the log ends (SPEC §9.2's
/// reference in replay).
fn logged_path(track: &Track, frame: u32, per_step: u32, steps: usize) -> Path {
    (0..steps as u32)
        .map_while(|k| track.at(frame.saturating_add(k.saturating_mul(per_step))))
        .map(|s| [s.x, s.y])
        .collect()
}

/// One replay step of the ego in `world` by `driver` (the planner's
/// `action`, `IDLE`, or IDM with MOBIL in the ego's place): its new state
/// in `world`'s frame, the step's outcome, and `frame` seeing the ego's
/// position, heading, speed and acceleration after each simulator frame.
fn drive_step(
    world: &mut EpisodeWorld,
    driver: EgoDriver,
    action: Action,
    mut frame: impl FnMut(u16, Vec2, f32, f32, f32),
) -> Result<(VehicleObservation, StepOutcome), ReplayError> {
    let ego_index = world.ego_index().ok_or(SimError::NoEgo)?;
    if driver != EgoDriver::Idm {
        let outcome = world.step_watched(action, |k, vehicles| {
            if let Some(v) = vehicles.get(ego_index) {
                frame(k, v.position, v.heading, v.speed, v.action.acceleration);
            }
        })?;
        let after: Observation = observe(world, 1)?;
        return Ok((after.ego, outcome));
    }
    // The ego as highway-env's IDMVehicle: the reference world steps every
    // vehicle on IDM; the step's reward is the scenario's for the ego's new
    // state, and its crash the reference world's.
    let before: Observation = observe(world, 1)?;
    let id = before.ego.id;
    let mut idm = reference_world(world)?;
    let mut k = 0u16;
    reference_step_watched(&mut idm, |vehicles| {
        if let Some(v) = vehicles.iter().find(|v| v.id == id) {
            frame(k, v.position, v.heading, v.speed, v.action.acceleration);
        }
        k += 1;
    });
    let v = idm
        .vehicles()
        .iter()
        .find(|v| v.id == id)
        .copied()
        .ok_or(SimError::NoEgo)?;
    let rank = |lane| {
        idm.road()
            .index(lane)
            .map_or(before.ego.lane, |i| i32::from(i.id))
    };
    let after = VehicleObservation {
        id,
        x: v.position.x,
        y: v.position.y,
        heading: v.heading,
        speed: v.speed,
        accel: v.action.acceleration,
        lane: rank(v.lane),
        target_lane: rank(v.target_lane),
        target_speed: v.target_speed,
    };
    let alone = Observation {
        ego: after,
        neighbours: heapless::Vec::new(),
        ..before
    };
    let mut scored = EpisodeWorld::blank();
    world_from_observation_with(&mut scored, &alone, *world.config())?;
    let outcome = StepOutcome {
        crashed: v.crashed,
        ..reward::evaluate(&scored, Action::Idle)
    };
    Ok((after, outcome))
}

/// Replays `config.ego` through `recording` with `backend` answering;
/// `on_step` sees each step the planner planned as it completes.
///
/// # Errors
/// When the recording has no lanes, the ego is unknown or not tracked at
/// the start, or the simulator or planner refuse their input.
pub fn run_replay(
    recording: &Recording,
    config: &ReplayConfig,
    backend: &mut dyn LlmBackend,
    mut on_step: impl FnMut(&ReplayStep),
) -> Result<ReplayLog, ReplayError> {
    if !matches!(recording.layout, Layout::Highway { .. }) {
        return Err(ReplayError::NoLanes);
    }
    let track: &Track = recording
        .track(config.ego)
        .ok_or(ReplayError::NoTrack(config.ego))?;
    let direction = track
        .driving_direction
        .ok_or(ReplayError::NoDirection(config.ego))?;
    let frame_map = HighwayFrame::new(&recording.layout, direction, x_extent(recording))?;
    let start = track
        .at(config.start_frame)
        .ok_or(ReplayError::NotAtStart {
            ego: config.ego,
            frame: config.start_frame,
        })?;
    let per_step = frames_per_step(recording);
    let episode = &config.episode;
    let target_speeds = anchored_target_speeds(start.speed())?;
    let sim = SimConfig {
        target_speeds,
        ..highway_sim()
    };
    let mut planner: Planner<EpisodeWorld> =
        Planner::new(episode.core, episode.ablation, episode.seed);
    let mut ego = frame_map.observe(config.ego, start);
    let mut frame = config.start_frame;
    let mut obs = observation(recording, &frame_map, config, ego, frame, 0);
    let mut steps = Vec::new();
    let mut scorer = EpisodeScorer::new(&episode.core.metrics, [start.x, start.y]);
    let mut odometer = Odometer::new([start.x, start.y]);
    let to_dataset = |path: &Path| -> Path {
        path.iter()
            .map(|p| {
                let (x, y) = frame_map.to_dataset(p[0], p[1]);
                [x, y]
            })
            .collect()
    };
    let dt = 1.0 / f32::from(sim.policy_frequency.max(1));
    // The world each step executes in, rebuilt in place from the step's
    // observation.
    let mut world = EpisodeWorld::blank();

    for step in 0..episode.steps {
        let next_frame = frame.saturating_add(per_step);
        let Some(logged) = track.at(next_frame) else {
            break; // The log ends: nothing to compare with.
        };
        world_from_observation_with(&mut world, &obs, sim)?;
        let cycle = match episode.driver {
            EgoDriver::Planner => Some(plan_cycle(
                episode,
                &mut planner,
                backend,
                &obs,
                u64::from(step),
                Some(world.clone()),
            )?),
            EgoDriver::ConstantVelocity | EgoDriver::Idm => None,
        };
        let horizon = scorer.horizon();
        let planned = match (&cycle, episode.driver) {
            (Some(c), _) => planned_path(&c.plan),
            (None, EgoDriver::Idm) => reference_forecast(&world, horizon)?,
            (None, _) => constant_velocity(&obs.ego, horizon, dt),
        };
        scorer.cycle(
            &to_dataset(&planned),
            &logged_path(track, next_frame, per_step, horizon),
        );
        if let Some(c) = &cycle {
            scorer.plan(&c.plan);
        }
        let sim_rate = f32::from(world.config().simulation_frequency.max(1));
        let action = cycle.as_ref().map_or(Action::Idle, |c| c.plan.action);
        // The ego after every simulator frame meets the log at the frame
        // nearest in time: at 1 s apart, oncoming boxes pass through each
        // other unseen.
        let mut collided_with = None;
        let (after, outcome) = drive_step(
            &mut world,
            episode.driver,
            action,
            |k, p, h, speed, accel| {
                let (x, y) = frame_map.to_dataset(p.x, p.y);
                scorer.frame([x, y], speed, accel);
                if collided_with.is_none() {
                    let log_frame = frame_after(recording, frame, f32::from(k + 1) / sim_rate);
                    let heading = frame_map.heading_to_dataset(h);
                    collided_with =
                        log_collision(recording, config, direction, (x, y), heading, log_frame);
                }
            },
        )?;
        for f in frame.saturating_add(1)..=next_frame {
            if let Some(s) = track.at(f) {
                odometer.frame([s.x, s.y]);
            }
        }
        ego = after;
        let at = frame_map.to_dataset(ego.x, ego.y);
        let step_crashed = outcome.crashed || collided_with.is_some();
        let reward = if step_crashed { 0.0 } else { outcome.reward };
        scorer.step(reward, step_crashed, outcome.on_road);
        let next = observation(
            recording,
            &frame_map,
            config,
            ego,
            next_frame,
            u64::from(step) + 1,
        );
        if let Some(mut cycle) = cycle {
            let started = std::time::Instant::now();
            let update = planner
                .update(&next, reward)
                .map_err(|e| ReplayError::Planner(e.to_string()))?;
            cycle.latency.update_ms = started.elapsed().as_secs_f64() * 1e3;
            let record = ReplayStep {
                step,
                frame,
                observation: obs,
                cycle,
                reward,
                update,
                crashed: step_crashed,
                collided_with,
                on_road: outcome.on_road,
                ego: [at.0, at.1],
                logged: [logged.x, logged.y],
            };
            on_step(&record);
            steps.push(record);
        }
        obs = next;
        frame = next_frame;
        if step_crashed || !outcome.on_road {
            break;
        }
    }
    let score = scorer
        .finish(u64::from(config.ego), odometer.distance, None)
        .map_err(|_| ReplayError::Sim(SimError::NonFinite))?;
    Ok(ReplayLog {
        config: config.clone(),
        recording: recording.id,
        backend: backend.name(),
        frame: frame_map,
        steps,
        crashed: score.crashed,
        off_road: score.off_road,
        target_speeds: target_speeds.as_slice().to_vec(),
        score,
    })
}

/// Replay segments for an evaluation: up to `count` (ego, start frame)
/// pairs, one per car whose track covers `steps` policy steps from one
/// second after it appears, spread evenly over such cars in id order.
#[must_use]
pub fn segments(recording: &Recording, steps: u32, count: usize) -> Vec<(u32, u32)> {
    let per_step = frames_per_step(recording);
    let lead = frame_after(recording, 0, 1.0);
    let need = per_step.saturating_mul(steps);
    let candidates: Vec<(u32, u32)> = recording
        .tracks
        .iter()
        .filter(|t| t.class == crate::dataset::VehicleClass::Car && t.driving_direction.is_some())
        .filter_map(|t| {
            let (first, _) = t.frames()?;
            let start = first.saturating_add(lead);
            let end = start.saturating_add(need);
            (t.at(start).is_some() && t.at(end).is_some()).then_some((t.id, start))
        })
        .collect();
    if count == 0 || candidates.is_empty() {
        return Vec::new();
    }
    let n = candidates.len();
    let take = count.min(n);
    (0..take)
        .filter_map(|k| candidates.get(k * n / take).copied())
        .collect()
}

/// What a set of replays scores (the paper's table row for a dataset):
/// per segment its open-loop means over its cycles and its closed-loop
/// outcome, then the estimates over segments (SPEC §9).
#[derive(Clone, Debug, PartialEq, Serialize)]
pub struct ReplaySummary {
    /// Replays.
    pub segments: usize,
    /// Open-loop ADE over replays, m.
    pub ade: Option<Estimate>,
    /// Open-loop FDE over replays, m.
    pub fde: Option<Estimate>,
    /// Open-loop SR over replays, as a share.
    pub sr: Option<Estimate>,
    /// Closed-loop successes among the replays.
    pub success: ctrail_core::metrics::Rate,
    /// Replays that ended in a collision.
    pub collisions: usize,
    /// Replays that left the road.
    pub off_road: usize,
    /// Steps planned degraded, of all steps.
    pub degraded_steps: (usize, usize),
}

/// The summary of `logs`.
#[must_use]
pub fn summarize(logs: &[ReplayLog]) -> ReplaySummary {
    let mut success = ctrail_core::metrics::Rate::default();
    for log in logs {
        success.push(log.score.success);
    }
    let steps = logs.iter().map(|l| l.steps.len()).sum();
    let degraded = logs
        .iter()
        .flat_map(|l| &l.steps)
        .filter(|s| s.cycle.plan.degraded.is_some())
        .count();
    let open = |f: fn(&ctrail_core::metrics::OpenLoop) -> Result<f64, _>| {
        Estimate::of(logs.iter().filter_map(|l| f(&l.score.open_loop).ok()))
    };
    ReplaySummary {
        segments: logs.len(),
        ade: open(ctrail_core::metrics::OpenLoop::ade),
        fde: open(ctrail_core::metrics::OpenLoop::fde),
        sr: open(ctrail_core::metrics::OpenLoop::sr),
        success,
        collisions: logs.iter().filter(|l| l.crashed).count(),
        off_road: logs.iter().filter(|l| l.off_road).count(),
        degraded_steps: (degraded, steps),
    }
}
