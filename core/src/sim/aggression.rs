//! Aggressive drivers: the NPCs of the paper's robustness test ("30 % of
//! NPC vehicles perform sudden cut-ins within 2 time steps at < 15 m
//! distance", §V, *Robustness to Aggressive Driving*). highway-env has no
//! such behaviour; this module is ctrail's reading of that sentence.
//!
//! An aggressive vehicle is an `IDMVehicle` whose [`CutIn`] state is
//! [`CutIn::Armed`]. While armed it drives as any other (IDM and MOBIL).
//! It **triggers** when, on a frame of its decision, all of this holds:
//! - it is not changing lane and moves at 1 m/s or more (MOBIL's own bar);
//! - the target (the ego) is on a lane beside its own, on the same road,
//!   that it can change into ([`Lane::is_reachable_from`](super::Lane::is_reachable_from)),
//!   and neither has crashed;
//! - along the target's lane it is ahead of the target by at least
//!   [`CutInParams::min_ahead`] (one vehicle length by default: no side
//!   overlap) and by less than [`CutInParams::max_gap`] (15 m), centre to
//!   centre (highway-env's `lane_distance_to`, the `d` of IDM).
//!
//! Then it takes the target's lane as its target lane at once, without
//! MOBIL's safety or gain criteria, and resets its lane-change timer as a
//! MOBIL decision does ([`CutIn::Cutting`]). It enters the lane when its
//! current lane (the closest one) becomes the target's; it is then
//! [`CutIn::Done`] and drives as a calm vehicle from there on, so every
//! aggressive vehicle cuts in at most once. A cut-in that has not entered
//! the lane within [`CutInParams::within`] seconds (2 policy steps) is
//! given up, also as `Done`. The target speed is left alone: a slower
//! vehicle cutting in makes the target brake, a faster one pulls away.
//!
//! Which vehicles are aggressive is drawn once, at spawn, by
//! [`make_aggressive`]: exactly [`aggressive_count`] of the IDM vehicles
//! (the share of their number rounded to the nearest integer, halves up),
//! uniformly without replacement from a caller's [`Uniform`].

use super::kinematics::{Driver, LENGTH, Vehicle};
use super::road::{LaneId, Others, RoadNetwork};
use super::scenario::Uniform;
use super::{SimError, World};
use crate::math::{abs, floor};
use serde::{Deserialize, Serialize};

/// Where an IDM vehicle stands with respect to cutting in.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq, Serialize, Deserialize)]
pub enum CutIn {
    /// A calm driver, never cutting in (every highway-env vehicle).
    #[default]
    Calm,
    /// Aggressive, waiting for the trigger.
    Armed,
    /// Changing into the target's lane, MOBIL suspended.
    Cutting,
    /// Has cut in, or given up: calm from now on.
    Done,
}

/// How aggressive vehicles cut in (m, s), set on the world
/// ([`SimConfig::cut_in`](super::SimConfig)).
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
pub struct CutInParams {
    /// Identifier of the vehicle cut in front of (the ego's).
    pub target: u32,
    /// Least lead over the target that triggers a cut-in (m, centre to centre).
    pub min_ahead: f32,
    /// Lead over the target below which a cut-in triggers (m, centre to centre).
    pub max_gap: f32,
    /// Time after the trigger within which the lane must be entered (s).
    pub within: f32,
}

impl CutInParams {
    /// Whether every bound is finite and `0 <= min_ahead < max_gap`, `within > 0`.
    #[must_use]
    pub fn is_valid(&self) -> bool {
        self.min_ahead.is_finite()
            && self.max_gap.is_finite()
            && self.within.is_finite()
            && 0.0 <= self.min_ahead
            && self.min_ahead < self.max_gap
            && self.within > 0.0
    }
}

