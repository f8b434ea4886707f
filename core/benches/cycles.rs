//! Planning cycles to count instructions on (issue 14, item 5): the C
//! ABI smoke test's scenes, planned by `Planner<World>` at the defaults
//! (K = 50, depth 10), each cycle being what `ctrail_plan_step` does —
//! `update` with the last reward, parse the replies, `recall`, `plan`.
//!
//! ```sh
//! cargo bench -p ctrail-core --bench cycles --no-run
//! valgrind --tool=callgrind --toggle-collect='*Planner*::plan' \
//!     target/release/deps/cycles-<hash> dense
//! ```
//!
//! A bench binary, not a criterion benchmark: instruction counts do not
//! depend on the machine's load, so one run under callgrind (or QEMU)
//! measures it. The argument picks the scenes (all of them when none is
//! given); each cycle prints its action, `C_t` bits, visits and an FNV-1a
//! hash of the plan's postcard bytes, so that two builds that must agree
//! bit for bit can be compared line by line.
//!
//! - `smoke`: `adapters/cabi/tests/smoke.c`'s three cycles (ego and two
//!   neighbours on three lanes; one good reply, one garbage, one failed
//!   query);
//! - `eight`: smoke's scene with seven neighbours (8 vehicles), placed as
//!   in smoke's dense cycle, with its five replies;
//! - `dense`: smoke's dense cycle (16 neighbours, five replies).
//!
//! `CTRAIL_SHIELD=off` in the environment plans with the RSS shield off
//! (SPEC §11; it is on in the defaults), for its cost side by side;
//! `CTRAIL_ROLLOUT=N` steps the search's random rollouts in `N` frames
//! (issue 14's opt-in coarse rollout; exact in the defaults).

use ctrail_core::mcts::Rollout;
use ctrail_core::observation::{Observation, RoadObservation, Scenario, VehicleObservation};
use ctrail_core::parse::{ParseConfig, Reply, parse_reply};
use ctrail_core::planner::{Ablation, Plan, Planner};
use ctrail_core::sim::World;
use ctrail_core::{Config, VehicleId};

/// `smoke.c`'s `car()`.
fn car(id: VehicleId, x: f32, lane: i32, speed: f32) -> VehicleObservation {
    VehicleObservation {
        id,
        x,
        y: 4.0 * lane as f32,
        speed,
        lane,
        target_lane: lane,
        target_speed: speed,
        ..VehicleObservation::default()
    }
}

/// `smoke.c`'s `scene()` at `step`, with `neighbours` of the dense
/// cycle's placement instead of its own two when given.
fn scene(step: u64, neighbours: Option<u32>) -> Observation {
    let dx = 25.0 * step as f32;
    let mut o = Observation {
        sequence: step,
        time: step as f32,
        road: RoadObservation {
            scenario: Scenario::Highway,
            lanes: 3,
            speed_limit: 30.0,
            length: 2000.0,
        },
        ego: car(659, 100.0 + dx, 1, 25.0),
        neighbours: heapless::Vec::new(),
    };
    let placed: Vec<VehicleObservation> = match neighbours {
        None => vec![car(992, 130.0 + dx, 2, 25.0), car(712, 160.0 + dx, 1, 22.0)],
        Some(n) => (0..n)
            .map(|k| {
                car(
                    k + 1,
                    60.0 + 15.0 * k as f32,
                    (k % 3) as i32,
                    22.0 + (k % 5) as f32,
                )
            })
            .collect(),
    };
    for v in placed {
        let _ = o.neighbours.push(v);
    }
    o
}

fn parsed(texts: &[Option<&str>], o: &Observation) -> Vec<Option<Reply>> {
    let ids: Vec<VehicleId> = o.neighbours.iter().map(|n| n.id).collect();
    texts
        .iter()
        .map(|t| {
            t.and_then(|t| parse_reply(t.as_bytes(), o.ego.id, &ids, &ParseConfig::default()).ok())
        })
        .collect()
}

/// FNV-1a over the plan's postcard encoding.
fn hash(plan: &Plan) -> u64 {
    let mut buf = [0u8; 1024];
    let bytes = postcard::to_slice(plan, &mut buf).map_or(&[][..], |b| &*b);
    bytes.iter().fold(0xcbf2_9ce4_8422_2325u64, |h, &b| {
        (h ^ u64::from(b)).wrapping_mul(0x0000_0100_0000_01b3)
    })
}

/// One cycle as `ctrail_plan_step` runs it; prints its line.
fn cycle(
    name: &str,
    planner: &mut Planner<World>,
    o: &Observation,
    texts: &[Option<&str>],
    reward: f32,
) {
    if !reward.is_nan() && planner.update(o, reward).is_err() {
        println!("{name} cycle {}: update refused", o.sequence);
        return;
    }
    let answers = parsed(texts, o);
    if let Err(e) = planner.recall(o, &answers) {
        println!("{name} cycle {}: recall refused: {e}", o.sequence);
        return;
    }
    match planner.plan(false) {
        Ok(plan) => println!(
            "{name} cycle {}: action {:?} c_t {:08x} visits {:?} hash {:016x}",
            o.sequence,
            plan.action,
            plan.c_t.to_bits(),
            plan.root.map(|r| r.visits),
            hash(&plan)
        ),
        Err(e) => println!("{name} cycle {}: plan refused: {e}", o.sequence),
    }
}

const GOOD: &str = "Action: Turn-Left\nRelation: [(659, 992, RightAhead), (659, 712, Ahead)]";
const GARBAGE: &str = "I cannot help with driving.";
const DENSE: &str = "Action: Faster\nRelation: [(659, 1, Back)]";

/// The defaults, with the shield off when `CTRAIL_SHIELD=off` and coarse
/// rollouts of `N` frames when `CTRAIL_ROLLOUT=N`.
fn config() -> Config {
    let mut c = Config::default();
    if std::env::var("CTRAIL_SHIELD").is_ok_and(|v| v == "off") {
        c.shield.enabled = false;
    }
    if let Some(frames) = std::env::var("CTRAIL_ROLLOUT")
        .ok()
        .and_then(|v| v.parse().ok())
    {
        c.search.rollout = Rollout::Coarse { frames };
    }
    c
}

fn smoke() {
    let mut p = Planner::<World>::new(config(), Ablation::default(), 7);
    for step in 0..3 {
        let reward = if step == 0 { f32::NAN } else { 0.8 };
        cycle(
            "smoke",
            &mut p,
            &scene(step, None),
            &[Some(GOOD), Some(GARBAGE), None],
            reward,
        );
    }
}

fn crowded(name: &str, neighbours: u32) {
    let mut p = Planner::<World>::new(config(), Ablation::default(), 3);
    cycle(
        name,
        &mut p,
        &scene(0, Some(neighbours)),
        &[Some(DENSE); 5],
        f32::NAN,
    );
}

fn main() {
    let which: Vec<String> = std::env::args()
        .skip(1)
        .filter(|a| !a.starts_with('-'))
        .collect();
    let wants = |s: &str| which.is_empty() || which.iter().any(|w| w == s);
    if wants("smoke") {
        smoke();
    }
    if wants("eight") {
        crowded("eight", 7);
    }
    if wants("dense") {
        crowded("dense", 16);
    }
}
