//! The RSS safety shield at the root of each cycle's search (SPEC §11):
//! which of the actions the scene offers would take the ego into a
//! situation RSS calls dangerous ([`crate::rss`]), so that the search
//! never picks one, and `SLOWER`, RSS's proper response, when all would.
//!
//! For each offered action the shield forks the world model into the
//! planner's scratch model and steps it once (the one-step prediction
//! SPEC §6.5 also makes), then compares every vehicle's predicted pair
//! with the ego against the observed one. An action is vetoed when it
//! makes some vehicle dangerous that was not, or leaves an existing
//! danger's longitudinal margin `gap_lon - d_lon` smaller than `SLOWER`
//! would. `SLOWER` is stepped first: its margins for the vehicles already
//! dangerous are kept (at most `K` of them), so no second world is held.
//!
//! SPEC §11 takes `SLOWER` for RSS's proper response, a brake. In
//! highway-env's action space it is not always one: the ego's lowest
//! target speed is 20 m/s, and there `SLOWER` keeps the speed, as `IDLE`
//! does. Behind a slower car the literal rule then vetoes the one way out
//! (a lane change that "creates" a milder danger with the car in the next
//! lane) and keeps the ego closing in on the car ahead: measured on the
//! goals' highway cells, C-TRAIL crashed in 28 of 100 episodes with the
//! literal rule and 6 without the shield (`docs/behaviour.md`). So the
//! default rule, [`VetoRule::NoWorseThanSlower`], vetoes an action SPEC's
//! rule vetoes only when it also leaves the ego's worst longitudinal
//! margin (over every vehicle in danger after it) below what `SLOWER`
//! leaves: while braking is safe, SPEC's rule exactly; when braking is no
//! way out either, the least dangerous of the actions stays open.
//! [`VetoRule::Literal`] is SPEC's text.
//!
//! SPEC §11 judges the predicted state at the step's end. Vehicles that
//! collide slide on, and can end the step past each other, where the
//! pair's distances look safe (traced: the ego's lane change hit a car
//! braking in the next lane, ended 5.7 m ahead of it, and was the one
//! action the shield left). So a predicted collision of the ego vetoes
//! the action ([`VetoReason::Collides`]) under either rule, and the
//! vehicle it hit is judged whatever its heading.
//!
//! The search's own first expansions cannot serve as these predictions:
//! the tree is open loop and keeps no states (each simulation re-runs the
//! model from the root), and the set of root actions must be fixed before
//! its first selection. So the shield costs one fork and one policy step
//! per offered action, measured in the README's shield section.

use crate::config::Profile;
use crate::mcts::WorldModel;
use crate::rss::{self, RssCheck, RssConfig, RssError, RssState};
use crate::{Action, ActionSet, VehicleId};
use core::fmt;
use postcard::experimental::max_size::MaxSize;
use serde::{Deserialize, Serialize};

/// Whether the shield runs, and its RSS parameters (SPEC §11).
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
#[serde(default)]
pub struct ShieldConfig {
    /// Run the shield at every root (on in the `ctrail` profile, off in `paper`).
    pub enabled: bool,
    /// The distances' parameters.
    pub rss: RssConfig,
    /// Which veto rule (the module's documentation says why two).
    pub rule: VetoRule,
    /// Only vehicles whose heading is within this of the ego's (rad) are
    /// judged: SPEC §11's distances are for traffic going the same way
    /// (SPEC is silent on crossing traffic; π/4 by default).
    pub same_direction: f32,
}

/// The veto rule of the shield.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq, Serialize, Deserialize)]
pub enum VetoRule {
    /// SPEC §11 to the letter: an action that creates a danger, or leaves
    /// an existing one's margin smaller than `SLOWER` would, is vetoed.
    Literal,
    /// SPEC §11's veto, kept only when the action also leaves the ego's
    /// worst longitudinal margin `gap_lon - d_lon` (over every vehicle
    /// dangerous after it) smaller than after `SLOWER`: when braking
    /// resolves every danger this is the literal rule; when it does not
    /// (`SLOWER` at the lowest target speed keeps the speed), an action no
    /// more dangerous than it stays open.
    #[default]
    NoWorseThanSlower,
    /// SPEC §11's veto while `SLOWER` leaves no vehicle dangerous (RSS's
    /// proper response is there); when braking is itself dangerous only
    /// a predicted collision vetoes, and the search chooses among the rest.
    WhileBrakingIsSafe,
}

