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
#[derive(Debug, PartialEq, Serialize, Deserialize)]
pub struct RoadNetwork<const L: usize = 32> {
    lanes: heapless::Vec<(LaneIndex, Lane), L>,
}

impl<const L: usize> Clone for RoadNetwork<L> {
    fn clone(&self) -> Self {
        Self {
            lanes: self.lanes.clone(),
        }
    }

    /// Copies the occupied slots in place.
    fn clone_from(&mut self, source: &Self) {
        self.lanes.clear();
        // Same capacity on both sides: the copy always fits.
        let _ = self.lanes.extend_from_slice(&source.lanes);
    }
}

impl<const L: usize> Default for RoadNetwork<L> {
    fn default() -> Self {
        Self::new()
    }
}

impl<const L: usize> RoadNetwork<L> {
    /// Removes every lane, keeping the memory.
    pub fn clear(&mut self) {
        self.lanes.clear();
    }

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
        // Pushed, then moved back to `at` pair by pair: heapless's `insert`
        // holds a panic for an index past the end.
        self.lanes
            .push((index, lane))
            .map_err(|_| SimError::CapacityFull)?;
        let mut k = self.lanes.len().saturating_sub(1);
        while k > at {
            if let Some([p, q]) = self.lanes.get_mut(k - 1..=k) {
                core::mem::swap(p, q);
            }
            k -= 1;
        }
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

/// Every vehicle but one, by rank in the world's list: what a deciding
/// vehicle reads while the world hands that vehicle itself out mutably,
/// so that `Road.act` needs no copy of it.
#[derive(Clone, Copy, Debug)]
pub struct Others<'a> {
    before: &'a [Vehicle],
    after: &'a [Vehicle],
}

impl<'a> Others<'a> {
    /// The vehicles around rank `before.len()`: those listed before it and
    /// those after it.
    #[must_use]
    pub fn around(before: &'a [Vehicle], after: &'a [Vehicle]) -> Self {
        Self { before, after }
    }

    /// `vehicles` without rank `me`.
    #[must_use]
    pub fn without(vehicles: &'a [Vehicle], me: usize) -> Self {
        Self {
            before: vehicles.get(..me).unwrap_or(vehicles),
            after: vehicles.get(me + 1..).unwrap_or(&[]),
        }
    }

    /// The rank of the vehicle left out.
    #[inline]
    #[must_use]
    pub fn me(&self) -> usize {
        self.before.len()
    }

    /// Vehicle `k`, `None` for the one left out.
    #[inline]
    #[must_use]
    pub fn get(&self, k: usize) -> Option<&'a Vehicle> {
        match k.checked_sub(self.before.len()) {
            None => self.before.get(k),
            Some(0) => None,
            Some(d) => self.after.get(d - 1),
        }
    }

    /// `(rank, vehicle)` in list order.
    pub fn iter(&self) -> impl Iterator<Item = (usize, &'a Vehicle)> + 'a {
        let skip = self.before.len() + 1;
        self.before.iter().enumerate().chain(
            self.after
                .iter()
                .enumerate()
                .map(move |(j, v)| (j + skip, v)),
        )
    }
}

