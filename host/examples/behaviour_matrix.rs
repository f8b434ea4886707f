//! Issue 4's behaviour measures — crashes against plain UCB1, and the root
//! visits' spread with and without the paper's error injection — for a
//! matrix of planner settings: SPEC's defaults and the settings that
//! isolate what drives the result (the mean of α instead of one draw,
//! SPEC §7's planner option; no EMA of α, `gamma_diri = 1`), at two budgets
//! and with both advisors of the synthetic LLM.
//!
//! ```text
//! cargo run --release -p ctrail-host --example behaviour_matrix -- \
//!     --seeds 100 --out target/behaviour
//! ```
//!
//! Writes `behaviour.md` (a Markdown table) and `behaviour.csv`, and prints
//! the table. Each row runs `seeds` 10-step highway episodes at density 2
//! three times: C-TRAIL on truthful answers (a), C-TRAIL on injected
//! answers (b), and plain UCB1 (the "without Dirichlet policy" ablation,
//! which never looks at the answers) — all with the row's budget and
//! settings. The expert advisor costs about 40 ms per cycle, so its rows
//! take minutes.

use ctrail_core::planner::Ablation;
use ctrail_host::behaviour::{
    SPREAD_FROM, crash_count, highway_episode, injected, mean_root_visit_spread, run_synthetic,
    truthful,
};
use ctrail_host::episode::{EpisodeConfig, EpisodeLog};
use ctrail_host::synthetic::{Advisor, EXPERT_SIMULATIONS, SyntheticConfig};
use indicatif::{ProgressBar, ProgressStyle};
use std::fmt::Write as _;
use std::path::PathBuf;
use std::sync::atomic::{AtomicU64, Ordering};

type Res<T> = Result<T, Box<dyn std::error::Error + Send + Sync>>;

/// One planner setting of the matrix.
#[derive(Clone, Copy, Debug)]
struct Setting {
    /// Simulations `K`.
    simulations: u32,
    /// The mean of α as π instead of a draw.
    mean_prior: bool,
    /// EMA weight of the new α target (SPEC's default 0.3; 1 = no EMA).
    gamma_diri: f32,
}

impl Setting {
    fn label(&self) -> String {
        let prior = if self.mean_prior {
            "mean of α"
        } else {
            "draw"
        };
        let ema = if self.gamma_diri >= 1.0 {
            "no EMA".to_owned()
        } else {
            format!("EMA {}", self.gamma_diri)
        };
        format!("K={} {prior}, {ema}", self.simulations)
    }

    fn is_spec_default(&self) -> bool {
        let d = ctrail_core::Config::default();
        !self.mean_prior
            && self.gamma_diri == d.policy.gamma_diri
            && self.simulations == d.search.simulations
    }

    fn episode(&self, seed: u64, ablation: Ablation) -> EpisodeConfig {
        let mut config = highway_episode(seed, ablation);
        config.core.search.simulations = self.simulations;
        config.core.policy.prior = if self.mean_prior {
            ctrail_core::policy::PriorRule::Mean
        } else {
            ctrail_core::policy::PriorRule::Draw
        };
        config.core.policy.gamma_diri = self.gamma_diri;
        config
    }
}

/// One row's figures.
struct Row {
    advisor: &'static str,
    setting: Setting,
    seeds: u64,
    crashes: usize,
    ucb1_crashes: usize,
    injected_crashes: usize,
    spread_clean: f32,
    spread_injected: f32,
}

struct Args {
    seeds: u64,
    out: PathBuf,
    advisors: Vec<&'static str>,
}

fn parse_args() -> Res<Args> {
    let mut args = Args {
        seeds: 100,
        out: PathBuf::from("target/behaviour"),
        advisors: vec!["human", "expert"],
    };
    let mut it = std::env::args().skip(1);
    while let Some(flag) = it.next() {
        let mut value = || it.next().ok_or_else(|| format!("{flag} needs a value"));
        match flag.as_str() {
            "--seeds" => args.seeds = value()?.parse()?,
            "--out" => args.out = PathBuf::from(value()?),
            "--advisor" => {
                args.advisors = match value()?.as_str() {
                    "human" => vec!["human"],
                    "expert" => vec!["expert"],
                    "both" => vec!["human", "expert"],
                    other => return Err(format!("unknown advisor {other}").into()),
                }
            }
            other => return Err(format!("unknown argument {other}").into()),
        }
    }
    Ok(args)
}

fn advisor(name: &str) -> Advisor {
    match name {
        "expert" => Advisor::Expert {
            simulations: EXPERT_SIMULATIONS,
        },
        _ => Advisor::Human,
    }
}