impl VetoRule {
    /// Whether SPEC §11's veto of `action` for `reason`, the action leaving
    /// the ego's worst margin at `margin` and `SLOWER` at `braking`, stands
    /// under this rule. A predicted collision always does.
    fn keeps(self, action: Action, reason: VetoReason, margin: f32, braking: f32) -> bool {
        reason == VetoReason::Collides
            || match self {
                VetoRule::Literal => true,
                // SLOWER is the rule's yardstick: its own veto is SPEC's.
                VetoRule::NoWorseThanSlower => action == Action::Slower || margin < braking,
                VetoRule::WhileBrakingIsSafe => braking == f32::INFINITY,
            }
    }
}

impl ShieldConfig {
    /// On in the `ctrail` profile, off in `paper` (the paper has no safety
    /// layer), with SPEC's RSS defaults either way.
    #[must_use]
    pub fn for_profile(profile: Profile) -> Self {
        ShieldConfig {
            enabled: profile == Profile::Ctrail,
            rss: RssConfig::default(),
            rule: VetoRule::default(),
            same_direction: core::f32::consts::FRAC_PI_4,
        }
    }
}

impl Default for ShieldConfig {
    fn default() -> Self {
        Self::for_profile(Profile::Ctrail)
    }
}

/// What the shield reads of a world model: the vehicles' RSS states.
pub trait RssView {
    /// The ego's state.
    fn ego_rss(&self) -> RssState;
    /// Calls `visit` with the id and state of every vehicle but the ego.
    fn for_each_other_rss<F: FnMut(VehicleId, RssState)>(&self, visit: F);
    /// The vehicle the ego has collided with in this state, if it has.
    /// A predicted collision is dangerous whatever the distances after
    /// it: vehicles that hit slide on, and can end the step past each
    /// other, outside RSS's distances.
    fn ego_collided_with(&self) -> Option<VehicleId>;
}

/// Why the shield could not judge a root.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum ShieldError {
    /// Its parameters or a vehicle's state ([`RssError`]).
    Rss(RssError),
    /// More vehicles are dangerous in the observed state than the shield
    /// keeps margins for (its `K`, the planner's neighbour capacity).
    TooManyDangers,
    /// `same_direction` is negative or not finite.
    BadDirection,
}

impl From<RssError> for ShieldError {
    fn from(e: RssError) -> Self {
        ShieldError::Rss(e)
    }
}

impl fmt::Display for ShieldError {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        match self {
            ShieldError::Rss(e) => write!(f, "{e}"),
            ShieldError::TooManyDangers => {
                f.write_str("more vehicles in RSS danger than the shield keeps")
            }
            ShieldError::BadDirection => {
                f.write_str("same_direction must be a finite angle of at least 0")
            }
        }
    }
}

/// Why an action was vetoed (SPEC §11).
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize, Deserialize, MaxSize)]
pub enum VetoReason {
    /// The vehicle is dangerous after the action and was not before.
    Creates,
    /// It was dangerous and the action leaves its `gap_lon - d_lon`
    /// smaller than `SLOWER` would.
    Worsens,
    /// The ego collides with it within the action's step. The check is
    /// of the state after the impact, whose gaps can look safe (the pair
    /// slid past each other), so the collision itself is the danger;
    /// vetoed under either [`VetoRule`].
    Collides,
}

impl VetoReason {
    /// Its code in the wire and C layouts (`PlanMsg`'s `VetoMsg`, the C
    /// ABI's `ctrail_veto`): 0 creates, 1 worsens, 2 collides.
    #[must_use]
    pub const fn code(self) -> u8 {
        match self {
            VetoReason::Creates => 0,
            VetoReason::Worsens => 1,
            VetoReason::Collides => 2,
        }
    }

    /// The reason of `code` ([`VetoReason::code`]), `None` for another.
    #[must_use]
    pub const fn from_code(code: u8) -> Option<Self> {
        match code {
            0 => Some(VetoReason::Creates),
            1 => Some(VetoReason::Worsens),
            2 => Some(VetoReason::Collides),
            _ => None,
        }
    }

