//! A C ABI over ctrail-core for ECU firmware (`include/ctrail.h`):
//! `#![no_std]`, no allocator, and the planner lives in memory the caller
//! owns and sizes with [`ctrail_planner_size`] and [`ctrail_planner_align`].
//!
//! One call per planning cycle, [`ctrail_plan_step`], does what the host's
//! loop does (SPEC §6–§8): `update` with the reward of the step that led to
//! this observation (pass NaN on the first cycle), parse the LLM's replies,
//! `recall`, and `plan`. Every input is checked — null pointers, storage
//! too small or misaligned, scenario codes, neighbour counts, non-finite
//! numbers, too many replies — and answered with a negative status, never a
//! panic; a refused call leaves the planner as it was where the core does.
//!
//! The `unsafe` here is the boundary itself: raw pointers from C, and
//! placing the planner into the caller's memory. The core forbids `unsafe`.
//!
//! Memory: the planner is [`ctrail_planner_size`] bytes (23 696 at the
//! defaults on a 64-bit host). A call's stack holds the observation, up to
//! [`CTRAIL_MAX_REPLIES`] parsed replies, the worlds recall builds and the
//! search's per-simulation copy of the world: one 16-vehicle cycle with
//! five replies needed 68–72 KB of stack on x86_64 (release), and the C
//! smoke test runs one in a 96 KB thread stack, so a growth past that
//! fails CI.
#![cfg_attr(not(test), no_std)]

use core::ffi::c_void;
use core::mem::{align_of, size_of};
use ctrail_core::Config;
use ctrail_core::mcts::SelectionRule;
use ctrail_core::mcts::tree::PREDICTED_STEPS;
use ctrail_core::observation::{
    DEFAULT_NEIGHBOURS, Observation, RoadObservation, Scenario, VehicleObservation,
};
use ctrail_core::parse::{ParseConfig, Reply, parse_reply};
use ctrail_core::planner::{Ablation, Degradation, Plan, Planner};
use ctrail_core::sim::World;

/// The planner behind the ABI: the core's defaults (32 neighbours, a
/// 256-node arena, the compact simulator as world model).
type CorePlanner = Planner<World>;

/// Most replies one cycle takes.
pub const CTRAIL_MAX_REPLIES: usize = 8;
/// Neighbours a [`CtrailObservation`] holds.
pub const CTRAIL_NEIGHBOURS: usize = DEFAULT_NEIGHBOURS;

/// The call succeeded.
pub const CTRAIL_OK: i32 = 0;
/// A pointer that must not be null was, or it was not aligned for its type.
pub const CTRAIL_ERR_NULL: i32 = -1;
/// The planner's storage is smaller than [`ctrail_planner_size`] or not
/// aligned to [`ctrail_planner_align`].
pub const CTRAIL_ERR_STORAGE: i32 = -2;
/// More than [`CTRAIL_MAX_REPLIES`] replies.
pub const CTRAIL_ERR_TOO_MANY_REPLIES: i32 = -3;
/// The observation is invalid: an unknown scenario code, more than
/// [`CTRAIL_NEIGHBOURS`] neighbours, or a number that is not finite.
pub const CTRAIL_ERR_OBSERVATION: i32 = -4;
/// The planner refused the observation (a world its model cannot build,
/// a repeated vehicle id).
pub const CTRAIL_ERR_PLANNER: i32 = -5;

/// One vehicle as observed (36 bytes). Units m, m/s, m/s², rad; lane 0 is
/// the leftmost.
#[repr(C)]
#[derive(Clone, Copy, Debug, Default, PartialEq)]
pub struct CtrailVehicle {
    /// Its identifier.
    pub id: u32,
    /// Lane index on its road.
    pub lane: i32,
    /// The lane it is heading for.
    pub target_lane: i32,
    /// Position along the road.
    pub x: f32,
    /// Lateral position (positive to the right).
    pub y: f32,
    /// Heading.
    pub heading: f32,
    /// Speed.
    pub speed: f32,
    /// Longitudinal acceleration.
    pub accel: f32,
    /// Speed set-point (its speed when unknown).
    pub target_speed: f32,
}

