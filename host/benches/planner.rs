//! Benchmarks of the planner (issue 4, item 6): one `plan()` with the
//! defaults (K = 50 simulations, depth 10, trust-aware PUCT, 256-node
//! arena) on highway-v0 with 8, 16 and 32 vehicles, and `recall()` +
//! `update()` alone at 16 vehicles.
//!
//! ```sh
//! cargo bench -p ctrail-host --bench planner
//! # side by side with an MCTS over the Python highway-env:
//! scripts/bench_planner_vs_python.sh
//! ```
//!
//! Scenes come from `spawn_scene` with the paper's *seen* highway (4 lanes,
//! density 2.0) and `vehicles = n - 1` (`n` counts the ego, as highway-env's
//! `vehicles_count` does not). Each cycle recalls 5 replies of the offline
//! synthetic LLM (default error rates, parsed by `parse_reply`) with the
//! simulator's own world as the model — what an episode does by default,
//! as rl-agents copies highway-env — and the planner lives on from cycle to
//! cycle (its trust table and `alpha` carry over, as in an episode).
//!
//! - `plan/vehicles/n`: only `plan()` is timed; `recall` before and
//!   `update` after it run outside the timing (`iter_custom`).
//! - `plan/shield_off/16`: the same at 16 vehicles with the RSS shield off
//!   (SPEC §11; on in the defaults), run right after `plan/vehicles/16` on
//!   the same scenes, for the shield's cost side by side (issue 12's goal:
//!   at most 10 % more with it). The two searches differ beyond the check
//!   itself: a vetoed action is never expanded, so its visits go elsewhere.
//!   `cargo bench -p ctrail-host --bench planner -- 'plan/.*/16'` runs the
//!   pair alone.
//! - The shield pair once more, paired call by call (after criterion, when
//!   measuring): [`PAIRED_ROUNDS`] rounds, each planning the same scene
//!   with the shield on and off, in alternating order, so that a change of
//!   the machine's load hits both alike (criterion's two runs are seconds
//!   apart, and on a shared machine their ratio swings by tens of %).
//! - `recall+update/vehicles/16`: `recall()` (world model built from the
//!   observation, `world_from_observation`) then `update()`, both timed,
//!   no `plan()` between them (so `update` skips its ego-step check, one
//!   `kinematic_trust`). `recall/vehicles/16` and
//!   `recall_with_model/vehicles/16` time the recall alone, with the model
//!   built from the observation and handed in (the world's clone is made
//!   outside the timing). `action_feasibility/vehicles/16` times the part
//!   of recall that simulates (`c_kin`: one policy step of the ego alone
//!   and one among the traffic, SPEC §6.5).
//!
//! Criterion prints `time` per call and `thrpt` in calls per second
//! (`elem/s` = plans/s). At the end the bench prints a summary table of
//! criterion's medians (µs per call, calls per second, against the targets
//! `plan()` ≤ 10 ms at 16 vehicles and `recall()` + `update()` ≤ 20 µs, the
//! shield's ≤ 10 %) and `size_of::<Planner<World>>()`, and writes the same as JSON to
//! `<target>/bench/planner.json`.

use std::hint::black_box;
use std::path::PathBuf;
use std::time::{Duration, Instant, SystemTime};

use criterion::measurement::WallTime;
use criterion::{BatchSize, BenchmarkGroup, BenchmarkId, Criterion, SamplingMode, Throughput};
use ctrail_core::mcts::{Transition, WorldModel};
use ctrail_core::observation::{Observation, Scenario};
use ctrail_core::parse::{ParseConfig, Reply, parse_reply};
use ctrail_core::planner::PlanningModel;
use ctrail_core::planner::{Ablation, Planner, action_feasibility};
use ctrail_core::relation::Pose;
use ctrail_core::rss::RssState;
use ctrail_core::shield::RssView;
use ctrail_core::sim::SimError;
use ctrail_core::sim::World;
use ctrail_core::sim::planning::observe;
use ctrail_core::sim::setup::{SceneConfig, spawn_scene};
use ctrail_core::trust::KinematicState;
use ctrail_core::{Action, Config, VehicleId};
use ctrail_host::synthetic::{SyntheticConfig, SyntheticLlm};
use std::sync::atomic::{AtomicU64, Ordering};

