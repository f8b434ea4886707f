//! A C ABI over ctrail-core for ECU firmware (`include/ctrail.h`):
//! `#![no_std]`, no allocator, and the planner lives in memory the caller
//! owns and sizes with [`ctrail_planner_size`] and [`ctrail_planner_align`].
//!
//! A planning cycle is three calls, as the host's loop (SPEC §6–§8):
//! [`ctrail_update`] with the reward of the step that led to this
//! observation (not on an episode's first cycle), [`ctrail_recall`] with the
//! LLM's replies, [`ctrail_plan`]; or the three in one, [`ctrail_plan_step`].
//! [`ctrail_planner_init_with`] takes a [`CtrailConfig`] (K, depth, the
//! trust and policy constants, ablations) that [`ctrail_config_default`]
//! fills with the core's defaults. Every input is checked — null pointers,
//! storage too small or misaligned, scenario codes, neighbour counts,
//! non-finite numbers, too many replies, a bad configuration — and answered
//! with a negative status, never a panic: the MCU runner's link proves that
//! no panic is reachable (feature `panic-is-link-error`).
//!
//! The `unsafe` here is the boundary itself: raw pointers from C, and
//! placing the planner into the caller's memory. The core forbids `unsafe`.
//!
//! Memory: [`ctrail_planner_size`] bytes of caller-owned storage hold the
//! planner and one call's scratch (the converted observation, the parsed
//! replies). The stack each call needs is measured on the emulated
//! Cortex-M4F by `.ci/mcu.sh` and written in `include/ctrail.h`.
#![cfg_attr(not(test), no_std)]

use core::ffi::c_void;
use core::mem::{align_of, size_of};
use core::ptr::addr_of_mut;
use ctrail_core::Config;
use ctrail_core::config::Profile;
use ctrail_core::mcts::select::ScoreRule;
use ctrail_core::mcts::tree::{MAX_DEPTH, PREDICTED_STEPS};
use ctrail_core::mcts::{Rollout, SelectionRule};
use ctrail_core::observation::{
    DEFAULT_NEIGHBOURS, Observation, RoadObservation, Scenario, VehicleObservation,
};
use ctrail_core::parse::{ParseConfig, Reply, parse_reply};
use ctrail_core::planner::{Ablation, Degradation, Plan, PlanError, Planner};
use ctrail_core::policy::PriorRule;
use ctrail_core::sim::World;

/// The planner behind the ABI: the core's capacities (32 neighbours, a
/// 256-node arena) over the compact simulator.
type CorePlanner = Planner<World>;

/// What lives in the caller's storage: the planner, and the scratch of one
/// call — the observation converted from C and the parsed replies — which
/// would otherwise sit on the caller's stack.
struct Slot {
    planner: CorePlanner,
    observation: Observation,
    answers: heapless::Vec<Option<Reply>, CTRAIL_MAX_REPLIES>,
}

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
/// The configuration is invalid: `simulations` 0, `depth` 0 or above 32,
/// a number that is not finite, an unknown profile or ablation bit.
pub const CTRAIL_ERR_CONFIG: i32 = -6;
/// [`ctrail_plan`] without a [`ctrail_recall`] for this cycle.
pub const CTRAIL_ERR_NO_RECALL: i32 = -7;

/// Ablation bit of [`CtrailConfig::ablation`]: `C_t` fixed at 1.
pub const CTRAIL_WITHOUT_TRUST: u8 = 1;
/// Ablation bit: UCB1 instead of trust-aware PUCT.
pub const CTRAIL_WITHOUT_DIRICHLET: u8 = 2;
/// Ablation bit: fresh trust only, no EMA.
pub const CTRAIL_WITHOUT_ADAPTIVE_UPDATE: u8 = 4;

