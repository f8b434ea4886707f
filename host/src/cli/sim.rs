//! `ctrail sim`: the compact simulator on its own, driven by a fixed
//! policy, with a per-step table and `scene.svg`, so a person can see what
//! the simulator does.

use super::figures::{self, Snapshot};
use super::{CliError, ScenarioArg, io_error, with_aggressive};
use clap::{Args, ValueEnum};
use ctrail_core::Action;
use ctrail_core::observation::Scenario;
use ctrail_core::rng::{Pcg32, uniform01};
use ctrail_core::sim::aggression::lead_in_lane;
use ctrail_core::sim::kinematics::{Driver, Vehicle};
use ctrail_core::sim::planning::{reference_step, reference_world};
use ctrail_core::sim::setup::{SceneConfig, spawn_scene};
use ctrail_core::sim::{CutIn, SimError, World};
use std::collections::BTreeMap;
use std::fs;
use std::path::PathBuf;

/// Who drives the ego.
#[derive(Clone, Copy, Debug, PartialEq, Eq, ValueEnum)]
pub enum Policy {
    /// IDLE at every step.
    Idle,
    /// A uniformly drawn meta-action at every step (seeded).
    Random,
    /// The reference driver of SPEC §9: IDM with MOBIL lane changes.
    Idm,
}

impl Policy {
    fn name(self) -> &'static str {
        match self {
            Policy::Idle => "idle",
            Policy::Random => "random",
            Policy::Idm => "idm",
        }
    }
}

/// `ctrail sim` flags.
#[derive(Args, Debug, Clone)]
pub struct SimArgs {
    /// Scenario.
    #[arg(long, value_enum, default_value = "highway")]
    pub scenario: ScenarioArg,
    /// Seed of the scene (and of the random policy).
    #[arg(long, default_value_t = 3)]
    pub seed: u64,
    /// Policy steps (1 s each).
    #[arg(long, default_value_t = 20)]
    pub steps: u32,
    /// Who drives the ego.
    #[arg(long, value_enum, default_value = "idle")]
    pub policy: Policy,
    /// Make this share of the NPCs aggressive, in [0, 1] (the paper's
    /// robustness test: 0.3): they cut in front of the ego at under 15 m
    /// within 2 steps (README, "Aggressive NPCs").
    #[arg(long, value_name = "SHARE")]
    pub aggressive: Option<f32>,
    /// Output folder [default: out/sim-<scenario>-<seed>-<policy>].
    #[arg(long)]
    pub out: Option<PathBuf>,
}

/// The table's header.
pub const HEADER: &str =
    "step  action           x (m)   y (m)  v (m/s)  lane      reward  crashed  vehicles  cut-ins";

/// Which world is stepped: the scene itself, or its reference copy where
/// the ego is an IDM driver (and so has no reward of its own).
enum Driven {
    Meta(World, Pcg32),
    Idm(World),
}

/// A vehicle's cut-in state (calm for the ego).
fn cut_in(v: &Vehicle) -> CutIn {
    match v.driver {
        Driver::Idm(s) => s.cut_in,
        Driver::Mdp(_) => CutIn::Calm,
    }
}

/// The aggressive vehicles' doings since the last row: `7 cutting` while
/// one changes into the ego's lane, `7 in 11.3 m` once it is in the lane
/// ahead of the ego (its lead, centre to centre), `7 done, not ahead` when
/// it gave up or is no longer in the lane ahead of the ego at the row.
fn cut_ins(world: &World, ego: &Vehicle, before: &BTreeMap<u32, CutIn>) -> String {
    let mut out = Vec::new();
    for v in world.vehicles() {
        let was = before.get(&v.id).copied().unwrap_or(CutIn::Calm);
        match (was, cut_in(v)) {
            (_, CutIn::Cutting) => out.push(format!("{} cutting", v.id)),
            (CutIn::Armed | CutIn::Cutting, CutIn::Done) => {
                out.push(match lead_in_lane(world.road(), ego, v) {
                    Some(lead) => format!("{} in {lead:.1} m", v.id),
                    None => format!("{} done, not ahead", v.id),
                });
            }
            _ => {}
        }
    }
    if out.is_empty() {
        "-".to_owned()
    } else {
        out.join(", ")
    }
}

fn states(world: &World) -> BTreeMap<u32, CutIn> {
    world.vehicles().iter().map(|v| (v.id, cut_in(v))).collect()
}

