//! The road network: lanes as edges between nodes (highway-env
//! `road/road.py`, `RoadNetwork`), and the neighbour search of `Road`.
//!
//! highway-env keys lanes by `(from, to, id)` strings in nested dicts; here
//! nodes are small integers ([`NodeId`]) and the lanes live in one
//! fixed-capacity array kept in the dicts' iteration order (roads grouped by
//! their `from` node in order of first insertion, then by `to`, then by
//! `id`). Every "first minimum wins" search of highway-env
//! (`get_closest_lane_index`, `next_lane`) therefore breaks ties the same way.

use super::kinematics::{Obstacle, Vehicle};
use super::lane::{Lane, LaneShape, VEHICLE_LENGTH};
use super::{Point, SimError, Vec2};
use serde::{Deserialize, Serialize};

/// A node of the road network (highway-env names them by strings such as
/// `"a"`, `"se"`; scenarios give each a number).
#[derive(Clone, Copy, Debug, PartialEq, Eq, PartialOrd, Ord, Hash, Serialize, Deserialize)]
pub struct NodeId(pub u8);

/// highway-env's `LaneIndex`: the road `from → to` and the lane's rank on it
/// (0 is the leftmost).
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash, Serialize, Deserialize)]
pub struct LaneIndex {
    /// Start node of the road.
    pub from: NodeId,
    /// End node of the road.
    pub to: NodeId,
    /// Rank of the lane on its road, 0 leftmost.
    pub id: u8,
}

impl LaneIndex {
    /// `(from, to, id)`.
    #[must_use]
    pub const fn new(from: u8, to: u8, id: u8) -> Self {
        Self {
            from: NodeId(from),
            to: NodeId(to),
            id,
        }
    }

    /// Same road (`lane_index[:2] == other[:2]`).
    #[inline]
    #[must_use]
    pub fn same_road(&self, o: &Self) -> bool {
        self.from == o.from && self.to == o.to
    }
}

/// A lane's slot in its [`RoadNetwork`]: a cheap handle valid for the
/// network it came from, once that network is complete (adding lanes may
/// renumber slots).
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash, Serialize, Deserialize)]
pub struct LaneId(pub u8);

/// One step of a planned route: a road, and optionally the lane on it
/// (`None` is highway-env's `(from, to, None)`).
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize, Deserialize)]
pub struct RouteStep {
    /// Start node.
    pub from: NodeId,
    /// End node.
    pub to: NodeId,
    /// Lane rank, or any lane.
    pub id: Option<u8>,
}

/// Most steps a [`Route`] holds.
pub const MAX_ROUTE: usize = 12;

/// A planned route: the roads a vehicle will follow (`Route`), a
/// fixed-capacity list. Empty is highway-env's `route = None`/`[]`.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq, Serialize, Deserialize)]
pub struct Route {
    steps: [Option<RouteStep>; MAX_ROUTE],
}

impl Route {
    /// The empty route.
    #[must_use]
    pub const fn empty() -> Self {
        Self {
            steps: [None; MAX_ROUTE],
        }
    }

    /// Number of steps.
    #[must_use]
    pub fn len(&self) -> usize {
        self.steps.iter().take_while(|s| s.is_some()).count()
    }

    /// No step left.
    #[must_use]
    pub fn is_empty(&self) -> bool {
        self.first().is_none()
    }

    /// The first step, if any.
    #[must_use]
    pub fn first(&self) -> Option<RouteStep> {
        self.steps.first().copied().flatten()
    }

    /// The steps in order.
    pub fn iter(&self) -> impl Iterator<Item = RouteStep> + '_ {
        self.steps.iter().map_while(|s| *s)
    }

    /// Appends a step.
    pub fn push(&mut self, step: RouteStep) -> Result<(), SimError> {
        let slot = self
            .steps
            .iter_mut()
            .find(|s| s.is_none())
            .ok_or(SimError::CapacityFull)?;
        *slot = Some(step);
        Ok(())
    }

    /// Drops the first step (`route.pop(0)`).
    pub fn pop_front(&mut self) {
        self.steps.rotate_left(1);
        if let Some(last) = self.steps.last_mut() {
            *last = None;
        }
    }
}