/// Vehicle counts, the ego included.
const VEHICLES: [u16; 3] = [8, 16, 32];
/// Vehicles of the `recall()` + `update()` benchmark.
const RECALL_VEHICLES: u16 = 16;
/// Seeded scenes per vehicle count; the bench cycles through them.
const SCENES: u64 = 4;
/// LLM replies per cycle (`M`, the default `Config::samples`).
const SAMPLES: u64 = 5;
/// The planner's seed.
const SEED: u64 = 7;
/// Targets of issue 4, item 6.
const PLAN_TARGET_US: f64 = 10_000.0;
const RECALL_UPDATE_TARGET_US: f64 = 20.0;
/// Vehicles of the shield-off `plan()` run.
const SHIELD_VEHICLES: u16 = 16;
/// Issue 12's goal: a cycle with the shield at most this much slower.
const SHIELD_TARGET_RATIO: f64 = 1.10;
/// Rounds of the paired shield comparison (one plan each way per round),
/// after [`PAIRED_WARM_UP`] untimed ones.
const PAIRED_ROUNDS: usize = 300;
/// Untimed rounds before the paired comparison's.
const PAIRED_WARM_UP: usize = 20;

/// The planner at its defaults.
type DefaultPlanner = Planner<World>;

/// Policy steps taken by [`Counted`] worlds (for `describe` only).
static STEPS: AtomicU64 = AtomicU64::new(0);

/// The default world, counting its policy steps: how many a plan takes
/// (the Python MCTS prints its `env.step` count to compare). Used only to
/// describe the scenes, never in the timed runs.
#[derive(Clone)]
struct Counted(World);

impl WorldModel for Counted {
    fn step(&mut self, action: Action) -> Transition {
        STEPS.fetch_add(1, Ordering::Relaxed);
        WorldModel::step(&mut self.0, action)
    }
    fn ego_pose(&self) -> Pose {
        self.0.ego_pose()
    }
    fn actions(&self) -> ctrail_core::ActionSet {
        self.0.actions()
    }
}

impl RssView for Counted {
    fn ego_rss(&self) -> RssState {
        self.0.ego_rss()
    }
    fn for_each_other_rss<F: FnMut(VehicleId, RssState)>(&self, visit: F) {
        self.0.for_each_other_rss(visit);
    }
    fn ego_collided_with(&self) -> Option<VehicleId> {
        self.0.ego_collided_with()
    }
}

impl PlanningModel for Counted {
    type Error = SimError;
    fn from_observation<const K: usize>(o: &Observation<K>) -> Result<Self, SimError> {
        World::from_observation(o).map(Counted)
    }
    fn blank() -> Self {
        Counted(World::blank())
    }
    fn without_traffic(&self) -> Self {
        Counted(self.0.without_traffic())
    }
    fn ego_state(&self) -> KinematicState {
        self.0.ego_state()
    }
    fn vehicle_state(&self, id: VehicleId) -> Option<KinematicState> {
        self.0.vehicle_state(id)
    }
}

/// One cycle's input: the simulator's world, its observation, the parsed
/// replies, and the observation after one idle step (for `update`).
struct Scene {
    world: World,
    observation: Observation,
    answers: Vec<Option<Reply>>,
    next: Observation,
    reward: f32,
}

fn scene(vehicles: u16, seed: u64) -> Result<Scene, String> {
    let config = SceneConfig {
        lanes: 4,
        vehicles: vehicles - 1,
        density: 2.0,
        aggressive: None,
    };
    let world: World = spawn_scene(Scenario::Highway, &config, seed).map_err(|e| e.to_string())?;
    if world.vehicles().len() != usize::from(vehicles) {
        return Err(format!(
            "spawned {} vehicles, wanted {vehicles}",
            world.vehicles().len()
        ));
    }
    let observation: Observation = observe(&world, 0).map_err(|e| e.to_string())?;
    let llm = SyntheticLlm::new(SyntheticConfig {
        seed,
        ..SyntheticConfig::default()
    });
    let ids: Vec<VehicleId> = observation.neighbours.iter().map(|n| n.id).collect();
    let answers = (0..SAMPLES)
        .map(|m| {
            let text = llm.reply(&observation, 0, m);
            parse_reply(
                text.as_bytes(),
                observation.ego.id,
                &ids,
                &ParseConfig::default(),
            )
            .ok()
        })
        .collect();
    let mut after = world.clone();
    let reward = after.step(Action::Idle).map_err(|e| e.to_string())?.reward;
    let next: Observation = observe(&after, 1).map_err(|e| e.to_string())?;
    Ok(Scene {
        world,
        observation,
        answers,
        next,
        reward,
    })
}