/// The planner's configuration (96 bytes): the search, the trust and the
/// policy constants of SPEC §3–§8 and the RSS shield's switch (§11).
/// [`ctrail_config_default`] fills it with the core's defaults; change any
/// field after that.
#[repr(C)]
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct CtrailConfig {
    /// Simulations per plan `K` (SPEC §8), at least 1.
    pub simulations: u32,
    /// Cut-off depth in policy steps, 1 to 32.
    pub depth: u32,
    /// Discount `gamma`.
    pub gamma: f32,
    /// A simulation stops once `gamma^d < tau`.
    pub tau: f32,
    /// Prior weight `lambda` of PUCT.
    pub lambda: f32,
    /// Exploration constant of UCB1.
    pub c_uct: f32,
    /// Below this `C_t` the plan degrades to UCB1.
    pub trust_floor: f32,
    /// Entropy penalty `alpha_llm` of commonsense trust (SPEC §3).
    pub alpha_llm: f32,
    /// Weights `w1..w4` of speed, acceleration, heading and lane (SPEC §4).
    pub weights: [f32; 4],
    /// Acceleration sensitivity `lambda_acc` (SPEC §4).
    pub lambda_acc: f32,
    /// Speed normaliser `v_max`, m/s (SPEC §4).
    pub v_max: f32,
    /// Gate threshold `eta` (SPEC §5).
    pub eta: f32,
    /// Gate steepness `kappa` (SPEC §5).
    pub kappa: f32,
    /// Slowest decay `gamma_decay` (SPEC §6).
    pub gamma_decay: f32,
    /// Prior trust `c0` (SPEC §6).
    pub c0: f32,
    /// Reward sensitivity `kappa_r` (SPEC §6).
    pub kappa_r: f32,
    /// Floor `eps` of every action's share (SPEC §7).
    pub eps: f32,
    /// Trust sharpening `beta` (SPEC §7).
    pub beta: f32,
    /// EMA weight `gamma_diri` of the new Dirichlet target (SPEC §7).
    pub gamma_diri: f32,
    /// The SPEC v2 profile the other choices were taken from: 0 ctrail,
    /// 1 paper (what [`ctrail_config_for_profile`] was given).
    pub profile: u8,
    /// The prior `π` (SPEC §7): 0 the mean of `alpha`, 1 one Dirichlet draw.
    pub prior: u8,
    /// Ablation bits: [`CTRAIL_WITHOUT_TRUST`] | [`CTRAIL_WITHOUT_DIRICHLET`]
    /// | [`CTRAIL_WITHOUT_ADAPTIVE_UPDATE`].
    pub ablation: u8,
    /// PUCT's score (SPEC §8): 0 the trust blend, 1 the paper's.
    pub score: u8,
    /// The RSS shield at the root of every search (SPEC §11): 1 on (the
    /// ctrail profile's default), 0 off (paper's). Its distances keep
    /// SPEC's defaults, its veto rule the core's (`VetoRule::NoWorseThanSlower`).
    pub shield: u8,
    /// Frames per step of the search's random rollouts (issue 14's coarse
    /// rollout, `SearchConfig::rollout`): 0 exact (the default), `n` a
    /// rollout step integrated in `n` frames instead of 15; `n` at or
    /// above 15 is the exact step. The tree's own steps stay exact.
    pub rollout_frames: u8,
    /// Zero.
    pub reserved: [u8; 2],
}

/// The profile of code `code` (0 ctrail, 1 paper).
fn profile_of(code: u8) -> Option<Profile> {
    [Profile::Ctrail, Profile::Paper]
        .get(usize::from(code))
        .copied()
}

/// `value` when `on`, else 0.
const fn bit(on: bool, value: u8) -> u8 {
    if on { value } else { 0 }
}

impl CtrailConfig {
    /// The fields of the core's `config` and `ablation`.
    fn from_core(config: &Config, ablation: Ablation) -> Self {
        let (s, t, p) = (&config.search, &config.trust, &config.policy);
        CtrailConfig {
            simulations: s.simulations,
            depth: s.depth,
            gamma: s.gamma,
            tau: s.tau,
            lambda: s.lambda,
            c_uct: s.c_uct,
            trust_floor: s.trust_floor,
            alpha_llm: t.alpha_llm,
            weights: t.weights,
            lambda_acc: t.lambda_acc,
            v_max: t.v_max,
            eta: t.eta,
            kappa: t.kappa,
            gamma_decay: t.gamma_decay,
            c0: t.c0,
            kappa_r: t.kappa_r,
            eps: p.eps,
            beta: p.beta,
            gamma_diri: p.gamma_diri,
            profile: match config.profile {
                Profile::Ctrail => 0,
                Profile::Paper => 1,
            },
            prior: match p.prior {
                PriorRule::Mean => 0,
                PriorRule::Draw => 1,
            },
            ablation: bit(ablation.without_trust, CTRAIL_WITHOUT_TRUST)
                | bit(ablation.without_dirichlet, CTRAIL_WITHOUT_DIRICHLET)
                | bit(
                    ablation.without_adaptive_update,
                    CTRAIL_WITHOUT_ADAPTIVE_UPDATE,
                ),
            score: match s.score {
                ScoreRule::TrustBlend => 0,
                ScoreRule::Paper => 1,
            },
            shield: u8::from(config.shield.enabled),
            // A count past 255 steps exactly, as 255 does.
            rollout_frames: match s.rollout {
                Rollout::Exact => 0,
                Rollout::Coarse { frames } => u8::try_from(frames).unwrap_or(u8::MAX),
            },
            reserved: [0; 2],
        }
    }

