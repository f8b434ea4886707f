//! Scenario builders: road networks and seeded vehicle spawning (the
//! `_make_road`/`_create_road` and `_make_vehicles`/`_create_vehicles` of
//! highway-env's `envs/*.py`).
//!
//! Randomness comes from the caller through [`Uniform`], so a seeded
//! source gives the same world on every platform. The draws are not
//! numpy's stream: a world spawned here is distributed as highway-env's,
//! not equal to it; exact reproduction starts from an explicit state
//! ([`World::push_vehicle`]).

use super::behavior::DELTA_RANGE;
use super::kinematics::IdmState;
use super::reward::{HighwayRules, Rules};
use super::road::{LaneIndex, NodeId, RoadNetwork, Route};
use super::world::{SimConfig, VehicleInit, World};
use super::{SimError, Vec2};
use crate::math::{exp, floor};
use core::f32::consts::PI;
use serde::{Deserialize, Serialize};

/// A source of uniform variates in `[0, 1)`. Any `FnMut() -> f32` is one.
pub trait Uniform {
    /// The next variate, in `[0, 1)`.
    fn next_f32(&mut self) -> f32;

    /// `uniform(low, high)`.
    fn uniform(&mut self, low: f32, high: f32) -> f32 {
        low + (high - low) * self.next_f32().clamp(0.0, 1.0)
    }

    /// `integers(n)`: uniform in `0..n` (0 when `n == 0`).
    fn below(&mut self, n: u8) -> u8 {
        let k = floor(self.next_f32().clamp(0.0, 1.0) * f32::from(n));
        (0..n).rev().find(|i| f32::from(*i) <= k).unwrap_or(0)
    }
}

impl<F: FnMut() -> f32> Uniform for F {
    fn next_f32(&mut self) -> f32 {
        self()
    }
}

/// highway-v0's scene (`HighwayEnv.default_config` and `_create_road`).
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
pub struct HighwayConfig {
    /// `lanes_count` (4).
    pub lanes_count: u8,
    /// `vehicles_count` (50): other vehicles; the world must hold them and the ego.
    pub vehicles_count: u16,
    /// `vehicles_density` (1).
    pub vehicles_density: f32,
    /// `ego_spacing` (2).
    pub ego_spacing: f32,
    /// `initial_lane_id` (`None`: uniform).
    pub initial_lane_id: Option<u8>,
    /// Speed limit of every lane (m/s) (30).
    pub speed_limit: f32,
    /// Road length (m) (10 000).
    pub road_length: f32,
    /// Initial speed of the ego (m/s) (25).
    pub ego_speed: f32,
    /// Reward and end rules.
    pub rules: HighwayRules,
}

impl Default for HighwayConfig {
    fn default() -> Self {
        Self {
            lanes_count: 4,
            vehicles_count: 50,
            vehicles_density: 1.0,
            ego_spacing: 2.0,
            initial_lane_id: None,
            speed_limit: 30.0,
            road_length: 10_000.0,
            ego_speed: 25.0,
            rules: HighwayRules::default(),
        }
    }
}

/// The highway's nodes `"0"` and `"1"`.
pub const HIGHWAY_NODES: (NodeId, NodeId) = (NodeId(0), NodeId(1));

/// `RoadNetwork.straight_road_network(lanes, speed_limit)` on nodes `"0" → "1"`.
pub fn highway_road<const L: usize>(
    lanes: u8,
    length: f32,
    speed_limit: f32,
) -> Result<RoadNetwork<L>, SimError> {
    let mut net = RoadNetwork::new();
    highway_road_into(&mut net, lanes, length, speed_limit)?;
    Ok(net)
}

/// [`highway_road`] into `net`, in place (no network is built on the stack).
pub fn highway_road_into<const L: usize>(
    net: &mut RoadNetwork<L>,
    lanes: u8,
    length: f32,
    speed_limit: f32,
) -> Result<(), SimError> {
    net.clear();
    net.straight_road(lanes, 0.0, length, 0.0, speed_limit, HIGHWAY_NODES)
}

/// An empty highway-v0 world (road only), for explicit states.
pub fn highway_world<const N: usize, const L: usize>(
    cfg: &HighwayConfig,
    sim: SimConfig,
) -> Result<World<N, L>, SimError> {
    let road = highway_road(cfg.lanes_count, cfg.road_length, cfg.speed_limit)?;
    World::new(sim, road, Rules::Highway(cfg.rules))
}

