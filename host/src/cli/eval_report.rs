//! The files of `ctrail eval`: `eval.md` (the paper-shaped table of the
//! headline slice, then every cell), `eval.csv` (a row per unit: cell and
//! seed), `eval.json` (everything), and the figures. A run and the merge of
//! its shards write them through [`write_all`], from the evaluation alone,
//! so they are the same bit for bit; a shard writes its `eval.json` and a
//! lossless [`PART_FILE`] for the merge.

use super::eval_figures;
use super::{CliError, io_error};
use ctrail_host::eval::{
    Cell, CellSummary, Environment, Evaluation, SeedResult, ShieldSetting, world_model_name,
};
use ctrail_host::metrics::Estimate;
use std::fmt::Write as _;
use std::path::Path;

/// `mean ± half-width`, scaled.
fn cell_text(e: Option<Estimate>, scale: f64, digits: usize) -> String {
    e.map_or("n/a".to_owned(), |e| {
        format!(
            "{:.digits$} ± {:.digits$}",
            e.mean * scale,
            e.half_width * scale
        )
    })
}

/// The environment's label in tables.
fn env_label(eval: &Evaluation, env: Environment) -> String {
    match (env, &eval.grid.highd) {
        (Environment::HighD, Some(h)) if h.dir.is_some() => {
            format!("highd (recording {})", h.recording)
        }
        (Environment::HighD, _) => "highd (synthetic sample)".to_owned(),
        (other, _) => other.name(),
    }
}

fn opt<T: ToString>(v: Option<T>) -> String {
    v.map_or("–".to_owned(), |v| v.to_string())
}

fn shield_name(s: Option<bool>) -> &'static str {
    match s {
        Some(true) => "on",
        Some(false) => "off",
        None => "–",
    }
}

/// The headline slice in words.
fn headline_words(eval: &Evaluation) -> String {
    let g = &eval.grid;
    format!(
        "K = {}, advice {}, advisor {}, world model {}, shield {}, aggressive share {}",
        opt(g.budgets.first()),
        g.advice.first().map_or("–", |a| a.name()),
        g.advisors.first().map_or("–", |a| a.name()),
        g.world_models.first().map_or("–", |w| world_model_name(*w)),
        match g.shields.first() {
            Some(ShieldSetting::On) => "on",
            Some(ShieldSetting::Off) => "off",
            _ => "as the profile says",
        },
        opt(g.aggressive.first().copied().flatten()),
    )
}

type Metric = (
    &'static str,
    fn(&CellSummary) -> Option<Estimate>,
    f64,
    usize,
    bool,
);

/// The paper-shaped rows: open loop, then closed loop.
const PAPER_METRICS: [Metric; 5] = [
    ("ADE (m) ↓", |c| c.ade, 1.0, 2, false),
    ("FDE (m) ↓", |c| c.fde, 1.0, 2, false),
    ("SR (%) ↑", |c| c.sr, 100.0, 1, true),
    ("SR_cl (%) ↑", |c| c.success_rate, 100.0, 1, true),
    ("crash (%) ↓", |c| c.crash_rate, 100.0, 1, false),
];

/// The paper-shaped table of the headline slice: a block of rows per
/// environment, a column per method, the best figure of a row in bold.
fn paper_table(eval: &Evaluation) -> String {
    let g = &eval.grid;
    let mut md = String::new();
    let _ = write!(md, "| environment | metric |");
    for m in &g.methods {
        let _ = write!(md, " {} |", m.title());
    }
    md.push_str("\n|---|---|");
    for _ in &g.methods {
        md.push_str("---|");
    }
    md.push('\n');
    for &env in &g.environments {
        let label = env_label(eval, env);
        let summaries: Vec<Option<&CellSummary>> = g
            .methods
            .iter()
            .map(|&m| {
                m.applies_to(env)
                    .then(|| eval.summary(&g.headline(env, m)))
                    .flatten()
            })
            .collect();
        for (k, (name, get, scale, digits, higher)) in PAPER_METRICS.iter().enumerate() {
            let values: Vec<Option<f64>> = summaries
                .iter()
                .map(|s| s.and_then(get).map(|e| e.mean))
                .collect();
            let best = values
                .iter()
                .flatten()
                .copied()
                .reduce(|a, b| if (b > a) == *higher { b } else { a });
            let all_equal = values.iter().flatten().all(|v| Some(*v) == best);
            let _ = write!(
                md,
                "| {} | {name} |",
                if k == 0 { label.as_str() } else { "" }
            );
            for (s, v) in summaries.iter().zip(&values) {
                let text = s.map_or("–".to_owned(), |s| cell_text(get(s), *scale, *digits));
                if v.is_some() && *v == best && !all_equal {
                    let _ = write!(md, " **{text}** |");
                } else {
                    let _ = write!(md, " {text} |");
                }
            }
            md.push('\n');
        }
    }
    md
}

