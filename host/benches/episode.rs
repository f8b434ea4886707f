//! Host time of whole closed-loop episodes (issue 14's "cheaper cycles",
//! asked for by the behaviour matrix's runs): highway-v0 episodes of up to
//! 40 policy steps (SPEC §9.1) at the ctrail profile's defaults (K = 50,
//! depth 10), the synthetic LLM's truthful human-like advisor answering,
//! run in-process as `ctrail run` runs them (`episode::run_episode`, the
//! simulator's own state as world model).
//!
//! ```sh
//! cargo bench -p ctrail-host --bench episode -- --seeds 1000..1008 --reps 5
//! # the search's rollouts stepped in 5 frames instead of 15 (opt-in):
//! cargo bench -p ctrail-host --bench episode -- --rollout coarse:5
//! ```
//!
//! A bench binary printing medians, not a criterion benchmark: an episode
//! takes about a second, and two builds are compared by running their
//! binaries one after the other, alternating, in one shell loop (the
//! machine is shared). Each repetition runs every seed once, on one
//! thread. Per repetition it prints the median milliseconds per episode
//! and per policy step; at the end the medians over all episodes, the
//! steps run (an episode ends early at a crash), the crashes, and an
//! FNV-1a hash of every action taken and the ego's x after it, so that
//! two builds that must plan alike can be told apart from two that do
//! not.

use ctrail_core::Config;
use ctrail_core::config::Profile;
use ctrail_core::mcts::Rollout;
use ctrail_core::observation::Scenario;
use ctrail_core::planner::Ablation;
use ctrail_core::sim::setup::SceneConfig;
use ctrail_host::behaviour::truthful;
use ctrail_host::episode::{EpisodeConfig, episode_steps, run_episode};
use ctrail_host::synthetic::{Advisor, SyntheticConfig, SyntheticLlm};
use std::time::Instant;

type Res<T> = Result<T, Box<dyn std::error::Error>>;

/// What to run.
struct Args {
    /// Scene and planner seeds, `first..end`.
    seeds: std::ops::Range<u64>,
    /// Repetitions of the whole seed range.
    reps: u32,
    /// How the search's rollouts step (`SearchConfig::rollout`).
    rollout: Rollout,
}

/// `exact` or `coarse:N` (`N` frames per rollout step).
fn parse_rollout(text: &str) -> Res<Rollout> {
    match text.split_once(':') {
        None if text == "exact" => Ok(Rollout::Exact),
        Some(("coarse", n)) => Ok(Rollout::Coarse { frames: n.parse()? }),
        _ => Err(format!("--rollout takes exact or coarse:N, not {text}").into()),
    }
}

fn parse_args() -> Res<Args> {
    let mut args = Args {
        seeds: 1000..1008,
        reps: 5,
        rollout: Rollout::Exact,
    };
    let mut it = std::env::args().skip(1);
    while let Some(flag) = it.next() {
        let mut value = || it.next().ok_or_else(|| format!("{flag} needs a value"));
        match flag.as_str() {
            "--seeds" => {
                let text = value()?;
                let (a, b) = text
                    .split_once("..")
                    .ok_or_else(|| format!("--seeds takes FIRST..END, not {text}"))?;
                args.seeds = a.parse()?..b.parse()?;
            }
            "--reps" => args.reps = value()?.parse()?,
            "--rollout" => args.rollout = parse_rollout(&value()?)?,
            // cargo bench passes --bench to every bench binary.
            "--bench" => {}
            other => return Err(format!("unknown argument {other}").into()),
        }
    }
    if args.seeds.is_empty() || args.reps == 0 {
        return Err("nothing to run: empty --seeds or --reps 0".into());
    }
    Ok(args)
}

/// The median of `values` (sorted in place); 0 for none.
fn median(values: &mut [f64]) -> f64 {
    values.sort_by(f64::total_cmp);
    let n = values.len();
    let at = |k: usize| values.get(k).copied().unwrap_or(0.0);
    if n % 2 == 1 {
        at(n / 2)
    } else {
        0.5 * (at((n / 2).saturating_sub(1)) + at(n / 2))
    }
}

/// FNV-1a over `bytes`, continuing from `hash`.
fn fnv1a(mut hash: u64, bytes: &[u8]) -> u64 {
    for &b in bytes {
        hash ^= u64::from(b);
        hash = hash.wrapping_mul(0x0100_0000_01b3);
    }
    hash
}

fn main() -> Res<()> {
    let args = parse_args()?;
    let mut core = Config::for_profile(Profile::Ctrail);
    core.search.rollout = args.rollout;
    println!(
        "episode bench: highway, up to {} steps, K = {}, depth {}, rollout {:?}, ctrail profile, seeds {}..{}, {} reps",
        episode_steps(Scenario::Highway),
        core.search.simulations,
        core.search.depth,
        core.search.rollout,
        args.seeds.start,
        args.seeds.end,
        args.reps
    );
    let mut per_episode = Vec::new();
    let mut per_step = Vec::new();
    let mut steps_run = 0usize;
    let mut crashes = 0usize;
    let mut actions = 0xcbf2_9ce4_8422_2325_u64;
    for rep in 0..args.reps {
        let mut rep_episode = Vec::new();
        let mut rep_step = Vec::new();
        for seed in args.seeds.clone() {
            let config = EpisodeConfig {
                scenario: Scenario::Highway,
                seed,
                steps: episode_steps(Scenario::Highway),
                ablation: Ablation::default(),
                scene: SceneConfig::SEEN,
                core,
                ..EpisodeConfig::default()
            };
            let mut llm = SyntheticLlm::new(SyntheticConfig {
                seed,
                ..truthful(Advisor::Human)
            });
            let start = Instant::now();
            let log = run_episode(&config, &mut llm, |_| {})?;
            let ms = start.elapsed().as_secs_f64() * 1e3;
            let steps = log.steps.len().max(1);
            rep_episode.push(ms);
            rep_step.push(ms / steps as f64);
            if rep == 0 {
                steps_run += log.steps.len();
                crashes += usize::from(log.crashed);
                for s in &log.steps {
                    actions = fnv1a(actions, &[s.cycle.plan.action as u8]);
                    actions = fnv1a(actions, &s.ego[0].to_bits().to_le_bytes());
                }
            }
        }
        per_episode.extend_from_slice(&rep_episode);
        per_step.extend_from_slice(&rep_step);
        println!(
            "rep {rep}: median {:.1} ms per episode, {:.2} ms per step",
            median(&mut rep_episode),
            median(&mut rep_step)
        );
    }
    println!(
        "median {:.1} ms per episode, {:.2} ms per step ({} episodes); {} steps and {} crashes per repetition, actions hash {actions:#018x}",
        median(&mut per_episode),
        median(&mut per_step),
        per_episode.len(),
        steps_run,
        crashes
    );
    Ok(())
}