    /// The name used in logs and JSON.
    #[must_use]
    pub const fn name(self) -> &'static str {
        match self {
            VetoReason::Creates => "creates",
            VetoReason::Worsens => "worsens",
            VetoReason::Collides => "collides",
        }
    }
}

/// One vetoed action, the vehicle that caused it, and that pair's gaps and
/// distances in the predicted state (m).
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize, MaxSize)]
pub struct Veto {
    /// The vetoed action.
    pub action: Action,
    /// The vehicle (of the dangerous ones, the one with the smallest
    /// longitudinal margin).
    pub vehicle: VehicleId,
    /// Which rule vetoed it.
    pub reason: VetoReason,
    /// `gap_lon`, `d_lon`, `gap_lat`, `d_lat` after the action.
    pub check: RssCheck,
}

/// What the shield decided at one root.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize, MaxSize)]
pub struct ShieldReport {
    /// Every vetoed action, in SPEC §1 index order.
    pub vetoes: heapless::Vec<Veto, { Action::COUNT }>,
    /// Every offered action was vetoed (the plan is `SLOWER`).
    pub all_vetoed: bool,
}

impl ShieldReport {
    /// The root actions the search may take of those `offered`: the ones
    /// not vetoed, or `SLOWER` alone when every one was.
    #[must_use]
    pub fn allowed(&self, offered: ActionSet) -> ActionSet {
        if self.all_vetoed {
            return ActionSet::of(&[Action::Slower]);
        }
        self.vetoes
            .iter()
            .fold(offered, |set, v| set.without(v.action))
    }

    /// Whether `action` was vetoed.
    #[must_use]
    pub fn vetoed(&self, action: Action) -> bool {
        self.vetoes.iter().any(|v| v.action == action)
    }
}

/// A vehicle dangerous in the observed state, and its longitudinal
/// margin after `SLOWER` (`None`: not in that prediction).
type Danger = (VehicleId, Option<f32>);

/// The shield's veto over the actions `root` offers (SPEC §11) under
/// `config.rule`, forking `root` into `scratch` (overwritten) for each
/// prediction and judging only the vehicles heading the ego's way
/// ([`ShieldConfig::same_direction`]). `K` bounds the vehicles already
/// dangerous in the observed state.
pub fn shield<M: WorldModel + RssView, const K: usize>(
    root: &M,
    scratch: &mut M,
    config: &ShieldConfig,
) -> Result<ShieldReport, ShieldError> {
    let (rss, within) = (&config.rss, config.same_direction);
    rss.validate()?;
    if !(within.is_finite() && within >= 0.0) {
        return Err(ShieldError::BadDirection);
    }
    let mut dangers = observed_dangers::<_, K>(&SameDirection::of(root, within), rss)?;
    scratch.clone_from(root);
    scratch.step(Action::Slower);
    let braked = SameDirection::of(&*scratch, within);
    let hit = braked.ego_collided_with();
    for (id, margin) in &mut dangers {
        *margin = pair_of(&braked, *id, rss)?.map(|c| margin_of(hit, *id, &c));
    }
    let (braking, braking_margin) = worst_danger(&braked, Action::Slower, &dangers, rss)?;
    let offered = root.actions().or_all();
    let mut vetoes = heapless::Vec::new();
    for action in offered.iter() {
        let (verdict, margin) = if action == Action::Slower {
            (braking, braking_margin)
        } else {
            scratch.clone_from(root);
            scratch.step(action);
            let predicted = SameDirection::of(&*scratch, within);
            worst_danger(&predicted, action, &dangers, rss)?
        };
        let verdict = verdict
            .filter(|(_, reason, _)| config.rule.keeps(action, *reason, margin, braking_margin));
        if let Some((vehicle, reason, check)) = verdict {
            // One veto per action at most, and at most COUNT actions.
            let _ = vetoes.push(Veto {
                action,
                vehicle,
                reason,
                check,
            });
        }
    }
    let all_vetoed = vetoes.len() == offered.len();
    Ok(ShieldReport { vetoes, all_vetoed })
}