/// `C_t` at 1-based step `k` of a cell, as text.
fn trust_at(c: &CellSummary, k: usize) -> String {
    c.trust
        .get(k.saturating_sub(1))
        .copied()
        .flatten()
        .map_or("–".to_owned(), |e| format!("{:.3}", e.mean))
}

/// Every cell, a row each.
fn cell_table(eval: &Evaluation) -> String {
    let mut md = String::from(
        "| environment | method | K | advice | advisor | world model | shield | aggr. | episodes | crash (%) | off road (%) | SR_cl (%) | return | progress (m) | reference (m) | speed (m/s) | hard brakes | ADE (m) | FDE (m) | SR (%) | spread | C_t step 3 | C_t step 10 |\n|---|---|---|---|---|---|---|---|---|---|---|---|---|---|---|---|---|---|---|---|---|---|---|\n",
    );
    for c in &eval.cells {
        let k = &c.cell;
        let _ = writeln!(
            md,
            "| {} | {} | {} | {} | {} | {} | {} | {} | {} | {} | {} | {} | {} | {} | {} | {} | {} | {} | {} | {} | {} | {} | {} |",
            env_label(eval, k.environment),
            k.method.title(),
            opt(k.budget),
            k.advice.map_or("–", |a| a.name()),
            k.advisor.map_or("–", |a| a.name()),
            k.world_model.map_or("–", world_model_name),
            shield_name(k.shield),
            opt(k.aggressive),
            c.episodes,
            cell_text(c.crash_rate, 100.0, 1),
            cell_text(c.off_road_rate, 100.0, 1),
            cell_text(c.success_rate, 100.0, 1),
            cell_text(c.total_reward, 1.0, 2),
            cell_text(c.progress, 1.0, 0),
            cell_text(c.progress_ref, 1.0, 0),
            cell_text(c.speed, 1.0, 1),
            cell_text(c.hard_brakes, 1.0, 2),
            cell_text(c.ade, 1.0, 2),
            cell_text(c.fde, 1.0, 2),
            cell_text(c.sr, 100.0, 1),
            cell_text(c.spread, 1.0, 3),
            trust_at(c, 3),
            trust_at(c, 10),
        );
    }
    md
}

/// `eval.md`.
#[must_use]
pub fn markdown(eval: &Evaluation) -> String {
    let g = &eval.grid;
    let seeds = g.seed_range();
    let mut md = String::new();
    let _ = writeln!(
        md,
        "# ctrail eval\n\nSeeds {}–{} ({} seeds) × {} episodes per cell, LLM back-end `{}`, M = {}. Episodes end where highway-env's do (highway 40 steps, merge past x = 370 m, roundabout 11, intersection 13; highD segments {} steps){}. Every figure is the mean over seeds ± the half-width of its 95 % Student-t interval (SPEC §9). Open loop (ADE, FDE, SR): each cycle's plan against the reference driver from the same state over H = 5 steps — the simulator's IDM/MOBIL driver, the logged human for highD. Closed loop: SR_cl, crash rate, return, progress against the reference's over the same episode.\n",
        seeds.start,
        seeds.end.saturating_sub(1),
        g.seeds,
        g.episodes,
        eval.backend,
        g.base.samples,
        g.steps_in(Environment::HighD),
        g.steps
            .map_or(String::new(), |s| format!(", capped at {s} steps")),
    );
    let _ = writeln!(
        md,
        "## The paper's table\n\nAt the headline slice: {}.\n",
        headline_words(eval)
    );
    md.push_str(&paper_table(eval));
    md.push_str(&ctrail_host::eval::goals::markdown(eval));
    md.push_str("\n## Every cell\n\n`–`: the axis does not apply (constant velocity has no budget, plain UCB1 asks no LLM, a replay has no world model to choose). Spread: mean normalised entropy of the root visits from step 4. C_t: mean over seeds at that step.\n\n");
    md.push_str(&cell_table(eval));
    md
}

fn num(v: Option<f64>) -> String {
    v.map_or(String::new(), |v| format!("{v}"))
}

fn count(v: Option<u64>) -> String {
    v.map_or(String::new(), |v| v.to_string())
}

/// The CSV columns of a cell.
fn cell_columns(c: &Cell) -> String {
    let o = |v: Option<String>| v.unwrap_or_default();
    format!(
        "{},{},{},{},{},{},{},{}",
        c.environment.name(),
        c.method.name(),
        o(c.budget.map(|k| k.to_string())),
        o(c.advice.map(|a| a.name().to_owned())),
        o(c.advisor.map(|a| a.name().to_owned())),
        o(c.world_model.map(|w| {
            match w {
                ctrail_host::episode::WorldModelSource::Observation => "observation",
                ctrail_host::episode::WorldModelSource::Simulator => "simulator",
            }
            .to_owned()
        })),
        o(c.shield.map(|s| if s { "on" } else { "off" }.to_owned())),
        o(c.aggressive.map(|a| a.to_string())),
    )
}

