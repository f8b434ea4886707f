//! `ctrail replay`: C-TRAIL drives logged cars of a highD recording while
//! the others move as logged ([`ctrail_host::replay`]); per segment a row
//! (or, for one `--ego`, a per-step table), then ADE, FDE (95 % intervals)
//! and SR over the segments, and in the output folder `replay.json`,
//! `summary.md`, `summary.csv` and a figure per segment.

use super::figures;
use super::run::{PlannerArgs, backend, planner_config};
use super::{CliError, io_error, repository_file};
use clap::{Args, ValueEnum};
use ctrail_host::dataset::{self, DatasetKind, LoadPolicy, Recording, RowError};
use ctrail_host::metrics::Estimate;
use ctrail_host::replay::{
    ReplayConfig, ReplayLog, ReplayStep, ReplaySummary, run_replay, segments, summarize,
};
use indicatif::{ProgressBar, ProgressStyle};
use serde::Serialize;
use std::fs;
use std::path::{Path, PathBuf};

/// The dataset a recording comes from.
#[derive(Clone, Copy, Debug, PartialEq, Eq, ValueEnum)]
pub enum DatasetArg {
    /// highD: motorways (replays).
    Highd,
    /// rounD: roundabouts (loads; its CSV files hold no lane layout to
    /// replay on).
    Round,
}

impl From<DatasetArg> for DatasetKind {
    fn from(d: DatasetArg) -> Self {
        match d {
            DatasetArg::Highd => DatasetKind::HighD,
            DatasetArg::Round => DatasetKind::RounD,
        }
    }
}

/// `ctrail replay` flags.
#[derive(Args, Debug, Clone)]
pub struct ReplayArgs {
    /// The dataset [default: highd].
    #[arg(long, value_enum)]
    pub dataset: Option<DatasetArg>,
    /// Folder of the recording's CSV files (NN_tracks.csv, NN_tracksMeta.csv,
    /// NN_recordingMeta.csv) [default: fixtures/datasets/<dataset>, small
    /// synthetic recordings in the datasets' formats].
    #[arg(long)]
    pub data: Option<PathBuf>,
    /// The recording, NN of NN_tracks.csv [default: 1 for highd, 0 for round].
    #[arg(long)]
    pub recording: Option<u32>,
    /// Drive this track only [default: --segments cars spread over the
    /// recording].
    #[arg(long)]
    pub ego: Option<u32>,
    /// The frame to start at, with --ego [default: one second after the
    /// track appears].
    #[arg(long, requires = "ego")]
    pub start_frame: Option<u32>,
    /// Segments to replay, one car each [default: 10].
    #[arg(long, conflicts_with = "ego")]
    pub segments: Option<usize>,
    /// Policy steps per segment (1 s each) [default: 10].
    #[arg(long)]
    pub steps: Option<u32>,
    /// Output folder [default: out/replay-<dataset>-<recording>].
    #[arg(long)]
    pub out: Option<PathBuf>,
    /// Fail on the first broken CSV row instead of leaving it out (every
    /// row left out is listed in replay.json).
    #[arg(long)]
    pub strict: bool,
    /// The planner and its LLM.
    #[command(flatten)]
    pub planner: PlannerArgs,
}

/// `replay.json`.
#[derive(Serialize)]
struct ReplayFile<'a> {
    dataset: DatasetKind,
    recording: u32,
    data: &'a Path,
    /// Every broken row left out, counted.
    skipped_count: u64,
    /// The first of them, with why.
    skipped_rows: &'a [RowError],
    summary: &'a ReplaySummary,
    segments: &'a [ReplayLog],
}

/// The table's header for one segment's steps.
const STEP_HEADER: &str =
    "step  frame  action        C_t  reward  |ego-logged|  degraded          LLM ms";

fn step_row(s: &ReplayStep) -> String {
    let gap = (s.ego[0] - s.logged[0]).hypot(s.ego[1] - s.logged[1]);
    let mut line = format!(
        "{:>4}  {:>5}  {:<11} {:>5.3}  {:>6.3}  {:>10.2} m  {:<16} {:>7.1}",
        s.step,
        s.frame,
        s.cycle.plan.action.name(),
        s.cycle.trust.c_t,
        s.reward,
        gap,
        s.cycle.plan.degraded.map_or("-", |d| d.name()),
        s.cycle.latency.llm_ms,
    );
    if s.crashed {
        match s.collided_with {
            Some(id) => line.push_str(&format!("  COLLISION with track {id}")),
            None => line.push_str("  COLLISION (simulated step)"),
        }
    }
    line
}

/// The table's header for segments.
const SEGMENT_HEADER: &str = "segment  track  frame  steps    ADE m    FDE m  success  ended";

fn metric(v: Option<f64>) -> String {
    v.map_or("n/a".to_owned(), |v| format!("{v:.2}"))
}