/// `(x * π) mod 1` with Python's sign convention: the initial IDM timer
/// `(sum(position) * π) % LANE_CHANGE_DELAY`, computed in `f64`.
#[must_use]
pub fn initial_timer(position: Vec2, delay: f64) -> f64 {
    let x = (f64::from(position.x) + f64::from(position.y)) * core::f64::consts::PI;
    let q = x / delay;
    // floor for f64 without std: truncate then correct towards -inf.
    let t = q as i64 as f64;
    let f = if t > q { t - 1.0 } else { t };
    x - f * delay
}

/// highway-v0's `_create_vehicles`: the ego (`Vehicle.create_random` at
/// `ego_speed` with `ego_spacing`), then `vehicles_count` IDM vehicles
/// (`create_random` with spacing `1 / vehicles_density`, then
/// `randomize_behavior`), each placed ahead of every earlier vehicle.
pub fn spawn_highway<const N: usize, const L: usize>(
    cfg: &HighwayConfig,
    sim: SimConfig,
    rng: &mut impl Uniform,
) -> Result<World<N, L>, SimError> {
    if cfg.lanes_count == 0 || cfg.vehicles_density.is_nan() || cfg.vehicles_density <= 0.0 {
        return Err(SimError::InvalidParameter);
    }
    let mut world: World<N, L> = highway_world(cfg, sim)?;
    if usize::from(cfg.vehicles_count) + 1 > N {
        return Err(SimError::CapacityFull);
    }
    let (from, to) = HIGHWAY_NODES;
    let delay = sim.idm.lane_change_delay;
    for k in 0..=cfg.vehicles_count {
        let is_ego = k == 0;
        let lane_id = match (is_ego, cfg.initial_lane_id) {
            (true, Some(id)) => id.min(cfg.lanes_count - 1),
            _ => rng.below(cfg.lanes_count),
        };
        let index = LaneIndex {
            from,
            to,
            id: lane_id,
        };
        let lane = *world.road().get_lane(index).ok_or(SimError::UnknownLane)?;
        let speed = if is_ego {
            cfg.ego_speed
        } else {
            rng.uniform(0.7 * lane.speed_limit, 0.8 * lane.speed_limit)
        };
        let spacing = if is_ego {
            cfg.ego_spacing
        } else {
            1.0 / cfg.vehicles_density
        };
        let offset = spacing * (12.0 + speed) * exp(-5.0 / 40.0 * f32::from(cfg.lanes_count));
        let x0 = world
            .vehicles()
            .iter()
            .map(|v| lane.local_coordinates(v.point()).0)
            .fold(None, |m: Option<f32>, s| Some(m.map_or(s, |m| m.max(s))))
            .unwrap_or(3.0 * offset);
        let x0 = x0 + offset * rng.uniform(0.9, 1.1);
        let position = lane.position(x0, 0.0);
        let heading = lane.heading_at(x0);
        let closest = world
            .road()
            .closest_lane(position, heading)
            .ok_or(SimError::UnknownLane)?;
        let closest = world.road().index(closest).ok_or(SimError::UnknownLane)?;
        let idm = if is_ego {
            None
        } else {
            let delta = rng.uniform(DELTA_RANGE[0], DELTA_RANGE[1]);
            Some(IdmState::new(initial_timer(position, delay), delta))
        };
        let target_speed = if is_ego {
            let speeds = world.config().target_speeds;
            speeds.speed(speeds.index_of(speed))
        } else {
            speed
        };
        world.push_vehicle(VehicleInit {
            id: u32::from(k),
            position,
            heading,
            speed,
            lane: closest,
            target_lane: closest,
            target_speed,
            route: Route::empty(),
            idm,
            crashed: false,
            impact: None,
        })?;
    }
    Ok(world)
}

/// `π` as the simulator's scalar, for scenario geometry in degrees.
#[must_use]
pub fn deg(d: f32) -> f32 {
    d * PI / 180.0
}

/// merge-v0's nodes, numbered in name order (`"a" < "b" < … < "k"`), as
/// highway-env's `bfs_paths` sorts names.
pub mod merge_nodes {
    use super::NodeId;
    /// `"a"`: start of the highway.
    pub const A: NodeId = NodeId(0);
    /// `"b"`: end of the converging section.
    pub const B: NodeId = NodeId(1);
    /// `"c"`: end of the merge section.
    pub const C: NodeId = NodeId(2);
    /// `"d"`: end of the highway.
    pub const D: NodeId = NodeId(3);
    /// `"j"`: start of the on-ramp.
    pub const J: NodeId = NodeId(4);
    /// `"k"`: start of the ramp's sine section.
    pub const K: NodeId = NodeId(5);
}