/// `eval.csv`: a row per unit (cell and seed), rates as fractions; new
/// columns go at the end, so readers of the older ones keep working.
#[must_use]
pub fn csv(eval: &Evaluation) -> String {
    let mut out = String::from(
        "environment,method,budget,advice,advisor,world_model,shield,aggressive,seed,episodes,crash_rate,off_road_rate,success_rate,return,progress,progress_ref,speed,hard_brakes,ade,fde,sr,cycles,spread,degraded_steps,steps,at_fault_crashes,vetoes,veto_cycles\n",
    );
    for s in &eval.seeds {
        let _ = writeln!(out, "{},{}", cell_columns(&s.cell), seed_columns(s));
    }
    out
}

fn seed_columns(s: &SeedResult) -> String {
    format!(
        "{},{},{},{},{},{},{},{},{},{},{},{},{},{},{},{},{},{},{},{}",
        s.seed,
        s.episodes.len(),
        num(s.crash_rate()),
        num(s.off_road_rate()),
        num(s.success_rate()),
        num(s.total_reward()),
        num(s.progress()),
        num(s.progress_ref()),
        num(s.speed()),
        num(s.hard_brakes()),
        num(s.ade()),
        num(s.fde()),
        num(s.sr()),
        s.open_loop().cycles,
        num(s.spread()),
        s.degraded(),
        s.steps(),
        count(s.at_fault_crashes()),
        count(s.vetoes()),
        count(s.veto_cycles()),
    )
}

/// Writes `eval.md`, `eval.csv`, `eval.json` and the figures into `out`
/// ([`SHIELD_FIGURE`] only for a grid with a shield on/off pair); returns
/// the names written.
///
/// # Errors
/// When a file cannot be written.
pub fn write_all(eval: &Evaluation, out: &Path) -> Result<Vec<&'static str>, CliError> {
    std::fs::create_dir_all(out).map_err(|e| io_error(out, &e))?;
    let write = |name: &str, text: &str| -> Result<(), CliError> {
        let path = out.join(name);
        std::fs::write(&path, text).map_err(|e| io_error(&path, &e))
    };
    write("eval.json", &json(eval)?)?;
    if eval.shard.is_some() {
        let bytes =
            postcard::to_allocvec(eval).map_err(|e| CliError(format!("{PART_FILE}: {e}")))?;
        let path = out.join(PART_FILE);
        std::fs::write(&path, bytes).map_err(|e| io_error(&path, &e))?;
        return Ok(vec!["eval.json", PART_FILE]);
    }
    write("eval.md", &markdown(eval))?;
    write("eval.csv", &csv(eval))?;
    write("eval.svg", &eval_figures::success_rates(eval))?;
    write("eval-budget.svg", &eval_figures::budgets(eval))?;
    write("eval-trust.svg", &eval_figures::trust(eval))?;
    let mut written = vec![
        "eval.md",
        "eval.csv",
        "eval.json",
        "eval.svg",
        "eval-budget.svg",
        "eval-trust.svg",
    ];
    match eval_figures::shield(eval) {
        Some(figure) => {
            write(SHIELD_FIGURE, &figure)?;
            written.push(SHIELD_FIGURE);
        }
        // An earlier run's figure into this folder would belong to
        // another grid.
        None => {
            let path = out.join(SHIELD_FIGURE);
            match std::fs::remove_file(&path) {
                Err(e) if e.kind() != std::io::ErrorKind::NotFound => {
                    return Err(io_error(&path, &e));
                }
                _ => {}
            }
        }
    }
    Ok(written)
}

/// The shield's on/off figure, written when the grid has a pair of cells
/// that differ only in the shield ([`eval_figures::shield_pairs`]).
pub const SHIELD_FIGURE: &str = "eval-shield.svg";

/// `eval.json`.
///
/// # Errors
/// When the evaluation cannot be serialised.
pub fn json(eval: &Evaluation) -> Result<String, CliError> {
    serde_json::to_string_pretty(eval).map_err(|e| CliError(format!("eval.json: {e}")))
}

/// The part file a shard writes beside its `eval.json`: the evaluation in
/// postcard, which keeps every float's bits (JSON parsers may round the
/// last digit), so that the merge is one run's evaluation bit for bit.
pub const PART_FILE: &str = "eval.part";

/// Reads the part file of a shard's folder.
///
/// # Errors
/// When it cannot be read or decoded.
pub fn read_part(dir: &Path) -> Result<Evaluation, CliError> {
    let path = dir.join(PART_FILE);
    let bytes = std::fs::read(&path).map_err(|e| io_error(&path, &e))?;
    postcard::from_bytes(&bytes).map_err(|e| {
        CliError(format!(
            "{}: {e} (not a part file of this ctrail version?)",
            path.display()
        ))
    })
}