fn ended(log: &ReplayLog) -> String {
    if let Some(s) = log.steps.iter().find(|s| s.crashed) {
        return match s.collided_with {
            Some(id) => format!("collision with track {id} at step {}", s.step),
            None => format!("collision in the simulated step {}", s.step),
        };
    }
    if log.off_road {
        return "left the road".to_owned();
    }
    if log.steps.len() < log.config.episode.steps as usize {
        return "the log ended".to_owned();
    }
    "-".to_owned()
}

fn segment_row(k: usize, log: &ReplayLog) -> String {
    format!(
        "{:>7}  {:>5}  {:>5}  {:>5}  {:>7}  {:>7}  {:<7}  {}",
        k,
        log.config.ego,
        log.config.start_frame,
        log.steps.len(),
        metric(log.score.ade()),
        metric(log.score.fde()),
        yes_no(log.score.success),
        ended(log)
    )
}

fn yes_no(b: bool) -> &'static str {
    if b { "yes" } else { "no" }
}

fn estimate(e: Option<Estimate>, scale: f64, unit: &str) -> String {
    e.map_or("n/a".to_owned(), |e| {
        format!(
            "{:.2} ± {:.2}{unit} (n = {})",
            e.mean * scale,
            e.half_width * scale,
            e.samples
        )
    })
}

/// The summary's lines for the terminal and `summary.md`.
fn summary_lines(summary: &ReplaySummary) -> Vec<String> {
    let sr = summary
        .success
        .value()
        .map_or("n/a".to_owned(), |v| format!("{:.1} %", 100.0 * v));
    vec![
        format!(
            "ADE      {}  (open loop at H = 5 against the logged human, SPEC §9.2; 95 % interval)",
            estimate(summary.ade, 1.0, " m")
        ),
        format!("FDE      {}", estimate(summary.fde, 1.0, " m")),
        format!("SR       {}", estimate(summary.sr, 100.0, " %")),
        format!(
            "SR_cl    {sr}  ({} of {} segments succeed in the closed loop, SPEC §9.1)",
            summary.success.hits, summary.success.trials
        ),
        format!(
            "ended    {} collisions, {} off the road",
            summary.collisions, summary.off_road
        ),
        format!(
            "degraded {} of {} steps",
            summary.degraded_steps.0, summary.degraded_steps.1
        ),
    ]
}

fn summary_markdown(
    kind: DatasetKind,
    recording: &Recording,
    logs: &[ReplayLog],
    summary: &ReplaySummary,
) -> String {
    let mut md = format!(
        "# ctrail replay: {} recording {}\n\n| segment | track | start frame | steps | ADE (m) | FDE (m) | SR | progress (m) | logged (m) | success | ended |\n|---|---|---|---|---|---|---|---|---|---|---|\n",
        kind.name(),
        recording.id
    );
    for (k, log) in logs.iter().enumerate() {
        md.push_str(&format!(
            "| {k} | {} | {} | {} | {} | {} | {} of {} | {:.1} | {:.1} | {} | {} |\n",
            log.config.ego,
            log.config.start_frame,
            log.steps.len(),
            metric(log.score.ade()),
            metric(log.score.fde()),
            log.score.open_loop.hits,
            log.score.open_loop.cycles,
            log.score.progress,
            log.score.progress_ref,
            yes_no(log.score.success),
            ended(log)
        ));
    }
    md.push('\n');
    for line in summary_lines(summary) {
        md.push_str(&format!("- {line}\n"));
    }
    if recording.skipped_count > 0 {
        md.push_str(&format!(
            "- {} broken CSV rows left out (the first {} listed in replay.json)\n",
            recording.skipped_count,
            recording.skipped.len()
        ));
    }
    md
}

fn summary_csv(logs: &[ReplayLog]) -> String {
    let mut csv = String::from(
        "segment,track,start_frame,steps,ade_m,fde_m,sr,progress_m,progress_logged_m,success,crashed,off_road\n",
    );
    for (k, log) in logs.iter().enumerate() {
        let num = |v: Option<f64>| v.map_or(String::new(), |v| format!("{v}"));
        let s = &log.score;
        csv.push_str(&format!(
            "{k},{},{},{},{},{},{},{},{},{},{},{}\n",
            log.config.ego,
            log.config.start_frame,
            log.steps.len(),
            num(s.ade()),
            num(s.fde()),
            num(s.sr()),
            s.progress,
            s.progress_ref,
            s.success,
            log.crashed,
            log.off_road
        ));
    }
    csv
}

/// The sample recordings' folder, `fixtures/datasets/<dataset>`.
pub fn sample_folder(kind: DatasetKind) -> PathBuf {
    repository_file(&format!("fixtures/datasets/{}", kind.name()))
}

