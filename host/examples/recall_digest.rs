//! Digests of the planner's outputs, for checking that a change to
//! `recall` (or to what it simulates) leaves every `TrustReport`, `c_kin`
//! and `Plan` bit for bit as it was; and a loop of `recall()` + `update()`
//! as the `recall+update` benchmark runs it, for a profiler.
//!
//! ```sh
//! cargo run --release -p ctrail-host --example recall_digest -- digest 200 3
//! cargo build --release -p ctrail-host --example recall_digest
//! valgrind --tool=callgrind target/release/examples/recall_digest loop 1000
//! ```
//!
//! `digest SEEDS CYCLES`: for every scenario, the seen, unseen and
//! aggressive (30 %) settings and seeds `0..SEEDS`, a short episode of
//! `CYCLES` cycles (recall from the observation, plan, step, update); after
//! each cycle one line, `scenario setting seed cycle digest`, chaining
//! (FNV-1a, 64 bits) the report and the plan (their `Debug` text, whose
//! floats print the shortest digits that read back to the same bits), the
//! step's outcome, and `action_feasibility` of every action on the
//! observed world and on the simulator's own (as bits).
//! `scripts/recall_digest_compare.sh REV` runs it on `REV` and here and
//! compares the outputs.
//!
//! `loop ITERS`: `recall()` + `update()` on the bench's four 16-vehicle
//! scenes, cycling, `ITERS` times. `step ITERS` and `alone ITERS`: one
//! policy step of those scenes' worlds, or of their ego alone.

use std::fmt::Write as _;

use ctrail_core::observation::{Observation, Scenario};
use ctrail_core::parse::{ParseConfig, Reply, parse_reply};
use ctrail_core::planner::{Ablation, Planner, PlanningModel, action_feasibility};
use ctrail_core::sim::World;
use ctrail_core::sim::planning::observe;
use ctrail_core::sim::setup::{SceneConfig, spawn_scene};
use ctrail_core::{Action, Config, VehicleId};
use ctrail_host::synthetic::{SyntheticConfig, SyntheticLlm};

/// FNV-1a over `text`, continuing from `hash`.
fn fnv(hash: &mut u64, text: &str) {
    for b in text.bytes() {
        *hash ^= u64::from(b);
        *hash = hash.wrapping_mul(0x0100_0000_01b3);
    }
}

/// The synthetic LLM's parsed replies to `observation` at `cycle`.
fn answers(llm: &SyntheticLlm, observation: &Observation, cycle: u64) -> Vec<Option<Reply>> {
    let ids: Vec<VehicleId> = observation.neighbours.iter().map(|n| n.id).collect();
    (0..5)
        .map(|m| {
            let text = llm.reply(observation, cycle, m);
            let parse = ParseConfig::default();
            parse_reply(text.as_bytes(), observation.ego.id, &ids, &parse).ok()
        })
        .collect()
}

/// `c_kin` of every action on `model`, as bits (errors as their name).
fn feasibilities(model: &World) -> String {
    let trust = Config::default().trust;
    let mut s = String::new();
    for a in Action::ALL {
        match action_feasibility(model, a, &trust) {
            Ok(c) => {
                let _ = write!(s, "{:08x} ", c.to_bits());
            }
            Err(e) => {
                let _ = write!(s, "{e:?} ");
            }
        }
    }
    s
}

