//! The `sim_trace` kind (SPEC §10, `docs/sim_trace.md`): builds the compact
//! simulator from a trace's explicit state, steps it with the trace's
//! actions and compares every frame with what the real highway-env did.
//! `x`, `y`, `speed` (and `target_speed` where recorded) within the
//! tolerance, `heading` within a tenth of it, `crashed`, `lane` and
//! `target_lane` exactly.

use super::check::{Checker, Failure, Read, malformed};
use ctrail_core::Action;
use ctrail_core::sim::aggression::CutIn;
use ctrail_core::sim::kinematics::IdmState;
use ctrail_core::sim::lane::Lane;
use ctrail_core::sim::regulation::Regulation;
use ctrail_core::sim::reward::{IntersectionRules, MergeRules, RoundaboutRules, Rules};
use ctrail_core::sim::road::{LaneIndex, NodeId, RoadNetwork, Route, RouteStep};
use ctrail_core::sim::scenario::{HighwayConfig, highway_world};
use ctrail_core::sim::{IdmParams, LaneId, SimConfig, TargetSpeeds, Vec2, VehicleInit, World};
use serde_json::{Value, json};

/// Capacities large enough for every recorded scenario (intersection-v0
/// spawns vehicles during the episode; its network has 40-odd lanes).
const TRACE_VEHICLES: usize = 64;
/// Lanes of the largest recorded network.
const TRACE_LANES: usize = 48;

fn get<'a>(v: &'a Value, key: &str, at: &str) -> Read<&'a Value> {
    match v.get(key) {
        Some(x) if !x.is_null() => Ok(x),
        _ => malformed(&format!("{at}.{key}"), "missing"),
    }
}

fn num(v: &Value, key: &str, at: &str) -> Read<f64> {
    match get(v, key, at)?.as_f64() {
        Some(x) => Ok(x),
        None => malformed(&format!("{at}.{key}"), "not a number"),
    }
}

fn float(v: &Value, key: &str, at: &str) -> Read<f32> {
    num(v, key, at).map(|x| x as f32)
}

fn small<T: TryFrom<u64>>(v: &Value, at: &str) -> Read<T> {
    match v.as_u64().map(T::try_from) {
        Some(Ok(x)) => Ok(x),
        _ => malformed(at, "not a small non-negative integer"),
    }
}

fn text<'a>(v: &'a Value, at: &str) -> Read<&'a str> {
    match v.as_str() {
        Some(s) => Ok(s),
        None => malformed(at, "not a string"),
    }
}

fn list<'a>(v: &'a Value, at: &str) -> Read<&'a Vec<Value>> {
    match v.as_array() {
        Some(a) => Ok(a),
        None => malformed(at, "not a list"),
    }
}

fn point(v: &Value, at: &str) -> Read<Vec2> {
    match v.as_array().map(Vec::as_slice) {
        Some([x, y]) => match (x.as_f64(), y.as_f64()) {
            (Some(x), Some(y)) => Ok(Vec2::new(x as f32, y as f32)),
            _ => malformed(at, "not an [x, y] pair of numbers"),
        },
        _ => malformed(at, "not an [x, y] pair"),
    }
}

fn sim_error(at: &str, e: impl std::fmt::Display) -> super::check::Malformed {
    super::check::Malformed {
        field: at.to_owned(),
        problem: format!("the simulator refused it: {e}"),
    }
}

/// A world built from a trace, with the trace's node names by node id.
struct Trace<const N: usize, const L: usize> {
    world: World<N, L>,
    nodes: Vec<String>,
}

impl<const N: usize, const L: usize> Trace<N, L> {
    fn node(&self, name: &Value, at: &str) -> Read<NodeId> {
        let name = text(name, at)?;
        match self.nodes.iter().position(|n| n == name).map(u8::try_from) {
            Some(Ok(i)) => Ok(NodeId(i)),
            _ => malformed(at, format!("unknown node {name:?}")),
        }
    }

