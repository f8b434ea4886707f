//! Who caused a crash (issue 12, item 3): the ego, or another road user.
//!
//! RSS (SPEC §11) holds a vehicle responsible for a danger it creates. A
//! collision of the ego counts as the ego's fault when its own action
//! made the dangerous situation that ended in it:
//! 1. the *partner* is the vehicle the ego hit: of the vehicles crashed
//!    after the collision step, the nearest to the ego (none: the ego hit
//!    an obstacle or a wall, its fault);
//! 2. the danger's *onset* is the last step `t` whose start state was not
//!    dangerous for the pair (`dangerous` of SPEC §11 in the true world;
//!    the collision state counts as dangerous), so that every state after
//!    it up to the collision was;
//! 3. the ego's action made it when, from the same state at `t`, `SLOWER`
//!    (RSS's proper response) would have left the pair not dangerous one
//!    step later. Otherwise the danger came from the other's motion (a
//!    cut-in by an aggressive NPC is the usual case), or the ego braked
//!    and was hit from behind, and the crash is another's fault.
//!
//! A pair dangerous from the episode's first state has no onset and
//! counts as another's fault (the ego never had a safe state to keep).
//! With the onset at the collision step itself, this is "one policy step
//! before the collision the ego's action made a danger that was not there".
//!
//! The judgement runs on the simulator's true states, whatever world
//! model the planner searched, so it is the same measure with the shield
//! on and off. [`FaultTracker`] keeps each step's start state (a world
//! copy per step, about 13.5 KB) until the episode ends.

use ctrail_core::mcts::WorldModel;
use ctrail_core::rss::{self, RssConfig, RssState};
use ctrail_core::shield::RssView;
use ctrail_core::sim::World;
use ctrail_core::{Action, VehicleId};
use serde::Serialize;

/// A crash's attribution.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize)]
pub struct CrashFault {
    /// The vehicle the ego hit (`None`: an obstacle or the road's edge).
    pub partner: Option<VehicleId>,
    /// The step at which the pair's danger began (`None`: the pair was
    /// dangerous from the first state, or there is no partner).
    pub onset: Option<u32>,
    /// Whether the ego's own action made the danger.
    pub ego_at_fault: bool,
}

/// The start state of each step of an episode, for [`FaultTracker::judge`].
#[derive(Debug, Default)]
pub struct FaultTracker<const N: usize = 32, const L: usize = 32> {
    states: Vec<World<N, L>>,
}

impl<const N: usize, const L: usize> FaultTracker<N, L> {
    /// An empty record.
    #[must_use]
    pub fn new() -> Self {
        FaultTracker { states: Vec::new() }
    }

    /// Records the state a step starts from (call before stepping it).
    pub fn record(&mut self, world: &World<N, L>) {
        self.states.push(world.clone());
    }

    /// Judges the collision that `crashed` (the state after the last
    /// recorded step) ended in; the steps' start states are those recorded.
    #[must_use]
    pub fn judge(&self, crashed: &World<N, L>, config: &RssConfig) -> CrashFault {
        let Some(partner) = crashed.ego_collided_with() else {
            return CrashFault {
                partner: None,
                onset: None,
                ego_at_fault: true,
            };
        };
        let onset = self
            .states
            .iter()
            .rposition(|s| !dangerous_pair(s, partner, config));
        let ego_at_fault = onset
            .and_then(|t| self.states.get(t))
            .is_some_and(|s| !dangerous_pair(&braked(s), partner, config));
        CrashFault {
            partner: Some(partner),
            onset: onset.and_then(|t| u32::try_from(t).ok()),
            ego_at_fault,
        }
    }
}

/// `world` one policy step after the ego brakes (`SLOWER`, RSS's proper
/// response), the others driving as they do.
fn braked<const N: usize, const L: usize>(world: &World<N, L>) -> World<N, L> {
    let mut next = World::blank();
    world.predict_into(&mut next, Action::Slower);
    next
}