/// `MergeEnv._make_road`: two highway lanes (`y = 0, 4`) over the sections
/// `ends = [150, 80, 80, 150]` m, and the on-ramp `j → k` (straight at
/// `y = 14.5`), `k → b` (sine, amplitude 3.25, pulsation 2π/160, phase
/// π/2) and `b → c` (straight at `y = 8`), all forbidden to change into;
/// every lane keeps the default speed limit 20 m/s. Returns the network
/// and the obstacle's position at the end of the ramp.
pub fn merge_road<const L: usize>() -> Result<(RoadNetwork<L>, Vec2), SimError> {
    let mut net = RoadNetwork::new();
    let obstacle = merge_road_into(&mut net)?;
    Ok((net, obstacle))
}

/// [`merge_road`] into `net`, in place (no network is built on the stack).
pub fn merge_road_into<const L: usize>(net: &mut RoadNetwork<L>) -> Result<Vec2, SimError> {
    use super::lane::{DEFAULT_SPEED_LIMIT as LIMIT, DEFAULT_WIDTH, Lane};
    use merge_nodes::{A, B, C, D, J, K};
    let ends = [150.0f32, 80.0, 80.0, 150.0];
    net.clear();
    for y in [0.0, DEFAULT_WIDTH] {
        net.add_lane(
            A,
            B,
            Lane::straight(Vec2::new(0.0, y), Vec2::new(ends[0] + ends[1], y), LIMIT)?,
        )?;
        net.add_lane(
            B,
            C,
            Lane::straight(
                Vec2::new(ends[0] + ends[1], y),
                Vec2::new(ends[0] + ends[1] + ends[2], y),
                LIMIT,
            )?,
        )?;
        net.add_lane(
            C,
            D,
            Lane::straight(
                Vec2::new(ends[0] + ends[1] + ends[2], y),
                Vec2::new(ends.iter().sum(), y),
                LIMIT,
            )?,
        )?;
    }
    let amplitude = 3.25;
    let y_ramp = 6.5 + 4.0 + 4.0;
    let mut ljk = Lane::straight(Vec2::new(0.0, y_ramp), Vec2::new(ends[0], y_ramp), LIMIT)?;
    ljk.forbidden = true;
    let mut lkb = Lane::sine(
        ljk.position(ends[0], -amplitude),
        ljk.position(ends[0] + ends[1], -amplitude),
        amplitude,
        2.0 * PI / (2.0 * ends[1]),
        PI / 2.0,
        LIMIT,
    )?;
    lkb.forbidden = true;
    let merge_start = lkb.position(ends[1], 0.0);
    let mut lbc = Lane::straight(merge_start, merge_start + Vec2::new(ends[2], 0.0), LIMIT)?;
    lbc.forbidden = true;
    let obstacle = lbc.position(ends[2], 0.0);
    net.add_lane(J, K, ljk)?;
    net.add_lane(K, B, lkb)?;
    net.add_lane(B, C, lbc)?;
    Ok(obstacle)
}

/// An IDM vehicle as highway-env's `IDMVehicle(road, position, heading,
/// speed)` constructor makes it: on its closest lane, targeting it, at its
/// own speed, with the initial timer of its position and `DELTA = 4`.
fn idm_at<const N: usize, const L: usize>(
    world: &World<N, L>,
    id: u32,
    position: Vec2,
    heading: f32,
    speed: f32,
) -> Result<VehicleInit, SimError> {
    let lane = world
        .road()
        .closest_lane(position, heading)
        .ok_or(SimError::UnknownLane)?;
    let lane = world.road().index(lane).ok_or(SimError::UnknownLane)?;
    Ok(VehicleInit {
        id,
        position,
        heading,
        speed,
        lane,
        target_lane: lane,
        target_speed: speed,
        route: Route::empty(),
        idm: Some(IdmState::new(
            initial_timer(position, world.config().idm.lane_change_delay),
            super::behavior::DELTA,
        )),
        crashed: false,
        impact: None,
    })
}

/// The ego as `MDPVehicle(road, position, heading, speed)` makes it.
fn ego_at<const N: usize, const L: usize>(
    world: &World<N, L>,
    position: Vec2,
    heading: f32,
    speed: f32,
) -> Result<VehicleInit, SimError> {
    let mut v = idm_at(world, 0, position, heading, speed)?;
    let speeds = world.config().target_speeds;
    v.idm = None;
    v.target_speed = speeds.speed(speeds.index_of(speed));
    Ok(v)
}