/// The aggressive-NPC option of a scene (the paper's robustness test).
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
#[serde(default)]
pub struct AggressiveConfig {
    /// Share of the IDM vehicles that are aggressive, in `[0, 1]` (0.3).
    pub share: f32,
    /// See [`CutInParams::min_ahead`] (m) (one vehicle length, 5).
    pub min_ahead: f32,
    /// See [`CutInParams::max_gap`] (m) (15).
    pub max_gap: f32,
    /// Policy steps within which a cut-in enters the lane (2).
    pub within_steps: f32,
}

impl AggressiveConfig {
    /// The paper's setting: 30 % of the NPCs, under 15 m, within 2 steps.
    pub const PAPER: Self = Self {
        share: 0.3,
        min_ahead: LENGTH,
        max_gap: 15.0,
        within_steps: 2.0,
    };

    /// [`AggressiveConfig::PAPER`] with another share.
    #[must_use]
    pub const fn with_share(share: f32) -> Self {
        Self {
            share,
            ..Self::PAPER
        }
    }
}

impl Default for AggressiveConfig {
    fn default() -> Self {
        Self::PAPER
    }
}

/// How many of `npcs` vehicles a `share` makes aggressive: `share * npcs`
/// rounded to the nearest integer, halves up (15 NPCs at 30 %: 4.5, so 5;
/// 4 at 30 %: 1). `None` for a share outside `[0, 1]`.
#[must_use]
pub fn aggressive_count(share: f32, npcs: usize) -> Option<usize> {
    if !(0.0..=1.0).contains(&share) {
        return None;
    }
    // A float-to-integer `as` saturates; `k` is an integer in `[0, npcs]`.
    let k = floor(share * npcs as f32 + 0.5) as usize;
    Some(k.min(npcs))
}

/// Makes [`aggressive_count`] of the world's IDM vehicles aggressive, drawn
/// uniformly without replacement from `rng` (a partial Fisher–Yates
/// shuffle of their ranks), with the ego as target; returns how many.
/// Fails without an ego, on an invalid setting, or on a share outside `[0, 1]`.
pub fn make_aggressive<const N: usize, const L: usize>(
    world: &mut World<N, L>,
    config: &AggressiveConfig,
    rng: &mut impl Uniform,
) -> Result<usize, SimError> {
    let target = world.ego().ok_or(SimError::NoEgo)?.id;
    let frequency = f32::from(world.config().policy_frequency.max(1));
    let params = CutInParams {
        target,
        min_ahead: config.min_ahead,
        max_gap: config.max_gap,
        within: config.within_steps / frequency,
    };
    if !params.is_valid() {
        return Err(SimError::InvalidParameter);
    }
    let mut ranks = [0u8; N];
    let mut npcs = 0usize;
    for (k, v) in world.vehicles().iter().enumerate() {
        if let (Driver::Idm(_), Some(slot), Ok(k)) =
            (v.driver, ranks.get_mut(npcs), u8::try_from(k))
        {
            *slot = k;
            npcs += 1;
        }
    }
    let count = aggressive_count(config.share, npcs).ok_or(SimError::InvalidParameter)?;
    let ranks = ranks.get_mut(..npcs).unwrap_or(&mut []);
    for i in 0..count {
        let left = u8::try_from(npcs - i).map_err(|_| SimError::CapacityFull)?;
        let j = i + usize::from(rng.below(left));
        ranks.swap(i, j.min(npcs - 1));
    }
    world.set_cut_in(Some(params))?;
    for &k in ranks.iter().take(count) {
        world.arm_cut_in(usize::from(k))?;
    }
    Ok(count)
}

/// `other`'s lead over `target` (m, centre to centre along `target`'s
/// lane) when `other` is on `target`'s lane and ahead of it: the quantity
/// a cut-in must bring under [`CutInParams::max_gap`].
#[must_use]
pub fn lead_in_lane<const L: usize>(
    net: &RoadNetwork<L>,
    target: &Vehicle,
    other: &Vehicle,
) -> Option<f32> {
    if other.lane != target.lane {
        return None;
    }
    let lead = lead_along(net, target, other)?;
    (lead > 0.0).then_some(lead)
}