/// The lanes of a road network, at most `L` of them (`RoadNetwork`).
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct RoadNetwork<const L: usize = 32> {
    lanes: heapless::Vec<(LaneIndex, Lane), L>,
}

impl<const L: usize> Default for RoadNetwork<L> {
    fn default() -> Self {
        Self::new()
    }
}

impl<const L: usize> RoadNetwork<L> {
    /// The empty network.
    #[must_use]
    pub const fn new() -> Self {
        Self {
            lanes: heapless::Vec::new(),
        }
    }

    /// Adds `lane` as the next lane of road `from → to` (`add_lane`) and
    /// returns its index. Lanes added afterwards may renumber [`LaneId`]s.
    pub fn add_lane(
        &mut self,
        from: NodeId,
        to: NodeId,
        lane: Lane,
    ) -> Result<LaneIndex, SimError> {
        if !lane.is_finite() {
            return Err(SimError::NonFinite);
        }
        if self.lanes.len() >= L || self.lanes.len() >= usize::from(u8::MAX) {
            return Err(SimError::CapacityFull);
        }
        let same_road = |(i, _): &(LaneIndex, Lane)| i.from == from && i.to == to;
        let id = self.lanes.iter().filter(|e| same_road(e)).count();
        let id = u8::try_from(id).map_err(|_| SimError::CapacityFull)?;
        // Insert where a dict of dicts would iterate it: after the last lane
        // of the same road, else after the last road leaving `from`, else last.
        let at = self
            .lanes
            .iter()
            .rposition(same_road)
            .or_else(|| self.lanes.iter().rposition(|(i, _)| i.from == from))
            .map_or(self.lanes.len(), |p| p + 1);
        let index = LaneIndex { from, to, id };
        self.lanes
            .insert(at, (index, lane))
            .map_err(|_| SimError::CapacityFull)?;
        Ok(index)
    }

    /// Number of lanes in the network.
    #[must_use]
    pub fn len(&self) -> usize {
        self.lanes.len()
    }

    /// No lane at all.
    #[must_use]
    pub fn is_empty(&self) -> bool {
        self.lanes.is_empty()
    }

    /// The lane in a slot.
    #[inline]
    #[must_use]
    pub fn lane(&self, id: LaneId) -> Option<&Lane> {
        self.lanes.get(usize::from(id.0)).map(|(_, l)| l)
    }

    /// The highway-env index of a slot.
    #[inline]
    #[must_use]
    pub fn index(&self, id: LaneId) -> Option<LaneIndex> {
        self.lanes.get(usize::from(id.0)).map(|(i, _)| *i)
    }

    /// The slot of a highway-env index (`get_lane`).
    #[must_use]
    pub fn id(&self, index: LaneIndex) -> Option<LaneId> {
        let p = self.lanes.iter().position(|(i, _)| *i == index)?;
        u8::try_from(p).ok().map(LaneId)
    }

    /// The slot of lane `id` on road `from → to`.
    #[must_use]
    pub fn id_on_road(&self, from: NodeId, to: NodeId, id: u8) -> Option<LaneId> {
        self.id(LaneIndex { from, to, id })
    }

    /// The lane of a highway-env index.
    #[must_use]
    pub fn get_lane(&self, index: LaneIndex) -> Option<&Lane> {
        self.id(index).and_then(|id| self.lane(id))
    }