fn row(
    world: &World,
    ego_id: u32,
    step: u32,
    action: &str,
    reward: Option<f32>,
    before: &BTreeMap<u32, CutIn>,
) -> String {
    let Some(ego) = world.vehicles().iter().find(|v| v.id == ego_id) else {
        return format!("{step:>4}  {action:<12}  (the ego has left the scene)");
    };
    let lane = world.road().index(ego.lane).map_or("?".to_owned(), |i| {
        format!("{}-{}:{}", i.from.0, i.to.0, i.id)
    });
    format!(
        "{:>4}  {:<12} {:>8.2} {:>7.2} {:>8.2}  {:<8} {:>7}  {:<7}  {:>8}  {}",
        step,
        action,
        ego.position.x,
        ego.position.y,
        ego.speed,
        lane,
        reward.map_or("-".to_owned(), |r| format!("{r:.3}")),
        if ego.crashed { "yes" } else { "no" },
        world.vehicles().len(),
        cut_ins(world, ego, before),
    )
}

/// The ids of the scene's vehicles whose cut-in state passes `keep`.
fn scene_ids(driven: &Driven, keep: impl Fn(CutIn) -> bool) -> Vec<String> {
    let (Driven::Meta(w, _) | Driven::Idm(w)) = driven;
    w.vehicles()
        .iter()
        .filter(|v| keep(cut_in(v)))
        .map(|v| v.id.to_string())
        .collect()
}

/// Runs `ctrail sim`.
///
/// # Errors
/// When the scene cannot be built or stepped, or the figure cannot be written.
pub fn run(args: &SimArgs) -> Result<(), CliError> {
    let scenario = Scenario::from(args.scenario);
    let config = with_aggressive(SceneConfig::SEEN, args.aggressive)?;
    let scene: World = spawn_scene(scenario, &config, args.seed)?;
    let ego_id = scene.ego().map(|e| e.id).ok_or(SimError::NoEgo)?;
    let mut driven = match args.policy {
        Policy::Idm => Driven::Idm(reference_world(&scene)?),
        Policy::Idle | Policy::Random => Driven::Meta(scene, Pcg32::new(args.seed, 7)),
    };
    let out = args.out.clone().unwrap_or_else(|| {
        PathBuf::from(format!(
            "out/sim-{}-{}-{}",
            scenario.name(),
            args.seed,
            args.policy.name()
        ))
    });
    fs::create_dir_all(&out).map_err(|e| io_error(&out, &e))?;

    println!(
        "ctrail sim: {}, seed {}, {} steps, policy {}",
        scenario.name(),
        args.seed,
        args.steps,
        args.policy.name()
    );
    if args.aggressive.is_some() {
        let ids: Vec<String> = scene_ids(&driven, |s| s != CutIn::Calm);
        let npcs = scene_ids(&driven, |_| true).len().saturating_sub(1);
        println!(
            "aggressive: {} of {npcs} NPCs ({})",
            ids.len(),
            if ids.is_empty() {
                "none".to_owned()
            } else {
                format!("ids {}", ids.join(", "))
            }
        );
    }
    println!("{HEADER}");
    let world = |d: &Driven| -> World {
        match d {
            Driven::Meta(w, _) | Driven::Idm(w) => w.clone(),
        }
    };
    let first = world(&driven);
    let mut before = states(&first);
    println!("{}", row(&first, ego_id, 0, "(start)", None, &before));
    let mut snapshots = vec![Snapshot::of(&first, ego_id, 0)];
    let mut actions: Vec<Option<Action>> = Vec::new();
    let mut ending = "the last step".to_owned();
    for step in 1..=args.steps {
        let (label, reward, done) = match &mut driven {
            Driven::Meta(w, rng) => {
                let action = match args.policy {
                    Policy::Random => {
                        let k = (uniform01(rng) * Action::COUNT as f32) as usize;
                        Action::from_index(k.min(Action::COUNT - 1)).unwrap_or(Action::Idle)
                    }
                    Policy::Idle | Policy::Idm => Action::Idle,
                };
                let outcome = w.step(action)?;
                actions.push(Some(action));
                let done = if outcome.crashed {
                    Some("a crash")
                } else if outcome.terminated {
                    Some("the scenario's end")
                } else if outcome.truncated {
                    Some("the time limit")
                } else {
                    None
                };
                (action.name().to_owned(), Some(outcome.reward), done)
            }
            Driven::Idm(w) => {
                reference_step(w);
                actions.push(None);
                let crashed = w.vehicles().iter().any(|v| v.id == ego_id && v.crashed);
                ("(idm)".to_owned(), None, crashed.then_some("a crash"))
            }
        };
        let now = world(&driven);
        println!("{}", row(&now, ego_id, step, &label, reward, &before));
        before = states(&now);
        snapshots.push(Snapshot::of(&now, ego_id, step));
        if let Some(why) = done {
            ending = format!("{why} at step {step}");
            break;
        }
    }
    println!("ended    after {ending}");
    let heading = format!(
        "ctrail sim: {}, seed {}, policy {}",
        scenario.name(),
        args.seed,
        args.policy.name()
    );
    let svg = figures::scene(world(&driven).road(), &snapshots, &heading, &actions);
    let path = out.join("scene.svg");
    fs::write(&path, svg).map_err(|e| io_error(&path, &e))?;
    println!("wrote    {}", path.display());
    Ok(())
}