fn scenes(vehicles: u16) -> Result<Vec<Scene>, String> {
    (1..=SCENES).map(|seed| scene(vehicles, seed)).collect()
}

fn planner() -> DefaultPlanner {
    planner_with(true)
}

/// The defaults, with the RSS shield (SPEC §11) on or off.
fn planner_with(shield: bool) -> DefaultPlanner {
    let mut config = Config::default();
    config.shield.enabled = shield;
    DefaultPlanner::new(config, Ablation::default(), SEED)
}

/// Prints how the first cycle of each scene is planned (rule, trust), so a
/// reader knows which search the figures time.
/// Returns the model steps of each scene's plan.
fn describe(vehicles: u16, pool: &[Scene]) -> Vec<u64> {
    let mut counts = Vec::new();
    let mut p: Planner<Counted> = Planner::new(Config::default(), Ablation::default(), SEED);
    for (k, s) in pool.iter().enumerate() {
        let recalled = p.recall_with_model(Counted(s.world.clone()), &s.observation, &s.answers);
        let before = STEPS.load(Ordering::Relaxed);
        let plan = p.plan(false);
        // Less the one step `plan` takes to predict the next states.
        let steps = STEPS
            .load(Ordering::Relaxed)
            .saturating_sub(before)
            .saturating_sub(1);
        match (recalled, plan) {
            (Ok(r), Ok(plan)) => {
                counts.push(steps);
                eprintln!(
                    "  {vehicles} vehicles, scene {}: {} neighbours, {}/{} valid replies, C_t {:.3}, \
                 rule {:?}{}, {} simulations, {steps} model steps, root visits {:?}, \
                 {} vetoed, choice {:?}",
                    k + 1,
                    s.observation.neighbours.len(),
                    r.valid_answers,
                    r.queries,
                    plan.c_t,
                    plan.rule,
                    plan.degraded
                        .map_or(String::new(), |d| format!(" (degraded: {})", d.name())),
                    plan.simulations,
                    plan.root.map(|a| a.visits),
                    plan.shield.as_ref().map_or(0, |r| r.vetoes.len()),
                    plan.action,
                );
            }
            (r, plan) => eprintln!(
                "  {vehicles} vehicles, scene {}: recall {:?} / plan {:?}",
                k + 1,
                r.err(),
                plan.err()
            ),
        }
        let _ = p.update(&s.next, s.reward);
    }
    counts
}

fn bench_plan(c: &mut Criterion, pools: &[(u16, Vec<Scene>)]) {
    let mut group = c.benchmark_group("plan");
    group.throughput(Throughput::Elements(1));
    group.sampling_mode(SamplingMode::Flat);
    group.sample_size(40);
    group.warm_up_time(Duration::from_secs(2));
    group.measurement_time(Duration::from_secs(6));
    for (vehicles, pool) in pools {
        let shields: &[(&str, bool)] = if *vehicles == SHIELD_VEHICLES {
            &[("vehicles", true), ("shield_off", false)]
        } else {
            &[("vehicles", true)]
        };
        for &(function, shield) in shields {
            group.bench_with_input(BenchmarkId::new(function, vehicles), pool, |b, pool| {
                let mut p = planner_with(shield);
                let mut next = pool.iter().cycle();
                b.iter_custom(|iters| {
                    let mut timed = Duration::ZERO;
                    for _ in 0..iters {
                        let Some(s) = next.next() else { break };
                        let _ = p.recall_with_model(s.world.clone(), &s.observation, &s.answers);
                        let start = Instant::now();
                        let plan = black_box(p.plan(false));
                        timed += start.elapsed();
                        drop(plan);
                        let _ = p.update(&s.next, s.reward);
                    }
                    timed
                });
            });
        }
    }
    group.finish();
}