    /// The core's configuration and ablation, or [`CTRAIL_ERR_CONFIG`].
    fn to_core(self) -> Result<(Config, Ablation), i32> {
        let floats = [
            self.gamma,
            self.tau,
            self.lambda,
            self.c_uct,
            self.trust_floor,
            self.alpha_llm,
            self.lambda_acc,
            self.v_max,
            self.eta,
            self.kappa,
            self.gamma_decay,
            self.c0,
            self.kappa_r,
            self.eps,
            self.beta,
            self.gamma_diri,
        ];
        let all_bits =
            CTRAIL_WITHOUT_TRUST | CTRAIL_WITHOUT_DIRICHLET | CTRAIL_WITHOUT_ADAPTIVE_UPDATE;
        let valid = self.simulations > 0
            && (1..=MAX_DEPTH as u32).contains(&self.depth)
            && floats.iter().chain(&self.weights).all(|v| v.is_finite())
            && self.ablation & !all_bits == 0
            && self.shield <= 1
            && self.reserved == [0; 2];
        let (Some(profile), Some(prior), Some(score)) = (
            profile_of(self.profile),
            [PriorRule::Mean, PriorRule::Draw].get(usize::from(self.prior)),
            [ScoreRule::TrustBlend, ScoreRule::Paper].get(usize::from(self.score)),
        ) else {
            return Err(CTRAIL_ERR_CONFIG);
        };
        if !valid {
            return Err(CTRAIL_ERR_CONFIG);
        }
        let mut c = Config::for_profile(profile);
        c.search.score = *score;
        c.policy.prior = *prior;
        c.search.simulations = self.simulations;
        c.search.depth = self.depth;
        c.search.gamma = self.gamma;
        c.search.tau = self.tau;
        c.search.lambda = self.lambda;
        c.search.c_uct = self.c_uct;
        c.search.trust_floor = self.trust_floor;
        c.trust.alpha_llm = self.alpha_llm;
        c.trust.weights = self.weights;
        c.trust.lambda_acc = self.lambda_acc;
        c.trust.v_max = self.v_max;
        c.trust.eta = self.eta;
        c.trust.kappa = self.kappa;
        c.trust.gamma_decay = self.gamma_decay;
        c.trust.c0 = self.c0;
        c.trust.kappa_r = self.kappa_r;
        c.policy.eps = self.eps;
        c.policy.beta = self.beta;
        c.policy.gamma_diri = self.gamma_diri;
        c.shield.enabled = self.shield == 1;
        c.search.rollout = match self.rollout_frames {
            0 => Rollout::Exact,
            frames => Rollout::Coarse {
                frames: u16::from(frames),
            },
        };
        let ablation = Ablation {
            without_trust: self.ablation & CTRAIL_WITHOUT_TRUST != 0,
            without_dirichlet: self.ablation & CTRAIL_WITHOUT_DIRICHLET != 0,
            without_adaptive_update: self.ablation & CTRAIL_WITHOUT_ADAPTIVE_UPDATE != 0,
        };
        Ok((c, ablation))
    }
}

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