/// `other`'s abscissa minus `target`'s on `target`'s lane (m).
fn lead_along<const L: usize>(
    net: &RoadNetwork<L>,
    target: &Vehicle,
    other: &Vehicle,
) -> Option<f32> {
    let lane = net.lane(target.lane)?;
    Some(lane.local_coordinates(other.point()).0 - lane.local_coordinates(target.point()).0)
}

/// The cut-in decision of vehicle `me` on this frame, before MOBIL's: an
/// armed vehicle that triggers takes the target's lane and resets its
/// timer; a cutting one finishes (in the lane, or out of time). Returns
/// whether MOBIL is suspended on this frame (a cut-in under way).
pub fn cut_in_policy<const L: usize>(
    net: &RoadNetwork<L>,
    others: &Others<'_>,
    params: &CutInParams,
    me: &mut Vehicle,
) -> bool {
    let Driver::Idm(state) = me.driver else {
        return false;
    };
    let next = match state.cut_in {
        CutIn::Calm | CutIn::Done => return false,
        CutIn::Armed => match trigger(net, others, params, me) {
            Some(lane) => {
                me.target_lane = lane;
                CutIn::Cutting
            }
            None => return false,
        },
        CutIn::Cutting => {
            if me.lane == me.target_lane || state.timer > f64::from(params.within) {
                CutIn::Done
            } else {
                return true;
            }
        }
    };
    if let Driver::Idm(s) = &mut me.driver {
        if next == CutIn::Cutting {
            s.timer = 0.0;
        }
        s.cut_in = next;
    }
    next == CutIn::Cutting
}