    /// A lane as a trace writes it: its rank on highway-v0, else `[from, to, id]`.
    fn lane(&self, v: &Value, at: &str) -> Read<LaneIndex> {
        match v {
            Value::Number(_) => Ok(LaneIndex::new(0, 1, small(v, at)?)),
            Value::Array(a) => match a.as_slice() {
                [from, to, id] => Ok(LaneIndex {
                    from: self.node(from, at)?,
                    to: self.node(to, at)?,
                    id: small(id, at)?,
                }),
                _ => malformed(at, "not [from, to, id]"),
            },
            _ => malformed(at, "not a lane"),
        }
    }

    fn lane_json(&self, id: LaneId) -> Value {
        let Some(i) = self.world.road().index(id) else {
            return Value::Null;
        };
        if self.world.rules().is_highway() {
            return json!(i.id);
        }
        let name = |n: NodeId| {
            self.nodes
                .get(usize::from(n.0))
                .cloned()
                .unwrap_or_default()
        };
        json!([name(i.from), name(i.to), i.id])
    }

    fn route(&self, v: Option<&Value>, at: &str) -> Read<Route> {
        let mut route = Route::empty();
        for step in v.and_then(Value::as_array).into_iter().flatten() {
            let [from, to, id] = list(step, at)?.as_slice() else {
                return malformed(at, "a route step is not [from, to, id]");
            };
            let id = if id.is_null() {
                None
            } else {
                Some(small(id, at)?)
            };
            route
                .push(RouteStep {
                    from: self.node(from, at)?,
                    to: self.node(to, at)?,
                    id,
                })
                .map_err(|e| sim_error(at, e))?;
        }
        Ok(route)
    }

    fn vehicle(&self, v: &Value, ego: bool, at: &str) -> Read<VehicleInit> {
        let idm = if ego {
            None
        } else {
            let yielding = match v.get("is_yielding").and_then(Value::as_bool) {
                Some(true) => Some(
                    v.get("yield_timer")
                        .map_or(Ok(0), |t| small(t, &format!("{at}.yield_timer")))?,
                ),
                _ => None,
            };
            Some(IdmState {
                timer: num(v, "timer", at)?,
                delta: float(v, "delta", at)?,
                enable_lane_change: v
                    .get("enable_lane_change")
                    .and_then(Value::as_bool)
                    .unwrap_or(true),
                yielding,
                cut_in: CutIn::Calm,
            })
        };
        Ok(VehicleInit {
            id: small(get(v, "id", at)?, &format!("{at}.id"))?,
            position: Vec2::new(float(v, "x", at)?, float(v, "y", at)?),
            heading: float(v, "heading", at)?,
            speed: float(v, "speed", at)?,
            lane: self.lane(get(v, "lane", at)?, &format!("{at}.lane"))?,
            target_lane: self.lane(get(v, "target_lane", at)?, &format!("{at}.target_lane"))?,
            target_speed: float(v, "target_speed", at)?,
            route: self.route(v.get("route"), &format!("{at}.route"))?,
            crashed: v.get("crashed").and_then(Value::as_bool).unwrap_or(false),
            impact: match v.get("impact") {
                Some(i) if !i.is_null() => Some(point(i, &format!("{at}.impact"))?),
                _ => None,
            },
            idm,
        })
    }
}