fn digest(seeds: u64, cycles: u64) {
    let settings = [
        ("seen", SceneConfig::SEEN),
        ("unseen", SceneConfig::UNSEEN),
        ("aggressive", SceneConfig::SEEN.with_aggressive(0.3)),
    ];
    for scenario in Scenario::ALL {
        for (name, setting) in &settings {
            for seed in 0..seeds {
                let mut world: World = match spawn_scene(scenario, setting, seed) {
                    Ok(w) => w,
                    Err(e) => {
                        println!("{} {name} {seed} spawn: {e}", scenario.name());
                        continue;
                    }
                };
                let llm = SyntheticLlm::new(SyntheticConfig {
                    seed,
                    ..SyntheticConfig::default()
                });
                let mut planner: Planner<World> =
                    Planner::new(Config::default(), Ablation::default(), seed);
                let mut hash = 0xcbf2_9ce4_8422_2325u64;
                for cycle in 0..cycles {
                    let Ok(observation) = observe::<32, 32, 32>(&world, cycle) else {
                        println!("{} {name} {seed} {cycle} no ego", scenario.name());
                        break;
                    };
                    let replies = answers(&llm, &observation, cycle);
                    let report = planner.recall(&observation, &replies);
                    fnv(&mut hash, &format!("{report:?}"));
                    match World::from_observation(&observation) {
                        Ok(model) => fnv(&mut hash, &feasibilities(&model)),
                        Err(e) => fnv(&mut hash, &format!("{e:?}")),
                    }
                    fnv(&mut hash, &feasibilities(&world));
                    let plan = planner.plan(false);
                    fnv(&mut hash, &format!("{plan:?}"));
                    let action = plan.map_or(Action::Idle, |p| p.action);
                    let outcome = world.step(action);
                    fnv(&mut hash, &format!("{outcome:?}"));
                    println!("{} {name} {seed} {cycle} {hash:016x}", scenario.name());
                    let Ok(next) = observe::<32, 32, 32>(&world, cycle + 1) else {
                        break;
                    };
                    let reward = outcome.map_or(0.0, |o| o.reward);
                    fnv(&mut hash, &format!("{:?}", planner.update(&next, reward)));
                    if outcome.is_ok_and(|o| o.terminated || o.truncated) {
                        break;
                    }
                }
            }
        }
    }
}

/// The bench's scenes: 16 vehicles on the seen highway, seeds 1 to 4, with
/// the observation after one idle step and its reward.
fn bench_scenes() -> Vec<(Observation, Vec<Option<Reply>>, Observation, f32)> {
    let config = SceneConfig {
        lanes: 4,
        vehicles: 15,
        density: 2.0,
        aggressive: None,
    };
    (1..=4)
        .filter_map(|seed| {
            let world: World = spawn_scene(Scenario::Highway, &config, seed).ok()?;
            let observation = observe(&world, 0).ok()?;
            let llm = SyntheticLlm::new(SyntheticConfig {
                seed,
                ..SyntheticConfig::default()
            });
            let replies = answers(&llm, &observation, 0);
            let mut after = world.clone();
            let reward = after.step(Action::Idle).ok()?.reward;
            Some((observation, replies, observe(&after, 1).ok()?, reward))
        })
        .collect()
}

fn run_loop(iters: u64) {
    let pool = bench_scenes();
    let mut planner: Planner<World> = Planner::new(Config::default(), Ablation::default(), 7);
    let mut c_kin = 0.0f32;
    for (observation, replies, next, reward) in pool.iter().cycle().take(iters as usize) {
        if let Ok(r) = planner.recall(std::hint::black_box(observation), replies) {
            c_kin += r.c_kin;
        }
        let _ = std::hint::black_box(planner.update(next, *reward));
    }
    println!("{iters} recall+update, sum of c_kin {c_kin}");
}

/// One policy step (`LANE_LEFT`, as the bench's `action_feasibility`) of
/// the bench's worlds, `ITERS` times, with every vehicle or (`alone`) with
/// the ego alone.
fn run_steps(iters: u64, alone: bool) {
    let config = SceneConfig {
        lanes: 4,
        vehicles: 15,
        density: 2.0,
        aggressive: None,
    };
    let pool: Vec<World> = (1..=4)
        .filter_map(|seed| spawn_scene(Scenario::Highway, &config, seed).ok())
        .map(|w: World| if alone { w.without_traffic() } else { w })
        .collect();
    let mut world = pool.first().cloned();
    let mut speed = 0.0f32;
    for start in pool.iter().cycle().take(iters as usize) {
        if let Some(w) = world.as_mut() {
            w.clone_from(start);
            let _ = std::hint::black_box(w.step(Action::LaneLeft));
            speed += w.ego().map_or(0.0, |e| e.speed);
        }
    }
    println!("{iters} policy steps, sum of ego speeds {speed}");
}

fn main() {
    let args: Vec<String> = std::env::args().skip(1).collect();
    let number = |k: usize, default: u64| {
        args.get(k)
            .and_then(|a| a.parse::<u64>().ok())
            .unwrap_or(default)
    };
    match args.first().map(String::as_str) {
        Some("loop") => run_loop(number(1, 1000)),
        Some("step") => run_steps(number(1, 1000), false),
        Some("alone") => run_steps(number(1, 1000), true),
        _ => digest(number(1, 200), number(2, 3)),
    }
}