/// One root action the RSS shield vetoed (24 bytes, SPEC §11): the
/// vehicle that caused it and that pair's gaps and safe distances after
/// the action, m.
#[repr(C)]
#[derive(Clone, Copy, Debug, Default, PartialEq)]
pub struct CtrailVeto {
    /// The vetoed action (as [`CtrailPlan::action`]).
    pub action: u8,
    /// 0 the action creates the danger, 1 it leaves an existing one worse
    /// than `SLOWER` would, 2 the ego collides with the vehicle within
    /// the step.
    pub reason: u8,
    /// Zero.
    pub reserved: [u8; 2],
    /// The vehicle.
    pub vehicle: u32,
    /// Longitudinal gap `|lon| - length`.
    pub gap_lon: f32,
    /// Safe longitudinal distance `d_lon`.
    pub d_lon: f32,
    /// Lateral gap `|lat| - width`.
    pub gap_lat: f32,
    /// Safe lateral distance `d_lat`.
    pub d_lat: f32,
}

/// A plan (264 bytes).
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
    /// The RSS shield (SPEC §11): 0 off, 1 on, 2 on and every offered
    /// action vetoed (the plan is `SLOWER`).
    pub shield: u8,
    /// How many of `vetoes` are filled.
    pub veto_count: u8,
    /// Zero.
    pub reserved: [u8; 2],
    /// The actions the shield vetoed, in action order.
    pub vetoes: [CtrailVeto; 5],
    /// Zero.
    pub reserved_tail: u32,
}

/// What a recall found (32 bytes).
#[repr(C)]
#[derive(Clone, Copy, Debug, Default, PartialEq)]
pub struct CtrailRecallReport {
    /// The planner's cycle number.
    pub cycle: u64,
    /// Scalar trust `C_t` (SPEC §6.6).
    pub c_t: f32,
    /// Mean fresh commonsense trust `c_llm` (SPEC §3).
    pub c_llm: f32,
    /// Feasibility of the majority action `c_kin` (SPEC §6.5).
    pub c_kin: f32,
    /// Replies taken (failed ones included).
    pub queries: u16,
    /// Replies that carried a valid action or relation.
    pub valid_answers: u16,
    /// The majority action, 255 when no reply named one.
    pub majority_action: u8,
    /// Zero.
    pub reserved: [u8; 7],
}

/// Bytes of storage a planner needs (the planner and one call's scratch).
#[unsafe(no_mangle)]
pub extern "C" fn ctrail_planner_size() -> usize {
    #[cfg(feature = "control-panic")]
    #[allow(clippy::indexing_slicing)]
    {
        // One reachable panic, for the control of `.ci/mcu.sh`: with
        // `panic-is-link-error` the firmware must then fail to link.
        let sizes = [size_of::<Slot>(); 2];
        return sizes[core::hint::black_box(2)];
    }
    #[cfg(not(feature = "control-panic"))]
    size_of::<Slot>()
}

/// The alignment a planner's storage needs.
#[unsafe(no_mangle)]
pub extern "C" fn ctrail_planner_align() -> usize {
    align_of::<Slot>()
}

/// The slot in `storage`, when it is large and aligned enough.
fn slot_at(storage: *mut c_void, size: usize) -> Result<*mut Slot, i32> {
    let p = storage.cast::<Slot>();
    if p.is_null() {
        return Err(CTRAIL_ERR_NULL);
    }
    if size < size_of::<Slot>() || !p.is_aligned() {
        return Err(CTRAIL_ERR_STORAGE);
    }
    Ok(p)
}

/// The slot a [`ctrail_planner_init`] placed in `storage`.
///
/// # Safety
/// As the calls that take `storage`: `size` bytes that an init filled and
/// that only this call uses.
unsafe fn slot<'a>(storage: *mut c_void, size: usize) -> Result<&'a mut Slot, i32> {
    let p = slot_at(storage, size)?;
    // SAFETY: non-null, aligned and large enough (checked); the caller
    // promises an initialised slot used by this call alone.
    Ok(unsafe { &mut *p })
}

/// Writes the core's defaults (profile ctrail) to `out`
/// (`CTRAIL_ERR_NULL` when it is null).
///
/// # Safety
/// `out` is null or points to room for one [`CtrailConfig`].
#[unsafe(no_mangle)]
pub unsafe extern "C" fn ctrail_config_default(out: *mut CtrailConfig) -> i32 {
    // SAFETY: the same contract.
    unsafe { ctrail_config_for_profile(0, out) }
}