fn network<const L: usize>(lanes: &[Value], nodes: &[String]) -> Read<RoadNetwork<L>> {
    let node = |n: &Value, at: &str| -> Read<NodeId> {
        let name = text(n, at)?;
        match nodes.iter().position(|x| x == name).map(u8::try_from) {
            Some(Ok(i)) => Ok(NodeId(i)),
            _ => malformed(at, "unknown node"),
        }
    };
    let mut net = RoadNetwork::new();
    for (k, l) in lanes.iter().enumerate() {
        let at = format!("input.network[{k}]");
        let limit = l.get("speed_limit").and_then(Value::as_f64).unwrap_or(20.0) as f32;
        let built = match text(get(l, "type", &at)?, &at)? {
            "straight" => Lane::straight(
                point(get(l, "start", &at)?, &at)?,
                point(get(l, "end", &at)?, &at)?,
                limit,
            ),
            "sine" => Lane::sine(
                point(get(l, "start", &at)?, &at)?,
                point(get(l, "end", &at)?, &at)?,
                float(l, "amplitude", &at)?,
                float(l, "pulsation", &at)?,
                float(l, "phase", &at)?,
                limit,
            ),
            "circular" => Lane::circular(
                point(get(l, "center", &at)?, &at)?,
                float(l, "radius", &at)?,
                float(l, "start_phase", &at)?,
                float(l, "end_phase", &at)?,
                get(l, "clockwise", &at)?.as_bool().unwrap_or(true),
                limit,
            ),
            other => return malformed(&at, format!("unknown lane type {other:?}")),
        };
        let mut lane = built.map_err(|e| sim_error(&at, e))?;
        lane.width = float(l, "width", &at)?;
        lane.forbidden = l.get("forbidden").and_then(Value::as_bool).unwrap_or(false);
        lane.priority =
            i8::try_from(l.get("priority").and_then(Value::as_i64).unwrap_or(0)).unwrap_or(0);
        let index = net
            .add_lane(
                node(get(l, "from", &at)?, &at)?,
                node(get(l, "to", &at)?, &at)?,
                lane,
            )
            .map_err(|e| sim_error(&at, e))?;
        if l.get("id").and_then(Value::as_u64) != Some(u64::from(index.id)) {
            return malformed(&at, "lane id out of order with highway-env's network");
        }
    }
    Ok(net)
}

fn idm_params(json: &Value) -> IdmParams {
    let mut p = IdmParams::HIGHWAY;
    let fields: [(&str, &mut f32); 8] = [
        ("ACC_MAX", &mut p.acc_max),
        ("COMFORT_ACC_MAX", &mut p.comfort_acc_max),
        ("COMFORT_ACC_MIN", &mut p.comfort_acc_min),
        ("DISTANCE_WANTED", &mut p.distance_wanted),
        ("TIME_WANTED", &mut p.time_wanted),
        ("POLITENESS", &mut p.politeness),
        ("LANE_CHANGE_MIN_ACC_GAIN", &mut p.lane_change_min_acc_gain),
        (
            "LANE_CHANGE_MAX_BRAKING_IMPOSED",
            &mut p.lane_change_max_braking_imposed,
        ),
    ];
    for (key, slot) in fields {
        if let Some(x) = json.get(key).and_then(Value::as_f64) {
            *slot = x as f32;
        }
    }
    if let Some(x) = json.get("LANE_CHANGE_DELAY").and_then(Value::as_f64) {
        p.lane_change_delay = x;
    }
    p
}

fn node_mask(nodes: &[String], keep: impl Fn(&str) -> bool) -> u64 {
    nodes
        .iter()
        .enumerate()
        .filter(|(_, n)| keep(n))
        .fold(0u64, |m, (k, _)| if k < 64 { m | (1 << k) } else { m })
}