/// The paired shield comparison: per round, the same scene planned with
/// the shield on and off (order alternating), each by its own planner that
/// lives on from round to round; only `plan()` is timed. Returns the
/// median µs with it, without it, and the ratio of the total times (on over
/// off).
fn paired_shield(pool: &[Scene]) -> Option<(f64, f64, f64)> {
    let mut on = planner_with(true);
    let mut off = planner_with(false);
    let mut times: [Vec<f64>; 2] = [Vec::new(), Vec::new()];
    for round in 0..PAIRED_WARM_UP + PAIRED_ROUNDS {
        let s = pool.get(round % pool.len().max(1))?;
        let order = if round % 2 == 0 { [0, 1] } else { [1, 0] };
        for k in order {
            let p = if k == 0 { &mut on } else { &mut off };
            let _ = p.recall_with_model(s.world.clone(), &s.observation, &s.answers);
            let start = Instant::now();
            let plan = black_box(p.plan(false));
            let us = start.elapsed().as_secs_f64() * 1e6;
            drop(plan);
            let _ = p.update(&s.next, s.reward);
            if round >= PAIRED_WARM_UP {
                times.get_mut(k)?.push(us);
            }
        }
    }
    let [mut t_on, mut t_off] = times;
    let total = t_on.iter().sum::<f64>() / t_off.iter().sum::<f64>();
    let median = |v: &mut Vec<f64>| {
        v.sort_by(f64::total_cmp);
        v.get(v.len() / 2).copied()
    };
    Some((median(&mut t_on)?, median(&mut t_off)?, total))
}

/// A group for the recall benchmarks: one element per iteration, 60
/// samples after a second's warm-up, `seconds` of measurement.
fn recall_group<'a>(
    c: &'a mut Criterion,
    name: &str,
    seconds: u64,
) -> BenchmarkGroup<'a, WallTime> {
    let mut group = c.benchmark_group(name);
    group.throughput(Throughput::Elements(1));
    group.sample_size(60);
    group.warm_up_time(Duration::from_secs(1));
    group.measurement_time(Duration::from_secs(seconds));
    group
}

fn bench_recall_update(c: &mut Criterion, pool: &[Scene]) {
    let mut group = recall_group(c, "recall+update", 4);
    // Everything in an iteration is timed: an untimed `plan()` between
    // recall and update would be 100x the timed part and make criterion
    // misjudge its iteration counts. Without a plan, `update` skips its
    // ego check (one `kinematic_trust`, tens of nanoseconds).
    group.bench_with_input(
        BenchmarkId::new("vehicles", RECALL_VEHICLES),
        pool,
        |b, pool| {
            let mut p = planner();
            let mut next = pool.iter().cycle();
            b.iter(|| {
                if let Some(s) = next.next() {
                    let report = p.recall(black_box(&s.observation), &s.answers);
                    drop(black_box(report));
                    let _ = black_box(p.update(black_box(&s.next), s.reward));
                }
            });
        },
    );
    group.finish();

    // The parts, to show where the time goes.
    let mut group = recall_group(c, "recall", 3);
    group.bench_with_input(
        BenchmarkId::new("vehicles", RECALL_VEHICLES),
        pool,
        |b, pool| {
            let mut p = planner();
            let mut next = pool.iter().cycle();
            b.iter(|| {
                if let Some(s) = next.next() {
                    drop(black_box(p.recall(black_box(&s.observation), &s.answers)));
                }
            });
        },
    );
    group.finish();
    // recall's one simulated step: `c_kin` of the majority action (the ego
    // alone and among the traffic, one policy step each, SPEC §6.5).
    let mut group = recall_group(c, "action_feasibility", 3);
    let trust = Config::default().trust;
    group.bench_with_input(
        BenchmarkId::new("vehicles", RECALL_VEHICLES),
        pool,
        |b, pool| {
            let mut next = pool.iter().cycle();
            b.iter(|| {
                if let Some(s) = next.next() {
                    let _ = black_box(action_feasibility(
                        black_box(&s.world),
                        Action::LaneLeft,
                        &trust,
                    ));
                }
            });
        },
    );
    group.finish();
    let mut group = recall_group(c, "recall_with_model", 3);
    group.bench_with_input(
        BenchmarkId::new("vehicles", RECALL_VEHICLES),
        pool,
        |b, pool| {
            let mut p = planner();
            let mut next = pool.iter().cycle();
            b.iter_batched(
                || next.next().map(|s| (s.world.clone(), s)),
                |input| {
                    if let Some((world, s)) = input {
                        drop(black_box(p.recall_with_model(
                            world,
                            black_box(&s.observation),
                            &s.answers,
                        )));
                    }
                },
                BatchSize::SmallInput,
            );
        },
    );
    group.finish();
}

