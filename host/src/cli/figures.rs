//! The figures of `ctrail run`, `ctrail sim`, `ctrail replay` and
//! `ctrail eval`: top views of the road with vehicles and their paths,
//! trust over time, and success rates per method.
//!
//! Top views keep highway-env's orientation: `x` to the right, `y`
//! downwards (lane 0 on top, "left" is up). A highway is hundreds of metres
//! long and 16 m wide, so a view is cropped to where the vehicles are and,
//! when a true-scale view would be a sliver, `y` is stretched; the factor
//! is printed on the figure and the axes stay in metres.

use super::shield_marks;
use crate::svg::{Frame, Svg, Swatch, legend};
use ctrail_core::Action;
use ctrail_core::planner::TrustReport;
use ctrail_core::sim::CutIn;
use ctrail_core::sim::kinematics::{Driver, LENGTH, OBSTACLE_SIZE, WIDTH};
use ctrail_core::sim::{RoadNetwork, World};
use ctrail_host::dataset::{Layout, Recording};
use ctrail_host::episode::EpisodeLog;
use ctrail_host::replay::{ReplayLog, frames_per_step};
use std::collections::BTreeMap;
use std::fmt::Write;

/// The ego's colour.
const EGO: &str = "#d62728";
/// The ego's outline.
const EGO_EDGE: &str = "#6b0f10";
/// Other vehicles' colour.
const OTHER: &str = "#4c78a8";
/// Other vehicles' outline.
const OTHER_EDGE: &str = "#1f3b5c";
/// Aggressive vehicles' colour (the robustness test's cut-in drivers).
const AGGRESSIVE: &str = "#9467bd";
/// Aggressive vehicles' outline.
const AGGRESSIVE_EDGE: &str = "#4a2d6b";
/// The reference driver's colour.
const REFERENCE: &str = "#222222";
/// Road surface.
const ROAD: &str = "#e3e3e3";
/// Lane edges.
const LANE_EDGE: &str = "#a8a8a8";
/// Margin around what a view shows, m.
const MARGIN: f64 = 10.0;
/// Widest span a view shows before it follows the ego instead, m.
const MAX_SPAN: f64 = 320.0;
/// How far across the ego's path a trajectory view reaches for others, m.
const REACH: f64 = 15.0;
/// How far a view that follows the ego reaches behind and ahead of it, m.
const FOLLOW: (f64, f64) = (60.0, 120.0);

/// One vehicle at one instant.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Body {
    /// Its identifier.
    pub id: u32,
    /// Centre, m.
    pub x: f64,
    /// Centre, m (to the ego's right when it heads along `+x`).
    pub y: f64,
    /// Heading, rad.
    pub heading: f64,
    /// Whether it is the ego.
    pub ego: bool,
    /// Whether it is an aggressive driver (of the robustness test).
    pub aggressive: bool,
    /// Whether it has crashed.
    pub crashed: bool,
}

/// Every vehicle and obstacle of a world after a policy step.
#[derive(Clone, Debug, PartialEq)]
pub struct Snapshot {
    /// Policy steps done.
    pub step: u32,
    /// Policy time, s (steps over the policy frequency).
    pub time: f64,
    /// The vehicles.
    pub bodies: Vec<Body>,
    /// Obstacles: centre and heading.
    pub obstacles: Vec<(f64, f64, f64)>,
}

impl Snapshot {
    /// The vehicles of `world`, `ego_id` marked as the ego.
    #[must_use]
    pub fn of(world: &World, ego_id: u32, step: u32) -> Self {
        Snapshot {
            step,
            time: f64::from(step) / f64::from(world.config().policy_frequency.max(1)),
            bodies: world
                .vehicles()
                .iter()
                .map(|v| Body {
                    id: v.id,
                    x: f64::from(v.position.x),
                    y: f64::from(v.position.y),
                    heading: f64::from(v.heading),
                    ego: v.id == ego_id,
                    aggressive: matches!(v.driver, Driver::Idm(s) if s.cut_in != CutIn::Calm),
                    crashed: v.crashed,
                })
                .collect(),
            obstacles: world
                .objects()
                .iter()
                .map(|o| {
                    (
                        f64::from(o.position.x),
                        f64::from(o.position.y),
                        f64::from(o.heading),
                    )
                })
                .collect(),
        }
    }

    /// The ego, if present.
    #[must_use]
    pub fn ego(&self) -> Option<&Body> {
        self.bodies.iter().find(|b| b.ego)
    }
}

/// An axis-aligned box of world coordinates, m.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Bounds {
    /// Smallest `x`.
    pub x0: f64,
    /// Largest `x`.
    pub x1: f64,
    /// Smallest `y`.
    pub y0: f64,
    /// Largest `y`.
    pub y1: f64,
}

impl Bounds {
    /// The box holding nothing.
    pub const EMPTY: Bounds = Bounds {
        x0: f64::INFINITY,
        x1: f64::NEG_INFINITY,
        y0: f64::INFINITY,
        y1: f64::NEG_INFINITY,
    };

    /// The box of some points.
    #[must_use]
    pub fn of(points: impl IntoIterator<Item = (f64, f64)>) -> Self {
        points.into_iter().fold(Bounds::EMPTY, Bounds::with)
    }

