//! The models × modes table of `docs/llm.md`: closed-loop highway episodes
//! with one LLM in one constraint mode, and per step `C_t`, raw and trusted
//! RPA ([`ctrail_host::llm::quality`]), the usable share of replies and the
//! LLM's time; at the end one Markdown row.
//!
//! ```sh
//! export CTRAIL_LLM_URL=$(bash .ci/llm-server.sh start)
//! cargo run --release -p ctrail-host --example llm_quality -- \
//!     --llm $CTRAIL_LLM_URL --constrain grammar --episodes 20 --steps 3 --first-seed 100
//! cargo run --release -p ctrail-host --example llm_quality -- --llm synthetic --episodes 20
//! cargo run --release -p ctrail-host --example llm_quality -- --llm synthetic --relation-error-rate 0.875
//! ```
//!
//! `--json FILE` also writes every step's figures. Progress goes to stderr.

use clap::Parser;
use ctrail_core::observation::Scenario;
use ctrail_host::episode::{EpisodeConfig, StepRecord, run_episode};
use ctrail_host::llm::LlmBackend;
use ctrail_host::llm::constrain::ConstrainMode;
use ctrail_host::llm::openai::{OpenAiBackend, OpenAiConfig};
use ctrail_host::llm::quality::CycleQuality;
use ctrail_host::synthetic::{SyntheticConfig, SyntheticLlm};
use indicatif::{ProgressBar, ProgressStyle};
use serde::Serialize;
use std::path::PathBuf;
use std::process::ExitCode;

#[derive(Parser, Debug)]
struct Args {
    /// `synthetic` or the base URL of an OpenAI-compatible server.
    #[arg(long, default_value = "synthetic")]
    llm: String,
    /// Model name sent to the server.
    #[arg(long, default_value = "smollm2-135m-instruct")]
    model: String,
    /// Constraint mode for an HTTP LLM.
    #[arg(long, value_enum, default_value = "auto")]
    constrain: ConstrainMode,
    /// Highway episodes.
    #[arg(long, default_value_t = 20)]
    episodes: u64,
    /// Steps per episode at most.
    #[arg(long, default_value_t = 10)]
    steps: u32,
    /// Seed of the first episode; episode `k` has seed `first_seed + k`.
    #[arg(long, default_value_t = 100)]
    first_seed: u64,
    /// Answers `M` per step.
    #[arg(long, default_value_t = 5)]
    samples: usize,
    /// Most tokens of an unconstrained reply.
    #[arg(long, default_value_t = 256)]
    max_tokens: u32,
    /// The synthetic LLM's chance that a relation is wrong (0.875 = 7 in 8:
    /// relations at chance among the eight, as SmolLM2-135M's are).
    #[arg(long, default_value_t = 0.05)]
    relation_error_rate: f32,
    /// Write every step's figures here as JSON.
    #[arg(long)]
    json: Option<PathBuf>,
}

/// One step's figures.
#[derive(Serialize)]
struct StepRow {
    seed: u64,
    step: u32,
    c_t: f32,
    c_llm: f32,
    c_kin: f32,
    degraded: Option<&'static str>,
    llm_ms: f64,
    quality: CycleQuality,
    raw_rpa: Option<f64>,
    trusted_rpa: Option<f64>,
}

fn row(seed: u64, s: &StepRecord) -> StepRow {
    let answers = s.cycle.replies.iter().map(|r| match &r.parsed {
        Some(Ok(reply)) => Some(reply),
        _ => None,
    });
    let quality = CycleQuality::of(answers, &s.cycle.trust.neighbours);
    StepRow {
        seed,
        step: s.step,
        c_t: s.cycle.trust.c_t,
        c_llm: s.cycle.trust.c_llm,
        c_kin: s.cycle.trust.c_kin,
        degraded: s.cycle.plan.degraded.map(|d| d.name()),
        llm_ms: s.cycle.latency.llm_ms,
        raw_rpa: quality.raw_rpa(),
        trusted_rpa: quality.trusted_rpa(),
        quality,
    }
}

fn backend(args: &Args, seed: u64) -> Result<Box<dyn LlmBackend>, String> {
    if args.llm == "synthetic" {
        return Ok(Box::new(SyntheticLlm::new(SyntheticConfig {
            seed,
            relation_error_rate: args.relation_error_rate,
            ..SyntheticConfig::default()
        })));
    }
    let mut b = OpenAiBackend::new(OpenAiConfig {
        base_url: args.llm.trim_end_matches('/').to_owned(),
        model: args.model.clone(),
        max_tokens: args.max_tokens,
        constrain: args.constrain,
        ..OpenAiConfig::default()
    })
    .map_err(|e| e.to_string())?;
    if let (_, Some(notice)) = b.resolve_constraint() {
        eprintln!("{notice}");
    }
    Ok(Box::new(b))
}