/// Where criterion writes (its own rule: `CRITERION_HOME`, else
/// `$CARGO_TARGET_DIR/criterion`, else the workspace's `target/criterion`).
fn target_dir() -> PathBuf {
    std::env::var_os("CARGO_TARGET_DIR").map_or_else(
        || {
            let host = PathBuf::from(env!("CARGO_MANIFEST_DIR"));
            host.parent()
                .map_or(host.join("target"), |root| root.join("target"))
        },
        PathBuf::from,
    )
}

fn criterion_dir() -> PathBuf {
    std::env::var_os("CRITERION_HOME").map_or_else(|| target_dir().join("criterion"), PathBuf::from)
}

/// Criterion's median point estimate (ns) of `group/function/value`.
/// Only estimates written by this run count (a filter may have skipped
/// some benchmarks, whose files are older).
fn median_ns(group: &str, function: &str, value: u16, since: SystemTime) -> Option<f64> {
    let path = criterion_dir()
        .join(group)
        .join(function)
        .join(value.to_string())
        .join("new/estimates.json");
    if std::fs::metadata(&path).and_then(|m| m.modified()).ok()? < since {
        return None;
    }
    let text = std::fs::read_to_string(path).ok()?;
    let json: serde_json::Value = serde_json::from_str(&text).ok()?;
    json.get("median")?.get("point_estimate")?.as_f64()
}