/// One cycle's observation (1 216 bytes).
#[repr(C)]
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct CtrailObservation {
    /// Sequence number.
    pub sequence: u64,
    /// Time since the episode began, s.
    pub time: f32,
    /// 0 highway, 1 merge, 2 roundabout, 3 intersection.
    pub scenario: u8,
    /// Lanes of the main road.
    pub lanes: u8,
    /// Zero.
    pub reserved: [u8; 2],
    /// Speed limit of the main road, m/s.
    pub speed_limit: f32,
    /// Length of the main road, m.
    pub length: f32,
    /// The ego.
    pub ego: CtrailVehicle,
    /// How many of `neighbours` are filled.
    pub neighbour_count: u32,
    /// The other vehicles in view.
    pub neighbours: [CtrailVehicle; CTRAIL_NEIGHBOURS],
}

/// One LLM reply: `len` bytes of text (not NUL-terminated; `bytes` null
/// for a query that failed).
#[repr(C)]
#[derive(Clone, Copy, Debug)]
pub struct CtrailText {
    /// The text.
    pub bytes: *const u8,
    /// Its length in bytes.
    pub len: usize,
}

/// A pose the plan predicts for the ego (12 bytes).
#[repr(C)]
#[derive(Clone, Copy, Debug, Default, PartialEq)]
pub struct CtrailPose {
    /// Position along the road, m.
    pub x: f32,
    /// Lateral position, m.
    pub y: f32,
    /// Heading, rad.
    pub heading: f32,
}

/// A plan (136 bytes).
#[repr(C)]
#[derive(Clone, Copy, Debug, Default, PartialEq)]
pub struct CtrailPlan {
    /// The meta-action: 0 LANE_LEFT, 1 IDLE, 2 LANE_RIGHT, 3 FASTER, 4 SLOWER.
    pub action: u8,
    /// 0 trust-aware PUCT, 1 UCB1.
    pub rule: u8,
    /// 0 none, 1 no valid answer, 2 trust below the floor, 3 deadline missed.
    pub degraded: u8,
    /// How many of `predicted` are filled.
    pub predicted_count: u8,
    /// Scalar trust `C_t`.
    pub c_t: f32,
    /// The prior `π` per action.
    pub prior: [f32; 5],
    /// Root visits per action.
    pub visits: [u32; 5],
    /// Root mean return per action.
    pub q: [f32; 5],
    /// The ego's predicted poses along the most-visited path.
    pub predicted: [CtrailPose; PREDICTED_STEPS],
    /// The planner's cycle number.
    pub cycle: u64,
}

/// Bytes of storage a planner needs.
#[unsafe(no_mangle)]
pub extern "C" fn ctrail_planner_size() -> usize {
    #[cfg(feature = "control-panic")]
    #[allow(clippy::indexing_slicing)]
    {
        // One reachable panic, for the control of `.ci/mcu.sh`: with
        // `panic-is-link-error` the firmware must then fail to link.
        let sizes = [size_of::<CorePlanner>(); 2];
        return sizes[core::hint::black_box(2)];
    }
    #[cfg(not(feature = "control-panic"))]
    size_of::<CorePlanner>()
}

/// The alignment a planner's storage needs.
#[unsafe(no_mangle)]
pub extern "C" fn ctrail_planner_align() -> usize {
    align_of::<CorePlanner>()
}

/// The planner in `storage`, when it is large and aligned enough.
fn planner_at(storage: *mut c_void, size: usize) -> Result<*mut CorePlanner, i32> {
    let p = storage.cast::<CorePlanner>();
    if p.is_null() {
        return Err(CTRAIL_ERR_NULL);
    }
    if size < size_of::<CorePlanner>() || !p.is_aligned() {
        return Err(CTRAIL_ERR_STORAGE);
    }
    Ok(p)
}

/// Places a fresh planner (the core's defaults, seeded by `seed`) into
/// `storage` of `size` bytes. Call it again to start a new episode.
///
/// # Safety
/// `storage` is null or points to `size` writable bytes that nothing else
/// uses while the planner lives there.
#[unsafe(no_mangle)]
pub unsafe extern "C" fn ctrail_planner_init(storage: *mut c_void, size: usize, seed: u64) -> i32 {
    match planner_at(storage, size) {
        Ok(p) => {
            // SAFETY: non-null, aligned and large enough (checked above);
            // the caller gives the memory to the planner.
            unsafe {
                p.write(CorePlanner::new(
                    Config::default(),
                    Ablation::default(),
                    seed,
                ))
            };
            CTRAIL_OK
        }
        Err(code) => code,
    }
}

fn vehicle(v: &CtrailVehicle) -> VehicleObservation {
    VehicleObservation {
        id: v.id,
        x: v.x,
        y: v.y,
        heading: v.heading,
        speed: v.speed,
        accel: v.accel,
        lane: v.lane,
        target_lane: v.target_lane,
        target_speed: v.target_speed,
    }
}