    /// All `(slot, index, lane)` triples in iteration order.
    pub fn iter(&self) -> impl Iterator<Item = (LaneId, LaneIndex, &Lane)> + '_ {
        self.lanes
            .iter()
            .enumerate()
            .map(|(k, (i, l))| (LaneId(u8::try_from(k).unwrap_or(u8::MAX)), *i, l))
    }

    /// Number of lanes on road `from → to` (`len(graph[from][to])`).
    #[must_use]
    pub fn lanes_on_road(&self, from: NodeId, to: NodeId) -> u8 {
        let n = self
            .lanes
            .iter()
            .filter(|(i, _)| i.from == from && i.to == to)
            .count();
        u8::try_from(n).unwrap_or(u8::MAX)
    }

    /// The lane closest to a pose, by [`Lane::distance_with_heading`]; the
    /// first in iteration order wins a tie (`get_closest_lane_index`).
    #[must_use]
    pub fn closest_lane(&self, p: impl Into<Point>, heading: f32) -> Option<LaneId> {
        let p = p.into();
        let mut best: Option<(usize, f32)> = None;
        for (k, (_, lane)) in self.lanes.iter().enumerate() {
            let d = lane.distance_with_heading(p, heading);
            // `np.argmin` takes the first minimum; a NaN distance is never the minimum here.
            if best.is_none_or(|(_, bd)| d < bd) {
                best = Some((k, d));
            }
        }
        best.and_then(|(k, _)| u8::try_from(k).ok()).map(LaneId)
    }

    /// The lanes beside `id` on its road, left (`id - 1`) first
    /// (`side_lanes`).
    #[must_use]
    pub fn side_lanes(&self, id: LaneId) -> [Option<LaneId>; 2] {
        let Some(i) = self.index(id) else {
            return [None, None];
        };
        let left =
            i.id.checked_sub(1)
                .and_then(|k| self.id_on_road(i.from, i.to, k));
        let right =
            i.id.checked_add(1)
                .and_then(|k| self.id_on_road(i.from, i.to, k));
        [left, right]
    }

    /// The lane to follow once lane `current` is finished (`next_lane`):
    /// along `route` when its next step starts where `current` ends (the
    /// finished step is dropped from `route`), else the outgoing road whose
    /// matching lane is closest to the position projected on `current`'s
    /// centre line. A lane with no outgoing road is its own next lane.
    pub fn next_lane(
        &self,
        current: LaneId,
        route: &mut Route,
        position: impl Into<Point>,
    ) -> LaneId {
        let position = position.into();
        let (Some(ci), Some(lane)) = (self.index(current), self.lane(current)) else {
            return current;
        };
        let mut next: Option<(NodeId, Option<u8>)> = None;
        if let Some(first) = route.first()
            && first.from == ci.from
            && first.to == ci.to
        {
            route.pop_front();
        }
        if let Some(first) = route.first()
            && first.from == ci.to
        {
            next = Some((first.to, first.id));
        }
        let (s, _) = lane.local_coordinates(position);
        let projected = lane.position(s, 0.0);
        let chosen = match next {
            Some((next_to, next_id)) => {
                self.next_lane_given_next_road(ci, next_to, next_id, projected)
            }
            None => {
                let mut best: Option<(LaneId, f32)> = None;
                let mut previous: Option<NodeId> = None;
                for (i, _) in self.lanes.iter().filter(|(i, _)| i.from == ci.to) {
                    // Each outgoing road once, in dict order.
                    if previous == Some(i.to) {
                        continue;
                    }
                    previous = Some(i.to);
                    if let Some(c) = self.next_lane_given_next_road(ci, i.to, None, projected)
                        && best.is_none_or(|(_, bd)| c.1 < bd)
                    {
                        best = Some(c);
                    }
                }
                best
            }
        };
        chosen.map_or(current, |(id, _)| id)
    }

    /// `next_lane_given_next_road`: on a road with as many lanes, keep the
    /// rank (or the route's); else the lane of `from' → next_to` closest to
    /// `p`. Returns the lane and its distance to `p`.
    fn next_lane_given_next_road(
        &self,
        ci: LaneIndex,
        next_to: NodeId,
        next_id: Option<u8>,
        p: Vec2,
    ) -> Option<(LaneId, f32)> {
        let here = self.lanes_on_road(ci.from, ci.to);
        let there = self.lanes_on_road(ci.to, next_to);
        let id = if here == there {
            next_id.unwrap_or(ci.id)
        } else {
            let mut best: Option<(u8, f32)> = None;
            for k in 0..there {
                let d = self
                    .get_lane(LaneIndex {
                        from: ci.to,
                        to: next_to,
                        id: k,
                    })?
                    .distance(p);
                if best.is_none_or(|(_, bd)| d < bd) {
                    best = Some((k, d));
                }
            }
            best?.0
        };
        let lid = self.id_on_road(ci.to, next_to, id)?;
        Some((lid, self.lane(lid)?.distance(p)))
    }

    /// Breadth-first shortest path of nodes from `start` to `goal`,
    /// exploring successors in increasing node order as highway-env's
    /// `bfs_paths` sorts them; written into `out` as route steps with no
    /// lane (`shortest_path` then `plan_route_to`). Returns whether a path
    /// was found.
    pub fn shortest_path(&self, start: NodeId, goal: NodeId, out: &mut Route) -> bool {
        // Paths are short (a handful of nodes), so a bounded BFS over
        // (node, parent slot) pairs in a fixed queue suffices.
        const Q: usize = 64;
        let mut queue: [(NodeId, u8, u8); Q] = [(NodeId(0), u8::MAX, 0); Q];
        let mut head = 0usize;
        let mut tail = 0usize;
        if let Some(slot) = queue.get_mut(tail) {
            *slot = (start, u8::MAX, 0);
            tail += 1;
        }
        while head < tail {
            let Some(&(node, _, depth)) = queue.get(head) else {
                break;
            };
            let here = head;
            head += 1;
            if usize::from(depth) + 1 >= MAX_ROUTE {
                continue;
            }
            // Successors in sorted order, skipping nodes already on this path.
            let mut last: Option<NodeId> = None;
            loop {
                let next = self
                    .lanes
                    .iter()
                    .filter(|(i, _)| i.from == node && last.is_none_or(|l| i.to > l))
                    .map(|(i, _)| i.to)
                    .min();
                let Some(next) = next else { break };
                last = Some(next);
                if self.on_path(&queue, here, next) {
                    continue;
                }
                if next == goal {
                    return self.write_path(&queue, here, goal, out);
                }
                if self.lanes.iter().any(|(i, _)| i.from == next)
                    && let Some(slot) = queue.get_mut(tail)
                {
                    *slot = (next, u8::try_from(here).unwrap_or(u8::MAX), depth + 1);
                    tail += 1;
                }
            }
        }
        false
    }

    fn on_path(&self, queue: &[(NodeId, u8, u8)], mut at: usize, node: NodeId) -> bool {
        while let Some(&(n, parent, _)) = queue.get(at) {
            if n == node {
                return true;
            }
            at = usize::from(parent);
        }
        false
    }

    fn write_path(
        &self,
        queue: &[(NodeId, u8, u8)],
        at: usize,
        goal: NodeId,
        out: &mut Route,
    ) -> bool {
        let mut nodes = [NodeId(0); MAX_ROUTE + 1];
        let mut n = 0usize;
        if let Some(slot) = nodes.get_mut(n) {
            *slot = goal;
            n += 1;
        }
        let mut k = at;
        while let Some(&(node, parent, _)) = queue.get(k) {
            let Some(slot) = nodes.get_mut(n) else {
                return false;
            };
            *slot = node;
            n += 1;
            k = usize::from(parent);
        }
        let path = nodes.get(..n).unwrap_or(&[]);
        for w in path.windows(2).rev() {
            if let [to, from] = *w
                && out.push(RouteStep { from, to, id: None }).is_err()
            {
                return false;
            }
        }
        true
    }
}