/// A model's RSS view with only the vehicles whose heading is within
/// `within` (rad) of the ego's: SPEC §11's distances are for vehicles
/// driving the same way (one behind the other, or side by side), so a car
/// crossing the ego's path on a roundabout's ring or at an intersection is
/// outside them (its lateral "velocity" gave `d_lat` of 153 m on the
/// roundabout, and every action was vetoed).
/// The vehicle the ego hit is judged whatever its heading.
struct SameDirection<'a, M> {
    model: &'a M,
    within: f32,
    collided: Option<VehicleId>,
}

impl<'a, M: RssView> SameDirection<'a, M> {
    fn of(model: &'a M, within: f32) -> Self {
        let collided = model.ego_collided_with();
        SameDirection {
            model,
            within,
            collided,
        }
    }
}

impl<M: RssView> RssView for SameDirection<'_, M> {
    fn ego_rss(&self) -> RssState {
        self.model.ego_rss()
    }

    fn for_each_other_rss<F: FnMut(VehicleId, RssState)>(&self, mut visit: F) {
        let heading = self.model.ego_rss().heading;
        self.model.for_each_other_rss(|id, state| {
            // A non-finite heading passes, for the check to refuse it.
            let apart = crate::math::wrap_to_pi(state.heading - heading).abs();
            if apart.is_nan() || apart <= self.within || self.collided == Some(id) {
                visit(id, state);
            }
        });
    }

    fn ego_collided_with(&self) -> Option<VehicleId> {
        self.collided
    }
}

/// The vehicles dangerous in `root`, each with no margin yet.
fn observed_dangers<M: RssView, const K: usize>(
    root: &M,
    config: &RssConfig,
) -> Result<heapless::Vec<Danger, K>, ShieldError> {
    let ego = root.ego_rss();
    let mut dangers = heapless::Vec::new();
    let mut failure = None;
    root.for_each_other_rss(|id, state| match rss::check(&ego, &state, config) {
        Ok(c) if c.dangerous() => {
            if dangers.push((id, None)).is_err() {
                failure = failure.or(Some(ShieldError::TooManyDangers));
            }
        }
        Ok(_) => {}
        Err(e) => failure = failure.or(Some(ShieldError::Rss(e))),
    });
    match failure {
        Some(e) => Err(e),
        None => Ok(dangers),
    }
}

/// The vehicle that makes an action vetoed, why, and its pair's check.
type Culprit = (VehicleId, VetoReason, RssCheck);

/// Of the vehicles that make `action` vetoed in `predicted`, the one with
/// the smallest longitudinal margin (the first such on ties; the vehicle
/// the ego hit, if it hit one); and the smallest margin of every vehicle
/// dangerous there (infinite when none is), which
/// [`VetoRule::NoWorseThanSlower`] compares with `SLOWER`'s. One pass over
/// the vehicles serves both.
fn worst_danger<M: RssView>(
    predicted: &M,
    action: Action,
    dangers: &[Danger],
    config: &RssConfig,
) -> Result<(Option<Culprit>, f32), ShieldError> {
    let ego = predicted.ego_rss();
    let collided = predicted.ego_collided_with();
    let mut worst: Option<(Culprit, f32)> = None;
    let mut margin = f32::INFINITY;
    let mut failure = None;
    predicted.for_each_other_rss(|id, state| {
        let after = match rss::check(&ego, &state, config) {
            Ok(c) if c.dangerous() || collided == Some(id) => c,
            Ok(_) => return,
            Err(e) => {
                failure = failure.or(Some(e));
                return;
            }
        };
        let this = margin_of(collided, id, &after);
        margin = crate::math::min(margin, this);
        let reason = match dangers.iter().find(|(d, _)| *d == id) {
            _ if collided == Some(id) => VetoReason::Collides,
            None => VetoReason::Creates,
            // SPEC §11: an existing danger may stay, no worse than braking.
            Some((_, Some(braking))) if action != Action::Slower && this < *braking => {
                VetoReason::Worsens
            }
            Some(_) => return,
        };
        if worst.is_none_or(|(_, w)| this < w) {
            worst = Some(((id, reason, after), this));
        }
    });
    match failure {
        Some(e) => Err(ShieldError::Rss(e)),
        None => Ok((worst.map(|(culprit, _)| culprit), margin)),
    }
}

/// The longitudinal margin `gap_lon - d_lon` of the ego's pair with `id`
/// (its `check`); minus infinity when `id` is the vehicle the ego hit.
fn margin_of(hit: Option<VehicleId>, id: VehicleId, check: &RssCheck) -> f32 {
    if hit == Some(id) {
        f32::NEG_INFINITY
    } else {
        check.lon_margin()
    }
}

