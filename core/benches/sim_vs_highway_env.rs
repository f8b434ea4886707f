//! The Rust half of `scripts/bench_sim_vs_highway_env.py` (issue 3, item 3):
//! steps the compact simulator from initial states exported by the real
//! highway-env, with the same meta-actions, and prints the median policy
//! steps per second over repeated rounds as one line of JSON.
//!
//! ```sh
//! cargo bench -p ctrail-core --bench sim_vs_highway_env -- --states FILE [--rounds R]
//! ```
//!
//! `FILE` (written by the script) holds `episodes`, each with an `input` in
//! the highway-v0 shape of a `sim_trace` fixture (docs/sim_trace.md:
//! `lanes`, `speed_limit`, `road_length`, `ego`, `others`,
//! `vehicle_order`, `idm_params`), the `actions` to play, and the `final`
//! vehicles highway-env reached with them (`id`, `x`, `y`, `speed`,
//! `crashed`). Before timing, one untimed pass compares the simulator's
//! final vehicles with those, so the figures are known to come from the
//! same trajectories. Each round forks every episode's world (outside the
//! timing) and times its steps; the round's rate is all steps over all
//! stepping time.

use std::process::ExitCode;
use std::time::Instant;

use ctrail_core::Action;
use ctrail_core::sim::kinematics::IdmState;
use ctrail_core::sim::road::{LaneIndex, Route};
use ctrail_core::sim::scenario::{HighwayConfig, highway_world};
use ctrail_core::sim::{IdmParams, SimConfig, TargetSpeeds, Vec2, VehicleInit, World};
use serde_json::{Value, json};

/// One exported episode, ready to run.
struct Episode {
    world: World,
    actions: Vec<Action>,
    expected: Vec<Value>,
}

fn field<'a>(v: &'a Value, key: &str) -> Result<&'a Value, String> {
    v.get(key)
        .filter(|x| !x.is_null())
        .ok_or_else(|| format!("missing field {key:?}"))
}

fn number(v: &Value, key: &str) -> Result<f64, String> {
    field(v, key)?
        .as_f64()
        .ok_or_else(|| format!("{key:?} is not a number"))
}

fn small<T: TryFrom<u64>>(v: &Value, key: &str) -> Result<T, String> {
    field(v, key)?
        .as_u64()
        .and_then(|x| T::try_from(x).ok())
        .ok_or_else(|| format!("{key:?} is not a small integer"))
}

/// A highway-v0 vehicle of a `sim_trace` input.
fn vehicle(v: &Value, ego: bool) -> Result<VehicleInit, String> {
    let lane = |key: &str| small::<u8>(v, key).map(|id| LaneIndex::new(0, 1, id));
    let idm = if ego {
        None
    } else {
        let mut s = IdmState::new(number(v, "timer")?, number(v, "delta")? as f32);
        s.enable_lane_change = v
            .get("enable_lane_change")
            .and_then(Value::as_bool)
            .unwrap_or(true);
        Some(s)
    };
    Ok(VehicleInit {
        id: small(v, "id")?,
        position: Vec2::new(number(v, "x")? as f32, number(v, "y")? as f32),
        heading: number(v, "heading")? as f32,
        speed: number(v, "speed")? as f32,
        lane: lane("lane")?,
        target_lane: lane("target_lane")?,
        target_speed: number(v, "target_speed")? as f32,
        route: Route::empty(),
        idm,
        crashed: v.get("crashed").and_then(Value::as_bool).unwrap_or(false),
        impact: None,
    })
}

fn idm_params(p: Option<&Value>) -> IdmParams {
    let mut idm = IdmParams::HIGHWAY;
    let Some(p) = p else { return idm };
    let get = |key: &str| p.get(key).and_then(Value::as_f64);
    let fields: [(&str, &mut f32); 8] = [
        ("ACC_MAX", &mut idm.acc_max),
        ("COMFORT_ACC_MAX", &mut idm.comfort_acc_max),
        ("COMFORT_ACC_MIN", &mut idm.comfort_acc_min),
        ("DISTANCE_WANTED", &mut idm.distance_wanted),
        ("TIME_WANTED", &mut idm.time_wanted),
        ("POLITENESS", &mut idm.politeness),
        (
            "LANE_CHANGE_MIN_ACC_GAIN",
            &mut idm.lane_change_min_acc_gain,
        ),
        (
            "LANE_CHANGE_MAX_BRAKING_IMPOSED",
            &mut idm.lane_change_max_braking_imposed,
        ),
    ];
    for (key, slot) in fields {
        if let Some(x) = get(key) {
            *slot = x as f32;
        }
    }
    if let Some(x) = get("LANE_CHANGE_DELAY") {
        idm.lane_change_delay = x;
    }
    idm
}