/// SPEC §11's `dangerous` for the ego and `id` in `world`; a crashed
/// pair, or a vehicle no longer there, counts as dangerous.
fn dangerous_pair<const N: usize, const L: usize>(
    world: &World<N, L>,
    id: VehicleId,
    config: &RssConfig,
) -> bool {
    let mut other: Option<RssState> = None;
    world.for_each_other_rss(|k, s| {
        if k == id {
            other = Some(s);
        }
    });
    let crashed = world.ego().is_some_and(|e| e.crashed);
    match other {
        Some(s) if !crashed => {
            rss::check(&world.ego_rss(), &s, config).is_ok_and(|c| c.dangerous())
        }
        _ => true,
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use ctrail_core::sim::road::{LaneIndex, Route};
    use ctrail_core::sim::scenario::{HIGHWAY_NODES, HighwayConfig, highway_world};
    use ctrail_core::sim::{CutInParams, IdmState, SimConfig, Vec2, VehicleInit};

    fn car(id: u32, x: f32, lane: u8, speed: f32, idm: bool) -> VehicleInit {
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

    fn road(cars: &[VehicleInit]) -> World<8, 8> {
        let cfg = HighwayConfig {
            lanes_count: 3,
            ..HighwayConfig::default()
        };
        let mut world: World<8, 8> = highway_world(&cfg, SimConfig::default()).unwrap();
        for c in cars {
            world.push_vehicle(*c).unwrap();
        }
        world
    }

    /// Steps `world` with `action` until the ego crashes (at most 20 steps),
    /// recording every start state; the judgement of that crash.
    fn drive(mut world: World<8, 8>, action: Action) -> CrashFault {
        let mut tracker = FaultTracker::new();
        for _ in 0..20 {
            tracker.record(&world);
            let out = world.step(action).unwrap();
            if out.crashed {
                return tracker.judge(&world, &RssConfig::default());
            }
        }
        panic!("no crash in 20 steps");
    }

    #[test]
    fn running_into_a_slower_car_is_the_egos_fault() {
        // 95 m behind a car 15 m/s slower: safe at first (d_lon 81 m),
        // dangerous one step later at the same speed, not had it braked.
        let fault = drive(
            road(&[car(0, 0.0, 1, 30.0, false), car(1, 100.0, 1, 15.0, true)]),
            Action::Idle,
        );
        assert_eq!(fault.partner, Some(1));
        assert_eq!(fault.onset, Some(0));
        assert!(fault.ego_at_fault);
    }

    #[test]
    fn being_run_into_from_behind_is_anothers_fault() {
        // A car 10 m behind at twice the ego's speed cannot brake in time;
        // the pair is dangerous from the first state.
        let fault = drive(
            road(&[car(0, 100.0, 1, 20.0, false), car(1, 85.0, 1, 40.0, true)]),
            Action::Idle,
        );
        assert_eq!(fault.partner, Some(1));
        assert_eq!(fault.onset, None);
        assert!(!fault.ego_at_fault);
    }

    #[test]
    fn a_cut_in_is_anothers_fault() {
        // An aggressive car 10 m ahead in the next lane, 10 m/s slower,
        // cuts in: laterally clear at first, dangerous one step later
        // whether the ego keeps its speed or brakes.
        let mut world = road(&[car(0, 100.0, 1, 30.0, false), car(1, 110.0, 0, 20.0, true)]);
        world
            .set_cut_in(Some(CutInParams {
                target: 0,
                min_ahead: 5.0,
                max_gap: 15.0,
                within: 2.0,
            }))
            .unwrap();
        world.arm_cut_in(1).unwrap();
        let fault = drive(world, Action::Idle);
        assert_eq!(fault.partner, Some(1));
        assert_eq!(fault.onset, Some(0));
        assert!(!fault.ego_at_fault, "{fault:?}");
    }

    #[test]
    fn no_partner_is_the_egos_fault() {
        let world = road(&[car(0, 0.0, 1, 30.0, false)]);
        let fault = FaultTracker::new().judge(&world, &RssConfig::default());
        assert_eq!(
            fault,
            CrashFault {
                partner: None,
                onset: None,
                ego_at_fault: true
            }
        );
    }
}