/// Writes the defaults of SPEC v2 profile `profile` (0 ctrail, 1 paper)
/// to `out`: `CTRAIL_ERR_CONFIG` for another code, `CTRAIL_ERR_NULL` for
/// a null `out`.
///
/// # Safety
/// `out` is null or points to room for one [`CtrailConfig`].
#[unsafe(no_mangle)]
pub unsafe extern "C" fn ctrail_config_for_profile(profile: u8, out: *mut CtrailConfig) -> i32 {
    if out.is_null() || !out.is_aligned() {
        return CTRAIL_ERR_NULL;
    }
    let Some(profile) = profile_of(profile) else {
        return CTRAIL_ERR_CONFIG;
    };
    let config = CtrailConfig::from_core(&Config::for_profile(profile), Ablation::default());
    // SAFETY: non-null and aligned; the caller passes room for one config.
    unsafe { out.write(config) };
    CTRAIL_OK
}

/// Places a fresh planner with `config` (null: the defaults), seeded by
/// `seed`, into `storage` of `size` bytes: a new episode.
///
/// # Safety
/// `storage` is null or points to `size` writable bytes that nothing else
/// uses while the planner lives there; `config` is null or points to one
/// [`CtrailConfig`].
#[unsafe(no_mangle)]
pub unsafe extern "C" fn ctrail_planner_init_with(
    storage: *mut c_void,
    size: usize,
    config: *const CtrailConfig,
    seed: u64,
) -> i32 {
    let p = match slot_at(storage, size) {
        Ok(p) => p,
        Err(code) => return code,
    };
    if !config.is_aligned() {
        return CTRAIL_ERR_NULL;
    }
    // SAFETY: aligned; the caller passes one config or null.
    let (config, ablation) = match unsafe { config.as_ref() } {
        None => (Config::default(), Ablation::default()),
        Some(c) => match c.to_core() {
            Ok(pair) => pair,
            Err(code) => return code,
        },
    };
    // SAFETY: non-null, aligned and large enough (checked above); the
    // caller gives the memory to the planner. Field by field, so that no
    // whole slot is built on the stack first.
    unsafe {
        addr_of_mut!((*p).planner).write(CorePlanner::new(config, ablation, seed));
        addr_of_mut!((*p).observation).write(Observation::default());
        addr_of_mut!((*p).answers).write(heapless::Vec::new());
    }
    CTRAIL_OK
}