/// The core's observation, or [`CTRAIL_ERR_OBSERVATION`].
fn observation(o: &CtrailObservation) -> Result<Observation, i32> {
    let scenario = Scenario::ALL
        .get(usize::from(o.scenario))
        .copied()
        .ok_or(CTRAIL_ERR_OBSERVATION)?;
    let count = usize::try_from(o.neighbour_count).map_err(|_| CTRAIL_ERR_OBSERVATION)?;
    let given = o.neighbours.get(..count).ok_or(CTRAIL_ERR_OBSERVATION)?;
    let mut neighbours = heapless::Vec::new();
    for n in given {
        neighbours
            .push(vehicle(n))
            .map_err(|_| CTRAIL_ERR_OBSERVATION)?;
    }
    let obs = Observation {
        sequence: o.sequence,
        time: o.time,
        road: RoadObservation {
            scenario,
            lanes: o.lanes,
            speed_limit: o.speed_limit,
            length: o.length,
        },
        ego: vehicle(&o.ego),
        neighbours,
    };
    if obs.is_finite() {
        Ok(obs)
    } else {
        Err(CTRAIL_ERR_OBSERVATION)
    }
}

fn c_plan(plan: &Plan) -> CtrailPlan {
    let mut out = CtrailPlan {
        action: plan.action.index() as u8,
        rule: match plan.rule {
            SelectionRule::TrustPuct => 0,
            SelectionRule::Ucb1 => 1,
        },
        degraded: match plan.degraded {
            None => 0,
            Some(Degradation::NoValidAnswer) => 1,
            Some(Degradation::LowTrust) => 2,
            Some(Degradation::DeadlineMissed) => 3,
        },
        predicted_count: u8::try_from(plan.predicted.len()).unwrap_or(u8::MAX),
        c_t: plan.c_t,
        prior: plan.prior,
        cycle: plan.cycle,
        ..CtrailPlan::default()
    };
    for (k, r) in plan.root.iter().enumerate() {
        if let (Some(v), Some(q)) = (out.visits.get_mut(k), out.q.get_mut(k)) {
            *v = r.visits;
            *q = r.q;
        }
    }
    for (slot, step) in out.predicted.iter_mut().zip(&plan.predicted) {
        *slot = CtrailPose {
            x: step.pose.x,
            y: step.pose.y,
            heading: step.pose.heading,
        };
    }
    out
}

/// The parsed replies of one cycle (`None` for a failed query or a reply
/// that does not parse).
fn parsed_replies(
    replies: *const CtrailText,
    count: usize,
    obs: &Observation,
) -> Result<heapless::Vec<Option<Reply>, CTRAIL_MAX_REPLIES>, i32> {
    if count > CTRAIL_MAX_REPLIES {
        return Err(CTRAIL_ERR_TOO_MANY_REPLIES);
    }
    if count > 0 && (replies.is_null() || !replies.is_aligned()) {
        return Err(CTRAIL_ERR_NULL);
    }
    // Pushed, not collected: heapless's `collect` panics when full.
    let mut ids: heapless::Vec<u32, CTRAIL_NEIGHBOURS> = heapless::Vec::new();
    for n in &obs.neighbours {
        let _ = ids.push(n.id);
    }
    let mut answers = heapless::Vec::new();
    for k in 0..count {
        // SAFETY: the caller passes `count` replies at `replies` (non-null
        // when count > 0, checked above).
        let text = unsafe { *replies.add(k) };
        // A length no slice can have is no reply (the parser refuses any
        // over its bound anyway).
        let answer = if text.bytes.is_null() || text.len > isize::MAX as usize {
            None
        } else {
            // SAFETY: the caller passes `len` readable bytes at `bytes`.
            let bytes = unsafe { core::slice::from_raw_parts(text.bytes, text.len) };
            parse_reply(bytes, obs.ego.id, &ids, &ParseConfig::default()).ok()
        };
        answers
            .push(answer)
            .map_err(|_| CTRAIL_ERR_TOO_MANY_REPLIES)?;
    }
    Ok(answers)
}