impl<const L: usize> RoadNetwork<L> {
    /// `RoadNetwork.straight_road_network`: `lanes` parallel straight lanes
    /// from `start` (m) for `length` (m), lane `i` at `y = 4 i` before the
    /// rotation by `angle` (rad), all with `speed_limit` (m/s), on road
    /// `nodes.0 → nodes.1`.
    pub fn straight_road(
        &mut self,
        lanes: u8,
        start: f32,
        length: f32,
        angle: f32,
        speed_limit: f32,
        nodes: (NodeId, NodeId),
    ) -> Result<(), SimError> {
        use crate::math::{cos, sin};
        let (c, s) = (cos(angle), sin(angle));
        // highway-env's rotation [[c, s], [-s, c]] applied to column vectors.
        let rot = |p: Vec2| Vec2::new(c * p.x + s * p.y, -s * p.x + c * p.y);
        for k in 0..lanes {
            let y = f32::from(k) * super::lane::DEFAULT_WIDTH;
            let origin = rot(Vec2::new(start, y));
            let end = rot(Vec2::new(start + length, y));
            self.add_lane(nodes.0, nodes.1, Lane::straight(origin, end, speed_limit)?)?;
        }
        Ok(())
    }
}

/// Something a neighbour search found: a vehicle or a static object, by
/// its rank in the world's lists.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Other {
    /// `vehicles[k]`.
    Vehicle(usize),
    /// `objects[k]`.
    Object(usize),
}