/// [`ctrail_planner_init_with`] the defaults.
///
/// # Safety
/// As [`ctrail_planner_init_with`].
#[unsafe(no_mangle)]
pub unsafe extern "C" fn ctrail_planner_init(storage: *mut c_void, size: usize, seed: u64) -> i32 {
    // SAFETY: the same contract.
    unsafe { ctrail_planner_init_with(storage, size, core::ptr::null(), seed) }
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

/// Converts `o` into `out` (the slot's, not a new one on the stack), or
/// [`CTRAIL_ERR_OBSERVATION`] (`out` then holds a part of it).
fn fill_observation(out: &mut Observation, o: &CtrailObservation) -> Result<(), i32> {
    let scenario = Scenario::ALL
        .get(usize::from(o.scenario))
        .copied()
        .ok_or(CTRAIL_ERR_OBSERVATION)?;
    let count = usize::try_from(o.neighbour_count).map_err(|_| CTRAIL_ERR_OBSERVATION)?;
    let given = o.neighbours.get(..count).ok_or(CTRAIL_ERR_OBSERVATION)?;
    out.sequence = o.sequence;
    out.time = o.time;
    out.road = RoadObservation {
        scenario,
        lanes: o.lanes,
        speed_limit: o.speed_limit,
        length: o.length,
    };
    out.ego = vehicle(&o.ego);
    out.neighbours.clear();
    for n in given {
        out.neighbours
            .push(vehicle(n))
            .map_err(|_| CTRAIL_ERR_OBSERVATION)?;
    }
    if out.is_finite() {
        Ok(())
    } else {
        Err(CTRAIL_ERR_OBSERVATION)
    }
}

/// The observation at `obs` converted into the slot's.
///
/// # Safety
/// `obs` is null or points to one observation.
unsafe fn take_observation(slot: &mut Slot, obs: *const CtrailObservation) -> Result<(), i32> {
    if !obs.is_aligned() {
        return Err(CTRAIL_ERR_NULL);
    }
    // SAFETY: aligned; the caller passes one observation or null.
    let o = unsafe { obs.as_ref() }.ok_or(CTRAIL_ERR_NULL)?;
    fill_observation(&mut slot.observation, o)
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
    if let Some(report) = &plan.shield {
        out.shield = if report.all_vetoed { 2 } else { 1 };
        // A report holds at most five vetoes.
        out.veto_count = u8::try_from(report.vetoes.len()).unwrap_or(u8::MAX);
        for (slot, v) in out.vetoes.iter_mut().zip(&report.vetoes) {
            *slot = CtrailVeto {
                action: v.action.index() as u8,
                reason: v.reason.code(),
                reserved: [0; 2],
                vehicle: v.vehicle,
                gap_lon: v.check.gap_lon,
                d_lon: v.check.d_lon,
                gap_lat: v.check.gap_lat,
                d_lat: v.check.d_lat,
            };
        }
    }
    out
}

/// Parses `count` replies at `replies` into the slot's answers (`None` for
/// a failed query or a reply that does not parse).
///
/// # Safety
/// `replies` points to `count` texts whose `bytes` point to `len` readable
/// bytes (or are null); it may be null when `count` is 0.
unsafe fn take_replies(
    slot: &mut Slot,
    replies: *const CtrailText,
    count: usize,
) -> Result<(), i32> {
    if count > CTRAIL_MAX_REPLIES {
        return Err(CTRAIL_ERR_TOO_MANY_REPLIES);
    }
    if count > 0 && (replies.is_null() || !replies.is_aligned()) {
        return Err(CTRAIL_ERR_NULL);
    }
    let obs = &slot.observation;
    // Pushed, not collected: heapless's `collect` panics when full.
    let mut ids: heapless::Vec<u32, CTRAIL_NEIGHBOURS> = heapless::Vec::new();
    for n in &obs.neighbours {
        let _ = ids.push(n.id);
    }
    slot.answers.clear();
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
        slot.answers
            .push(answer)
            .map_err(|_| CTRAIL_ERR_TOO_MANY_REPLIES)?;
    }
    Ok(())
}

/// The observation and the replies of a call into the slot.
///
/// # Safety
/// As [`take_observation`] and [`take_replies`].
unsafe fn take_inputs(
    slot: &mut Slot,
    obs: *const CtrailObservation,
    replies: *const CtrailText,
    count: usize,
) -> Result<(), i32> {
    // SAFETY: the caller's contract, passed on.
    unsafe {
        take_observation(slot, obs)?;
        take_replies(slot, replies, count)
    }
}

/// Update: the `[0, 1]` reward of the step that led to `obs` steers the
/// next recall's trust decay (SPEC §6.3); `obs` checks the ego's predicted
/// step. Call it before [`ctrail_recall`] on every cycle but an episode's
/// first.
///
/// # Safety
/// `planner` is storage of `size` bytes a [`ctrail_planner_init`] filled;
/// `obs` points to one observation. Null pointers are refused.
#[unsafe(no_mangle)]
pub unsafe extern "C" fn ctrail_update(
    planner: *mut c_void,
    size: usize,
    obs: *const CtrailObservation,
    reward: f32,
) -> i32 {
    // SAFETY: the caller's contract, passed on.
    let slot = match unsafe { slot(planner, size) } {
        Ok(s) => s,
        Err(code) => return code,
    };
    // SAFETY: the caller passes one observation or null.
    if let Err(code) = unsafe { take_observation(slot, obs) } {
        return code;
    }
    update(slot, reward)
}

fn update(slot: &mut Slot, reward: f32) -> i32 {
    match slot.planner.update(&slot.observation, reward) {
        Ok(_) => CTRAIL_OK,
        Err(_) => CTRAIL_ERR_OBSERVATION,
    }
}