fn build<const N: usize, const L: usize>(
    input: &Value,
    params: Option<&Value>,
) -> Read<Trace<N, L>> {
    let mut sim = SimConfig::default();
    if let Some(p) = params {
        if let Some(f) = p.get("simulation_frequency") {
            sim.simulation_frequency = small(f, "params.simulation_frequency")?;
        }
        if let Some(f) = p.get("policy_frequency") {
            sim.policy_frequency = small(f, "params.policy_frequency")?;
        }
    }
    let ego = get(input, "ego", "input")?;
    if let Some(speeds) = ego.get("target_speeds").and_then(Value::as_array) {
        let speeds: Vec<f32> = speeds
            .iter()
            .filter_map(Value::as_f64)
            .map(|x| x as f32)
            .collect();
        sim.target_speeds =
            TargetSpeeds::new(&speeds).map_err(|e| sim_error("input.ego.target_speeds", e))?;
    }
    if let Some(p) = input.get("idm_params") {
        sim.idm = idm_params(p);
    }
    let scenario = text(get(input, "scenario", "input")?, "input.scenario")?;
    let (world, nodes) = if scenario == "highway" {
        let config = HighwayConfig {
            lanes_count: small(get(input, "lanes", "input")?, "input.lanes")?,
            speed_limit: float(input, "speed_limit", "input")?,
            road_length: float(input, "road_length", "input")?,
            ..HighwayConfig::default()
        };
        let world: World<N, L> = highway_world(&config, sim).map_err(|e| sim_error("input", e))?;
        (world, vec!["0".to_owned(), "1".to_owned()])
    } else {
        let lanes = list(get(input, "network", "input")?, "input.network")?;
        let mut nodes: Vec<String> = lanes
            .iter()
            .flat_map(|l| {
                ["from", "to"].map(|k| {
                    l.get(k)
                        .and_then(Value::as_str)
                        .unwrap_or_default()
                        .to_owned()
                })
            })
            .collect();
        // Node ids in name order, as highway-env's search sorts successor names.
        nodes.sort();
        nodes.dedup();
        let net = network(lanes, &nodes)?;
        let named = |name: &str| -> Read<NodeId> {
            match nodes.iter().position(|n| n == name).map(u8::try_from) {
                Some(Ok(i)) => Ok(NodeId(i)),
                _ => malformed("input.network", format!("no node {name:?}")),
            }
        };
        let rules = match scenario {
            "merge" => Rules::Merge(MergeRules {
                merge_lane: LaneIndex {
                    from: named("b")?,
                    to: named("c")?,
                    id: 2,
                },
                end_x: 370.0,
            }),
            "roundabout" => Rules::Roundabout(RoundaboutRules { duration: 11.0 }),
            "intersection" => Rules::Intersection(IntersectionRules {
                duration: 13.0,
                inner_leaving_nodes: node_mask(&nodes, |n| n.contains("il")),
                outer_nodes: node_mask(&nodes, |n| n.contains('o')),
            }),
            other => return malformed("input.scenario", format!("unknown scenario {other:?}")),
        };
        let world = World::new(sim, net, rules).map_err(|e| sim_error("input.network", e))?;
        (world, nodes)
    };
    let mut trace = Trace { world, nodes };
    if let Some(r) = input.get("regulation").filter(|r| !r.is_null()) {
        trace.world.set_regulation(Some(Regulation {
            steps: small(
                get(r, "steps", "input.regulation")?,
                "input.regulation.steps",
            )?,
            frequency: small(
                get(r, "regulation_frequency", "input.regulation")?,
                "input.regulation.regulation_frequency",
            )?,
            yield_duration: float(r, "yield_duration", "input.regulation")?,
        }));
    }
    for (k, o) in input
        .get("objects")
        .and_then(Value::as_array)
        .into_iter()
        .flatten()
        .enumerate()
    {
        let at = format!("input.objects[{k}]");
        let position = Vec2::new(float(o, "x", &at)?, float(o, "y", &at)?);
        trace
            .world
            .push_obstacle(position, float(o, "heading", &at)?)
            .map_err(|e| sim_error(&at, e))?;
    }
    let others = list(get(input, "others", "input")?, "input.others")?;
    let mut all: Vec<(&Value, bool)> = vec![(ego, true)];
    all.extend(others.iter().map(|v| (v, false)));
    let order: Vec<u64> = match input.get("vehicle_order").and_then(Value::as_array) {
        Some(order) => order.iter().filter_map(Value::as_u64).collect(),
        None => all
            .iter()
            .filter_map(|(v, _)| v.get("id").and_then(Value::as_u64))
            .collect(),
    };
    for id in order {
        let Some((v, is_ego)) = all
            .iter()
            .find(|(v, _)| v.get("id").and_then(Value::as_u64) == Some(id))
        else {
            return malformed("input.vehicle_order", format!("no vehicle {id}"));
        };
        let at = if *is_ego {
            "input.ego".to_owned()
        } else {
            format!("input.others[id {id}]")
        };
        let init = trace.vehicle(v, *is_ego, &at)?;
        trace
            .world
            .push_vehicle(init)
            .map_err(|e| sim_error(&at, e))?;
    }
    Ok(trace)
}

/// The world a `sim_trace` input starts from (SPEC §10,
/// `docs/sim_trace.md`), in a world of `N` vehicles and `L` lanes — for
/// benchmarks and tools that replay recorded states.
pub fn trace_world<const N: usize, const L: usize>(
    input: &Value,
    params: Option<&Value>,
) -> Result<World<N, L>, String> {
    build(input, params)
        .map(|t| t.world)
        .map_err(|m| format!("{}: {}", m.field, m.problem))
}