/// `Road.neighbour_vehicles`: the vehicle (or object) just ahead of and
/// just behind the vehicle at `at` on lane `lane`, projecting it onto that
/// lane. Candidates are the `others`, then every object, that lie on that
/// lane with a 1 m margin (with `connected`, also on the next and previous
/// lanes of the same rank, shifted by their lengths). Ahead means
/// `s ≤ s_other`, the smallest such `s_other`, the last candidate winning
/// a tie; behind means `s_other < s`, the largest, the first winning.
#[must_use]
#[inline(never)]
pub fn neighbour_vehicles<const L: usize>(
    net: &RoadNetwork<L>,
    others: Others<'_>,
    at: Point,
    objects: &[Obstacle],
    lane: LaneId,
    connected: bool,
) -> Neighbours {
    let (Some(lane_ref), Some(li)) = (net.lane(lane), net.index(lane)) else {
        return Neighbours {
            front: None,
            rear: None,
            s: f32::NAN,
        };
    };
    let s = lane_ref.local_coordinates(at).0;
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
    for (k, v) in others.iter() {
        consider(Other::Vehicle(k), v.point());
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

/// A member's tag: a vehicle's rank, or `OBJECT` plus an object's rank.
const OBJECT: u16 = 0x100;
/// No member.
const NOBODY: u16 = u16::MAX;
/// No lane yet in [`Closest`].
const NO_LANE: u8 = u8::MAX;

/// `on_lane(margin = 1)` of a lane of `width` and `length` from local
/// coordinates, as [`Lane::on_lane_local`] but without short-circuits,
/// which would branch on every comparison.
#[inline(always)]
fn on_lane_margin(width: f32, length: f32, s: f32, r: f32) -> bool {
    (crate::math::abs(r) <= width / 2.0 + 1.0)
        & (-VEHICLE_LENGTH <= s)
        & (s < length + VEHICLE_LENGTH)
}

/// One step of `get_closest_lane_index`: `best` (distance, lane) after
/// lane `id`, at local coordinates `(s, r)` from a body of `heading`, of
/// `length` and heading `heading_at(s)` ([`Lane::distance_with_heading`];
/// the first minimum wins, as `np.argmin`). `cheap`: `heading_at` costs
/// nothing, so every distance is compared without a branch on the
/// outcome; otherwise, as every term of the distance is non-negative,
/// `|r| >= best` rules the lane out before its heading is computed.
#[inline(always)]
#[allow(clippy::too_many_arguments)]
fn closer(
    best: Option<(f32, u8)>,
    id: u8,
    s: f32,
    r: f32,
    heading: f32,
    length: f32,
    heading_at: impl Fn(f32) -> f32,
    cheap: bool,
) -> Option<(f32, u8)> {
    use crate::math::{abs, max, wrap_to_pi};
    let distance = || {
        let angle = abs(wrap_to_pi(heading - heading_at(s)));
        abs(r) + max(s - length, 0.0) + max(0.0 - s, 0.0) + angle
    };
    Some(match best {
        None => (distance(), id),
        Some((bd, bl)) if cheap => {
            let d = distance();
            let better = d < bd;
            (if better { d } else { bd }, if better { id } else { bl })
        }
        Some((bd, bl)) => {
            if abs(r) < bd {
                let d = distance();
                if d < bd { (d, id) } else { (bd, bl) }
            } else {
                (bd, bl)
            }
        }
    })
}

/// Notes membership `m` as number `found` of `list` when `on`, without a
/// branch on it: which lanes a body is on is unpredictable from one body
/// to the next. Returns the new count; a full list makes the index
/// incomplete.
#[inline(always)]
fn record(
    list: &mut [Membership],
    complete: &mut bool,
    found: usize,
    on: bool,
    m: Membership,
) -> usize {
    if let Some(slot) = list.get_mut(found) {
        *slot = m;
        found + usize::from(on)
    } else {
        *complete &= !on;
        found
    }
}

/// [`crate::math::wrap_to_pi`], its rare out-of-range half kept out of
/// line so that the index's inner loop keeps its values in registers.
#[inline(always)]
fn wrap(x: f32) -> f32 {
    use core::f32::consts::PI;
    #[cold]
    #[inline(never)]
    fn far(x: f32) -> f32 {
        crate::math::wrap_to_pi(x)
    }
    if (-PI..PI).contains(&x) { x } else { far(x) }
}

/// Most vehicles per chunk of [`LaneOccupancy::index_straight`].
const CHUNK: usize = 16;

/// The compensated positions and headings of up to `W` vehicles, one
/// array per quantity.
#[derive(Clone, Copy)]
struct Chunk<const W: usize> {
    x: [f32; W],
    y: [f32; W],
    carry_x: [f32; W],
    carry_y: [f32; W],
    heading: [f32; W],
}

impl<const W: usize> Chunk<W> {
    /// The state of `vehicles` (at most `W`), zeros after them.
    fn of(vehicles: &[Vehicle]) -> Self {
        let mut at = Self {
            x: [0.0; W],
            y: [0.0; W],
            carry_x: [0.0; W],
            carry_y: [0.0; W],
            heading: [0.0; W],
        };
        for (i, v) in vehicles.iter().enumerate() {
            at.set(i, v);
        }
        at
    }

    fn set(&mut self, i: usize, v: &Vehicle) {
        let slots = (
            self.x.get_mut(i),
            self.y.get_mut(i),
            self.carry_x.get_mut(i),
            self.carry_y.get_mut(i),
            self.heading.get_mut(i),
        );
        if let (Some(x), Some(y), Some(cx), Some(cy), Some(h)) = slots {
            (*x, *y) = (v.position.x, v.position.y);
            (*cx, *cy) = (v.position_carry.x, v.position_carry.y);
            *h = v.heading;
        }
    }

    /// Local coordinates `(s, r)` on straight lane `f` (as
    /// `StraightLane.local_coordinates` of the compensated points) and the
    /// heading relative to the lane, not yet wrapped.
    #[inline(always)]
    fn on(&self, f: &Flat) -> ([f32; W], [f32; W], [f32; W]) {
        let mut s = [0.0f32; W];
        let mut r = [0.0f32; W];
        let mut w = [0.0f32; W];
        let points = self
            .x
            .iter()
            .zip(&self.y)
            .zip(self.carry_x.iter().zip(&self.carry_y));
        for ((s, r), ((&x, &y), (&cx, &cy))) in s.iter_mut().zip(r.iter_mut()).zip(points) {
            let (dx, dy) = ((x - f.start.x) - cx, (y - f.start.y) - cy);
            *s = dx * f.direction.x + dy * f.direction.y;
            *r = dx * f.lateral.x + dy * f.lateral.y;
        }
        for (w, &h) in w.iter_mut().zip(&self.heading) {
            *w = h - f.heading;
        }
        (s, r, w)
    }
}

/// A straight lane's geometry as the index reads it.
#[derive(Clone, Copy, Debug, Default)]
struct Flat {
    start: Vec2,
    direction: Vec2,
    lateral: Vec2,
    length: f32,
    heading: f32,
    /// Half the width plus `on_lane`'s 1 m margin.
    half_width: f32,
    /// `length + VEHICLE_LENGTH`, the end of `on_lane`.
    end: f32,
}

/// A body on a lane: the first pass of [`LaneOccupancy`]'s index.
#[derive(Clone, Copy, Debug, Default)]
struct Membership {
    lane: u8,
    who: u16,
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
    /// Members' abscissae (m), lane after lane.
    s: [f32; OCCUPANCY_CAPACITY],
    /// Members' tags, in step with `s`.
    who: [u16; OCCUPANCY_CAPACITY],
    len: usize,
    /// Each lane's members, `s[a..b]`.
    range: [(u16, u16); L],
    /// Memberships as found, body by body (scratch of the index).
    found: [Membership; OCCUPANCY_CAPACITY],
    /// The lanes' geometry when they are all straight (scratch of the index).
    flat: [Flat; L],
    /// Each vehicle's neighbours on its current lane, found once per frame
    /// (`lane == NO_LANE` when it is not on it, or beyond `MAX_FUSED` vehicles).
    own: [Own; MAX_FUSED],
    complete: bool,
    /// Whether `flat` is copied from the network on every index or kept.
    geometry: Geometry,
}

/// Whether [`LaneOccupancy`] copies the lanes' geometry on every index.
#[derive(Clone, Copy, Debug, PartialEq)]
enum Geometry {
    /// Copied on every index: callers may pass another network each time.
    Copied,
    /// Copied on the first index, then kept (whether every lane is
    /// straight, once known): the caller passes one unchanged network.
    Kept(Option<bool>),
}

/// A vehicle's neighbours on its own lane, as member tags (`NOBODY` for
/// none) and abscissae.
#[derive(Clone, Copy, Debug)]
struct Own {
    lane: u8,
    s: f32,
    front: (u16, f32),
    rear: (u16, f32),
}

impl Own {
    const NONE: Self = Self {
        lane: NO_LANE,
        s: 0.0,
        front: (NOBODY, 0.0),
        rear: (NOBODY, 0.0),
    };
}

impl<const L: usize> Default for LaneOccupancy<L> {
    #[inline(always)]
    fn default() -> Self {
        Self {
            s: [0.0; OCCUPANCY_CAPACITY],
            who: [NOBODY; OCCUPANCY_CAPACITY],
            len: 0,
            range: [(0, 0); L],
            found: [Membership::default(); OCCUPANCY_CAPACITY],
            flat: [Flat::default(); L],
            own: [Own::NONE; MAX_FUSED],
            complete: false,
            geometry: Geometry::Copied,
        }
    }
}

impl<const L: usize> LaneOccupancy<L> {
    /// Indexes `vehicles` and `objects` on every lane of `net`.
    #[must_use]
    pub fn build(net: &RoadNetwork<L>, vehicles: &[Vehicle], objects: &[Obstacle]) -> Self {
        let mut occ = Self::default();
        occ.rebuild(net, vehicles, objects);
        occ
    }

    /// Back to [`LaneOccupancy::default`], in place (a world keeps its
    /// index between steps and starts each step from this): field by
    /// field, as `*self = Self::default()` builds the 6.5 kB default on
    /// the stack first. The pattern names every field, so a new one does
    /// not compile until it is reset here too.
    pub fn clear(&mut self) {
        let Self {
            s,
            who,
            len,
            range,
            found,
            flat,
            own,
            complete,
            geometry,
        } = self;
        s.fill(0.0);
        who.fill(NOBODY);
        *len = 0;
        range.fill((0, 0));
        found.fill(Membership::default());
        flat.fill(Flat::default());
        own.fill(Own::NONE);
        *complete = false;
        *geometry = Geometry::Copied;
    }

    /// [`LaneOccupancy::build`] in place, reusing this index's storage
    /// rather than returning a new one (6.5 kB at `L = 32`) by value.
    pub fn rebuild(&mut self, net: &RoadNetwork<L>, vehicles: &[Vehicle], objects: &[Obstacle]) {
        self.index(net, vehicles, objects, None, true);
        self.locate(net, vehicles);
    }

    /// Promises that every later call passes the same network, unchanged
    /// (a world's road during one policy step), so the lanes' geometry is
    /// copied once, not on every frame.
    pub(super) fn keep_geometry(&mut self) {
        self.geometry = Geometry::Kept(None);
    }

    /// Re-indexes after the vehicles moved, and re-assigns each vehicle's
    /// current lane to the closest one (`Vehicle.on_state_update`, see
    /// [`RoadNetwork::closest_lane`]). Both need every vehicle's local
    /// coordinates on every lane, so they share one pass.
    pub fn update(&mut self, net: &RoadNetwork<L>, vehicles: &mut [Vehicle], objects: &[Obstacle]) {
        self.reassign(net, vehicles, objects, true);
    }

    /// The lane re-assignment of [`LaneOccupancy::update`] alone, for the
    /// last frame of a step, whose index nobody reads: the index is left
    /// incomplete, so a search on it would scan every body instead.
    pub fn assign_lanes(
        &mut self,
        net: &RoadNetwork<L>,
        vehicles: &mut [Vehicle],
        objects: &[Obstacle],
    ) {
        self.reassign(net, vehicles, objects, false);
    }

    /// [`LaneOccupancy::update`], re-indexing only with `members`.
    fn reassign(
        &mut self,
        net: &RoadNetwork<L>,
        vehicles: &mut [Vehicle],
        objects: &[Obstacle],
        members: bool,
    ) {
        if vehicles.len() > MAX_FUSED {
            for v in vehicles.iter_mut() {
                if let Some(l) = net.closest_lane(v.point(), v.heading) {
                    v.lane = l;
                }
            }
            if members {
                self.index(net, vehicles, objects, None, true);
                self.locate(net, vehicles);
            } else {
                self.complete = false;
            }
            return;
        }
        let mut closest = [NO_LANE; MAX_FUSED];
        self.index(net, vehicles, objects, Some(&mut closest), members);
        for (v, &l) in vehicles.iter_mut().zip(closest.iter()) {
            if l != NO_LANE {
                v.lane = LaneId(l);
            }
        }
        if members {
            self.locate(net, vehicles);
        }
    }

    /// Finds each vehicle's neighbours on its current lane: in a lane's
    /// sorted members they are next to it, unless abscissae tie.
    fn locate(&mut self, net: &RoadNetwork<L>, vehicles: &[Vehicle]) {
        let mut lane_of = [NO_LANE; MAX_FUSED];
        for (l, v) in lane_of.iter_mut().zip(vehicles) {
            *l = v.lane.0;
        }
        for o in self.own.iter_mut().take(vehicles.len()) {
            o.lane = NO_LANE;
        }
        let lanes = self.range.iter().take(net.lanes.len());
        for (k, &(a, b)) in (0u8..).zip(lanes) {
            let range = usize::from(a)..usize::from(b);
            let (Some(ss), Some(ww)) = (self.s.get(range.clone()), self.who.get(range)) else {
                continue;
            };
            let mut ties = false;
            for (x, y) in ss.iter().zip(ss.iter().skip(1)) {
                ties |= x == y;
            }
            let mut previous = (NOBODY, 0.0f32);
            for (p, (&sv, &w)) in ss.iter().zip(ww).enumerate() {
                let here = (w, sv);
                let own = lane_of.get(usize::from(w)) == Some(&k);
                if let (true, Some(slot)) = (own, self.own.get_mut(usize::from(w))) {
                    let (front, rear) = if ties {
                        let (f, r) = around(ss, p, sv);
                        let member = |i: usize| match (ww.get(i), ss.get(i)) {
                            (Some(&w), Some(&s)) => (w, s),
                            _ => (NOBODY, 0.0),
                        };
                        (
                            f.map_or((NOBODY, 0.0), member),
                            r.map_or((NOBODY, 0.0), member),
                        )
                    } else {
                        let next = match (ww.get(p + 1), ss.get(p + 1)) {
                            (Some(&w), Some(&s)) => (w, s),
                            _ => (NOBODY, 0.0),
                        };
                        (next, previous)
                    };
                    *slot = Own {
                        lane: k,
                        s: sv,
                        front,
                        rear,
                    };
                }
                previous = here;
            }
        }
    }

    /// `neighbour_vehicles` of vehicle `me` on its own lane `lane` as found
    /// by the last index, or `None` when it is not a member of that lane.
    #[must_use]
    pub fn own(&self, me: usize, lane: LaneId) -> Option<Neighbours> {
        let own = self
            .own
            .get(me)
            .filter(|o| o.lane == lane.0 && self.complete)?;
        let found = |(w, s): (u16, f32)| (w != NOBODY).then(|| decode((w, s)));
        Some(Neighbours {
            front: found(own.front),
            rear: found(own.rear),
            s: own.s,
        })
    }

    /// Finds every body's lanes (and, into `closest`, each vehicle's
    /// closest lane), then groups the memberships by lane, each lane's in
    /// body order, and sorts each lane's by abscissa. Without `members`,
    /// only the closest lanes are found, and the index is left incomplete.
    fn index(
        &mut self,
        net: &RoadNetwork<L>,
        vehicles: &[Vehicle],
        objects: &[Obstacle],
        mut closest: Option<&mut [u8; MAX_FUSED]>,
        members: bool,
    ) {
        self.len = 0;
        self.complete = vehicles.len() < usize::from(u8::MAX)
            && objects.len() < usize::from(u8::MAX)
            && net.lanes.len() <= L;
        let mut found = 0usize;
        let straight = match self.geometry {
            Geometry::Kept(Some(straight)) => straight,
            Geometry::Kept(None) => {
                let straight = self.flatten(net);
                self.geometry = Geometry::Kept(Some(straight));
                straight
            }
            Geometry::Copied => self.flatten(net),
        };
        if straight {
            let lanes = net.lanes.len();
            found = if members {
                self.index_straight::<true>(vehicles, closest.as_deref_mut(), lanes)
            } else {
                self.index_straight::<false>(vehicles, closest.as_deref_mut(), lanes)
            };
        }
        for (rank, v) in vehicles.iter().enumerate().filter(|_| !straight) {
            let p = v.point();
            let who = u16::try_from(rank).unwrap_or(NOBODY);
            // `get_closest_lane_index`: the first minimum of
            // `distance_with_heading` wins, as `np.argmin`.
            let mut best: Option<(f32, u8)> = None;
            let fuse = closest.is_some();
            for (k, (_, lane)) in net.lanes.iter().enumerate() {
                let id = u8::try_from(k).unwrap_or(NO_LANE);
                // One inlined body per shape: straight lanes (all of the
                // highway) get their dot products and constant heading inline.
                let (on, sv) = match &lane.shape {
                    LaneShape::Straight(sl) => {
                        let (sv, rv) = sl.local_coordinates(p);
                        if fuse {
                            best = closer(
                                best,
                                id,
                                sv,
                                rv,
                                v.heading,
                                sl.length,
                                |_| sl.heading,
                                true,
                            );
                        }
                        (on_lane_margin(lane.width, sl.length, sv, rv), sv)
                    }
                    _ => {
                        let (sv, rv) = lane.local_coordinates(p);
                        if fuse {
                            let heading_at = |s| lane.heading_at(s);
                            best = closer(
                                best,
                                id,
                                sv,
                                rv,
                                v.heading,
                                lane.length(),
                                heading_at,
                                false,
                            );
                        }
                        (on_lane_margin(lane.width, lane.length(), sv, rv), sv)
                    }
                };
                if members {
                    found = self.record(found, on, id, who, sv);
                }
            }
            if let (Some(c), Some((_, l))) =
                (closest.as_deref_mut().and_then(|c| c.get_mut(rank)), best)
            {
                *c = l;
            }
        }
        if !members {
            self.complete = false;
            return;
        }
        for (rank, o) in objects.iter().enumerate() {
            let who = OBJECT | u16::try_from(rank).unwrap_or(0xFF);
            for (k, (_, lane)) in net.lanes.iter().enumerate() {
                let (sv, rv) = lane.local_coordinates(o.position);
                let id = u8::try_from(k).unwrap_or(NO_LANE);
                let on = on_lane_margin(lane.width, lane.length(), sv, rv);
                found = self.record(found, on, id, who, sv);
            }
        }
        self.group(net.lanes.len(), found);
    }

    /// Copies the lanes' geometry into `flat` when every lane is straight.
    fn flatten(&mut self, net: &RoadNetwork<L>) -> bool {
        for (f, (_, lane)) in self.flat.iter_mut().zip(net.lanes.iter()) {
            let LaneShape::Straight(sl) = &lane.shape else {
                return false;
            };
            *f = Flat {
                start: sl.start,
                direction: sl.direction,
                lateral: sl.direction_lateral,
                length: sl.length,
                heading: sl.heading,
                half_width: lane.width / 2.0 + 1.0,
                end: sl.length + VEHICLE_LENGTH,
            };
        }
        net.lanes.len() <= L
    }

    /// The vehicles' part of [`LaneOccupancy::index`] on a network of
    /// `lanes` straight lanes, from `flat`. Vehicles go by chunks of
    /// [`CHUNK`], their state gathered into arrays, so that the geometry of
    /// a chunk on a lane compiles to vector instructions (the same IEEE
    /// operations in the same order, element by element). A last chunk of
    /// 1, up to 4 or up to 8 vehicles (the ego alone of SPEC §6.5's
    /// prediction, a small scene) goes in arrays of that width, not
    /// computing 16 lanes of padding.
    #[inline(never)]
    fn index_straight<const MEMBERS: bool>(
        &mut self,
        vehicles: &[Vehicle],
        mut closest: Option<&mut [u8; MAX_FUSED]>,
        lanes: usize,
    ) -> usize {
        let mut found = 0usize;
        let mut first = 0usize;
        while let Some(rest) = vehicles.get(first..).filter(|r| !r.is_empty()) {
            let closest = closest.as_deref_mut();
            let (found_now, taken) = match rest.len() {
                0..=1 => self.chunk_straight::<MEMBERS, 1>(rest, first, closest, lanes, found),
                2..=4 => self.chunk_straight::<MEMBERS, 4>(rest, first, closest, lanes, found),
                5..=8 => self.chunk_straight::<MEMBERS, 8>(rest, first, closest, lanes, found),
                _ => {
                    let chunk = rest.get(..CHUNK).unwrap_or(rest);
                    self.chunk_straight::<MEMBERS, CHUNK>(chunk, first, closest, lanes, found)
                }
            };
            found = found_now;
            first += taken;
        }
        found
    }

    /// [`LaneOccupancy::index_straight`] for the `chunk` of (at most `W`)
    /// vehicles from rank `first` on, after `found` memberships. Returns
    /// the memberships found so far and the vehicles taken.
    #[inline(always)]
    fn chunk_straight<const MEMBERS: bool, const W: usize>(
        &mut self,
        chunk: &[Vehicle],
        first: usize,
        closest: Option<&mut [u8; MAX_FUSED]>,
        lanes: usize,
        mut found: usize,
    ) -> (usize, usize) {
        use crate::math::abs;
        let chunk = chunk.get(..W).unwrap_or(chunk);
        let flat = self.flat.get(..lanes).unwrap_or(&[]);
        let (list, complete) = (&mut self.found, &mut self.complete);
        let at = Chunk::<W>::of(chunk);
        let mut best_d = [0.0f32; W];
        let mut best_lane = [0u8; W];
        // The chunk's vehicles, one bit each.
        let live = u32::MAX >> (32 - chunk.len().clamp(1, 32));
        for (k, f) in flat.iter().enumerate() {
            let id = u8::try_from(k).unwrap_or(NO_LANE);
            let (s, r, w) = at.on(f);
            // `distance_with_heading`: `|r| + max(s - length, 0) +
            // max(-s, 0) + |angle|`. The maxima are written as
            // selections, which vectorise; they differ from `f32::max`
            // only in the sign of a zero, which no sum or comparison
            // of these non-negative distances can tell.
            let positive = |x: f32| if x > 0.0 { x } else { 0.0 };
            let mut d = [0.0f32; W];
            let mut wrapped = false;
            for (((d, &s), &r), &w) in d.iter_mut().zip(&s).zip(&r).zip(&w) {
                *d = abs(r) + positive(s - f.length) + positive(0.0 - s) + abs(w);
                wrapped |= !(-core::f32::consts::PI..core::f32::consts::PI).contains(&w);
            }
            // An angle out of [-π, π) is wrapped first (rarely needed).
            if wrapped {
                for (((d, &s), &r), &w) in d.iter_mut().zip(&s).zip(&r).zip(&w) {
                    let angle = abs(wrap(w));
                    *d = abs(r) + positive(s - f.length) + positive(0.0 - s) + angle;
                }
            }
            // The first minimum wins, as `np.argmin`.
            if k == 0 {
                best_d = d;
                best_lane = [id; W];
            } else {
                for ((bd, bl), &d) in best_d.iter_mut().zip(best_lane.iter_mut()).zip(&d) {
                    let better = d < *bd;
                    *bd = if better { d } else { *bd };
                    *bl = if better { id } else { *bl };
                }
            }
            // `on_lane(margin = 1)`, as one bit per vehicle of the chunk:
            // a vehicle is on one or two of the lanes, so visiting the
            // set bits records its memberships without a pass over
            // every (vehicle, lane) pair.
            if !MEMBERS {
                continue;
            }
            let mut on = [false; W];
            for ((on, &s), &r) in on.iter_mut().zip(&s).zip(&r) {
                *on = (abs(r) <= f.half_width) & (-VEHICLE_LENGTH <= s) & (s < f.end);
            }
            let mut bits = 0u32;
            for (k, &on) in on.iter().enumerate() {
                bits |= u32::from(on) << k;
            }
            bits &= live;
            while bits != 0 {
                let i = bits.trailing_zeros() as usize;
                bits &= bits - 1;
                let who = u16::try_from(first + i).unwrap_or(NOBODY);
                let s = s.get(i).copied().unwrap_or(f32::NAN);
                found = record(list, complete, found, true, Membership { lane: id, who, s });
            }
        }
        if let Some(closest) = closest {
            let slots = closest.iter_mut().skip(first).take(chunk.len());
            for (slot, &l) in slots.zip(&best_lane) {
                *slot = if flat.is_empty() { NO_LANE } else { l };
            }
        }
        (found, chunk.len())
    }

    /// [`record`] into this index.
    #[inline(always)]
    fn record(&mut self, found: usize, on: bool, lane: u8, who: u16, s: f32) -> usize {
        record(
            &mut self.found,
            &mut self.complete,
            found,
            on,
            Membership { lane, who, s },
        )
    }

    /// Groups the first `found` memberships by lane (a stable counting
    /// sort, so each lane's stay in body order), then sorts each lane's by
    /// abscissa.
    fn group(&mut self, lanes: usize, found: usize) {
        let found = self.found.get(..found).unwrap_or(&[]);
        let mut next = [0u16; L];
        for m in found {
            if let Some(c) = next.get_mut(usize::from(m.lane)) {
                *c += 1;
            }
        }
        let mut start = 0u16;
        for (range, c) in self.range.iter_mut().zip(next.iter_mut()).take(lanes) {
            let count = *c;
            *range = (start, start + count);
            *c = start;
            start += count;
        }
        // Up to 16 vehicles and no object, the memberships come lane after
        // lane already (see `index_straight`): the counting sort keeps them
        // where they are.
        if found
            .windows(2)
            .all(|w| matches!(w, [a, b] if a.lane <= b.lane))
        {
            let slots = self.s.iter_mut().zip(self.who.iter_mut());
            for ((s, w), m) in slots.zip(found) {
                *s = m.s;
                *w = m.who;
            }
        } else {
            for m in found {
                if let Some(c) = next.get_mut(usize::from(m.lane)) {
                    let at = usize::from(*c);
                    if let (Some(s), Some(w)) = (self.s.get_mut(at), self.who.get_mut(at)) {
                        *s = m.s;
                        *w = m.who;
                    }
                    *c += 1;
                }
            }
        }
        self.len = usize::from(start);
        for k in 0..lanes {
            if let Some(&(a, b)) = self.range.get(k) {
                self.sort(usize::from(a), usize::from(b));
            }
        }
    }

    /// Sorts the members in `a..b` by abscissa, stably, so members of
    /// equal abscissa stay in body order. Bodies keep their order along a
    /// lane from frame to frame, and highway-env spawns each ahead of the
    /// previous, so this insertion sort does little work.
    fn sort(&mut self, a: usize, b: usize) {
        let (Some(s), Some(w)) = (self.s.get_mut(a..b), self.who.get_mut(a..b)) else {
            return;
        };
        for i in 1..s.len() {
            let mut j = i;
            while let (Some(&x), Some(&y)) = (s.get(j.wrapping_sub(1)), s.get(j)) {
                if x <= y {
                    break;
                }
                // Pairs matched by pattern: a swap by index could panic.
                if let Some([p, q]) = s.get_mut(j - 1..=j) {
                    core::mem::swap(p, q);
                }
                if let Some([p, q]) = w.get_mut(j - 1..=j) {
                    core::mem::swap(p, q);
                }
                j -= 1;
            }
        }
    }

    /// `neighbour_vehicles` of vehicle `me` (whose abscissa on `lane` is
    /// `s`) from the index, or `None` when the index cannot answer.
    ///
    /// Members are sorted by abscissa, ties in body order, so the front is
    /// the last of the first run at or after `s` and the rear the first of
    /// the last run before it. `me`'s own membership, if any, has exactly
    /// the abscissa `s` (the same arithmetic), hence sits in the first run
    /// and is skipped there; the rare other cases are left to the scan.
    #[must_use]
    pub fn query(&self, me: usize, lane: LaneId, s: f32) -> Option<Neighbours> {
        if !self.complete || s.is_nan() {
            return None;
        }
        let &(a, b) = self.range.get(usize::from(lane.0))?;
        let range = usize::from(a)..usize::from(b);
        let (ss, ww) = (self.s.get(range.clone())?, self.who.get(range)?);
        // A complete index has fewer than 255 vehicles, so `me` fits.
        let me = u16::try_from(me).unwrap_or(NOBODY);
        let split = ss.partition_point(|&sv| sv < s);
        let mut front = None;
        let mut first = split;
        while ww.get(first) == Some(&me) {
            first += 1;
        }
        if let (Some(&sf), Some(&wf)) = (ss.get(first), ww.get(first)) {
            let mut last = (wf, sf);
            for (&sv, &w) in ss.iter().zip(ww).skip(first + 1) {
                if sv != sf {
                    break;
                }
                if w != me {
                    last = (w, sv);
                }
            }
            front = Some(last);
        }
        let mut rear = None;
        if let Some(&sr) = split.checked_sub(1).and_then(|k| ss.get(k)) {
            let run = ss
                .get(..split)?
                .iter()
                .rev()
                .take_while(|&&sv| sv == sr)
                .count();
            let wr = *ww.get(split - run)?;
            if wr == me {
                return None;
            }
            rear = Some((wr, sr));
        }
        Some(Neighbours {
            front: front.map(decode),
            rear: rear.map(decode),
            s,
        })
    }
}

/// The neighbours of member `p` at abscissa `s` among a lane's members
/// sorted by abscissa `ss`: the front is the last other member of `p`'s run
/// of equal abscissae, else the last of the next run; the rear is the first
/// of the previous run (`Road.neighbour_vehicles`' tie rules).
fn around(ss: &[f32], p: usize, s: f32) -> (Option<usize>, Option<usize>) {
    let at = |i: usize| ss.get(i).copied().unwrap_or(f32::NAN);
    // The run of abscissa `s` around `p`: `[lo, hi)`.
    let mut hi = p + 1;
    while at(hi) == s {
        hi += 1;
    }
    let mut lo = p;
    while lo > 0 && at(lo - 1) == s {
        lo -= 1;
    }
    let front = if hi > p + 1 {
        Some(hi - 1)
    } else if lo < p {
        Some(p - 1)
    } else if hi < ss.len() {
        let v = at(hi);
        let mut f = hi;
        while at(f + 1) == v {
            f += 1;
        }
        Some(f)
    } else {
        None
    };
    let rear = lo.checked_sub(1).map(|mut r| {
        let v = at(r);
        while r > 0 && at(r - 1) == v {
            r -= 1;
        }
        r
    });
    (front, rear)
}

/// A member's tag and abscissa as a search result.
fn decode((w, s): (u16, f32)) -> (Other, f32) {
    let o = if w & OBJECT != 0 {
        Other::Object(usize::from(w & !OBJECT))
    } else {
        Other::Vehicle(usize::from(w))
    };
    (o, s)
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