/// The target's lane when `me` is placed to cut in front of the target
/// (see the [module docs](self)).
fn trigger<const L: usize>(
    net: &RoadNetwork<L>,
    others: &Others<'_>,
    params: &CutInParams,
    me: &Vehicle,
) -> Option<LaneId> {
    if me.lane != me.target_lane || abs(me.speed) < 1.0 {
        return None;
    }
    let (_, target) = others.iter().find(|(_, v)| v.id == params.target)?;
    if target.crashed || !net.side_lanes(target.lane).contains(&Some(me.lane)) {
        return None;
    }
    if !net
        .lane(target.lane)
        .is_some_and(|l| l.is_reachable_from(me.point()))
    {
        return None;
    }
    let lead = lead_along(net, target, me)?;
    (params.min_ahead <= lead && lead < params.max_gap).then_some(target.lane)
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::Action;
    use crate::observation::Scenario;
    use crate::sim::planning::reference_world;
    use crate::sim::setup::{SceneConfig, spawn_scene};

    /// What one episode of an IDM-driven ego met, measured from the states
    /// frame by frame (not from the world's own bookkeeping).
    #[derive(Default, Debug)]
    struct Tally {
        npcs: usize,
        aggressive: usize,
        /// Aggressive vehicles seen switching to `Cutting`.
        triggers: usize,
        /// Of those, how many entered the ego's lane ahead of it with a
        /// lead under 15 m within 2 policy steps (30 frames) of the trigger.
        cut_ins: usize,
        /// The ego crashed.
        crashed: bool,
        /// Frames on which the ego braked at 5 m/s² or more (IDM's
        /// comfortable deceleration `b`).
        hard_brakes: usize,
    }

    fn state(v: &Vehicle) -> CutIn {
        match v.driver {
            Driver::Idm(s) => s.cut_in,
            Driver::Mdp(_) => CutIn::Calm,
        }
    }

    /// `steps` policy steps of `scene` on highway seed `seed`, the ego on
    /// highway-env's IDM driver (the SPEC §9 reference driver).
    fn episode(scene: &SceneConfig, seed: u64, steps: u32) -> Tally {
        let world: World = spawn_scene(Scenario::Highway, scene, seed).unwrap();
        let ego_id = world.ego().unwrap().id;
        let mut t = Tally {
            npcs: world.vehicles().len() - 1,
            aggressive: world
                .vehicles()
                .iter()
                .filter(|v| state(v) == CutIn::Armed)
                .count(),
            ..Tally::default()
        };
        let mut w = reference_world(&world).unwrap();
        let frames_per_step = u32::from(w.config().frames_per_step());
        let mut triggered: Vec<(u32, u32, bool)> = Vec::new();
        for frame in 0..steps * frames_per_step {
            w.idle_frame();
            let ego = *w.vehicles().iter().find(|v| v.id == ego_id).unwrap();
            t.hard_brakes += usize::from(ego.action.acceleration <= -5.0);
            for v in w.vehicles() {
                if state(v) == CutIn::Cutting && !triggered.iter().any(|e| e.0 == v.id) {
                    triggered.push((v.id, frame, false));
                }
                if let Some(e) = triggered.iter_mut().find(|e| e.0 == v.id)
                    && !e.2
                    && frame - e.1 <= 2 * frames_per_step
                    && lead_in_lane(w.road(), &ego, v).is_some_and(|lead| lead < 15.0)
                {
                    e.2 = true;
                }
            }
            if ego.crashed {
                t.crashed = true;
                break;
            }
        }
        t.triggers = triggered.len();
        t.cut_ins = triggered.iter().filter(|e| e.2).count();
        t
    }

    #[test]
    fn aggressive_npcs_cut_in_and_the_ego_pays_for_it() {
        const SEEDS: u64 = 300;
        let calm = SceneConfig::SEEN;
        let aggressive = SceneConfig::SEEN.with_aggressive(0.3);
        let (mut npcs, mut chosen, mut triggers, mut cut_ins) = (0, 0, 0, 0);
        let (mut crashes, mut calm_crashes, mut brakes, mut calm_brakes) = (0, 0, 0, 0);
        for seed in 0..SEEDS {
            let a = episode(&aggressive, seed, 20);
            let c = episode(&calm, seed, 20);
            // 30 % of 15 NPCs is 4.5, rounded up to 5 in every scene.
            assert_eq!((a.npcs, a.aggressive), (15, 5), "seed {seed}");
            assert_eq!((c.aggressive, c.triggers), (0, 0), "seed {seed}");
            npcs += a.npcs;
            chosen += a.aggressive;
            triggers += a.triggers;
            cut_ins += a.cut_ins;
            crashes += usize::from(a.crashed);
            calm_crashes += usize::from(c.crashed);
            brakes += a.hard_brakes;
            calm_brakes += c.hard_brakes;
        }
        let share = chosen as f32 / npcs as f32;
        eprintln!(
            "{SEEDS} seeds: {chosen} of {npcs} NPCs aggressive, {triggers} triggers, \
             {cut_ins} cut-ins; ego crashes {crashes} (calm {calm_crashes}), \
             hard-brake frames {brakes} (calm {calm_brakes})"
        );
        assert!((0.3..0.34).contains(&share), "{share}");
        // Cut-ins happen, and nearly every trigger becomes one.
        assert!(triggers >= 100, "{triggers} triggers");
        assert!(cut_ins * 10 >= triggers * 9, "{cut_ins} of {triggers}");
        // The IDM ego crashes several times as often, and brakes harder more often.
        assert!(
            crashes >= 3 * calm_crashes.max(3),
            "{crashes} vs {calm_crashes}"
        );
        assert!(brakes * 10 >= calm_brakes * 12, "{brakes} vs {calm_brakes}");
    }

    #[test]
    fn a_seed_reproduces_the_aggressive_scene_bit_for_bit() {
        let scene = SceneConfig::UNSEEN.with_aggressive(0.3);
        let armed = |w: &World| -> Vec<u32> {
            w.vehicles()
                .iter()
                .filter(|v| state(v) != CutIn::Calm)
                .map(|v| v.id)
                .collect()
        };
        let mut picks = std::collections::BTreeSet::new();
        for seed in 0..20 {
            let mut a: World = spawn_scene(Scenario::Highway, &scene, seed).unwrap();
            let mut b: World = spawn_scene(Scenario::Highway, &scene, seed).unwrap();
            assert_eq!(armed(&a).len(), 6);
            picks.insert(armed(&a));
            for k in 0..20 {
                let act = Action::ALL[k % Action::ALL.len()];
                assert_eq!(a.step(act), b.step(act));
            }
            assert_eq!(a, b);
        }
        // The draw depends on the seed.
        assert!(picks.len() >= 15, "{}", picks.len());
    }

    #[test]
    fn the_traffic_is_the_same_with_and_without_the_option() {
        for scenario in Scenario::ALL {
            for seed in 0..10 {
                let calm: World = spawn_scene(scenario, &SceneConfig::SEEN, seed).unwrap();
                let none = SceneConfig::SEEN.with_aggressive(0.0);
                let mut zero: World = spawn_scene(scenario, &none, seed).unwrap();
                assert_eq!(zero.vehicles(), calm.vehicles(), "{scenario:?} {seed}");
                // Cut-in parameters but no aggressive vehicle: highway-env's traffic.
                let mut calm = calm;
                for _ in 0..10 {
                    assert_eq!(zero.step(Action::Idle), calm.step(Action::Idle));
                }
                assert_eq!(zero.vehicles(), calm.vehicles(), "{scenario:?} {seed}");
            }
        }
    }

    #[test]
    fn the_planned_ego_is_cut_in_on_too() {
        let scene = SceneConfig::SEEN.with_aggressive(0.3);
        let mut cut_ins = std::collections::BTreeSet::new();
        for seed in 0..100u64 {
            let mut w: World = spawn_scene(Scenario::Highway, &scene, seed).unwrap();
            for _ in 0..20 {
                let out = w.step(Action::Idle).unwrap();
                let ego = *w.ego().unwrap();
                let ahead = w
                    .vehicles()
                    .iter()
                    .filter(|v| state(v) == CutIn::Done)
                    .filter(|v| lead_in_lane(w.road(), &ego, v).is_some_and(|l| l < 15.0));
                cut_ins.extend(ahead.map(|v| (seed, v.id)));
                if out.terminated {
                    break;
                }
            }
        }
        assert!(cut_ins.len() >= 20, "{}", cut_ins.len());
    }

    #[test]
    fn bad_settings_are_refused() {
        let mut w: World = spawn_scene(Scenario::Highway, &SceneConfig::SEEN, 1).unwrap();
        let mut rng = || 0.5f32;
        let bad = [
            AggressiveConfig::with_share(1.5),
            AggressiveConfig {
                max_gap: 2.0,
                ..AggressiveConfig::PAPER
            },
            AggressiveConfig {
                within_steps: f32::NAN,
                ..AggressiveConfig::PAPER
            },
        ];
        for config in bad {
            assert_eq!(
                make_aggressive(&mut w, &config, &mut rng),
                Err(SimError::InvalidParameter)
            );
        }
        let ego = w.ego_index().unwrap();
        assert_eq!(w.arm_cut_in(ego), Err(SimError::InvalidParameter));
        assert_eq!(w.arm_cut_in(99), Err(SimError::InvalidParameter));
        assert_eq!(
            make_aggressive(&mut w, &AggressiveConfig::PAPER, &mut rng),
            Ok(5)
        );
    }

    #[test]
    fn the_share_rounds_to_the_nearest_count_halves_up() {
        assert_eq!(aggressive_count(0.3, 15), Some(5));
        assert_eq!(aggressive_count(0.3, 20), Some(6));
        assert_eq!(aggressive_count(0.3, 4), Some(1));
        assert_eq!(aggressive_count(0.3, 1), Some(0));
        assert_eq!(aggressive_count(0.0, 15), Some(0));
        assert_eq!(aggressive_count(1.0, 15), Some(15));
        assert_eq!(aggressive_count(0.5, 3), Some(2));
        assert_eq!(aggressive_count(1.5, 3), None);
        assert_eq!(aggressive_count(f32::NAN, 3), None);
    }
}
