//! Per-scenario reward and end conditions (the `_reward`, `_rewards`,
//! `_is_terminated`, `_is_truncated` of highway-env's `envs/*.py`).

use super::kinematics::{Driver, Vehicle};
use super::lmap;
use super::road::{LaneIndex, NodeId, RoadNetwork};
use super::world::{StepOutcome, World};
use crate::Action;
use serde::{Deserialize, Serialize};

/// highway-v0's reward weights and limits (`HighwayEnv.default_config`).
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
pub struct HighwayRules {
    /// `collision_reward` (−1).
    pub collision_reward: f32,
    /// `right_lane_reward` (0.1), scaled by the target lane's rank.
    pub right_lane_reward: f32,
    /// `high_speed_reward` (0.4), scaled by the forward speed in the range.
    pub high_speed_reward: f32,
    /// `reward_speed_range` (m/s) ([20, 30]).
    pub reward_speed_range: [f32; 2],
    /// `normalize_reward` (true).
    pub normalize_reward: bool,
    /// `offroad_terminal` (false).
    pub offroad_terminal: bool,
    /// `duration` (s) (40).
    pub duration: f32,
}

impl Default for HighwayRules {
    fn default() -> Self {
        Self {
            collision_reward: -1.0,
            right_lane_reward: 0.1,
            high_speed_reward: 0.4,
            reward_speed_range: [20.0, 30.0],
            normalize_reward: true,
            offroad_terminal: false,
            duration: 40.0,
        }
    }
}

/// merge-v0's reward (`MergeEnv`): the merging lane is `merge_lane`.
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
pub struct MergeRules {
    /// The on-ramp lane after the merge point, `("b", "c", 2)`.
    pub merge_lane: LaneIndex,
    /// The episode ends once the ego's `x` passes this (m) (370).
    pub end_x: f32,
}

/// roundabout-v0's reward (`RoundaboutEnv`).
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
pub struct RoundaboutRules {
    /// `duration` (s) (11).
    pub duration: f32,
}

/// intersection-v0's reward (`IntersectionEnv`).
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
pub struct IntersectionRules {
    /// `duration` (s) (13).
    pub duration: f32,
    /// Nodes named `il*` (inner, leaving the crossing), as a bit mask by node id.
    pub inner_leaving_nodes: u64,
    /// Nodes named `o*` (outer), as a bit mask by node id.
    pub outer_nodes: u64,
}

/// Which scenario's reward and end conditions apply.
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
pub enum Rules {
    /// highway-v0.
    Highway(HighwayRules),
    /// merge-v0.
    Merge(MergeRules),
    /// roundabout-v0.
    Roundabout(RoundaboutRules),
    /// intersection-v0.
    Intersection(IntersectionRules),
}

impl Rules {
    /// highway-v0's rules.
    #[must_use]
    pub fn is_highway(&self) -> bool {
        matches!(self, Self::Highway(_))
    }
}

fn on_road<const L: usize>(net: &RoadNetwork<L>, v: &Vehicle) -> bool {
    net.lane(v.lane).is_some_and(|l| l.on_lane(v.point(), 0.0))
}

fn bit(mask: u64, n: NodeId) -> bool {
    n.0 < 64 && (mask >> n.0) & 1 == 1
}