/// One planning cycle: `update` with `reward` (the `[0, 1]` reward of the
/// step that led to `obs`; NaN on an episode's first cycle), then parse
/// `reply_count` replies, `recall` and `plan` (SPEC §6–§8). The plan goes
/// to `out`. `deadline_missed` says the LLM did not answer in time (the
/// plan then degrades to UCB1, SPEC §8).
///
/// # Safety
/// `planner` is storage of `size` bytes a [`ctrail_planner_init`] filled;
/// `obs` and `out` point to one value each; `replies` to `reply_count`
/// texts whose `bytes` point to `len` readable bytes (or are null). Null
/// pointers are refused, not followed.
#[unsafe(no_mangle)]
pub unsafe extern "C" fn ctrail_plan_step(
    planner: *mut c_void,
    size: usize,
    obs: *const CtrailObservation,
    replies: *const CtrailText,
    reply_count: usize,
    reward: f32,
    deadline_missed: bool,
    out: *mut CtrailPlan,
) -> i32 {
    let p = match planner_at(planner, size) {
        Ok(p) => p,
        Err(code) => return code,
    };
    if obs.is_null() || out.is_null() || !obs.is_aligned() || !out.is_aligned() {
        return CTRAIL_ERR_NULL;
    }
    // SAFETY: non-null; the caller passes one observation.
    let observation = match observation(unsafe { &*obs }) {
        Ok(o) => o,
        Err(code) => return code,
    };
    let answers = match parsed_replies(replies, reply_count, &observation) {
        Ok(a) => a,
        Err(code) => return code,
    };
    // SAFETY: checked non-null and aligned; `ctrail_planner_init` placed a
    // planner there, and the caller gives it to this call alone.
    let planner = unsafe { &mut *p };
    if !reward.is_nan() && planner.update(&observation, reward).is_err() {
        return CTRAIL_ERR_OBSERVATION;
    }
    if planner.recall(&observation, &answers).is_err() {
        return CTRAIL_ERR_PLANNER;
    }
    match planner.plan(deadline_missed) {
        Ok(plan) => {
            // SAFETY: non-null; the caller passes room for one plan.
            unsafe { out.write(c_plan(&plan)) };
            CTRAIL_OK
        }
        Err(_) => CTRAIL_ERR_PLANNER,
    }
}

/// A panic cannot happen on any input (the core and this crate are linted
/// so); should one ever, the firmware's watchdog sees a stopped task.
#[cfg(all(not(test), not(feature = "panic-is-link-error")))]
#[panic_handler]
fn on_panic(_: &core::panic::PanicInfo<'_>) -> ! {
    loop {
        core::hint::spin_loop();
    }
}

/// The proof that no input reaches a panic: this handler calls a symbol
/// nothing defines, so a program that links this library links only if
/// the linker, collecting what its entry points reach, finds no panic
/// path (`.ci/mcu.sh` links the MCU runner so, and a control that must
/// fail to link).
#[cfg(all(not(test), feature = "panic-is-link-error"))]
#[panic_handler]
fn on_panic(_: &core::panic::PanicInfo<'_>) -> ! {
    unsafe extern "C" {
        /// Defined nowhere: a reference to it is a reachable panic.
        fn ctrail_panic_is_reachable() -> !;
    }
    // SAFETY: never runs; a program with a path here does not link.
    unsafe { ctrail_panic_is_reachable() }
}

/// The host's precompiled `core` carries unwind tables that name this
/// symbol even under `panic = "abort"`; nothing unwinds, so it never runs.
/// (Targets such as thumbv7em need no such symbol.)
#[cfg(all(not(test), target_os = "linux"))]
#[unsafe(no_mangle)]
pub extern "C" fn rust_eh_personality() {}

#[cfg(test)]
mod tests {
    #![allow(clippy::unwrap_used, clippy::indexing_slicing)]
    use super::*;
    use core::mem::offset_of;
    use ctrail_core::Action;

    #[test]
    fn the_layouts_are_the_headers() {
        assert_eq!(size_of::<CtrailVehicle>(), 36);
        assert_eq!(size_of::<CtrailObservation>(), 1216);
        assert_eq!(offset_of!(CtrailObservation, ego), 24);
        assert_eq!(offset_of!(CtrailObservation, neighbour_count), 60);
        assert_eq!(offset_of!(CtrailObservation, neighbours), 64);
        assert_eq!(size_of::<CtrailPlan>(), 136);
        assert_eq!(offset_of!(CtrailPlan, c_t), 4);
        assert_eq!(offset_of!(CtrailPlan, visits), 28);
        assert_eq!(offset_of!(CtrailPlan, predicted), 68);
        assert_eq!(offset_of!(CtrailPlan, cycle), 128);
        assert_eq!(size_of::<CtrailPose>(), 12);
        assert_eq!(PREDICTED_STEPS, 5);
        assert_eq!(Action::COUNT, 5);
    }
}