/// The result of a neighbour search on one lane: who is just ahead and
/// just behind, each with its abscissa on that lane (m), and the searching
/// vehicle's own abscissa `s` there.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Neighbours {
    /// The preceding vehicle or object, and its abscissa.
    pub front: Option<(Other, f32)>,
    /// The following vehicle or object, and its abscissa.
    pub rear: Option<(Other, f32)>,
    /// The searching vehicle's abscissa on the lane.
    pub s: f32,
}

/// `Road.neighbour_vehicles`: the vehicle (or object) just ahead of and
/// just behind `me` on lane `lane`, projecting `me` onto it. Candidates
/// are every other vehicle, then every object, that lies on that lane
/// with a 1 m margin (with `connected`, also on the next and previous
/// lanes of the same rank, shifted by their lengths). Ahead means
/// `s ≤ s_other`, the smallest such `s_other`, the last candidate winning
/// a tie; behind means `s_other < s`, the largest, the first winning.
#[must_use]
#[inline(never)]
pub fn neighbour_vehicles<const L: usize>(
    net: &RoadNetwork<L>,
    vehicles: &[Vehicle],
    objects: &[Obstacle],
    me: usize,
    lane: LaneId,
    connected: bool,
) -> Neighbours {
    let (Some(lane_ref), Some(li), Some(me_v)) =
        (net.lane(lane), net.index(lane), vehicles.get(me))
    else {
        return Neighbours {
            front: None,
            rear: None,
            s: f32::NAN,
        };
    };
    let s = lane_ref.local_coordinates(me_v.point()).0;
    let mut front: Option<(Other, f32)> = None;
    let mut rear: Option<(Other, f32)> = None;

    let mut search: [Option<(LaneId, f32)>; 1 + 2 * 4] = [None; 9];
    if let Some(first) = search.first_mut() {
        *first = Some((lane, 0.0));
    }
    if connected {
        fill_connected(net, li, lane_ref.length(), &mut search);
    }

    let mut consider = |who: Other, p: Point| {
        for &(sl, offset) in search.iter().flatten() {
            let Some(l) = net.lane(sl) else { continue };
            let (sv, rv) = l.local_coordinates(p);
            if !l.on_lane_local(sv, rv, 1.0) {
                continue;
            }
            let sv = sv + offset;
            if s <= sv && front.is_none_or(|(_, f)| sv <= f) {
                front = Some((who, sv));
            }
            if sv < s && rear.is_none_or(|(_, r)| sv > r) {
                rear = Some((who, sv));
            }
            break;
        }
    };
    for (k, v) in vehicles.iter().enumerate() {
        if k != me {
            consider(Other::Vehicle(k), v.point());
        }
    }
    for (k, o) in objects.iter().enumerate() {
        consider(Other::Object(k), o.position.into());
    }
    Neighbours { front, rear, s }
}

/// Most (body, lane) memberships a [`LaneOccupancy`] records; past that
/// it is incomplete and neighbour searches scan every body instead.
pub const OCCUPANCY_CAPACITY: usize = 256;

/// Most vehicles whose lane re-assignment [`LaneOccupancy::update`] fuses
/// with the index; beyond, it searches each vehicle's closest lane apart.
const MAX_FUSED: usize = 64;

#[derive(Clone, Copy, Debug, Default)]
struct Member {
    /// Rank among vehicles, or among objects when `object`.
    rank: u8,
    object: bool,
    /// Abscissa on the lane (m).
    s: f32,
}