/// merge-v0 (`MergeEnv._make_vehicles`): the ego on `a → b` lane 1 at
/// 30 m, 30 m/s; three IDM vehicles on a random highway lane near 90, 70
/// and 5 m (±5 m, speeds 29, 31, 31.5 ± 1 m/s); one merging IDM vehicle on
/// the ramp at 110 m, 20 m/s, targeting 30 m/s; the obstacle at the ramp's end.
pub fn spawn_merge<const N: usize, const L: usize>(
    sim: SimConfig,
    rng: &mut impl Uniform,
) -> Result<World<N, L>, SimError> {
    use super::reward::MergeRules;
    use merge_nodes::{A, B, C, J, K};
    let (road, obstacle) = merge_road()?;
    let rules = Rules::Merge(MergeRules {
        merge_lane: LaneIndex {
            from: B,
            to: C,
            id: 2,
        },
        end_x: 370.0,
    });
    let mut world: World<N, L> = World::new(sim, road, rules)?;
    world.push_obstacle(obstacle, 0.0)?;
    let lane =
        |w: &World<N, L>, i: LaneIndex| w.road().get_lane(i).copied().ok_or(SimError::UnknownLane);
    let ego_lane = lane(
        &world,
        LaneIndex {
            from: A,
            to: B,
            id: 1,
        },
    )?;
    let ego = ego_at(&world, ego_lane.position(30.0, 0.0), 0.0, 30.0)?;
    world.push_vehicle(ego)?;
    for (k, (x, v)) in [(90.0, 29.0), (70.0, 31.0), (5.0, 31.5)]
        .into_iter()
        .enumerate()
    {
        let l = lane(
            &world,
            LaneIndex {
                from: A,
                to: B,
                id: rng.below(2),
            },
        )?;
        let p = l.position(x + rng.uniform(-5.0, 5.0), 0.0);
        let speed = v + rng.uniform(-1.0, 1.0);
        let init = idm_at(
            &world,
            u32::try_from(k + 1).unwrap_or(u32::MAX),
            p,
            0.0,
            speed,
        )?;
        world.push_vehicle(init)?;
    }
    let ramp = lane(
        &world,
        LaneIndex {
            from: J,
            to: K,
            id: 0,
        },
    )?;
    let mut merging = idm_at(&world, 4, ramp.position(110.0, 0.0), 0.0, 20.0)?;
    merging.target_speed = 30.0;
    world.push_vehicle(merging)?;
    Ok(world)
}

/// roundabout-v0's nodes, numbered in name order (`"ee" < "eer" < … <
/// "wxs"`), as highway-env's `bfs_paths` sorts names. Ring nodes are
/// `se, ex, ee, nx, ne, wx, we, sx` (entries `*e`, exits `*x`); access
/// roads `*er → *es → *e` enter and `*x → *xs → *xr` leave.
pub mod roundabout_nodes {
    use super::NodeId;
    /// Node names in id order.
    pub const NAMES: [&str; 24] = [
        "ee", "eer", "ees", "ex", "exr", "exs", "ne", "ner", "nes", "nx", "nxr", "nxs", "se",
        "ser", "ses", "sx", "sxr", "sxs", "we", "wer", "wes", "wx", "wxr", "wxs",
    ];

    /// The node of a name, if it is one.
    #[must_use]
    pub fn node(name: &str) -> Option<NodeId> {
        NAMES
            .iter()
            .position(|n| *n == name)
            .and_then(|k| u8::try_from(k).ok())
            .map(NodeId)
    }
}

/// `RoundaboutEnv._make_road`: two ring lanes (radii 20 and 24 m, centre
/// at the origin, counter-clockwise in the screen frame) in eight arcs
/// between the entries and exits (α = 24°), and four access roads of a
/// straight lane (170 m from the centre to 42.5 m) and a sine lane
/// (amplitude 5 m, pulsation 2π/85) each way; default speed limit 20 m/s.
pub fn roundabout_road<const L: usize>() -> Result<RoadNetwork<L>, SimError> {
    let mut net = RoadNetwork::new();
    roundabout_road_into(&mut net)?;
    Ok(net)
}