/// The reward and end conditions after a policy step with `action`.
pub fn evaluate<const N: usize, const L: usize>(w: &World<N, L>, action: Action) -> StepOutcome {
    let net = w.road();
    let Some(ego) = w.ego() else {
        return StepOutcome {
            reward: 0.0,
            raw_reward: 0.0,
            terminated: true,
            truncated: false,
            crashed: false,
            on_road: false,
        };
    };
    let crashed = ego.crashed;
    let on = on_road(net, ego);
    let crash = if crashed { 1.0 } else { 0.0 };
    let on_f = if on { 1.0 } else { 0.0 };
    let lane_change = if matches!(action, Action::LaneLeft | Action::LaneRight) {
        1.0
    } else {
        0.0
    };
    let (raw, terminated, truncated) = match w.rules() {
        Rules::Highway(r) => {
            // `right_lane_reward` uses the *target* lane's rank over the
            // current road's lane count; speed is the forward speed.
            let rank = net.index(ego.target_lane).map_or(0.0, |i| f32::from(i.id));
            let lanes = net
                .index(ego.lane)
                .map_or(1, |i| net.lanes_on_road(i.from, i.to));
            let right = rank / f32::from(lanes.saturating_sub(1).max(1));
            let forward = ego.speed * crate::math::cos(ego.heading);
            let speed = lmap(forward, r.reward_speed_range, [0.0, 1.0]).clamp(0.0, 1.0);
            let mut reward = r.collision_reward * crash
                + r.right_lane_reward * right
                + r.high_speed_reward * speed;
            if r.normalize_reward {
                reward = lmap(
                    reward,
                    [
                        r.collision_reward,
                        r.high_speed_reward + r.right_lane_reward,
                    ],
                    [0.0, 1.0],
                );
            }
            (
                reward * on_f,
                crashed || (r.offroad_terminal && !on),
                w.time() >= r.duration,
            )
        }
        Rules::Merge(r) => {
            let (collision, right_w, speed_w, merging_w, lane_change_w) =
                (-1.0, 0.1, 0.2, -0.5, -0.05);
            let rank = net.index(ego.lane).map_or(0.0, |i| f32::from(i.id));
            let speed = lmap(ego.speed, [20.0, 30.0], [0.0, 1.0]);
            let merge_lane = net.id(r.merge_lane);
            let merging: f32 = w
                .vehicles()
                .iter()
                .filter(|v| Some(v.lane) == merge_lane)
                .map(|v| (v.target_speed - v.speed) / v.target_speed)
                .sum();
            let reward = collision * crash
                + right_w * rank
                + speed_w * speed
                + lane_change_w * lane_change
                + merging_w * merging;
            let reward = lmap(
                reward,
                [collision + merging_w, speed_w + right_w],
                [0.0, 1.0],
            );
            (reward, crashed || ego.position.x > r.end_x, false)
        }
        Rules::Roundabout(r) => {
            let (collision, speed_w, lane_change_w) = (-1.0, 0.2, -0.05);
            let index = match ego.driver {
                Driver::Mdp(m) => f32::from(m.speed_index),
                Driver::Idm(_) => f32::from(w.config().target_speeds.index_of(ego.speed)),
            };
            // highway-env divides by the size of the *default* speed list (3).
            let speed = index / 2.0;
            let reward = collision * crash + speed_w * speed + lane_change_w * lane_change;
            let reward = lmap(reward, [collision, speed_w], [0.0, 1.0]);
            (reward * on_f, crashed, w.time() >= r.duration)
        }
        Rules::Intersection(r) => {
            let (collision, speed_w, arrived_w) = (-5.0, 1.0, 1.0);
            let arrived = has_arrived(net, ego, r);
            let speed = lmap(ego.speed, [7.0, 9.0], [0.0, 1.0]).clamp(0.0, 1.0);
            let a = if arrived { 1.0 } else { 0.0 };
            let mut reward = collision * crash + speed_w * speed + arrived_w * a;
            if arrived {
                reward = arrived_w;
            }
            // highway-env leaves it unnormalised; map [-5, 1] onto [0, 1] here.
            let reward = lmap(reward * on_f, [collision, arrived_w], [0.0, 1.0]);
            (reward, crashed || arrived, w.time() >= r.duration)
        }
    };
    StepOutcome {
        reward: if raw.is_nan() {
            0.0
        } else {
            raw.clamp(0.0, 1.0)
        },
        raw_reward: raw,
        terminated,
        truncated,
        crashed,
        on_road: on,
    }
}

impl IntersectionRules {
    /// An exit lane: from an `il*` node to an `o*` node (highway-env's
    /// substring tests `"il" in from and "o" in to`).
    #[must_use]
    pub fn is_exit(&self, i: LaneIndex) -> bool {
        bit(self.inner_leaving_nodes, i.from) && bit(self.outer_nodes, i.to)
    }
}

/// `IntersectionEnv.has_arrived`: on a lane from an `il*` node to an `o*`
/// node, at least 25 m along it.
#[must_use]
pub fn has_arrived<const L: usize>(
    net: &RoadNetwork<L>,
    v: &Vehicle,
    r: &IntersectionRules,
) -> bool {
    let (Some(i), Some(l)) = (net.index(v.lane), net.lane(v.lane)) else {
        return false;
    };
    r.is_exit(i) && l.local_coordinates(v.point()).0 >= 25.0
}