/// `plan_steps`: per vehicle count, the model steps of each scene's plan;
/// `paired`: [`paired_shield`]'s figures.
fn summary(plan_steps: &[(u16, Vec<u64>)], paired: Option<(f64, f64, f64)>, since: SystemTime) {
    let size = core::mem::size_of::<DefaultPlanner>();
    let mut rows = Vec::new();
    println!();
    println!("## Planner benchmark (criterion medians)");
    println!();
    println!("| benchmark | vehicles | median µs per call | calls per second | target |");
    println!("|---|---:|---:|---:|---|");
    let mut line = |name: &str, group: &str, vehicles: u16, target: Option<f64>| {
        let (group, function) = group.split_once('/').unwrap_or((group, "vehicles"));
        let Some(ns) = median_ns(group, function, vehicles, since) else {
            println!("| {name} | {vehicles} | (not run) | | |");
            return;
        };
        let us = ns / 1e3;
        let verdict = target.map_or(String::new(), |t| {
            format!("≤ {t} µs: {}", if us <= t { "met" } else { "MISSED" })
        });
        println!(
            "| {name} | {vehicles} | {us:.1} | {:.0} | {verdict} |",
            1e6 / us
        );
        rows.push(serde_json::json!({
            "benchmark": name,
            "vehicles": vehicles,
            "median_us": us,
            "per_second": 1e6 / us,
            "target_us": target,
        }));
    };
    for (n, _) in plan_steps {
        line("plan()", "plan", *n, (*n == 16).then_some(PLAN_TARGET_US));
        if *n == SHIELD_VEHICLES {
            line("plan(), shield off", "plan/shield_off", *n, None);
        }
    }
    line(
        "recall() + update()",
        "recall+update",
        RECALL_VEHICLES,
        Some(RECALL_UPDATE_TARGET_US),
    );
    line("recall() alone", "recall", RECALL_VEHICLES, None);
    line(
        "recall_with_model() alone",
        "recall_with_model",
        RECALL_VEHICLES,
        None,
    );
    line(
        "action_feasibility() (recall's c_kin step)",
        "action_feasibility",
        RECALL_VEHICLES,
        None,
    );
    let shield_ratio = median_ns("plan", "vehicles", SHIELD_VEHICLES, since)
        .zip(median_ns("plan", "shield_off", SHIELD_VEHICLES, since))
        .map(|(on, off)| on / off);
    if let Some(ratio) = shield_ratio {
        println!();
        println!(
            "shield cost at {SHIELD_VEHICLES} vehicles: plan() on / off = {ratio:.3} \
             ({:+.1} %; goal ≤ {:+.0} %: {})",
            (ratio - 1.0) * 100.0,
            (SHIELD_TARGET_RATIO - 1.0) * 100.0,
            if ratio <= SHIELD_TARGET_RATIO {
                "met"
            } else {
                "MISSED"
            }
        );
    }
    if let Some((on, off, total)) = paired {
        println!(
            "shield cost, paired ({PAIRED_ROUNDS} rounds, the same scene both ways, order \
             alternating): median plan() {on:.1} µs on, {off:.1} µs off, on / off = {:.3} \
             (total time {total:.3}; goal ≤ {SHIELD_TARGET_RATIO:.2}: {})",
            on / off,
            if on / off <= SHIELD_TARGET_RATIO {
                "met"
            } else {
                "MISSED"
            }
        );
    }
    println!();
    println!(
        "size_of::<Planner<World>>() = {size} bytes (defaults: 32 neighbour slots, \
         256-node arena, World<32, 32>; World alone {} bytes)",
        core::mem::size_of::<World>()
    );
    let out = serde_json::json!({
        "config": {
            "simulations": Config::default().search.simulations,
            "depth": Config::default().search.depth,
            "gamma": f64::from(Config::default().search.gamma),
            "lanes": 4,
            "density": 2.0,
            "samples": SAMPLES,
            "scenes_per_count": SCENES,
        },
        "results": rows,
        "shield_on_over_off": shield_ratio,
        "shield_paired": paired.map(|(on, off, total)| serde_json::json!({
            "rounds": PAIRED_ROUNDS,
            "median_on_us": on,
            "median_off_us": off,
            "on_over_off": on / off,
            "total_on_over_off": total,
        })),
        "plan_model_steps": plan_steps
            .iter()
            .map(|(n, steps)| serde_json::json!({ "vehicles": n, "per_scene": steps }))
            .collect::<Vec<_>>(),
        "size_of_planner_bytes": size,
        "size_of_world_bytes": core::mem::size_of::<World>(),
    });
    let dir = target_dir().join("bench");
    let written = std::fs::create_dir_all(&dir).and_then(|()| {
        std::fs::write(
            dir.join("planner.json"),
            serde_json::to_string_pretty(&out).unwrap_or_default(),
        )
    });
    match written {
        Ok(()) => println!("written: {}", dir.join("planner.json").display()),
        Err(e) => eprintln!("could not write {}: {e}", dir.display()),
    }
}

fn main() {
    let since = SystemTime::now();
    let mut pools = Vec::new();
    for n in VEHICLES {
        match scenes(n) {
            Ok(pool) => pools.push((n, pool)),
            Err(e) => eprintln!("{n} vehicles: {e}; skipped"),
        }
    }
    eprintln!("scenes (first cycle of a fresh planner on each):");
    let steps: Vec<(u16, Vec<u64>)> = pools
        .iter()
        .map(|(n, pool)| (*n, describe(*n, pool)))
        .collect();
    let mut c = Criterion::default().configure_from_args();
    bench_plan(&mut c, &pools);
    match scenes(RECALL_VEHICLES) {
        Ok(pool) => bench_recall_update(&mut c, &pool),
        Err(e) => eprintln!("recall+update: {e}; skipped"),
    }
    c.final_summary();
    // Criterion's rule: without `--bench` (`cargo test --benches`) or with
    // `--test`, each benchmark runs once; nothing of this run to summarise.
    let args: Vec<String> = std::env::args().collect();
    let measured = args.iter().any(|a| a == "--bench")
        && !args
            .iter()
            .any(|a| a == "--test" || a == "--list" || a.starts_with("--profile-time"));
    if !measured {
        return;
    }
    let paired = pools
        .iter()
        .find(|(n, _)| *n == SHIELD_VEHICLES)
        .and_then(|(_, pool)| paired_shield(pool));
    summary(&steps, paired, since);
}