/// Recall: parses `reply_count` replies to `obs` (each `len` bytes, `NULL`
/// for a query that failed) and turns them into trust and the Dirichlet
/// concentration (SPEC §3–§7). What it found goes to `out` when that is
/// not null.
///
/// # Safety
/// `planner` as for [`ctrail_update`]; `obs` points to one observation;
/// `replies` to `reply_count` texts whose `bytes` point to `len` readable
/// bytes (or are null); `out` is null or points to room for one result.
#[unsafe(no_mangle)]
pub unsafe extern "C" fn ctrail_recall(
    planner: *mut c_void,
    size: usize,
    obs: *const CtrailObservation,
    replies: *const CtrailText,
    reply_count: usize,
    out: *mut CtrailRecallReport,
) -> i32 {
    if !out.is_aligned() {
        return CTRAIL_ERR_NULL;
    }
    // SAFETY: the caller's contract, passed on.
    let slot = match unsafe { slot(planner, size) } {
        Ok(s) => s,
        Err(code) => return code,
    };
    // SAFETY: the caller passes one observation and `reply_count` replies.
    if let Err(code) = unsafe { take_inputs(slot, obs, replies, reply_count) } {
        return code;
    }
    match recall(slot) {
        Ok(report) => {
            // SAFETY: aligned (checked); null or room for one result.
            if let Some(out) = unsafe { out.as_mut() } {
                *out = report;
            }
            CTRAIL_OK
        }
        Err(code) => code,
    }
}

fn recall(slot: &mut Slot) -> Result<CtrailRecallReport, i32> {
    let report = slot
        .planner
        .recall(&slot.observation, &slot.answers)
        .map_err(|_| CTRAIL_ERR_PLANNER)?;
    Ok(CtrailRecallReport {
        cycle: report.cycle,
        c_t: report.c_t,
        c_llm: report.c_llm,
        c_kin: report.c_kin,
        queries: report.queries,
        valid_answers: report.valid_answers,
        majority_action: report.majority_action.map_or(u8::MAX, |a| a.index() as u8),
        reserved: [0; 7],
    })
}

/// Plan: draws the prior and searches (SPEC §7–§8) for the observation of
/// this cycle's [`ctrail_recall`]; the plan goes to `out`.
/// `deadline_missed` says the LLM did not answer in time (the plan then
/// degrades to UCB1, SPEC §8).
///
/// # Safety
/// `planner` as for [`ctrail_update`]; `out` points to room for one plan.
#[unsafe(no_mangle)]
pub unsafe extern "C" fn ctrail_plan(
    planner: *mut c_void,
    size: usize,
    deadline_missed: bool,
    out: *mut CtrailPlan,
) -> i32 {
    if out.is_null() || !out.is_aligned() {
        return CTRAIL_ERR_NULL;
    }
    // SAFETY: the caller's contract, passed on.
    let slot = match unsafe { slot(planner, size) } {
        Ok(s) => s,
        Err(code) => return code,
    };
    match slot.planner.plan(deadline_missed) {
        Ok(plan) => {
            // SAFETY: non-null and aligned; room for one plan.
            unsafe { out.write(c_plan(&plan)) };
            CTRAIL_OK
        }
        Err(PlanError::NoRecall) => CTRAIL_ERR_NO_RECALL,
        Err(_) => CTRAIL_ERR_PLANNER,
    }
}