    /// This box grown to hold a point (non-finite points are skipped).
    #[must_use]
    pub fn with(self, (x, y): (f64, f64)) -> Self {
        if !(x.is_finite() && y.is_finite()) {
            return self;
        }
        Bounds {
            x0: self.x0.min(x),
            x1: self.x1.max(x),
            y0: self.y0.min(y),
            y1: self.y1.max(y),
        }
    }

    /// Whether it holds at least a point.
    #[must_use]
    pub fn is_empty(&self) -> bool {
        !(self.x0 <= self.x1 && self.y0 <= self.y1)
    }

    /// Grown by `m` on every side.
    #[must_use]
    pub fn grow(self, m: f64) -> Self {
        Bounds {
            x0: self.x0 - m,
            x1: self.x1 + m,
            y0: self.y0 - m,
            y1: self.y1 + m,
        }
    }

    /// The overlap with `o`, or `self` when they do not overlap.
    #[must_use]
    pub fn clip_to(self, o: Bounds) -> Self {
        let c = Bounds {
            x0: self.x0.max(o.x0),
            x1: self.x1.min(o.x1),
            y0: self.y0.max(o.y0),
            y1: self.y1.min(o.y1),
        };
        if c.is_empty() { self } else { c }
    }

    /// Width, m.
    #[must_use]
    pub fn width(&self) -> f64 {
        self.x1 - self.x0
    }

    /// Height, m.
    #[must_use]
    pub fn height(&self) -> f64 {
        self.y1 - self.y0
    }
}

/// The outline of every lane, as polygons of world points.
#[must_use]
pub fn lane_outlines(road: &RoadNetwork) -> Vec<Vec<(f64, f64)>> {
    road.iter()
        .map(|(_, _, lane)| {
            let length = lane.length();
            let straight = matches!(lane.shape, ctrail_core::sim::LaneShape::Straight(_));
            // Curves every 2 m; at most 400 points per edge.
            let n: u16 = if straight {
                1
            } else {
                (length / 2.0).ceil().clamp(2.0, 400.0) as u16
            };
            let half = lane.width / 2.0;
            let edge = |r: f32| -> Vec<(f64, f64)> {
                (0..=n)
                    .map(|k| {
                        let p = lane.position(length * f32::from(k) / f32::from(n), r);
                        (f64::from(p.x), f64::from(p.y))
                    })
                    .collect()
            };
            let mut outline = edge(-half);
            outline.extend(edge(half).into_iter().rev());
            outline
        })
        .collect()
}

/// The vehicles of `snapshots` and the `extra` points (such as paths)
/// with a margin, inside the road.
fn around(outlines: &[Vec<(f64, f64)>], snapshots: &[&Snapshot], extra: &[(f64, f64)]) -> Bounds {
    let road = Bounds::of(outlines.iter().flatten().copied()).grow(3.0);
    let bodies = snapshots.iter().flat_map(|s| s.bodies.iter());
    let b = Bounds::of(bodies.map(|b| (b.x, b.y)).chain(extra.iter().copied()))
        .grow(MARGIN)
        .clip_to(road);
    if b.is_empty() {
        Bounds {
            x0: 0.0,
            x1: 100.0,
            y0: 0.0,
            y1: 20.0,
        }
    } else {
        b
    }
}

/// How the views of a run are framed: one area for all when it is small
/// enough, else a window of fixed size that follows the ego along the
/// long side(s).
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Framing {
    shared: Bounds,
    follow_x: bool,
    follow_y: bool,
}

impl Framing {
    /// The framing of every vehicle in `snapshots`.
    #[must_use]
    pub fn new(outlines: &[Vec<(f64, f64)>], snapshots: &[&Snapshot]) -> Self {
        let shared = around(outlines, snapshots, &[]);
        Framing {
            shared,
            follow_x: shared.width() > MAX_SPAN,
            follow_y: shared.height() > MAX_SPAN,
        }
    }

    /// Whether the view follows the ego.
    #[must_use]
    pub fn follows(&self) -> bool {
        self.follow_x || self.follow_y
    }

    /// The area shown for snapshot `s`.
    #[must_use]
    pub fn at(&self, s: &Snapshot) -> Bounds {
        let mut b = self.shared;
        if let Some(e) = s.ego() {
            if self.follow_x {
                (b.x0, b.x1) = (e.x - FOLLOW.0, e.x + FOLLOW.1);
            }
            if self.follow_y {
                let half = (FOLLOW.0 + FOLLOW.1) / 2.0;
                (b.y0, b.y1) = (e.y - half, e.y + half);
            }
        }
        b
    }
}

/// A top-view frame for `b`, `width` px wide at true scale when that is at
/// least `min_height` px high (else `y` is stretched to it), and at most
/// `max_height` px high (else narrower).
#[must_use]
pub fn top_view(
    b: Bounds,
    left: f64,
    top: f64,
    width: f64,
    min_height: f64,
    max_height: f64,
) -> Frame {
    let (w, h) = (b.width().max(1.0), b.height().max(1.0));
    let mut width = width;
    let mut height = h * width / w;
    if height < min_height {
        height = min_height;
    } else if height > max_height {
        width = w * max_height / h;
        height = max_height;
    }
    Frame {
        left,
        top,
        width,
        height,
        x: (b.x0, b.x0 + w),
        y: (b.y0, b.y0 + h),
        y_down: true,
        integer_x: false,
    }
}