fn percent(v: Option<f64>) -> String {
    v.map_or_else(|| "n/a".to_owned(), |v| format!("{:.1} %", 100.0 * v))
}

fn median(mut v: Vec<f64>) -> f64 {
    v.sort_by(f64::total_cmp);
    match v.len() {
        0 => 0.0,
        n if n % 2 == 1 => v.get(n / 2).copied().unwrap_or(0.0),
        n => {
            (v.get(n / 2 - 1).copied().unwrap_or(0.0) + v.get(n / 2).copied().unwrap_or(0.0)) / 2.0
        }
    }
}

fn main() -> ExitCode {
    let args = Args::parse();
    let bar = ProgressBar::new(args.episodes * u64::from(args.steps));
    bar.set_style(
        ProgressStyle::with_template("{spinner} {pos}/{len} steps {bar:30} {elapsed} {msg}")
            .unwrap_or_else(|_| ProgressStyle::default_bar()),
    );
    let mut rows = Vec::new();
    let mut total = CycleQuality::default();
    let (mut crashes, mut degraded, mut name) = (0u32, 0usize, String::new());
    println!("seed step    C_t  c_llm  c_kin  usable  rawRPA  trustRPA   LLM ms  degraded");
    for k in 0..args.episodes {
        let seed = args.first_seed + k;
        let mut llm = match backend(&args, seed) {
            Ok(b) => b,
            Err(e) => {
                eprintln!("error: {e}");
                return ExitCode::FAILURE;
            }
        };
        let config = EpisodeConfig {
            scenario: Scenario::Highway,
            seed,
            steps: args.steps,
            samples: args.samples,
            max_tokens: args.max_tokens,
            ..EpisodeConfig::default()
        };
        let log = run_episode(&config, llm.as_mut(), |s| {
            let r = row(seed, s);
            bar.suspend(|| {
                println!(
                    "{seed:>4} {:>4}  {:>5.3}  {:>5.3}  {:>5.3}  {:>2}/{:<2}  {:>6}  {:>8}  {:>7.0}  {}",
                    r.step,
                    r.c_t,
                    r.c_llm,
                    r.c_kin,
                    r.quality.usable,
                    r.quality.replies,
                    percent(r.raw_rpa),
                    percent(r.trusted_rpa),
                    r.llm_ms,
                    r.degraded.unwrap_or("-"),
                );
            });
            bar.inc(1);
            rows.push(r);
        });
        let log = match log {
            Ok(log) => log,
            Err(e) => {
                eprintln!("error: episode {seed}: {e}");
                return ExitCode::FAILURE;
            }
        };
        crashes += u32::from(log.crashed);
        degraded += log.degraded_steps();
        name = log.backend;
    }
    bar.finish_and_clear();
    for r in &rows {
        total.add(&r.quality);
    }
    let llm_ms = median(rows.iter().map(|r| r.llm_ms).collect());
    let c_t = median(rows.iter().map(|r| f64::from(r.c_t)).collect());
    println!();
    println!(
        "| LLM | usable replies | strictly clean | raw RPA | trusted RPA | consensus RPA | median C_t | median LLM ms/step | crashes | degraded steps |"
    );
    println!("|---|---|---|---|---|---|---|---|---|---|");
    println!(
        "| {name} | {} ({}/{}) | {}/{} | {} ({}/{}) | {} | {} | {c_t:.3} | {llm_ms:.0} | {crashes}/{} | {degraded}/{} |",
        percent(total.usable_share()),
        total.usable,
        total.replies,
        total.strictly_clean,
        total.replies,
        percent(total.raw_rpa()),
        total.pairs_right,
        total.pairs,
        percent(total.trusted_rpa()),
        percent(total.consensus_rpa()),
        args.episodes,
        rows.len(),
    );
    if let Some(path) = &args.json {
        let text = serde_json::to_string_pretty(&rows).unwrap_or_default();
        if let Err(e) = std::fs::write(path, text) {
            eprintln!("error: {}: {e}", path.display());
            return ExitCode::FAILURE;
        }
    }
    ExitCode::SUCCESS
}