/// Which bodies lie on which lane (with `on_lane`'s 1 m margin) in one
/// frame, each lane's members in body order (vehicles, then objects) with
/// their abscissa. Positions only change in `Road.step`, so one index
/// serves every neighbour search of a `Road.act` pass; a search then scans
/// a lane's few members instead of every body, and visits them in the
/// order `Road.neighbour_vehicles` does, so ties break identically.
#[derive(Clone, Debug)]
pub struct LaneOccupancy<const L: usize> {
    members: heapless::Vec<Member, OCCUPANCY_CAPACITY>,
    range: [(u16, u16); L],
    complete: bool,
}

impl<const L: usize> Default for LaneOccupancy<L> {
    fn default() -> Self {
        Self {
            members: heapless::Vec::new(),
            range: [(0, 0); L],
            complete: false,
        }
    }
}

impl<const L: usize> LaneOccupancy<L> {
    /// Indexes `vehicles` and `objects` on every lane of `net`.
    #[must_use]
    pub fn build(net: &RoadNetwork<L>, vehicles: &[Vehicle], objects: &[Obstacle]) -> Self {
        let mut occ = Self::default();
        occ.index(net, vehicles, objects, None);
        occ
    }

    /// Re-indexes after the vehicles moved, and re-assigns each vehicle's
    /// current lane to the closest one (`Vehicle.on_state_update`, see
    /// [`RoadNetwork::closest_lane`]). Both need every vehicle's local
    /// coordinates on every lane, so they share one pass.
    pub fn update(&mut self, net: &RoadNetwork<L>, vehicles: &mut [Vehicle], objects: &[Obstacle]) {
        let mut best: [Option<(f32, LaneId)>; MAX_FUSED] = [None; MAX_FUSED];
        if vehicles.len() > MAX_FUSED {
            for v in vehicles.iter_mut() {
                if let Some(l) = net.closest_lane(v.position, v.heading) {
                    v.lane = l;
                }
            }
            self.index(net, vehicles, objects, None);
            return;
        }
        self.index(net, vehicles, objects, Some(&mut best));
        for (v, b) in vehicles.iter_mut().zip(best) {
            if let Some((_, l)) = b {
                v.lane = l;
            }
        }
    }

    fn index(
        &mut self,
        net: &RoadNetwork<L>,
        vehicles: &[Vehicle],
        objects: &[Obstacle],
        mut best: Option<&mut [Option<(f32, LaneId)>; MAX_FUSED]>,
    ) {
        self.members.clear();
        self.complete =
            vehicles.len() < usize::from(u8::MAX) && objects.len() < usize::from(u8::MAX);
        for (k, (_, lane)) in net.lanes.iter().enumerate() {
            let start = self.members.len();
            let id = LaneId(u8::try_from(k).unwrap_or(u8::MAX));
            let best = best.as_deref_mut();
            // One monomorphic loop per shape: straight lanes (all of the
            // highway) get their two dot products inlined.
            match &lane.shape {
                LaneShape::Straight(sl) => {
                    let heading = sl.heading;
                    self.scan(
                        lane,
                        id,
                        vehicles,
                        objects,
                        best,
                        |p| sl.local_coordinates(p),
                        |_| heading,
                    );
                }
                _ => self.scan(
                    lane,
                    id,
                    vehicles,
                    objects,
                    best,
                    |p| lane.local_coordinates(p),
                    |s| lane.heading_at(s),
                ),
            }
            if let Some(range) = self.range.get_mut(k) {
                *range = (
                    u16::try_from(start).unwrap_or(u16::MAX),
                    u16::try_from(self.members.len()).unwrap_or(u16::MAX),
                );
            }
        }
    }