/// [`roundabout_road`] into `net`, in place (no network is built on the stack).
pub fn roundabout_road_into<const L: usize>(net: &mut RoadNetwork<L>) -> Result<(), SimError> {
    use super::lane::{DEFAULT_SPEED_LIMIT as LIMIT, Lane};
    let n = |name: &str| roundabout_nodes::node(name).ok_or(SimError::UnknownLane);
    net.clear();
    let center = Vec2::new(0.0, 0.0);
    let alpha = 24.0;
    let ring = [
        ("se", "ex", 90.0 - alpha, alpha),
        ("ex", "ee", alpha, -alpha),
        ("ee", "nx", -alpha, -90.0 + alpha),
        ("nx", "ne", -90.0 + alpha, -90.0 - alpha),
        ("ne", "wx", -90.0 - alpha, -180.0 + alpha),
        ("wx", "we", -180.0 + alpha, -180.0 - alpha),
        ("we", "sx", 180.0 - alpha, 90.0 + alpha),
        ("sx", "se", 90.0 + alpha, 90.0 - alpha),
    ];
    for radius in [20.0f32, 24.0] {
        for (from, to, a, b) in ring {
            net.add_lane(
                n(from)?,
                n(to)?,
                Lane::circular(center, radius, deg(a), deg(b), false, LIMIT)?,
            )?;
        }
    }
    let access = 170.0f32;
    let dev = 85.0f32;
    let a = 5.0f32;
    let delta_st = 0.2 * dev;
    let delta_en = dev - delta_st;
    let w = 2.0 * PI / dev;
    let v = Vec2::new;
    let straight = |p: Vec2, q: Vec2| Lane::straight(p, q, LIMIT);
    let sine = |p: Vec2, q: Vec2, phase: f32| Lane::sine(p, q, a, w, phase, LIMIT);
    let entry_phase = -PI / 2.0;
    let exit_phase = -PI / 2.0 + w * delta_en;
    net.add_lane(
        n("ser")?,
        n("ses")?,
        straight(v(2.0, access), v(2.0, dev / 2.0))?,
    )?;
    net.add_lane(
        n("ses")?,
        n("se")?,
        sine(
            v(2.0 + a, dev / 2.0),
            v(2.0 + a, dev / 2.0 - delta_st),
            entry_phase,
        )?,
    )?;
    net.add_lane(
        n("sx")?,
        n("sxs")?,
        sine(
            v(-2.0 - a, -dev / 2.0 + delta_en),
            v(-2.0 - a, dev / 2.0),
            exit_phase,
        )?,
    )?;
    net.add_lane(
        n("sxs")?,
        n("sxr")?,
        straight(v(-2.0, dev / 2.0), v(-2.0, access))?,
    )?;
    net.add_lane(
        n("eer")?,
        n("ees")?,
        straight(v(access, -2.0), v(dev / 2.0, -2.0))?,
    )?;
    net.add_lane(
        n("ees")?,
        n("ee")?,
        sine(
            v(dev / 2.0, -2.0 - a),
            v(dev / 2.0 - delta_st, -2.0 - a),
            entry_phase,
        )?,
    )?;
    net.add_lane(
        n("ex")?,
        n("exs")?,
        sine(
            v(-dev / 2.0 + delta_en, 2.0 + a),
            v(dev / 2.0, 2.0 + a),
            exit_phase,
        )?,
    )?;
    net.add_lane(
        n("exs")?,
        n("exr")?,
        straight(v(dev / 2.0, 2.0), v(access, 2.0))?,
    )?;
    net.add_lane(
        n("ner")?,
        n("nes")?,
        straight(v(-2.0, -access), v(-2.0, -dev / 2.0))?,
    )?;
    net.add_lane(
        n("nes")?,
        n("ne")?,
        sine(
            v(-2.0 - a, -dev / 2.0),
            v(-2.0 - a, -dev / 2.0 + delta_st),
            entry_phase,
        )?,
    )?;
    net.add_lane(
        n("nx")?,
        n("nxs")?,
        sine(
            v(2.0 + a, dev / 2.0 - delta_en),
            v(2.0 + a, -dev / 2.0),
            exit_phase,
        )?,
    )?;
    net.add_lane(
        n("nxs")?,
        n("nxr")?,
        straight(v(2.0, -dev / 2.0), v(2.0, -access))?,
    )?;
    net.add_lane(
        n("wer")?,
        n("wes")?,
        straight(v(-access, 2.0), v(-dev / 2.0, 2.0))?,
    )?;
    net.add_lane(
        n("wes")?,
        n("we")?,
        sine(
            v(-dev / 2.0, 2.0 + a),
            v(-dev / 2.0 + delta_st, 2.0 + a),
            entry_phase,
        )?,
    )?;
    net.add_lane(
        n("wx")?,
        n("wxs")?,
        sine(
            v(dev / 2.0 - delta_en, -2.0 - a),
            v(-dev / 2.0, -2.0 - a),
            exit_phase,
        )?,
    )?;
    net.add_lane(
        n("wxs")?,
        n("wxr")?,
        straight(v(-dev / 2.0, -2.0), v(-access, -2.0))?,
    )?;
    Ok(())
}