/// The world of a highway-v0 `sim_trace` input.
fn world(input: &Value) -> Result<World, String> {
    let ego = field(input, "ego")?;
    let mut sim = SimConfig {
        idm: idm_params(input.get("idm_params")),
        ..SimConfig::default()
    };
    if let Some(speeds) = ego.get("target_speeds").and_then(Value::as_array) {
        let speeds: Vec<f32> = speeds
            .iter()
            .filter_map(Value::as_f64)
            .map(|x| x as f32)
            .collect();
        sim.target_speeds = TargetSpeeds::new(&speeds).map_err(|e| e.to_string())?;
    }
    let config = HighwayConfig {
        lanes_count: small(input, "lanes")?,
        speed_limit: number(input, "speed_limit")? as f32,
        road_length: number(input, "road_length")? as f32,
        ..HighwayConfig::default()
    };
    let mut world: World = highway_world(&config, sim).map_err(|e| e.to_string())?;
    let others = field(input, "others")?
        .as_array()
        .ok_or("\"others\" is not a list")?;
    let mut all: Vec<(&Value, bool)> = vec![(ego, true)];
    all.extend(others.iter().map(|v| (v, false)));
    let order: Vec<u64> = match input.get("vehicle_order").and_then(Value::as_array) {
        Some(order) => order.iter().filter_map(Value::as_u64).collect(),
        None => all
            .iter()
            .filter_map(|(v, _)| v.get("id")?.as_u64())
            .collect(),
    };
    for id in order {
        let (v, ego) = all
            .iter()
            .find(|(v, _)| v.get("id").and_then(Value::as_u64) == Some(id))
            .ok_or_else(|| format!("no vehicle {id}"))?;
        world
            .push_vehicle(vehicle(v, *ego)?)
            .map_err(|e| format!("vehicle {id}: {e}"))?;
    }
    Ok(world)
}

fn episodes(file: &Value) -> Result<Vec<Episode>, String> {
    let list = field(file, "episodes")?
        .as_array()
        .ok_or("\"episodes\" is not a list")?;
    list.iter()
        .enumerate()
        .map(|(k, e)| {
            let at = |m: String| format!("episode {k}: {m}");
            let actions = field(e, "actions")
                .map_err(at)?
                .as_array()
                .ok_or_else(|| at("\"actions\" is not a list".into()))?
                .iter()
                .map(|a| a.as_str().and_then(Action::from_name))
                .collect::<Option<Vec<_>>>()
                .ok_or_else(|| at("an action is not an action name".into()))?;
            Ok(Episode {
                world: world(field(e, "input").map_err(at)?).map_err(at)?,
                actions,
                expected: e
                    .get("final")
                    .and_then(Value::as_array)
                    .cloned()
                    .unwrap_or_default(),
            })
        })
        .collect()
}

/// Largest |difference| of `x`, `y`, `speed` between the simulator's final
/// vehicles and highway-env's, and how many vehicles disagree on `crashed`
/// (or are missing).
fn deviation(runs: &[Episode]) -> (f64, usize) {
    let mut worst = 0.0f64;
    let mut mismatched = 0usize;
    for e in runs {
        let mut w = e.world.clone();
        for &a in &e.actions {
            let _ = w.step(a);
        }
        for want in &e.expected {
            let id = want.get("id").and_then(Value::as_u64);
            let Some(v) = w.vehicles().iter().find(|v| Some(u64::from(v.id)) == id) else {
                mismatched += 1;
                continue;
            };
            let got = [v.position.x, v.position.y, v.speed];
            for (key, got) in ["x", "y", "speed"].into_iter().zip(got) {
                if let Some(x) = want.get(key).and_then(Value::as_f64) {
                    worst = worst.max((x - f64::from(got)).abs());
                }
            }
            if want.get("crashed").and_then(Value::as_bool) != Some(v.crashed) {
                mismatched += 1;
            }
        }
    }
    (worst, mismatched)
}

fn median(mut xs: Vec<f64>) -> f64 {
    xs.sort_by(f64::total_cmp);
    let n = xs.len();
    match (xs.get(n / 2), n.checked_sub(1).and_then(|m| xs.get(m / 2))) {
        (Some(&hi), Some(&lo)) => 0.5 * (hi + lo),
        _ => f64::NAN,
    }
}

fn run() -> Result<Value, String> {
    let args: Vec<String> = std::env::args().collect();
    let arg = |name: &str| {
        args.iter()
            .position(|a| a == name)
            .and_then(|k| args.get(k + 1))
            .cloned()
    };
    let path = arg("--states").ok_or("usage: --states FILE [--rounds R]")?;
    let rounds: usize = match arg("--rounds") {
        Some(r) => r.parse().map_err(|_| "--rounds: not a count")?,
        None => 7,
    };
    let text = std::fs::read_to_string(&path).map_err(|e| format!("{path}: {e}"))?;
    let file: Value = serde_json::from_str(&text).map_err(|e| format!("{path}: {e}"))?;
    let runs = episodes(&file)?;
    let steps: usize = runs.iter().map(|e| e.actions.len()).sum();
    if steps == 0 {
        return Err("no steps to time".into());
    }
    let (worst, mismatched) = deviation(&runs);
    let mut rates = Vec::with_capacity(rounds);
    for _ in 0..rounds.max(1) {
        let mut seconds = 0.0f64;
        for e in &runs {
            let mut w = e.world.clone();
            let start = Instant::now();
            for &a in &e.actions {
                let _ = std::hint::black_box(w.step(a));
            }
            seconds += start.elapsed().as_secs_f64();
            std::hint::black_box(&w);
        }
        rates.push(steps as f64 / seconds);
    }
    let vehicles = runs.first().map_or(0, |e| e.world.vehicles().len());
    Ok(json!({
        "side": "ctrail sim (Rust)",
        "episodes": runs.len(),
        "vehicles": vehicles,
        "steps_per_round": steps,
        "rounds": rates.len(),
        "steps_per_second": rates.clone(),
        "median_steps_per_second": median(rates),
        "size_of_world_bytes": core::mem::size_of::<World>(),
        "max_abs_deviation_x_y_speed": worst,
        "vehicles_mismatched": mismatched,
    }))
}

fn main() -> ExitCode {
    match run() {
        Ok(report) => {
            println!("{report}");
            ExitCode::SUCCESS
        }
        Err(e) => {
            eprintln!("sim_vs_highway_env: {e}");
            ExitCode::FAILURE
        }
    }
}