    /// Adds the members of one lane and updates each vehicle's closest lane.
    #[inline(always)]
    #[allow(clippy::too_many_arguments)]
    fn scan(
        &mut self,
        lane: &Lane,
        id: LaneId,
        vehicles: &[Vehicle],
        objects: &[Obstacle],
        mut best: Option<&mut [Option<(f32, LaneId)>; MAX_FUSED]>,
        coords: impl Fn(Point) -> (f32, f32),
        heading_at: impl Fn(f32) -> f32,
    ) {
        let length = lane.length();
        let half_width = lane.width / 2.0 + 1.0;
        for (rank, v) in vehicles.iter().enumerate() {
            let (sv, rv) = coords(v.point());
            if let Some(b) = best.as_deref_mut().and_then(|b| b.get_mut(rank)) {
                // `distance_with_heading`; the first minimum wins, as `np.argmin`.
                // Every term is non-negative, so `|r|` alone can rule a lane out.
                if b.is_none_or(|(bd, _)| crate::math::abs(rv) < bd) {
                    let angle =
                        crate::math::abs(crate::math::wrap_to_pi(v.heading - heading_at(sv)));
                    let d =
                        crate::math::abs(rv) + (sv - length).max(0.0) + (0.0 - sv).max(0.0) + angle;
                    if b.is_none_or(|(bd, _)| d < bd) {
                        *b = Some((d, id));
                    }
                }
            }
            // `on_lane(margin = 1)`.
            if crate::math::abs(rv) <= half_width
                && -VEHICLE_LENGTH <= sv
                && sv < length + VEHICLE_LENGTH
            {
                let m = Member {
                    rank: u8::try_from(rank).unwrap_or(u8::MAX),
                    object: false,
                    s: sv,
                };
                self.complete &= self.members.push(m).is_ok();
            }
        }
        for (rank, o) in objects.iter().enumerate() {
            let (sv, rv) = coords(o.position.into());
            if lane.on_lane_local(sv, rv, 1.0) {
                let m = Member {
                    rank: u8::try_from(rank).unwrap_or(u8::MAX),
                    object: true,
                    s: sv,
                };
                self.complete &= self.members.push(m).is_ok();
            }
        }
    }

    /// `neighbour_vehicles` of vehicle `me` (whose abscissa on `lane` is
    /// `s`) from the index, or `None` when the index cannot answer.
    fn query(&self, me: usize, lane: LaneId, s: f32) -> Option<Neighbours> {
        if !self.complete {
            return None;
        }
        let &(a, b) = self.range.get(usize::from(lane.0))?;
        let members = self.members.get(usize::from(a)..usize::from(b))?;
        // ±∞ sentinels are exact here: member abscissae are finite.
        let (mut front, mut s_front) = (None, f32::INFINITY);
        let (mut rear, mut s_rear) = (None, f32::NEG_INFINITY);
        for m in members {
            if !m.object && usize::from(m.rank) == me {
                continue;
            }
            let sv = m.s;
            if s <= sv && sv <= s_front {
                (front, s_front) = (Some(m), sv);
            }
            if sv < s && sv > s_rear {
                (rear, s_rear) = (Some(m), sv);
            }
        }
        let who = |m: &Member| {
            let o = if m.object {
                Other::Object(usize::from(m.rank))
            } else {
                Other::Vehicle(usize::from(m.rank))
            };
            (o, m.s)
        };
        Some(Neighbours {
            front: front.map(who),
            rear: rear.map(who),
            s,
        })
    }
}

/// [`neighbour_vehicles`] answered from a [`LaneOccupancy`] of the same
/// bodies when it can (no connected lanes, index complete), else by the
/// full scan.
#[must_use]
pub fn neighbour_vehicles_indexed<const L: usize>(
    net: &RoadNetwork<L>,
    occupancy: &LaneOccupancy<L>,
    vehicles: &[Vehicle],
    objects: &[Obstacle],
    me: usize,
    lane: LaneId,
    connected: bool,
) -> Neighbours {
    if !connected
        && let (Some(l), Some(v)) = (net.lane(lane), vehicles.get(me))
        && let Some(found) = occupancy.query(me, lane, l.local_coordinates(v.point()).0)
    {
        return found;
    }
    neighbour_vehicles(net, vehicles, objects, me, lane, connected)
}