/// `ControlledVehicle.plan_route_to(destination)`: the current lane, then
/// the roads of the shortest path from its end node (just the current
/// lane when there is none).
pub fn plan_route_to<const L: usize>(
    net: &RoadNetwork<L>,
    lane: LaneIndex,
    destination: NodeId,
) -> Route {
    use super::road::RouteStep;
    let mut route = Route::empty();
    // A one-step route always fits.
    let _ = route.push(RouteStep {
        from: lane.from,
        to: lane.to,
        id: Some(lane.id),
    });
    let mut path = Route::empty();
    if net.shortest_path(lane.to, destination, &mut path) {
        for step in path.iter() {
            if route.push(step).is_err() {
                break;
            }
        }
    }
    route
}

/// `Uniform`-driven standard normal variate (Box–Muller), for the
/// `np_random.normal()` draws of roundabout-v0 and intersection-v0.
pub fn normal(rng: &mut impl Uniform) -> f32 {
    use crate::math::{cos, ln, sqrt};
    let u1 = 1.0 - rng.next_f32().clamp(0.0, 1.0 - f32::EPSILON);
    let u2 = rng.next_f32();
    sqrt(-2.0 * ln(u1)) * cos(2.0 * PI * u2)
}

/// roundabout-v0 (`RoundaboutEnv._make_vehicles`): the ego on
/// `ser → ses` at 125 m, 8 m/s, heading as at 140 m, routed to `nxs`; an
/// incoming IDM vehicle on the outer ring `we → sx` near 5 m; two on the
/// inner ring near ±20 m; one entering from `eer → ees` near 50 m; each
/// routed to a random exit among `exr, sxr, nxr` with a randomised `DELTA`
/// (positions ± 2 m and speeds 16 ± 2 m/s normal).
pub fn spawn_roundabout<const N: usize, const L: usize>(
    sim: SimConfig,
    duration: f32,
    rng: &mut impl Uniform,
) -> Result<World<N, L>, SimError> {
    use super::reward::RoundaboutRules;
    let n = |name: &str| roundabout_nodes::node(name).ok_or(SimError::UnknownLane);
    let road = roundabout_road()?;
    let mut world: World<N, L> =
        World::new(sim, road, Rules::Roundabout(RoundaboutRules { duration }))?;
    let lane_of = |w: &World<N, L>,
                   from: &str,
                   to: &str,
                   id: u8|
     -> Result<(LaneIndex, super::lane::Lane), SimError> {
        let index = LaneIndex {
            from: n(from)?,
            to: n(to)?,
            id,
        };
        Ok((
            index,
            *w.road().get_lane(index).ok_or(SimError::UnknownLane)?,
        ))
    };
    let (_, ego_lane) = lane_of(&world, "ser", "ses", 0)?;
    let mut ego = ego_at(
        &world,
        ego_lane.position(125.0, 0.0),
        ego_lane.heading_at(140.0),
        8.0,
    )?;
    ego.route = plan_route_to(world.road(), ego.lane, n("nxs")?);
    world.push_vehicle(ego)?;
    let destinations = [n("exr")?, n("sxr")?, n("nxr")?];
    let mut id = 1u32;
    let mut spawn = |w: &mut World<N, L>,
                     from: &str,
                     to: &str,
                     lane: u8,
                     s: f32,
                     rng: &mut dyn FnMut() -> f32| {
        let mut next = || rng();
        let (_, l) = lane_of(w, from, to, lane)?;
        let s = s + normal(&mut next) * 2.0;
        let speed = 16.0 + normal(&mut next) * 2.0;
        let mut v = idm_at(w, id, l.position(s, 0.0), l.heading_at(s), speed)?;
        let dest = destinations
            .get(usize::from(next.below(3)))
            .copied()
            .unwrap_or(destinations[0]);
        v.route = plan_route_to(w.road(), v.lane, dest);
        if let Some(state) = v.idm.as_mut() {
            state.delta = next.uniform(DELTA_RANGE[0], DELTA_RANGE[1]);
        }
        id += 1;
        w.push_vehicle(v)
    };
    let mut draw = || rng.next_f32();
    spawn(&mut world, "we", "sx", 1, 5.0, &mut draw)?;
    spawn(&mut world, "we", "sx", 0, 20.0, &mut draw)?;
    spawn(&mut world, "we", "sx", 0, -20.0, &mut draw)?;
    spawn(&mut world, "eer", "ees", 0, 50.0, &mut draw)?;
    Ok(world)
}