/// Runs `ctrail replay`.
///
/// # Errors
/// When the recording cannot be loaded (or, with `--strict`, holds a broken
/// row), holds no lane layout, names no such track, or the output cannot be
/// written. A failing LLM is not an error: its steps run degraded.
pub fn run(args: &ReplayArgs) -> Result<(), CliError> {
    let kind: DatasetKind = args.dataset.unwrap_or(DatasetArg::Highd).into();
    let data = args.data.clone().unwrap_or_else(|| sample_folder(kind));
    let id = args.recording.unwrap_or(match kind {
        DatasetKind::HighD => 1,
        DatasetKind::RounD => 0,
    });
    let policy = if args.strict {
        LoadPolicy::Strict
    } else {
        LoadPolicy::SkipBrokenRows
    };
    let recording = dataset::load(kind, &data, id, policy).map_err(|e| CliError(e.to_string()))?;
    // Before anything can fail: what was left out explains a failure.
    if recording.skipped_count > 0 {
        println!(
            "data     {} broken rows left out, the first: {}",
            recording.skipped_count,
            recording
                .skipped
                .first()
                .map_or(String::new(), ToString::to_string)
        );
    }
    args.planner.one_shield()?;
    let file = args.planner.file_config()?;
    let mut episode = planner_config(&args.planner, &file);
    episode.steps = args.steps.or(file.episode.steps).unwrap_or(episode.steps);
    let mut llm = backend(&args.planner, &file, &episode)?;
    let llm_name = llm.as_dyn().name();
    let chosen: Vec<(u32, u32)> = match args.ego {
        Some(ego) => {
            let track = recording
                .track(ego)
                .ok_or_else(|| CliError(format!("no track {ego} in recording {id}")))?;
            let start = match args.start_frame {
                Some(f) => f,
                None => track.frames().map_or(0, |(first, _)| {
                    first.saturating_add(recording.frame_rate.round() as u32)
                }),
            };
            vec![(ego, start)]
        }
        None => segments(&recording, episode.steps, args.segments.unwrap_or(10)),
    };
    if chosen.is_empty() {
        return Err(CliError(format!(
            "no car in recording {id} is tracked long enough for {} steps",
            episode.steps
        )));
    }
    let out = args
        .out
        .clone()
        .unwrap_or_else(|| PathBuf::from(format!("out/replay-{}-{id:02}", kind.name())));
    fs::create_dir_all(&out).map_err(|e| io_error(&out, &e))?;

    println!(
        "ctrail replay: {} recording {id} ({} tracks, {} fps), {} segment(s) of {} steps, M = {}, LLM {llm_name}",
        kind.name(),
        recording.tracks.len(),
        recording.frame_rate,
        chosen.len(),
        episode.steps,
        episode.samples,
    );
    let single = chosen.len() == 1;
    println!("{}", if single { STEP_HEADER } else { SEGMENT_HEADER });
    let bar = ProgressBar::new(chosen.len() as u64);
    bar.set_style(
        ProgressStyle::with_template("{spinner} segment {pos}/{len} {bar:32} {elapsed} {msg}")
            .unwrap_or_else(|_| ProgressStyle::default_bar()),
    );
    let mut logs = Vec::with_capacity(chosen.len());
    for (k, (ego, start)) in chosen.into_iter().enumerate() {
        bar.set_message(format!("track {ego}"));
        let config = ReplayConfig::new(episode.clone(), ego, start);
        let log = run_replay(&recording, &config, llm.as_dyn(), |s| {
            if single {
                bar.suspend(|| println!("{}", step_row(s)));
            }
        })
        .map_err(|e| CliError(format!("track {ego} from frame {start}: {e}")))?;
        if !single {
            bar.suspend(|| println!("{}", segment_row(k, &log)));
        }
        bar.inc(1);
        logs.push(log);
    }
    bar.finish_and_clear();
    let summary = summarize(&logs);
    for line in summary_lines(&summary) {
        println!("{line}");
    }
    write_outputs(&out, kind, &data, &recording, &logs, &summary)?;
    println!(
        "wrote    {}/{{replay.json, summary.md, summary.csv, segment-<track>.svg}}",
        out.display()
    );
    Ok(())
}

fn write_outputs(
    out: &Path,
    kind: DatasetKind,
    data: &Path,
    recording: &Recording,
    logs: &[ReplayLog],
    summary: &ReplaySummary,
) -> Result<(), CliError> {
    let write = |name: &str, text: &str| -> Result<(), CliError> {
        let path = out.join(name);
        fs::write(&path, text).map_err(|e| io_error(&path, &e))
    };
    let file = ReplayFile {
        dataset: kind,
        recording: recording.id,
        data,
        skipped_count: recording.skipped_count,
        skipped_rows: &recording.skipped,
        summary,
        segments: logs,
    };
    let json =
        serde_json::to_string_pretty(&file).map_err(|e| CliError(format!("replay.json: {e}")))?;
    write("replay.json", &json)?;
    write(
        "summary.md",
        &summary_markdown(kind, recording, logs, summary),
    )?;
    write("summary.csv", &summary_csv(logs))?;
    for log in logs {
        write(
            &format!("segment-{}.svg", log.config.ego),
            &figures::replay(log, recording),
        )?;
    }
    Ok(())
}