/// The extra lanes of `neighbour_vehicles_connected_lanes`: for every road
/// leaving `li.to`, its lane of the same rank (or its first), offset by the
/// length of `li`; for every road arriving at `li.from`, likewise, offset by
/// minus its own length.
fn fill_connected<const L: usize>(
    net: &RoadNetwork<L>,
    li: LaneIndex,
    length: f32,
    out: &mut [Option<(LaneId, f32)>],
) {
    let mut slots = out.iter_mut().skip(1);
    let mut last_to: Option<NodeId> = None;
    for (i, _) in net.lanes.iter().filter(|(i, _)| i.from == li.to) {
        if last_to == Some(i.to) {
            continue;
        }
        last_to = Some(i.to);
        let n = net.lanes_on_road(i.from, i.to);
        let id = if li.id < n { li.id } else { 0 };
        if let (Some(lid), Some(slot)) = (net.id_on_road(i.from, i.to, id), slots.next()) {
            *slot = Some((lid, length));
        }
    }
    let mut last_road: Option<(NodeId, NodeId)> = None;
    for (i, _) in net.lanes.iter().filter(|(i, _)| i.to == li.from) {
        if last_road == Some((i.from, i.to)) {
            continue;
        }
        last_road = Some((i.from, i.to));
        let n = net.lanes_on_road(i.from, i.to);
        let id = if li.id < n { li.id } else { 0 };
        if let Some(lid) = net.id_on_road(i.from, i.to, id)
            && let (Some(l), Some(slot)) = (net.lane(lid), slots.next())
        {
            *slot = Some((lid, -l.length()));
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn dict_order_and_closest() {
        let mut net: RoadNetwork<8> = RoadNetwork::new();
        net.straight_road(3, 0.0, 1000.0, 0.0, 30.0, (NodeId(0), NodeId(1)))
            .unwrap();
        assert_eq!(net.len(), 3);
        let c = net.closest_lane(Vec2::new(10.0, 4.9), 0.0).unwrap();
        assert_eq!(net.index(c).unwrap().id, 1);
        // Exactly between lanes 1 and 2: the first wins.
        let c = net.closest_lane(Vec2::new(10.0, 6.0), 0.0).unwrap();
        assert_eq!(net.index(c).unwrap().id, 1);
        assert_eq!(
            net.side_lanes(c),
            [
                net.id_on_road(NodeId(0), NodeId(1), 0),
                net.id_on_road(NodeId(0), NodeId(1), 2)
            ]
        );
    }

    #[test]
    fn insertion_keeps_dict_order() {
        let mut net: RoadNetwork<8> = RoadNetwork::new();
        let l = |y: f32| Lane::straight(Vec2::new(0.0, y), Vec2::new(10.0, y), 20.0).unwrap();
        net.add_lane(NodeId(0), NodeId(1), l(0.0)).unwrap();
        net.add_lane(NodeId(1), NodeId(2), l(1.0)).unwrap();
        net.add_lane(NodeId(0), NodeId(1), l(2.0)).unwrap();
        net.add_lane(NodeId(0), NodeId(3), l(3.0)).unwrap();
        let order: Vec<_> = net
            .iter()
            .map(|(_, i, _)| (i.from.0, i.to.0, i.id))
            .collect();
        assert_eq!(order, vec![(0, 1, 0), (0, 1, 1), (0, 3, 0), (1, 2, 0)]);
    }

    #[test]
    fn bfs_path() {
        let mut net: RoadNetwork<8> = RoadNetwork::new();
        let l = |y: f32| Lane::straight(Vec2::new(0.0, y), Vec2::new(10.0, y), 20.0).unwrap();
        net.add_lane(NodeId(0), NodeId(1), l(0.0)).unwrap();
        net.add_lane(NodeId(1), NodeId(2), l(1.0)).unwrap();
        net.add_lane(NodeId(2), NodeId(3), l(2.0)).unwrap();
        net.add_lane(NodeId(1), NodeId(3), l(3.0)).unwrap();
        let mut r = Route::empty();
        assert!(net.shortest_path(NodeId(0), NodeId(3), &mut r));
        let steps: Vec<_> = r.iter().map(|s| (s.from.0, s.to.0)).collect();
        assert_eq!(steps, vec![(0, 1), (1, 3)]);
    }
}