/// intersection-v0's nodes, numbered in name order: `il0..il3` (0–3,
/// inner, leaving the crossing), `ir0..ir3` (4–7, inner, reaching it),
/// `o0..o3` (8–11, outer ends); corner 0 south, 1 west, 2 north, 3 east.
pub mod intersection_nodes {
    use super::NodeId;
    /// `"il<k>"`.
    #[must_use]
    pub const fn il(k: u8) -> NodeId {
        NodeId(k % 4)
    }
    /// `"ir<k>"`.
    #[must_use]
    pub const fn ir(k: u8) -> NodeId {
        NodeId(4 + k % 4)
    }
    /// `"o<k>"`.
    #[must_use]
    pub const fn o(k: u8) -> NodeId {
        NodeId(8 + k % 4)
    }
}

/// intersection-v0's end rules (`duration` 13 s).
#[must_use]
pub fn intersection_rules() -> super::reward::IntersectionRules {
    super::reward::IntersectionRules {
        duration: 13.0,
        inner_leaving_nodes: 0x00F,
        outer_nodes: 0xF00,
    }
}

/// `IntersectionEnv._make_road`: per corner `k` (rotated by 90° k), an
/// incoming lane `o<k> → ir<k>` (100 m), a right turn to `il<k-1>`
/// (radius 9 m), a left turn to `il<k+1>` (radius 13 m, one priority
/// lower), a straight crossing to `il<k+2>`, and the exit `il<k-1> →
/// o<k-1>`; speed limit 10 m/s; priority 3 on the horizontal roads
/// (odd `k`), 1 on the vertical ones.
pub fn intersection_road<const L: usize>() -> Result<RoadNetwork<L>, SimError> {
    let mut net = RoadNetwork::new();
    intersection_road_into(&mut net)?;
    Ok(net)
}

/// [`intersection_road`] into `net`, in place (no network is built on the stack).
pub fn intersection_road_into<const L: usize>(net: &mut RoadNetwork<L>) -> Result<(), SimError> {
    use super::lane::{DEFAULT_WIDTH as W, Lane};
    use crate::math::{cos, sin};
    use intersection_nodes::{il, ir, o};
    let right_turn_radius = W + 5.0;
    let left_turn_radius = right_turn_radius + W;
    let outer = right_turn_radius + W / 2.0;
    let access = 50.0 + 50.0;
    let limit = 10.0;
    net.clear();
    for corner in 0..4u8 {
        let angle = deg(90.0 * f32::from(corner));
        let priority: i8 = if corner % 2 == 1 { 3 } else { 1 };
        let (c, s) = (cos(angle), sin(angle));
        let rot = |x: f32, y: f32| Vec2::new(c * x - s * y, s * x + c * y);
        let with = |mut l: Lane, p: i8| {
            l.priority = p;
            l
        };
        let incoming = Lane::straight(rot(W / 2.0, access + outer), rot(W / 2.0, outer), limit)?;
        net.add_lane(o(corner), ir(corner), with(incoming, priority))?;
        let right = Lane::circular(
            rot(outer, outer),
            right_turn_radius,
            angle + deg(180.0),
            angle + deg(270.0),
            true,
            limit,
        )?;
        net.add_lane(ir(corner), il(corner + 3), with(right, priority))?;
        let l_center = rot(-left_turn_radius + W / 2.0, left_turn_radius - W / 2.0);
        let left = Lane::circular(
            l_center,
            left_turn_radius,
            angle,
            angle - deg(90.0),
            false,
            limit,
        )?;
        net.add_lane(ir(corner), il(corner + 1), with(left, priority - 1))?;
        let straight = Lane::straight(rot(W / 2.0, outer), rot(W / 2.0, -outer), limit)?;
        net.add_lane(ir(corner), il(corner + 2), with(straight, priority))?;
        let exit = Lane::straight(rot(outer, W / 2.0), rot(access + outer, W / 2.0), limit)?;
        net.add_lane(il(corner + 3), o(corner + 3), with(exit, priority))?;
    }
    Ok(())
}

