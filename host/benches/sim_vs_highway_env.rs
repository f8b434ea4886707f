//! The Rust half of `scripts/bench_sim_vs_highway_env.py` (issue 3, item 3):
//! steps the compact simulator from initial states exported by the real
//! highway-env, with the same meta-actions, and prints the median policy
//! steps per second over repeated rounds as one line of JSON.
//!
//! ```sh
//! cargo bench -p ctrail-host --bench sim_vs_highway_env -- --states FILE [--rounds R]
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
use ctrail_core::sim::World;
use ctrail_host::conform::trace_world;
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
                world: trace_world(field(e, "input").map_err(at)?, None).map_err(at)?,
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