/// How much `frame` stretches `y` against `x`.
#[must_use]
pub fn stretch(frame: &Frame) -> f64 {
    frame.sy() / frame.sx()
}

/// Draws the road's lanes.
pub fn draw_road(svg: &mut Svg, frame: &Frame, outlines: &[Vec<(f64, f64)>]) {
    let to_px = |o: &Vec<(f64, f64)>| -> Vec<(f64, f64)> {
        o.iter().map(|&(x, y)| frame.px(x, y)).collect()
    };
    for o in outlines {
        svg.polygon(&to_px(o), &format!(r#"fill="{ROAD}" stroke="none""#));
    }
    for o in outlines {
        svg.polygon(
            &to_px(o),
            &format!(r#"fill="none" stroke="{LANE_EDGE}" stroke-width="0.8""#),
        );
    }
}

/// Draws a vehicle as its rectangle (`LENGTH × WIDTH`), a mark at its
/// front, and a cross when it has crashed; `filled` false draws the
/// outline only.
pub fn draw_body(svg: &mut Svg, frame: &Frame, b: &Body, filled: bool) {
    let (fill, edge) = if b.ego {
        (EGO, EGO_EDGE)
    } else if b.aggressive {
        (AGGRESSIVE, AGGRESSIVE_EDGE)
    } else {
        (OTHER, OTHER_EDGE)
    };
    let corners = rectangle(
        frame,
        (b.x, b.y),
        b.heading,
        f64::from(LENGTH),
        f64::from(WIDTH),
    );
    let attrs = if filled {
        format!(r#"fill="{fill}" stroke="{edge}" stroke-width="1""#)
    } else {
        format!(r##"fill="#ffffff" fill-opacity="0.7" stroke="{fill}" stroke-width="1.5""##)
    };
    svg.polygon(&corners, &attrs);
    if let [a, b2, c, _] = corners.as_slice() {
        // The front edge is corners 0–1; mark its middle and the body's centre.
        let tip = ((a.0 + b2.0) / 2.0, (a.1 + b2.1) / 2.0);
        let centre = ((a.0 + c.0) / 2.0, (a.1 + c.1) / 2.0);
        let mid = (centre.0 * 0.4 + tip.0 * 0.6, centre.1 * 0.4 + tip.1 * 0.6);
        svg.line(mid, tip, r##"stroke="#ffffff" stroke-width="1.5""##);
    }
    if b.crashed {
        let (u, v) = frame.px(b.x, b.y);
        let a = 7.0;
        let cross = r##"stroke="#ff9f1c" stroke-width="3""##;
        svg.line((u - a, v - a), (u + a, v + a), cross);
        svg.line((u - a, v + a), (u + a, v - a), cross);
    }
}

/// Draws an obstacle.
pub fn draw_obstacle(svg: &mut Svg, frame: &Frame, (x, y, h): (f64, f64, f64)) {
    let size = f64::from(OBSTACLE_SIZE);
    let corners = rectangle(frame, (x, y), h, size, size);
    svg.polygon(
        &corners,
        r##"fill="#555555" stroke="#000000" stroke-width="1""##,
    );
}

/// A vehicle-shaped rectangle centred on a world point. Where `y` is
/// stretched, the rectangle keeps the vehicle's proportions at the `x`
/// scale (a glyph, not a stretched footprint) and points along the
/// heading as drawn; it is never smaller than 10 px long.
fn rectangle(
    frame: &Frame,
    (x, y): (f64, f64),
    heading: f64,
    length: f64,
    width: f64,
) -> Vec<(f64, f64)> {
    let (u, v) = frame.px(x, y);
    let scale = frame.sx().min(frame.sy()).max(10.0 / length);
    let (l, w) = (length * scale / 2.0, width * scale / 2.0);
    let (dx, dy) = (heading.cos() * frame.sx(), heading.sin() * frame.sy());
    let norm = dx.hypot(dy).max(1e-9);
    let (c, s) = (dx / norm, dy / norm);
    [(l, w), (l, -w), (-l, -w), (-l, w)]
        .iter()
        .map(|&(a, b)| (u + a * c - b * s, v + a * s + b * c))
        .collect()
}

/// The paths of every vehicle over `snapshots`, by identifier.
fn paths(snapshots: &[Snapshot]) -> BTreeMap<u32, Vec<(f64, f64)>> {
    let mut paths: BTreeMap<u32, Vec<(f64, f64)>> = BTreeMap::new();
    for s in snapshots {
        for b in &s.bodies {
            paths.entry(b.id).or_default().push((b.x, b.y));
        }
    }
    paths
}

fn to_px(frame: &Frame, points: &[(f64, f64)]) -> Vec<(f64, f64)> {
    points.iter().map(|&(x, y)| frame.px(x, y)).collect()
}

/// A figure's title at `at` and a subtitle under it.
pub fn title(svg: &mut Svg, at: (f64, f64), main: &str, sub: &str) {
    svg.text(
        at,
        16.0,
        "start",
        main,
        r##"font-weight="bold" fill="#111111""##,
    );
    if !sub.is_empty() {
        svg.text(
            (at.0, at.1 + 18.0),
            12.0,
            "start",
            sub,
            r##"fill="#444444""##,
        );
    }
}

/// Closes a figure of `width` whose plot is `frame` with the legend below it.
pub fn finish_with_legend(
    mut svg: Svg,
    frame: &Frame,
    width: f64,
    entries: &[(Swatch, String)],
) -> String {
    legend(
        &mut svg,
        70.0,
        frame.top + frame.height + 62.0,
        width - 100.0,
        entries,
    );
    svg.finish()
}

fn stretch_note(frame: &Frame) -> String {
    let k = stretch(frame);
    if k > 1.05 {
        format!("y stretched ×{k:.1}")
    } else {
        "true scale".to_owned()
    }
}

/// `trajectory.svg` of a run: the road, every vehicle's path, the vehicles
/// at start (outline) and end (filled), the ego's path with a dot per step,
/// the reference driver's ego path dashed, and the shield's vetoes
/// ([`shield_marks`]) where the ego planned those steps.
#[must_use]
pub fn trajectory(log: &EpisodeLog, road: &RoadNetwork, snapshots: &[Snapshot]) -> String {
    let ego_path: Vec<(f64, f64)> = std::iter::once((log.initial.ego.x, log.initial.ego.y))
        .chain(log.steps.iter().map(|s| (s.ego[0], s.ego[1])))
        .map(|(x, y)| (f64::from(x), f64::from(y)))
        .collect();
    let reference_path: Vec<(f64, f64)> = std::iter::once((log.initial.ego.x, log.initial.ego.y))
        .chain(log.steps.iter().map(|s| (s.reference[0], s.reference[1])))
        .map(|(x, y)| (f64::from(x), f64::from(y)))
        .collect();
    let outlines = lane_outlines(road);
    let extra: Vec<(f64, f64)> = ego_path.iter().chain(&reference_path).copied().collect();
    // Crop around the ego's and the reference's paths: the others are drawn
    // where they pass through that stretch.
    let road = Bounds::of(outlines.iter().flatten().copied()).grow(3.0);
    let ego_bounds = around(&outlines, &[], &extra);
    let (x0, x1) = (
        ego_bounds.x0 - FOLLOW.0 / 2.0,
        ego_bounds.x1 + FOLLOW.0 / 2.0,
    );
    // Tall enough for every vehicle that passes through that stretch.
    let passing = snapshots
        .iter()
        .flat_map(|s| s.bodies.iter())
        .filter(|b| b.x >= x0 && b.x <= x1)
        .map(|b| (b.x, b.y));
    let tall = Bounds::of(passing).grow(3.0);
    let bounds = Bounds {
        x0,
        x1,
        y0: ego_bounds.y0.min(tall.y0.max(ego_bounds.y0 - REACH)),
        y1: ego_bounds.y1.max(tall.y1.min(ego_bounds.y1 + REACH)),
    }
    .clip_to(road);
    let width = 1200.0;
    let frame = top_view(bounds, 70.0, 62.0, width - 100.0, 300.0, 640.0);
    let height = frame.top + frame.height + 110.0;
    let mut svg = Svg::new(width, height);

    let c = &log.config;
    let metric = |v: Option<f64>| v.map_or("n/a".to_owned(), |v| format!("{v:.2} m"));
    let success = if log.score.success { "yes" } else { "no" };
    title(
        &mut svg,
        (70.0, 24.0),
        &format!(
            "ctrail run: {}, seed {}, {} steps, LLM {}",
            c.scenario.name(),
            c.seed,
            log.steps.len(),
            log.backend
        ),
        &format!(
            "ADE {} · FDE {} (open loop, H = 5) · success {success} · {} of {} steps degraded · {}",
            metric(log.score.ade()),
            metric(log.score.fde()),
            log.degraded_steps(),
            log.steps.len(),
            stretch_note(&frame)
        ),
    );

    frame.clip(&mut svg);
    draw_road(&mut svg, &frame, &outlines);
    for o in snapshots
        .first()
        .map(|s| s.obstacles.as_slice())
        .unwrap_or_default()
    {
        draw_obstacle(&mut svg, &frame, *o);
    }
    let ego_id = log.initial.ego.id;
    for (id, path) in paths(snapshots) {
        if id != ego_id {
            svg.polyline(
                &to_px(&frame, &path),
                &format!(r#"stroke="{OTHER}" stroke-width="1.5" stroke-opacity="0.75""#),
            );
        }
    }
    if let Some(first) = snapshots.first() {
        for b in first.bodies.iter().filter(|b| !b.ego) {
            draw_body(&mut svg, &frame, b, false);
        }
    }
    if let Some(last) = snapshots.last() {
        for b in last.bodies.iter().filter(|b| !b.ego) {
            draw_body(&mut svg, &frame, b, true);
        }
    }
    svg.polyline(
        &to_px(&frame, &reference_path),
        &format!(r#"stroke="{REFERENCE}" stroke-width="2" stroke-dasharray="7 5""#),
    );
    svg.polyline(
        &to_px(&frame, &ego_path),
        &format!(r#"stroke="{EGO}" stroke-width="2.5""#),
    );
    for p in &ego_path {
        svg.circle(frame.px(p.0, p.1), 2.5, &format!(r#"fill="{EGO_EDGE}""#));
    }
    let vetoes = shield_marks::marks(
        &ego_path,
        log.steps.iter().map(|s| s.cycle.plan.shield.as_ref()),
    );
    shield_marks::draw(&mut svg, &frame, &vetoes, |step, id| {
        snapshots
            .get(step)
            .and_then(|s| s.bodies.iter().find(|b| b.id == id))
            .map(|b| (b.x, b.y))
    });
    let ego_at = |s: Option<&Snapshot>| s.and_then(|s| s.ego().copied());
    if let Some(b) = ego_at(snapshots.first()) {
        draw_body(&mut svg, &frame, &b, false);
    }
    if let Some(b) = ego_at(snapshots.last()) {
        draw_body(&mut svg, &frame, &b, true);
    }
    // Step numbers at the start, every fifth step and the end, where they
    // do not cover the one before.
    let mut last_label: Option<(f64, f64)> = None;
    for (k, p) in ego_path.iter().enumerate() {
        if k == 0 || k + 1 == ego_path.len() || k % 5 == 0 {
            let (u, v) = frame.px(p.0, p.1);
            if last_label.is_some_and(|(a, b)| (u - a).hypot(v - b) < 16.0) {
                continue;
            }
            last_label = Some((u, v));
            svg.text(
                (u, v - 9.0),
                10.0,
                "middle",
                &k.to_string(),
                &format!(r#"fill="{EGO_EDGE}""#),
            );
        }
    }
    svg.end_group();
    frame.axes(&mut svg, "x (m)", "y (m), lane 0 on top");

    let mut entries = vec![
        (
            Swatch::Line(format!(r#"stroke="{EGO}" stroke-width="2.5""#)),
            "ego (C-TRAIL), dot = step".to_owned(),
        ),
        (
            Swatch::Line(format!(
                r#"stroke="{REFERENCE}" stroke-width="2" stroke-dasharray="7 5""#
            )),
            "reference driver (IDM/MOBIL) from the same start".to_owned(),
        ),
        (
            Swatch::Line(format!(r#"stroke="{OTHER}" stroke-width="1.5""#)),
            "other vehicles".to_owned(),
        ),
        (
            Swatch::Box(format!(
                r##"fill="#ffffff" stroke="{OTHER}" stroke-width="1.5""##
            )),
            "at start".to_owned(),
        ),
        (
            Swatch::Box(format!(r#"fill="{OTHER}" stroke="{OTHER_EDGE}""#)),
            "at end".to_owned(),
        ),
    ];
    entries.extend(aggressive_entry(snapshots.iter()));
    entries.extend(shield_marks::legend_entries(&vetoes));
    if snapshots.iter().any(|s| s.bodies.iter().any(|b| b.crashed)) {
        entries.push((
            Swatch::Line(r##"stroke="#ff9f1c" stroke-width="3""##.to_owned()),
            "crashed".to_owned(),
        ));
    }
    finish_with_legend(svg, &frame, width, &entries)
}

/// The legend entry of the aggressive vehicles, when a snapshot has one.
fn aggressive_entry<'a>(
    mut snapshots: impl Iterator<Item = &'a Snapshot>,
) -> Option<(Swatch, String)> {
    snapshots
        .any(|s| s.bodies.iter().any(|b| b.aggressive))
        .then(|| {
            (
                Swatch::Box(format!(r#"fill="{AGGRESSIVE}" stroke="{AGGRESSIVE_EDGE}""#)),
                "aggressive (cuts in front of the ego)".to_owned(),
            )
        })
}

/// A line of `trust.svg`: label, colour, stroke width, and what it reads.
type Series = (
    &'static str,
    &'static str,
    &'static str,
    fn(&TrustReport) -> f32,
);

/// `trust.svg` of a run: `C_t`, mean `c_llm`, `c_kin` and RPA per step,
/// degraded steps shaded with the reason's initial.
#[must_use]
pub fn trust(log: &EpisodeLog) -> String {
    let (width, height) = (960.0, 420.0);
    let n = log.steps.len().max(1) as f64;
    let frame = Frame {
        left: 70.0,
        top: 62.0,
        width: width - 100.0,
        height: 250.0,
        x: (-0.5, n - 0.5),
        y: (-0.03, 1.05),
        y_down: false,
        integer_x: true,
    };
    let mut svg = Svg::new(width, height);
    let c = &log.config;
    title(
        &mut svg,
        (70.0, 24.0),
        &format!(
            "Trust per step: {}, seed {}, LLM {}",
            c.scenario.name(),
            c.seed,
            log.backend
        ),
        &format!(
            "M = {} answers per step · {} of {} steps degraded (search fell back to UCB1)",
            c.samples,
            log.degraded_steps(),
            log.steps.len()
        ),
    );
    frame.grid(&mut svg);
    for s in &log.steps {
        if let Some(d) = s.cycle.plan.degraded {
            let k = f64::from(s.step);
            let (u0, _) = frame.px(k - 0.5, 0.0);
            let (u1, _) = frame.px(k + 0.5, 0.0);
            svg.rect(
                u0,
                frame.top,
                u1 - u0,
                frame.height,
                r##"fill="#f4a6a6" fill-opacity="0.45""##,
            );
            let initial = d.name().chars().next().unwrap_or('?').to_ascii_uppercase();
            svg.text(
                ((u0 + u1) / 2.0, frame.top + 14.0),
                11.0,
                "middle",
                &initial.to_string(),
                r##"fill="#9b1c1c" font-weight="bold""##,
            );
        }
    }
    let series: [Series; 3] = [
        ("C_t (scalar trust)", "#111111", "3", |t| t.c_t),
        ("c_llm (mean commonsense trust)", "#1f77b4", "2", |t| {
            t.c_llm
        }),
        (
            "c_kin (feasibility of the majority action)",
            "#2ca02c",
            "2",
            |t| t.c_kin,
        ),
    ];
    for (_, colour, stroke, get) in &series {
        let points: Vec<(f64, f64)> = log
            .steps
            .iter()
            .map(|s| frame.px(f64::from(s.step), f64::from(get(&s.cycle.trust))))
            .collect();
        svg.polyline(
            &points,
            &format!(r#"stroke="{colour}" stroke-width="{stroke}""#),
        );
        for p in &points {
            svg.circle(*p, 3.0, &format!(r#"fill="{colour}""#));
        }
    }
    for s in &log.steps {
        let (correct, total) = s.cycle.trust.rpa;
        if total > 0 {
            let rpa = f64::from(correct) / f64::from(total);
            let (u, v) = frame.px(f64::from(s.step), rpa);
            svg.rect(
                u - 3.5,
                v - 3.5,
                7.0,
                7.0,
                r##"fill="none" stroke="#ff7f0e" stroke-width="1.5""##,
            );
        }
    }
    frame.axes(&mut svg, "step", "trust");
    let mut entries: Vec<(Swatch, String)> = series
        .iter()
        .map(|(label, colour, stroke, _)| {
            (
                Swatch::Line(format!(r#"stroke="{colour}" stroke-width="{stroke}""#)),
                (*label).to_owned(),
            )
        })
        .collect();
    entries.push((
        Swatch::Box(r##"fill="none" stroke="#ff7f0e" stroke-width="1.5""##.to_owned()),
        "RPA (relations right)".to_owned(),
    ));
    entries.push((
        Swatch::Box(r##"fill="#f4a6a6""##.to_owned()),
        "degraded: N no valid answer, L low trust, D deadline missed".to_owned(),
    ));
    finish_with_legend(svg, &frame, width, &entries)
}

/// `scene.svg` of `ctrail sim`: the last snapshot large, with the last
/// seconds of every path, then a time strip of snapshots.
#[must_use]
pub fn scene(
    road: &RoadNetwork,
    snapshots: &[Snapshot],
    heading: &str,
    actions: &[Option<Action>],
) -> String {
    let outlines = lane_outlines(road);
    let width = 1200.0;
    let inner = width - 100.0;
    let Some(last) = snapshots.last() else {
        return Svg::new(width, 100.0).finish();
    };
    let all: Vec<&Snapshot> = snapshots.iter().collect();
    let framing = Framing::new(&outlines, &all);
    let main = top_view(framing.at(last), 70.0, 62.0, inner, 150.0, 600.0);

    // The strip: up to six snapshots evenly spread over the run.
    let n = snapshots.len() - 1;
    let mut picks: Vec<usize> = (0..6)
        .map(|i| (i * n + 2) / 5)
        .filter(|&k| k <= n)
        .collect();
    picks.dedup();
    let strip: Vec<&Snapshot> = picks.iter().filter_map(|&k| snapshots.get(k)).collect();
    let probe = top_view(framing.at(last), 0.0, 0.0, inner, 0.0, f64::INFINITY);
    let stacked = probe.width / probe.height > 2.5;
    let strip_top = main.top + main.height + 80.0;
    let mut frames = Vec::with_capacity(strip.len());
    let mut y = strip_top;
    let columns = strip.len().clamp(1, 3);
    let cell = (inner - 20.0 * (columns as f64 - 1.0)) / columns as f64;
    for (k, s) in strip.iter().enumerate() {
        let b = framing.at(s);
        let f = if stacked {
            let f = top_view(b, 70.0, y, inner, 90.0, 220.0);
            y += f.height + 44.0;
            f
        } else {
            let col = (k % columns) as f64;
            let f = top_view(b, 70.0 + col * (cell + 20.0), y, cell, 120.0, cell);
            if k % columns == columns - 1 || k + 1 == strip.len() {
                y += f.height + 56.0;
            }
            f
        };
        frames.push(f);
    }
    let height = y + 70.0;
    let mut svg = Svg::new(width, height);
    title(
        &mut svg,
        (70.0, 24.0),
        heading,
        &format!(
            "after step {} (t = {:.0} s) · {}",
            last.step,
            last.time,
            stretch_note(&main)
        ),
    );

    let all_paths = paths(snapshots);
    main.clip(&mut svg);
    draw_road(&mut svg, &main, &outlines);
    for o in &last.obstacles {
        draw_obstacle(&mut svg, &main, *o);
    }
    // The last five seconds of every path.
    let recent: Vec<Snapshot> = snapshots.iter().rev().take(6).rev().cloned().collect();
    for (id, path) in paths(&recent) {
        let ego = last.ego().is_some_and(|e| e.id == id);
        let colour = if ego { EGO } else { OTHER };
        svg.polyline(
            &to_px(&main, &path),
            &format!(r#"stroke="{colour}" stroke-width="2" stroke-opacity="0.6""#),
        );
    }
    for b in last.bodies.iter().filter(|b| !b.ego).chain(last.ego()) {
        draw_body(&mut svg, &main, b, true);
        let (u, v) = main.px(b.x, b.y);
        svg.text(
            (u, v - 8.0),
            9.0,
            "middle",
            &b.id.to_string(),
            r##"fill="#222222""##,
        );
    }
    svg.end_group();
    main.axes(&mut svg, "x (m)", "y (m), lane 0 on top");

    svg.text(
        (70.0, strip_top - 28.0),
        14.0,
        "start",
        "Time strip",
        r##"font-weight="bold" fill="#111111""##,
    );
    for (f, s) in frames.iter().zip(&strip) {
        let action = s
            .step
            .checked_sub(1)
            .and_then(|k| actions.get(k as usize).copied().flatten())
            .map_or(String::new(), |a| format!(", last action {}", a.name()));
        let mut label = format!("step {} (t = {:.0} s){action}", s.step, s.time);
        if let Some(e) = s.ego() {
            let _ = write!(label, ", ego at ({:.0}, {:.0}) m", e.x, e.y);
        }
        svg.text(
            (f.left, f.top - 5.0),
            11.0,
            "start",
            &label,
            r##"fill="#333333""##,
        );
        f.clip(&mut svg);
        draw_road(&mut svg, f, &outlines);
        for o in &s.obstacles {
            draw_obstacle(&mut svg, f, *o);
        }
        if let Some(e) = s.ego()
            && let Some(path) = all_paths.get(&e.id)
        {
            let upto: Vec<(f64, f64)> = path.iter().take(s.step as usize + 1).copied().collect();
            svg.polyline(
                &to_px(f, &upto),
                &format!(r#"stroke="{EGO}" stroke-width="1.5" stroke-opacity="0.6""#),
            );
        }
        for b in s.bodies.iter().filter(|b| !b.ego).chain(s.ego()) {
            draw_body(&mut svg, f, b, true);
        }
        svg.end_group();
        svg.rect(
            f.left,
            f.top,
            f.width,
            f.height,
            r##"fill="none" stroke="#888888""##,
        );
        f.x_ticks_only(&mut svg);
    }
    let bottom = frames.iter().map(|f| f.top + f.height).fold(0.0, f64::max);
    let note = if framing.follows() {
        "x (m); each snapshot follows the ego over the same span of road"
    } else {
        "x (m); every snapshot shows the same area"
    };
    svg.text(
        (70.0, bottom + 30.0),
        11.0,
        "start",
        note,
        r##"fill="#555555""##,
    );
    let mut entries = vec![
        (
            Swatch::Box(format!(r#"fill="{EGO}" stroke="{EGO_EDGE}""#)),
            "ego".to_owned(),
        ),
        (
            Swatch::Box(format!(r#"fill="{OTHER}" stroke="{OTHER_EDGE}""#)),
            "other vehicles (IDM/MOBIL)".to_owned(),
        ),
    ];
    entries.extend(aggressive_entry(snapshots.iter()));
    entries.extend([
        (
            Swatch::Line(format!(
                r#"stroke="{OTHER}" stroke-width="2" stroke-opacity="0.6""#
            )),
            "path of the last 5 s".to_owned(),
        ),
        (
            Swatch::Line(r##"stroke="#ff9f1c" stroke-width="3""##.to_owned()),
            "crashed".to_owned(),
        ),
        (
            Swatch::Box(r##"fill="#555555" stroke="#000000""##.to_owned()),
            "obstacle".to_owned(),
        ),
    ]);
    legend(&mut svg, 70.0, height - 30.0, inner, &entries);
    svg.finish()
}

/// `segment-<ego>.svg` of `ctrail replay`: the carriageway's lane markings,
/// the logged paths of the vehicles the ego met (grey), the ego's logged
/// path (dashed) and the path C-TRAIL drove, each with a dot per step;
/// a thin line joins where the two were at the same time (its length is
/// that step's displacement), every other step is numbered, a cross
/// marks a collision, and the shield's vetoes are marked where C-TRAIL
/// planned those steps ([`shield_marks`]). Dataset metres.
#[must_use]
pub fn replay(log: &ReplayLog, recording: &Recording) -> String {
    let Some(track) = recording.track(log.config.ego) else {
        return Svg::new(10.0, 10.0).finish();
    };
    let start = track
        .at(log.config.start_frame)
        .map(|s| (f64::from(s.x), f64::from(s.y)));
    let point = |p: [f32; 2]| (f64::from(p[0]), f64::from(p[1]));
    let driven: Vec<(f64, f64)> = start
        .into_iter()
        .chain(log.steps.iter().map(|s| point(s.ego)))
        .collect();
    let logged: Vec<(f64, f64)> = start
        .into_iter()
        .chain(log.steps.iter().map(|s| point(s.logged)))
        .collect();
    let end_frame = log.steps.last().map_or(log.config.start_frame, |s| {
        s.frame.saturating_add(frames_per_step(recording))
    });
    let met: std::collections::BTreeSet<u32> = log
        .steps
        .iter()
        .flat_map(|s| s.observation.neighbours.iter().map(|n| n.id))
        .collect();
    let others: Vec<Vec<(f64, f64)>> = met
        .iter()
        .filter_map(|id| recording.track(*id))
        .map(|t| {
            t.states
                .iter()
                .filter(|s| (log.config.start_frame..=end_frame).contains(&s.frame))
                .map(|s| (f64::from(s.x), f64::from(s.y)))
                .collect()
        })
        .collect();
    let markings: Vec<f64> = match &recording.layout {
        Layout::Highway { upper, lower } => {
            let side = if track.driving_direction == Some(1) {
                upper
            } else {
                lower
            };
            side.iter().map(|m| f64::from(*m)).collect()
        }
        Layout::Roundabout => Vec::new(),
    };
    let bounds = Bounds::of(driven.iter().chain(&logged).copied())
        .with((
            driven.first().map_or(0.0, |p| p.0),
            markings.first().copied().unwrap_or(0.0),
        ))
        .with((
            driven.first().map_or(0.0, |p| p.0),
            markings.last().copied().unwrap_or(0.0),
        ))
        .grow(2.0);
    let (width, height) = (960.0, 360.0);
    let frame = top_view(bounds, 70.0, 62.0, width - 100.0, 160.0, 200.0);
    let mut svg = Svg::new(width, height);
    let c = &log.config;
    title(
        &mut svg,
        (70.0, 24.0),
        &format!(
            "Replay: highD recording {}, track {} from frame {}, LLM {}",
            log.recording, c.ego, c.start_frame, log.backend
        ),
        &format!(
            "{} steps · open loop ADE {} · FDE {} · {} · target speeds {} m/s · {}",
            log.steps.len(),
            log.score
                .ade()
                .map_or("n/a".to_owned(), |v| format!("{v:.2} m")),
            log.score
                .fde()
                .map_or("n/a".to_owned(), |v| format!("{v:.2} m")),
            if log.score.success {
                "success"
            } else {
                "no success"
            },
            log.target_speeds
                .iter()
                .map(|v| format!("{v:.1}"))
                .collect::<Vec<_>>()
                .join(", "),
            stretch_note(&frame)
        ),
    );
    frame.clip(&mut svg);
    for m in &markings {
        let (x0, _) = frame.px(frame.x.0, *m);
        let (x1, y) = frame.px(frame.x.1, *m);
        svg.line(
            (x0, y),
            (x1, y),
            r##"stroke="#999999" stroke-width="1" stroke-dasharray="6 6""##,
        );
    }
    for path in &others {
        svg.polyline(
            &to_px(&frame, path),
            r##"stroke="#bbbbbb" stroke-width="2""##,
        );
    }
    let logged_px = to_px(&frame, &logged);
    let driven_px = to_px(&frame, &driven);
    // Where the two were at the same time.
    for (a, b) in driven_px.iter().zip(&logged_px).skip(1) {
        svg.line(*a, *b, r##"stroke="#555555" stroke-width="0.8""##);
    }
    svg.polyline(
        &logged_px,
        &format!(r#"stroke="{OTHER}" stroke-width="2.5" stroke-dasharray="7 5""#),
    );
    for p in &logged_px {
        svg.circle(*p, 3.0, &format!(r#"fill="{OTHER}""#));
    }
    svg.polyline(&driven_px, &format!(r#"stroke="{EGO}" stroke-width="2.5""#));
    for p in &driven_px {
        svg.circle(*p, 3.0, &format!(r#"fill="{EGO}""#));
    }
    for (k, p) in logged_px.iter().enumerate().step_by(2) {
        svg.text(
            (p.0, p.1 - 7.0),
            10.0,
            "middle",
            &format!("{k} s"),
            r##"fill="#333333""##,
        );
    }
    let vetoes = shield_marks::marks(
        &driven,
        log.steps.iter().map(|s| s.cycle.plan.shield.as_ref()),
    );
    shield_marks::draw(&mut svg, &frame, &vetoes, |step, id| {
        let frame = log.steps.get(step)?.frame;
        let s = recording.track(id)?.at(frame)?;
        Some((f64::from(s.x), f64::from(s.y)))
    });
    for (s, p) in log.steps.iter().zip(driven_px.iter().skip(1)) {
        if s.crashed {
            let (u, v) = *p;
            let cross = r##"stroke="#000000" stroke-width="3""##;
            svg.line((u - 7.0, v - 7.0), (u + 7.0, v + 7.0), cross);
            svg.line((u - 7.0, v + 7.0), (u + 7.0, v - 7.0), cross);
        }
    }
    svg.end_group();
    frame.axes(&mut svg, "x (m)", "y (m)");
    let mut entries = vec![
        (
            Swatch::Line(format!(r#"stroke="{EGO}" stroke-width="2.5""#)),
            "driven by C-TRAIL (a dot per step, × a collision)".to_owned(),
        ),
        (
            Swatch::Line(format!(
                r#"stroke="{OTHER}" stroke-width="2.5" stroke-dasharray="7 5""#
            )),
            "logged (the human driver, a dot per step, seconds from the start)".to_owned(),
        ),
        (
            Swatch::Line(r##"stroke="#555555" stroke-width="0.8""##.to_owned()),
            "the two at the same time".to_owned(),
        ),
        (
            Swatch::Line(r##"stroke="#bbbbbb" stroke-width="2""##.to_owned()),
            "logged vehicles it observed".to_owned(),
        ),
        (
            Swatch::Line(r##"stroke="#999999" stroke-dasharray="6 6""##.to_owned()),
            "lane markings".to_owned(),
        ),
    ];
    entries.extend(shield_marks::legend_entries(&vetoes));
    finish_with_legend(svg, &frame, width, &entries)
}
