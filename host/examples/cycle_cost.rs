//! What one planning cycle costs, input by input, for counting under
//! callgrind: each input (a `ctrail_host::cycle_input` file, as the fuzz
//! target `observation_cycle` reads it) runs through [`measured_cycle`] —
//! recall, plan and update at the default configuration (K = 50, depth
//! 10) — once, in file order. `scripts/cycle_cost.sh` runs this under
//! `valgrind --tool=callgrind --toggle-collect=*measured_cycle*
//! --dump-after=*measured_cycle*`, so each call's instructions land in a
//! dump of their own, and compares them per scenario and vehicle count.
//!
//! ```text
//! cargo run --release -p ctrail-host --example cycle_cost -- FILE_OR_FOLDER...
//! ```
//!
//! One line per input on standard output: `index file scenario vehicles
//! outcome`, where `index` counts the measured calls (an input the
//! validation refuses is listed with `-` and not measured).
//!
//! `--steps` measures instead ten policy steps of the world rebuilt from
//! each observation with no validation at all (`world_from_observation`
//! checks finiteness only): how the simulator itself scales with absurd
//! but finite values.

use ctrail_core::Action;
use ctrail_core::Config;
use ctrail_core::sim::planning::world_from_observation;
use ctrail_host::cycle_input::CycleInput;
use ctrail_host::episode::EpisodeWorld;
use std::path::{Path, PathBuf};

/// One cycle of `input` on a fresh planner: what callgrind counts.
#[inline(never)]
fn measured_cycle(input: &CycleInput) -> String {
    match input.run(Config::default(), 7) {
        Ok(plan) => format!("plan {}", plan.action.name()),
        Err(e) => format!("refused: {e}"),
    }
}

/// Ten policy steps of the world an observation describes.
#[inline(never)]
fn measured_steps(world: &mut EpisodeWorld) -> String {
    let mut crashed = false;
    for _ in 0..10 {
        match world.step(Action::Idle) {
            Ok(out) => crashed |= out.crashed,
            Err(e) => return format!("step: {e}"),
        }
    }
    format!("stepped, crashed {crashed}")
}

fn files(args: &[String]) -> Vec<PathBuf> {
    let mut out = Vec::new();
    for a in args {
        let p = Path::new(a);
        if p.is_dir() {
            let mut entries: Vec<PathBuf> = std::fs::read_dir(p)
                .map(|d| d.filter_map(|e| e.ok().map(|e| e.path())).collect())
                .unwrap_or_default();
            entries.sort();
            out.extend(entries.into_iter().filter(|e| e.is_file()));
        } else {
            out.push(p.to_owned());
        }
    }
    out
}

fn main() {
    let args: Vec<String> = std::env::args().skip(1).collect();
    let steps = args.iter().any(|a| a == "--steps");
    let paths: Vec<String> = args.into_iter().filter(|a| a != "--steps").collect();
    let mut index = 0usize;
    for path in files(&paths) {
        let Some(input) = std::fs::read(&path)
            .ok()
            .and_then(|b| CycleInput::decode(&b))
        else {
            continue;
        };
        let obs = &input.observation;
        let vehicles = obs.neighbours.len() + 1;
        let scenario = obs.road.scenario.name();
        let outcome = if steps {
            match world_from_observation::<32, 32, 32>(obs) {
                Ok(mut world) => Some(measured_steps(&mut world)),
                Err(e) => {
                    println!("- {} {scenario} {vehicles} world: {e}", path.display());
                    None
                }
            }
        } else if let Err(e) = obs.validate() {
            println!("- {} {scenario} {vehicles} invalid: {e}", path.display());
            None
        } else {
            Some(measured_cycle(&input))
        };
        if let Some(outcome) = outcome {
            println!("{index} {} {scenario} {vehicles} {outcome}", path.display());
            index += 1;
        }
    }
}