/// Runs one `sim_trace` fixture.
pub fn run(input: &Value, params: Option<&Value>, check: &mut Checker<'_>) -> Read<()> {
    let mut trace: Trace<TRACE_VEHICLES, TRACE_LANES> = build(input, params)?;
    let actions = list(get(input, "actions", "input")?, "input.actions")?;
    let Some(frames) = check.take("frames") else {
        return malformed("expected.frames", "missing");
    };
    let frames = list(frames, "expected.frames")?;
    if frames.len() != actions.len() {
        return malformed("expected.frames", "one frame list per action is needed");
    }
    let tolerance = check.tolerance;
    let mut failures: Vec<Failure> = Vec::new();
    let mut fail = |field: String, expected: String, got: String| {
        failures.push(Failure {
            file: check.file.to_owned(),
            field,
            expected,
            got,
        });
    };
    for (step, (name, frame)) in actions.iter().zip(frames).enumerate() {
        let at = format!("input.actions[{step}]");
        let Some(action) = text(name, &at).ok().and_then(Action::from_name) else {
            return malformed(&at, "not an action name");
        };
        if let Err(e) = trace.world.step(action) {
            fail(
                format!("expected.frames[{step}]"),
                "a step".to_owned(),
                format!("simulator error: {e}"),
            );
            break;
        }
        // intersection-v0 spawns after each step; the trace gives what spawned.
        if let Some(spawned) = input
            .get("spawns")
            .and_then(|s| s.get(step))
            .and_then(Value::as_array)
        {
            for (k, v) in spawned.iter().enumerate() {
                let at = format!("input.spawns[{step}][{k}]");
                let init = trace.vehicle(v, false, &at)?;
                trace
                    .world
                    .push_vehicle(init)
                    .map_err(|e| sim_error(&at, e))?;
            }
        }
        let frame = list(frame, &format!("expected.frames[{step}]"))?;
        let got_ids: Vec<u64> = trace
            .world
            .vehicles()
            .iter()
            .map(|v| u64::from(v.id))
            .collect();
        let want_ids: Vec<u64> = frame
            .iter()
            .filter_map(|e| e.get("id").and_then(Value::as_u64))
            .collect();
        if got_ids != want_ids {
            fail(
                format!("expected.frames[{step}] ids"),
                format!("{want_ids:?}"),
                format!("{got_ids:?}"),
            );
            break;
        }
        for (e, v) in frame.iter().zip(trace.world.vehicles()) {
            let at = format!("expected.frames[{step}][id {}]", v.id);
            let numbers = [
                ("x", f64::from(v.position.x), tolerance),
                ("y", f64::from(v.position.y), tolerance),
                ("speed", f64::from(v.speed), tolerance),
                ("heading", f64::from(v.heading), tolerance / 10.0),
                ("target_speed", f64::from(v.target_speed), tolerance),
            ];
            for (key, got, tol) in numbers {
                let want = match e.get(key) {
                    Some(w) => w.as_f64(),
                    None if key == "target_speed" => continue,
                    None => None,
                };
                match want {
                    Some(w) if (w - got).abs() <= tol => {}
                    Some(w) => fail(
                        format!("{at}.{key}"),
                        format!("{w}"),
                        format!("{got} (|diff| {:.3e} > {tol:.0e})", (w - got).abs()),
                    ),
                    None => fail(format!("{at}.{key}"), "a number".to_owned(), String::new()),
                }
            }
            if e.get("crashed").and_then(Value::as_bool) != Some(v.crashed) {
                fail(
                    format!("{at}.crashed"),
                    e.get("crashed")
                        .map_or("missing".to_owned(), Value::to_string),
                    v.crashed.to_string(),
                );
            }
            for (key, id) in [("lane", v.lane), ("target_lane", v.target_lane)] {
                // `null`: a label the recorder found to depend on rounding.
                if let Some(want) = e.get(key).filter(|w| !w.is_null()) {
                    let got = trace.lane_json(id);
                    if &got != want {
                        fail(format!("{at}.{key}"), want.to_string(), got.to_string());
                    }
                }
            }
        }
    }
    check.failures.extend(failures);
    Ok(())
}