/// `IntersectionEnv._spawn_vehicle`: with probability `spawn_probability`,
/// an IDM vehicle on a random entry `o<a> → ir<a>` at
/// `longitudinal + 5 + N(0, position_deviation²)` m, speed
/// `8 + N(0, speed_deviation²)` m/s, routed to another random exit `o<b>`
/// (straight across with `go_straight`), with a randomised `DELTA`;
/// dropped when within 15 m of any vehicle. Returns whether it was added.
pub fn spawn_intersection_vehicle<const N: usize, const L: usize>(
    world: &mut World<N, L>,
    rng: &mut impl Uniform,
    longitudinal: f32,
    position_deviation: f32,
    speed_deviation: f32,
    spawn_probability: f32,
    go_straight: bool,
) -> Result<bool, SimError> {
    use intersection_nodes::{ir, o};
    if rng.next_f32() > spawn_probability {
        return Ok(false);
    }
    let a = rng.below(4);
    let b = (a + 1 + rng.below(3)) % 4;
    let b = if go_straight { (a + 2) % 4 } else { b };
    let index = LaneIndex {
        from: o(a),
        to: ir(a),
        id: 0,
    };
    let lane = *world.road().get_lane(index).ok_or(SimError::UnknownLane)?;
    let s = longitudinal + 5.0 + normal(rng) * position_deviation;
    let speed = 8.0 + normal(rng) * speed_deviation;
    let id = world
        .vehicles()
        .iter()
        .map(|v| v.id)
        .max()
        .map_or(0, |m| m.saturating_add(1));
    let mut v = idm_at(world, id, lane.position(s, 0.0), lane.heading_at(s), speed)?;
    if world
        .vehicles()
        .iter()
        .any(|w| (w.position - v.position).norm() < 15.0)
    {
        return Ok(false);
    }
    v.route = plan_route_to(world.road(), v.lane, o(b));
    if let Some(state) = v.idm.as_mut() {
        state.delta = rng.uniform(DELTA_RANGE[0], DELTA_RANGE[1]);
    }
    world.push_vehicle(v)?;
    Ok(true)
}

/// intersection-v0's reset (`_make_vehicles`): IDM constants 7 / 6 / −3,
/// nine spawn attempts along the entries, 3 s of simulation without the
/// ego, a challenger going straight at 60 m, then the ego on `o0 → ir0`
/// near 60 m (+5 N(1, 1)) at 10 m/s routed to `o1`, appended last; other
/// vehicles within 20 m of it are removed. `sim.target_speeds` should be
/// `[0, 4.5, 9]`.
pub fn spawn_intersection<const N: usize, const L: usize>(
    mut sim: SimConfig,
    rng: &mut impl Uniform,
) -> Result<World<N, L>, SimError> {
    use intersection_nodes::{ir, o};
    sim.idm = super::behavior::IdmParams::INTERSECTION;
    let mut world: World<N, L> = World::new(
        sim,
        intersection_road()?,
        Rules::Intersection(intersection_rules()),
    )?;
    world.set_regulation(Some(super::regulation::Regulation::default()));
    for t in 0..9u8 {
        spawn_intersection_vehicle(
            &mut world,
            rng,
            80.0 * f32::from(t) / 9.0,
            1.0,
            1.0,
            0.6,
            false,
        )?;
    }
    for _ in 0..3 * u32::from(sim.simulation_frequency) {
        world.idle_frame();
    }
    spawn_intersection_vehicle(&mut world, rng, 60.0, 0.1, 0.0, 1.0, true)?;
    let lane = *world
        .road()
        .get_lane(LaneIndex {
            from: o(0),
            to: ir(0),
            id: 0,
        })
        .ok_or(SimError::UnknownLane)?;
    let s = 60.0 + 5.0 * (1.0 + normal(rng));
    let mut ego = ego_at(
        &world,
        lane.position(s, 0.0),
        lane.heading_at(60.0),
        lane.speed_limit,
    )?;
    ego.id = world
        .vehicles()
        .iter()
        .map(|v| v.id)
        .max()
        .map_or(0, |m| m.saturating_add(1));
    ego.route = plan_route_to(world.road(), ego.lane, o(1));
    let at = ego.position;
    world.push_vehicle(ego)?;
    let mut k = 0;
    while k < world.vehicles().len() {
        let near = world.ego_index() != Some(k)
            && world
                .vehicles()
                .get(k)
                .is_some_and(|v| (v.position - at).norm() < 20.0);
        if near {
            world.remove_vehicle(k)?;
        } else {
            k += 1;
        }
    }
    Ok(world)
}