/// The ego's pair with vehicle `id` in `model`, if `id` is there.
fn pair_of<M: RssView>(
    model: &M,
    id: VehicleId,
    config: &RssConfig,
) -> Result<Option<RssCheck>, RssError> {
    let mut state = None;
    model.for_each_other_rss(|other, s| {
        if other == id && state.is_none() {
            state = Some(s);
        }
    });
    state
        .map(|s| rss::check(&model.ego_rss(), &s, config))
        .transpose()
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::mcts::Transition;
    use crate::relation::Pose;

    /// Cars on a straight road, one second a step: the ego's `FASTER` and
    /// `SLOWER` change its speed by 5 m/s (`SLOWER` not below
    /// `min_speed`), a lane change is instant and stays on the road; the
    /// others keep lane and speed. The ego hits a car of its lane that it
    /// was behind and ends the step beside or past (`hit`): the two then
    /// drive on, as vehicles that collide slide on in the simulator.
    #[derive(Clone, Debug)]
    struct Road {
        lanes: i32,
        min_speed: f32,
        ego: (f32, i32, f32),
        others: heapless::Vec<(VehicleId, f32, i32, f32), 4>,
        hit: Option<VehicleId>,
    }

    impl WorldModel for Road {
        fn step(&mut self, action: Action) -> Transition {
            let (x, lane, speed) = &mut self.ego;
            match action {
                Action::LaneLeft if *lane > 0 => *lane -= 1,
                Action::LaneRight if *lane + 1 < self.lanes => *lane += 1,
                Action::Faster => *speed += 5.0,
                Action::Slower => *speed = (*speed - 5.0).max(self.min_speed),
                _ => {}
            }
            let (behind, lane) = (*x, *lane);
            *x += *speed;
            let ahead = *x;
            self.hit = None;
            for (id, x, other_lane, speed) in &mut self.others {
                let was_ahead = *x > behind;
                *x += *speed;
                if *other_lane == lane && was_ahead && ahead > *x - 5.0 {
                    self.hit = self.hit.or(Some(*id));
                }
            }
            Transition {
                reward: 0.5,
                terminal: self.hit.is_some(),
            }
        }

        fn ego_pose(&self) -> Pose {
            Pose {
                x: self.ego.0,
                y: 4.0 * self.ego.1 as f32,
                heading: 0.0,
            }
        }
    }

    fn state(x: f32, lane: i32, speed: f32) -> RssState {
        RssState {
            x,
            y: 4.0 * lane as f32,
            heading: 0.0,
            speed,
        }
    }

    impl RssView for Road {
        fn ego_rss(&self) -> RssState {
            state(self.ego.0, self.ego.1, self.ego.2)
        }
        fn for_each_other_rss<F: FnMut(VehicleId, RssState)>(&self, mut visit: F) {
            for &(id, x, lane, speed) in &self.others {
                visit(id, state(x, lane, speed));
            }
        }
        fn ego_collided_with(&self) -> Option<VehicleId> {
            self.hit
        }
    }

    /// The shield over `world`, forking into a scratch copy.
    fn judge<M: WorldModel + RssView>(
        world: &M,
        config: &RssConfig,
    ) -> Result<ShieldReport, ShieldError> {
        shield::<M, 8>(world, &mut world.clone(), &with(config, VetoRule::Literal))
    }

    /// A shield configuration of `rss` and `rule`, every vehicle judged.
    fn with(rss: &RssConfig, rule: VetoRule) -> ShieldConfig {
        ShieldConfig {
            rss: *rss,
            rule,
            same_direction: core::f32::consts::PI,
            ..ShieldConfig::default()
        }
    }

    fn road(lanes: i32, ego: (f32, i32, f32), others: &[(VehicleId, f32, i32, f32)]) -> Road {
        Road {
            lanes,
            min_speed: 0.0,
            ego,
            others: others.iter().copied().collect(),
            hit: None,
        }
    }

    fn vetoed(report: &ShieldReport) -> heapless::Vec<(Action, VehicleId, VetoReason), 5> {
        report
            .vetoes
            .iter()
            .map(|v| (v.action, v.vehicle, v.reason))
            .collect()
    }

    #[test]
    fn where_slower_cannot_brake_the_milder_danger_of_a_lane_change_stays_open() {
        // highway-env's ego at its lowest target speed (20 m/s), 20 m
        // behind a car at 15 m/s in the left lane; a car at 18 m/s 25 m
        // ahead in the right lane. SLOWER keeps 20 m/s, as IDLE does: the
        // margin ahead falls to 10 - 32.9 m. LANE_RIGHT makes the right
        // lane's car dangerous (18 - 26.75 m), milder than that.
        let mut world = road(2, (0.0, 0, 20.0), &[(1, 20.0, 0, 15.0), (2, 25.0, 1, 18.0)]);
        world.min_speed = 20.0;
        let config = RssConfig::default();
        let literal = shield::<Road, 8>(
            &world,
            &mut world.clone(),
            &with(&config, VetoRule::Literal),
        );
        assert_eq!(
            vetoed(&literal.unwrap()).as_slice(),
            [
                (Action::LaneRight, 2, VetoReason::Creates),
                (Action::Faster, 1, VetoReason::Worsens)
            ]
        );
        let bounded = shield::<Road, 8>(
            &world,
            &mut world.clone(),
            &with(&config, VetoRule::NoWorseThanSlower),
        );
        assert_eq!(
            vetoed(&bounded.unwrap()).as_slice(),
            [(Action::Faster, 1, VetoReason::Worsens)]
        );
        // Braking is itself dangerous here: only a collision would veto.
        let aside = shield::<Road, 8>(
            &world,
            &mut world.clone(),
            &with(&config, VetoRule::WhileBrakingIsSafe),
        );
        assert_eq!(vetoed(&aside.unwrap()).as_slice(), []);
    }

    #[test]
    fn where_slower_brakes_out_of_every_danger_both_rules_agree() {
        // A car 40 m ahead at the ego's speed: FASTER creates a danger,
        // SLOWER leaves none, so nothing is milder than braking.
        let world = road(3, (0.0, 1, 20.0), &[(7, 45.0, 1, 20.0)]);
        let config = RssConfig::default();
        let [literal, bounded, aside] = [
            VetoRule::Literal,
            VetoRule::NoWorseThanSlower,
            VetoRule::WhileBrakingIsSafe,
        ]
        .map(|rule| shield::<Road, 8>(&world, &mut world.clone(), &with(&config, rule)).unwrap());
        assert_eq!(literal, bounded);
        assert_eq!(literal, aside);
        assert_eq!(
            vetoed(&bounded).as_slice(),
            [(Action::Faster, 7, VetoReason::Creates)]
        );
    }

    #[test]
    fn a_collision_within_the_step_is_vetoed_though_the_pair_ends_it_apart() {
        // Traced in a highway run (seed 27003, step 1): a car 3.5 m ahead
        // in the right lane at 9 m/s, the ego at 25 m/s. LANE_RIGHT hits
        // it, and the ego ends the step 12.5 m past it, where RSS's
        // distances call the pair safe (the car behind is the slow one).
        let world = road(3, (0.0, 1, 25.0), &[(1, 3.5, 2, 9.0)]);
        let mut after = world.clone();
        after.step(Action::LaneRight);
        let (ego, car) = (after.ego_rss(), state(after.others[0].1, 2, 9.0));
        let check = rss::check(&ego, &car, &RssConfig::default()).unwrap();
        assert!(!check.dangerous(), "{check:?}");
        for rule in [VetoRule::Literal, VetoRule::NoWorseThanSlower] {
            let config = with(&RssConfig::default(), rule);
            let report = shield::<Road, 8>(&world, &mut world.clone(), &config).unwrap();
            assert_eq!(
                vetoed(&report).as_slice(),
                [(Action::LaneRight, 1, VetoReason::Collides)]
            );
            assert_eq!(report.vetoes[0].check, check);
        }
    }

    #[test]
    fn a_collision_is_vetoed_even_where_braking_collides_too() {
        // SLOWER cannot brake (25 m/s is the lowest speed) and hits the car
        // ahead, as IDLE and FASTER do; LANE_RIGHT hits the right lane's
        // car. "No worse than SLOWER" (and "while braking is safe") would
        // leave it open; a collision is vetoed anyway, so only LANE_LEFT,
        // into the empty lane, is left.
        let mut world = road(3, (0.0, 1, 25.0), &[(7, 12.0, 1, 15.0), (1, 3.5, 2, 9.0)]);
        world.min_speed = 25.0;
        for rule in [VetoRule::NoWorseThanSlower, VetoRule::WhileBrakingIsSafe] {
            let config = with(&RssConfig::default(), rule);
            let report = shield::<Road, 8>(&world, &mut world.clone(), &config).unwrap();
            assert_eq!(
                vetoed(&report).as_slice(),
                [
                    (Action::Idle, 7, VetoReason::Collides),
                    (Action::LaneRight, 1, VetoReason::Collides),
                    (Action::Faster, 7, VetoReason::Collides),
                    (Action::Slower, 7, VetoReason::Collides)
                ],
                "{rule:?}"
            );
            assert_eq!(
                report.allowed(world.actions()),
                ActionSet::of(&[Action::LaneLeft])
            );
        }
    }

    #[test]
    fn speeding_up_behind_a_car_is_vetoed_and_the_rest_is_left() {
        // 40 m gap at 20 m/s each: d_lon 22 m now; FASTER's next step has
        // a 35 m gap against d_lon(25, 20) = 44.1 m.
        let world = road(3, (0.0, 1, 20.0), &[(7, 45.0, 1, 20.0)]);
        let report = judge(&world, &RssConfig::default()).unwrap();
        assert_eq!(
            vetoed(&report).as_slice(),
            [(Action::Faster, 7, VetoReason::Creates)]
        );
        let veto = report.vetoes[0];
        assert_eq!(veto.check.gap_lon, 35.0);
        assert!(veto.check.d_lon > veto.check.gap_lon && veto.check.gap_lat < veto.check.d_lat);
        assert!(!report.all_vetoed);
        assert!(!report.allowed(world.actions()).contains(Action::Faster));
        assert_eq!(report.allowed(world.actions()).len(), 4);
    }

    #[test]
    fn an_existing_danger_may_only_be_left_or_braked_out_of() {
        // 25 m behind a car 10 m/s slower: dangerous already. IDLE and
        // FASTER close in more than SLOWER does; the lane changes leave.
        let world = road(3, (0.0, 1, 30.0), &[(4, 30.0, 1, 20.0)]);
        let report = judge(&world, &RssConfig::default()).unwrap();
        assert_eq!(
            vetoed(&report).as_slice(),
            [
                (Action::Idle, 4, VetoReason::Worsens),
                (Action::Faster, 4, VetoReason::Worsens)
            ]
        );
        assert_eq!(
            report.allowed(world.actions()),
            ActionSet::of(&[Action::LaneLeft, Action::LaneRight, Action::Slower])
        );
    }

    #[test]
    fn when_every_action_is_vetoed_only_slower_is_left() {
        // One lane; braking brings the follower (id 2) too close, keeping
        // speed or speeding up brings the ego too close to the leader (1).
        let world = road(
            1,
            (0.0, 0, 20.0),
            &[(1, 40.0, 0, 15.0), (2, -30.0, 0, 20.0)],
        );
        let report = judge(&world, &RssConfig::default()).unwrap();
        assert!(report.all_vetoed);
        assert_eq!(
            report.allowed(world.actions()),
            ActionSet::of(&[Action::Slower])
        );
        assert_eq!(report.vetoes.len(), 5);
        let slower = report.vetoes.iter().find(|v| v.action == Action::Slower);
        assert_eq!(
            slower.map(|v| (v.vehicle, v.reason)),
            Some((2, VetoReason::Creates))
        );
    }

    #[test]
    fn the_worst_of_several_dangerous_vehicles_is_reported() {
        // Two slower leaders in the ego's lane; the nearer is the worse.
        let world = road(1, (0.0, 0, 30.0), &[(8, 60.0, 0, 20.0), (9, 45.0, 0, 20.0)]);
        let report = judge(&world, &RssConfig::default()).unwrap();
        let faster = report.vetoes.iter().find(|v| v.action == Action::Faster);
        assert_eq!(faster.map(|v| v.vehicle), Some(9));
        // Both are dangerous already: a shield that keeps one margin refuses.
        assert_eq!(
            shield::<Road, 1>(
                &world,
                &mut world.clone(),
                &with(&RssConfig::default(), VetoRule::Literal)
            ),
            Err(ShieldError::TooManyDangers)
        );
    }

    #[test]
    fn only_offered_actions_are_judged_and_bad_parameters_are_errors() {
        #[derive(Clone, Debug)]
        struct Longitudinal(Road);
        impl WorldModel for Longitudinal {
            fn step(&mut self, action: Action) -> Transition {
                self.0.step(action)
            }
            fn ego_pose(&self) -> Pose {
                self.0.ego_pose()
            }
            fn actions(&self) -> ActionSet {
                ActionSet::LONGITUDINAL
            }
        }
        impl RssView for Longitudinal {
            fn ego_rss(&self) -> RssState {
                self.0.ego_rss()
            }
            fn for_each_other_rss<F: FnMut(VehicleId, RssState)>(&self, visit: F) {
                self.0.for_each_other_rss(visit);
            }
            fn ego_collided_with(&self) -> Option<VehicleId> {
                self.0.ego_collided_with()
            }
        }
        let world = Longitudinal(road(3, (0.0, 1, 20.0), &[]));
        let report = judge(&world, &RssConfig::default()).unwrap();
        assert_eq!(report.allowed(world.actions()), ActionSet::LONGITUDINAL);
        assert!(report.vetoes.is_empty());
        let bad = RssConfig {
            b_lat: 0.0,
            ..RssConfig::default()
        };
        assert_eq!(
            judge(&world, &bad),
            Err(ShieldError::Rss(RssError::BadParameter))
        );
        let mut nan = road(3, (0.0, 1, 20.0), &[(3, f32::NAN, 1, 20.0)]);
        assert_eq!(
            judge(&nan, &RssConfig::default()),
            Err(ShieldError::Rss(RssError::NonFinite))
        );
        nan.others.clear();
        assert!(judge(&nan, &RssConfig::default()).is_ok());
    }

    #[test]
    fn a_car_crossing_the_egos_heading_is_outside_the_same_direction_model() {
        /// [`Road`] whose other cars all head across the ego's lane (π/2).
        #[derive(Clone, Debug)]
        struct Crossing(Road);
        impl WorldModel for Crossing {
            fn step(&mut self, action: Action) -> Transition {
                self.0.step(action)
            }
            fn ego_pose(&self) -> Pose {
                self.0.ego_pose()
            }
        }
        impl RssView for Crossing {
            fn ego_rss(&self) -> RssState {
                self.0.ego_rss()
            }
            fn for_each_other_rss<F: FnMut(VehicleId, RssState)>(&self, mut visit: F) {
                self.0.for_each_other_rss(|id, s| {
                    visit(
                        id,
                        RssState {
                            heading: core::f32::consts::FRAC_PI_2,
                            ..s
                        },
                    );
                });
            }
            fn ego_collided_with(&self) -> Option<VehicleId> {
                self.0.ego_collided_with()
            }
        }
        // 30 m ahead, across the lane: judged, it vetoes; by default
        // (within π/4 of the ego's heading) it is not judged.
        let world = Crossing(road(3, (0.0, 1, 20.0), &[(5, 30.0, 1, 10.0)]));
        let judged = judge(&world, &RssConfig::default()).unwrap();
        assert!(!judged.vetoes.is_empty());
        let by_default =
            shield::<Crossing, 8>(&world, &mut world.clone(), &ShieldConfig::default());
        assert_eq!(by_default.unwrap().vetoes.len(), 0);
        // A crossing car the ego hits is judged whatever its heading.
        let hit = Crossing(road(3, (0.0, 1, 20.0), &[(5, 10.0, 1, 10.0)]));
        let report = shield::<Crossing, 8>(&hit, &mut hit.clone(), &ShieldConfig::default());
        assert_eq!(
            vetoed(&report.unwrap()).as_slice(),
            [
                (Action::Idle, 5, VetoReason::Collides),
                (Action::Faster, 5, VetoReason::Collides)
            ]
        );
        let bad = ShieldConfig {
            same_direction: -1.0,
            ..ShieldConfig::default()
        };
        assert_eq!(
            shield::<Crossing, 8>(&world, &mut world.clone(), &bad),
            Err(ShieldError::BadDirection)
        );
    }
}