/// Runs the episodes of seeds `0..seeds` on both cores, in seed order.
fn run_all(
    seeds: u64,
    bar: &ProgressBar,
    one: impl Fn(u64) -> Res<EpisodeLog> + Sync,
) -> Res<Vec<EpisodeLog>> {
    let next = AtomicU64::new(0);
    let workers = std::thread::available_parallelism().map_or(1, |n| n.get().min(2));
    let mut logs: Vec<(u64, EpisodeLog)> = std::thread::scope(|scope| {
        let handles: Vec<_> = (0..workers)
            .map(|_| {
                scope.spawn(|| -> Res<Vec<(u64, EpisodeLog)>> {
                    let mut mine = Vec::new();
                    loop {
                        let seed = next.fetch_add(1, Ordering::Relaxed);
                        if seed >= seeds {
                            return Ok(mine);
                        }
                        mine.push((seed, one(seed)?));
                        bar.inc(1);
                    }
                })
            })
            .collect();
        let mut all = Vec::new();
        for h in handles {
            all.extend(h.join().map_err(|_| "a worker panicked")??);
        }
        Ok::<_, Box<dyn std::error::Error + Send + Sync>>(all)
    })?;
    logs.sort_by_key(|(seed, _)| *seed);
    Ok(logs.into_iter().map(|(_, log)| log).collect())
}

fn measure(
    advisor_name: &'static str,
    setting: Setting,
    seeds: u64,
    bar: &ProgressBar,
) -> Res<Row> {
    let llm_clean: SyntheticConfig = truthful(advisor(advisor_name));
    let llm_injected = injected(advisor(advisor_name));
    let ucb1 = Ablation {
        without_dirichlet: true,
        ..Ablation::default()
    };
    let run = |ablation: Ablation, llm: SyntheticConfig| {
        run_all(seeds, bar, |seed| {
            Ok(run_synthetic(&setting.episode(seed, ablation), llm)?)
        })
    };
    let clean = run(Ablation::default(), llm_clean)?;
    let noisy = run(Ablation::default(), llm_injected)?;
    let plain = run(ucb1, llm_clean)?;
    Ok(Row {
        advisor: advisor_name,
        setting,
        seeds,
        crashes: crash_count(&clean),
        ucb1_crashes: crash_count(&plain),
        injected_crashes: crash_count(&noisy),
        spread_clean: mean_root_visit_spread(&clean, SPREAD_FROM),
        spread_injected: mean_root_visit_spread(&noisy, SPREAD_FROM),
    })
}

fn markdown(rows: &[Row]) -> String {
    let mut out = String::from(
        "| advisor | setting | seeds | C-TRAIL crashes (a) | UCB1 crashes | (a) < UCB1 | crashes (b) | spread (a) | spread (b) | (b) > (a) |\n\
         |---|---|---|---|---|---|---|---|---|---|\n",
    );
    for r in rows {
        let mark = |ok: bool| if ok { "yes" } else { "no" };
        let default = if r.setting.is_spec_default() {
            " (SPEC default)"
        } else {
            ""
        };
        let _ = writeln!(
            out,
            "| {} | {}{} | {} | {} | {} | {} | {} | {:.3} | {:.3} | {} |",
            r.advisor,
            r.setting.label(),
            default,
            r.seeds,
            r.crashes,
            r.ucb1_crashes,
            mark(r.crashes < r.ucb1_crashes),
            r.injected_crashes,
            r.spread_clean,
            r.spread_injected,
            mark(r.spread_injected > r.spread_clean),
        );
    }
    out
}

fn csv(rows: &[Row]) -> String {
    let mut out = String::from(
        "advisor,simulations,mean_prior,gamma_diri,seeds,crashes,ucb1_crashes,injected_crashes,spread_clean,spread_injected\n",
    );
    for r in rows {
        let _ = writeln!(
            out,
            "{},{},{},{},{},{},{},{},{:.4},{:.4}",
            r.advisor,
            r.setting.simulations,
            r.setting.mean_prior,
            r.setting.gamma_diri,
            r.seeds,
            r.crashes,
            r.ucb1_crashes,
            r.injected_crashes,
            r.spread_clean,
            r.spread_injected
        );
    }
    out
}

fn main() -> Res<()> {
    let args = parse_args()?;
    let spec = ctrail_core::Config::default();
    let mut settings = Vec::new();
    for simulations in [spec.search.simulations, 10] {
        for (mean_prior, gamma_diri) in [
            (false, spec.policy.gamma_diri),
            (true, spec.policy.gamma_diri),
            (false, 1.0),
            (true, 1.0),
        ] {
            settings.push(Setting {
                simulations,
                mean_prior,
                gamma_diri,
            });
        }
    }
    let rows_total = (settings.len() * args.advisors.len()) as u64;
    let bar = ProgressBar::new(rows_total * 3 * args.seeds);
    bar.set_style(ProgressStyle::with_template(
        "{elapsed_precise} [{bar:40}] {pos}/{len} episodes, eta {eta} {msg}",
    )?);
    let mut rows = Vec::new();
    for &name in &args.advisors {
        for &setting in &settings {
            bar.set_message(format!("{name}, {}", setting.label()));
            rows.push(measure(name, setting, args.seeds, &bar)?);
        }
    }
    bar.finish_and_clear();
    std::fs::create_dir_all(&args.out)?;
    let table = markdown(&rows);
    std::fs::write(args.out.join("behaviour.md"), &table)?;
    std::fs::write(args.out.join("behaviour.csv"), csv(&rows))?;
    print!("{table}");
    println!("written: {}", args.out.join("behaviour.{md,csv}").display());
    Ok(())
}