/// One planning cycle in one call: [`ctrail_update`] with `reward` (NaN
/// on an episode's first cycle: no update), [`ctrail_recall`] and
/// [`ctrail_plan`]. The plan goes to `out`.
///
/// # Safety
/// As [`ctrail_recall`] and [`ctrail_plan`].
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
    if out.is_null() || !out.is_aligned() {
        return CTRAIL_ERR_NULL;
    }
    // SAFETY: the caller's contract, passed on.
    let slot = match unsafe { slot(planner, size) } {
        Ok(s) => s,
        Err(code) => return code,
    };
    // SAFETY: the caller passes one observation and `reply_count` replies.
    if let Err(code) = unsafe { take_inputs(slot, obs, replies, reply_count) } {
        return code;
    }
    if !reward.is_nan() {
        let status = update(slot, reward);
        if status != CTRAIL_OK {
            return status;
        }
    }
    if let Err(code) = recall(slot) {
        return code;
    }
    // SAFETY: as checked above.
    unsafe { ctrail_plan(planner, size, deadline_missed, out) }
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
        assert_eq!(size_of::<CtrailPlan>(), 264);
        assert_eq!(offset_of!(CtrailPlan, shield), 136);
        assert_eq!(offset_of!(CtrailPlan, vetoes), 140);
        assert_eq!(size_of::<CtrailVeto>(), 24);
        assert_eq!(offset_of!(CtrailVeto, vehicle), 4);
        assert_eq!(offset_of!(CtrailVeto, d_lat), 20);
        assert_eq!(offset_of!(CtrailPlan, c_t), 4);
        assert_eq!(offset_of!(CtrailPlan, visits), 28);
        assert_eq!(offset_of!(CtrailPlan, predicted), 68);
        assert_eq!(offset_of!(CtrailPlan, cycle), 128);
        assert_eq!(size_of::<CtrailPose>(), 12);
        assert_eq!(size_of::<CtrailConfig>(), 96);
        assert_eq!(offset_of!(CtrailConfig, shield), 92);
        assert_eq!(offset_of!(CtrailConfig, rollout_frames), 93);
        assert_eq!(offset_of!(CtrailConfig, weights), 32);
        assert_eq!(offset_of!(CtrailConfig, profile), 88);
        assert_eq!(size_of::<CtrailRecallReport>(), 32);
        assert_eq!(offset_of!(CtrailRecallReport, queries), 20);
        assert_eq!(offset_of!(CtrailRecallReport, majority_action), 24);
        assert_eq!(MAX_DEPTH, 32);
        assert_eq!(PREDICTED_STEPS, 5);
        assert_eq!(Action::COUNT, 5);
    }

    #[test]
    fn the_default_config_is_the_cores_and_survives_the_round_trip() {
        let mut c = CtrailConfig::from_core(&Config::default(), Ablation::default());
        assert_eq!(
            c.to_core().unwrap(),
            (Config::default(), Ablation::default())
        );
        c.simulations = 10;
        c.ablation = CTRAIL_WITHOUT_TRUST | CTRAIL_WITHOUT_ADAPTIVE_UPDATE;
        let (core, ablation) = c.to_core().unwrap();
        assert_eq!(core.search.simulations, 10);
        assert!(
            ablation.without_trust
                && !ablation.without_dirichlet
                && ablation.without_adaptive_update
        );
        assert_eq!(CtrailConfig::from_core(&core, ablation), c);
        let paper = Config::for_profile(Profile::Paper);
        let p = CtrailConfig::from_core(&paper, Ablation::default());
        assert_eq!((p.profile, p.prior, p.score, p.shield), (1, 1, 1, 0));
        assert_eq!(p.to_core().unwrap().0, paper);
        assert_eq!(c.shield, 1);
        let off = CtrailConfig { shield: 0, ..c };
        assert!(!off.to_core().unwrap().0.shield.enabled);
        assert_eq!(c.rollout_frames, 0);
        let coarse = CtrailConfig {
            rollout_frames: 5,
            ..c
        };
        let (core, ablation) = coarse.to_core().unwrap();
        assert_eq!(core.search.rollout, Rollout::Coarse { frames: 5 });
        assert_eq!(CtrailConfig::from_core(&core, ablation), coarse);
    }

    #[test]
    fn a_bad_config_is_refused() {
        let good = CtrailConfig::from_core(&Config::default(), Ablation::default());
        let bad = [
            CtrailConfig {
                simulations: 0,
                ..good
            },
            CtrailConfig { depth: 0, ..good },
            CtrailConfig { depth: 33, ..good },
            CtrailConfig {
                eta: f32::NAN,
                ..good
            },
            CtrailConfig {
                weights: [0.25, f32::INFINITY, 0.25, 0.25],
                ..good
            },
            CtrailConfig { profile: 2, ..good },
            CtrailConfig { prior: 2, ..good },
            CtrailConfig { score: 2, ..good },
            CtrailConfig {
                ablation: 8,
                ..good
            },
            CtrailConfig { shield: 2, ..good },
            CtrailConfig {
                reserved: [0, 1],
                ..good
            },
        ];
        for c in bad {
            assert_eq!(c.to_core().err(), Some(CTRAIL_ERR_CONFIG), "{c:?}");
        }
    }
}
