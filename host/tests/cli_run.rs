//! `ctrail run`, `ctrail replay`, `ctrail eval` and `ctrail sim` as a user
//! runs them.

// Helpers outside `#[test]` functions fail the test the same way.
#![allow(clippy::unwrap_used, clippy::indexing_slicing, clippy::panic)]

use ctrail_core::Action;
use serde_json::Value;
use std::path::{Path, PathBuf};
use std::process::{Command, Output};

fn ctrail() -> Command {
    Command::new(env!("CARGO_BIN_EXE_ctrail"))
}

/// `ctrail ARGS --out OUT`, run to its end.
fn ctrail_into(args: &[&str], out: &Path) -> Output {
    ctrail().args(args).arg("--out").arg(out).output().unwrap()
}

/// A fresh folder under the system's temporary folder, removed on drop.
struct TempDir(PathBuf);

impl TempDir {
    fn new(name: &str) -> Self {
        let dir =
            std::env::temp_dir().join(format!("ctrail-cli-run-{}-{name}", std::process::id()));
        let _ = std::fs::remove_dir_all(&dir);
        std::fs::create_dir_all(&dir).unwrap();
        TempDir(dir)
    }
}

impl Drop for TempDir {
    fn drop(&mut self) {
        let _ = std::fs::remove_dir_all(&self.0);
    }
}

impl TempDir {
    /// `ctrail run` with `base`, then `flags`, into the folder `name` here,
    /// asserted to succeed: the folder and the run's stdout.
    fn run(&self, name: &str, base: &[&str], flags: &[&str]) -> (PathBuf, String) {
        let dir = self.0.join(name);
        let mut args = vec!["run"];
        args.extend_from_slice(base);
        args.extend_from_slice(flags);
        let out = ctrail_into(&args, &dir);
        let (stdout, stderr) = text(&out);
        assert!(out.status.success(), "{stdout}\n{stderr}");
        (dir, stdout)
    }
}

fn text(out: &Output) -> (String, String) {
    (
        String::from_utf8_lossy(&out.stdout).into_owned(),
        String::from_utf8_lossy(&out.stderr).into_owned(),
    )
}

/// The table rows: lines that start with a step number and then a word.
fn rows(stdout: &str) -> Vec<Vec<&str>> {
    stdout
        .lines()
        .map(|l| l.split_whitespace().collect::<Vec<_>>())
        .filter(|w| w.len() > 2 && w[0].parse::<u32>().is_ok())
        .collect()
}

fn assert_svg(path: &Path, element: &str) {
    let svg = std::fs::read_to_string(path).unwrap_or_else(|e| panic!("{}: {e}", path.display()));
    assert!(svg.starts_with("<svg"), "{}", path.display());
    assert!(svg.trim_end().ends_with("</svg>"), "{}", path.display());
    assert!(svg.contains(element), "{}: no {element}", path.display());
}

/// The command failed, saying the aggressive share is out of range.
fn assert_refused_share(out: &Output) {
    let (_, stderr) = text(out);
    assert!(!out.status.success());
    assert!(
        stderr.contains("aggressive share must lie in [0, 1]"),
        "{stderr}"
    );
}

fn run_json(dir: &Path) -> Value {
    let text = std::fs::read_to_string(dir.join("run.json")).unwrap();
    serde_json::from_str(&text).unwrap()
}

#[test]
fn run_with_no_flags_is_offline_and_writes_its_log_and_figures() {
    let tmp = TempDir::new("default");
    let out_dir = tmp.0.join("out");
    let out = ctrail()
        .arg("run")
        .arg("--out")
        .arg(&out_dir)
        .current_dir(&tmp.0)
        .output()
        .unwrap();
    let (stdout, stderr) = text(&out);
    assert!(out.status.success(), "{stdout}\n{stderr}");
    assert!(!stderr.contains("warning"), "{stderr}");

    let table = rows(&stdout);
    assert_eq!(table.len(), 10, "{stdout}");
    for (k, row) in table.iter().enumerate() {
        assert_eq!(row[0], k.to_string(), "{stdout}");
        assert!(Action::from_name(row[1]).is_some(), "{stdout}");
    }
    for key in ["ADE ", "FDE ", "SR ", "success ", "latency "] {
        assert!(
            stdout.lines().any(|l| l.starts_with(key)),
            "no {key}line: {stdout}"
        );
    }
    assert!(
        stdout
            .lines()
            .any(|l| l.starts_with("ADE ") && l.contains(" m")),
        "{stdout}"
    );

    let log = run_json(&out_dir);
    let steps = log["steps"].as_array().unwrap();
    assert_eq!(steps.len(), 10);
    assert_eq!(log["backend"], "synthetic");
    for (k, step) in steps.iter().enumerate() {
        assert_eq!(step["step"], k as u64);
        assert!(step["prompt"].as_str().unwrap().len() > 100);
        assert_eq!(step["replies"].as_array().unwrap().len(), 5);
        assert!(step["trust"]["c_t"].is_number());
        assert!(step["plan"]["root"].is_array());
    }
    let score = &log["score"];
    assert_eq!(score["open_loop"]["cycles"], 10, "{score}");
    assert!(score["open_loop"]["ade_sum"].is_number(), "{score}");
    assert!(
        score["return"].is_number() && score["progress"].is_number(),
        "{score}"
    );
    assert_svg(&out_dir.join("trajectory.svg"), "<polygon");
    assert_svg(&out_dir.join("trust.svg"), "<polyline");
}

#[test]
fn the_shield_is_on_by_default_off_on_request_and_off_in_the_paper_profile() {
    let tmp = TempDir::new("shield");
    let plans_shield = |flags: &[&str], name: &str| {
        let (dir, stdout) = tmp.run(name, &["--steps", "3", "--seed", "4"], flags);
        let summary = stdout.lines().find(|l| l.starts_with("shield ")).unwrap();
        let log = run_json(&dir);
        let shields: Vec<Value> = log["steps"]
            .as_array()
            .unwrap()
            .iter()
            .map(|s| s["plan"]["shield"].clone())
            .collect();
        (summary.to_owned(), shields)
    };
    let (summary, on) = plans_shield(&[], "on");
    assert!(summary.contains("vetoes in"), "{summary}");
    assert_eq!(on.len(), 3);
    for report in &on {
        assert!(
            report["vetoes"].is_array() && report["all_vetoed"].is_boolean(),
            "{report}"
        );
    }
    for (flags, name) in [
        (&["--shield", "off"][..], "off"),
        (&["--profile", "paper"][..], "paper"),
    ] {
        let (summary, off) = plans_shield(flags, name);
        assert!(summary.starts_with("shield   off"), "{name}: {summary}");
        assert!(off.iter().all(Value::is_null), "{name}: {off:?}");
    }
    let (_, forced) = plans_shield(&["--profile", "paper", "--shield", "on"], "paper-on");
    assert!(forced.iter().all(Value::is_object));
    // `both` is eval's grid axis: a single run refuses it.
    let out = ctrail_into(
        &["run", "--steps", "1", "--shield", "both"],
        &tmp.0.join("both"),
    );
    let (stdout, stderr) = text(&out);
    assert!(!out.status.success(), "{stdout}");
    assert!(stderr.contains("--shield both"), "{stderr}");
}

#[test]
fn run_against_a_dead_server_completes_with_degraded_steps() {
    let tmp = TempDir::new("dead");
    let out_dir = tmp.0.join("out");
    let out = ctrail()
        .args([
            "run",
            "--llm",
            "http://127.0.0.1:1/v1",
            "--steps",
            "2",
            "--deadline",
            "1",
        ])
        .arg("--out")
        .arg(&out_dir)
        .output()
        .unwrap();
    let (stdout, stderr) = text(&out);
    assert!(out.status.success(), "{stdout}\n{stderr}");
    let table = rows(&stdout);
    assert_eq!(table.len(), 2, "{stdout}");
    assert!(
        table.iter().all(|r| r
            .iter()
            .any(|w| *w == "no_valid_answer" || *w == "deadline_missed")),
        "{stdout}"
    );

    let log = run_json(&out_dir);
    let steps = log["steps"].as_array().unwrap();
    assert_eq!(steps.len(), 2);
    for step in steps {
        assert!(!step["plan"]["degraded"].is_null(), "{step}");
        assert!(!step["faults"].as_array().unwrap().is_empty());
        for reply in step["replies"].as_array().unwrap() {
            assert!(reply["text"].get("Err").is_some(), "{reply}");
        }
    }
    assert_svg(&out_dir.join("trajectory.svg"), "<polygon");
    assert_svg(&out_dir.join("trust.svg"), "<polyline");
}

#[test]
fn a_config_file_is_read_and_its_typos_are_refused() {
    let tmp = TempDir::new("config");
    let good = tmp.0.join("good.toml");
    std::fs::write(
        &good,
        "[search]\nsimulations = 8\n[episode]\nsteps = 3\nscenario = \"merge\"\n",
    )
    .unwrap();
    let out = ctrail()
        .arg("run")
        .arg("--config")
        .arg(&good)
        .arg("--out")
        .arg(tmp.0.join("out"))
        .output()
        .unwrap();
    let (stdout, stderr) = text(&out);
    assert!(out.status.success(), "{stdout}\n{stderr}");
    assert!(
        stdout.starts_with("ctrail run: merge, seed 0, 3 steps"),
        "{stdout}"
    );
    let log = run_json(&tmp.0.join("out"));
    assert_eq!(log["config"]["core"]["search"]["simulations"], 8);

    let bad = tmp.0.join("bad.toml");
    std::fs::write(&bad, "[search]\nsimulaitons = 8\n").unwrap();
    let out = ctrail()
        .arg("run")
        .arg("--config")
        .arg(&bad)
        .output()
        .unwrap();
    let (_, stderr) = text(&out);
    assert!(!out.status.success());
    assert!(stderr.contains("search.simulaitons"), "{stderr}");
    assert!(!stderr.contains("panicked"), "{stderr}");
}

/// `ctrail sim ARGS --out DIR`.
fn sim(args: &[&str], dir: &Path) -> Output {
    ctrail()
        .arg("sim")
        .args(args)
        .arg("--out")
        .arg(dir)
        .output()
        .unwrap()
}

#[test]
fn sim_with_the_reference_driver_writes_a_scene() {
    let tmp = TempDir::new("sim");
    let out = sim(&["--policy", "idm", "--steps", "5"], &tmp.0);
    let (stdout, stderr) = text(&out);
    assert!(out.status.success(), "{stdout}\n{stderr}");
    let table = rows(&stdout);
    assert!((2..=6).contains(&table.len()), "{stdout}");
    assert_eq!(table[0][0], "0");
    assert_svg(&tmp.0.join("scene.svg"), "<polygon");
}

#[test]
fn sim_with_aggressive_npcs_reports_their_cut_ins() {
    let tmp = TempDir::new("sim-aggressive");
    let args = ["--seed", "2", "--policy", "idm", "--steps", "6"];
    let out = sim(&[&args[..], &["--aggressive", "0.3"]].concat(), &tmp.0);
    let (stdout, stderr) = text(&out);
    assert!(out.status.success(), "{stdout}\n{stderr}");
    assert!(stdout.contains("aggressive: 5 of 15 NPCs"), "{stdout}");
    // Seed 2: an aggressive vehicle is in the ego's lane ahead after step 1.
    let cut = rows(&stdout).into_iter().find(|r| {
        r.windows(2)
            .any(|w| w[0] == "in" && w[1].parse::<f32>().is_ok_and(|g| g < 15.0))
    });
    assert!(cut.is_some(), "{stdout}");
    assert_svg(
        &tmp.0.join("scene.svg"),
        "aggressive (cuts in front of the ego)",
    );
    let bad = sim(&["--aggressive", "1.5", "--steps", "1"], &tmp.0);
    assert_refused_share(&bad);
}

#[test]
fn run_with_aggressive_npcs_records_and_draws_them() {
    let tmp = TempDir::new("run-aggressive");
    let out_dir = tmp.0.join("out");
    let run = |share: &str| {
        ctrail()
            .args([
                "run",
                "--seed",
                "2",
                "--steps",
                "3",
                "--aggressive",
                share,
                "--out",
            ])
            .arg(&out_dir)
            .current_dir(&tmp.0)
            .output()
            .unwrap()
    };
    let out = run("0.3");
    let (stdout, stderr) = text(&out);
    assert!(out.status.success(), "{stdout}\n{stderr}");
    let log = run_json(&out_dir);
    let share = &log["config"]["scene"]["aggressive"]["share"];
    assert!((share.as_f64().unwrap() - 0.3).abs() < 1e-6, "{share}");
    assert_svg(
        &out_dir.join("trajectory.svg"),
        "aggressive (cuts in front of the ego)",
    );
    let bad = run("1.5");
    assert_refused_share(&bad);
}

#[test]
fn sim_runs_every_scenario_and_policy() {
    for scenario in ["highway", "merge", "roundabout", "intersection"] {
        for policy in ["idle", "random", "idm"] {
            let tmp = TempDir::new(&format!("sim-{scenario}-{policy}"));
            let args = ["--scenario", scenario, "--policy", policy, "--steps", "4"];
            let out = sim(&args, &tmp.0);
            let (stdout, stderr) = text(&out);
            assert!(
                out.status.success(),
                "{scenario} {policy}: {stdout}\n{stderr}"
            );
            assert_svg(&tmp.0.join("scene.svg"), "<polygon");
        }
    }
}

/// The sample highD recording's folder.
fn highd_sample() -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR")).join("../fixtures/datasets/highd")
}

#[test]
fn replay_with_no_flags_scores_the_sample_recording_and_writes_tables_and_figures() {
    let tmp = TempDir::new("replay");
    let out_dir = tmp.0.join("out");
    let out = ctrail_into(&["replay", "--segments", "3", "--steps", "4"], &out_dir);
    let (stdout, stderr) = text(&out);
    assert!(out.status.success(), "{stdout}\n{stderr}");
    // A row per segment: its number, the track, the start frame, steps.
    let table = rows(&stdout);
    assert_eq!(table.len(), 3, "{stdout}");
    for line in ["ADE ", "FDE ", "SR ", "ended "] {
        assert!(
            stdout.lines().any(|l| l.starts_with(line)),
            "{line}: {stdout}"
        );
    }
    let log: Value =
        serde_json::from_str(&std::fs::read_to_string(out_dir.join("replay.json")).unwrap())
            .unwrap();
    assert_eq!(log["dataset"], "HighD");
    let segments = log["segments"].as_array().unwrap();
    assert_eq!(segments.len(), 3);
    assert_eq!(log["summary"]["segments"], 3);
    for (seg, row) in segments.iter().zip(&table) {
        assert_eq!(seg["config"]["ego"].to_string(), row[1]);
        let steps = seg["steps"].as_array().unwrap();
        assert!(!steps.is_empty() && steps.len() <= 4);
        for step in steps {
            assert!(step["prompt"].as_str().unwrap().contains("Ego"));
            assert!(step["logged"].is_array() && step["ego"].is_array());
        }
        let ego = seg["config"]["ego"].as_u64().unwrap();
        let figure = out_dir.join(format!("segment-{ego}.svg"));
        assert_svg(&figure, "<polyline");
        // The shield's marks at the steps it vetoed at.
        let vetoed: Vec<usize> = steps
            .iter()
            .enumerate()
            .filter(|(_, s)| !s["plan"]["shield"]["vetoes"].as_array().unwrap().is_empty())
            .map(|(k, _)| k)
            .collect();
        let svg = std::fs::read_to_string(&figure).unwrap();
        let marked: Vec<usize> = veto_marks(&svg).iter().map(|m| m.0).collect();
        assert_eq!(marked, vetoed, "segment {ego}");
    }
    let md = std::fs::read_to_string(out_dir.join("summary.md")).unwrap();
    assert_eq!(
        md.lines()
            .filter(|l| l.starts_with("| ") && !l.starts_with("| segment"))
            .count(),
        3,
        "{md}"
    );
    let csv = std::fs::read_to_string(out_dir.join("summary.csv")).unwrap();
    assert_eq!(csv.lines().count(), 4, "{csv}");
}

#[test]
fn replay_of_one_track_prints_its_steps_and_broken_rows_are_reported_or_refused() {
    let tmp = TempDir::new("replay-broken");
    let data = tmp.0.join("data");
    std::fs::create_dir_all(&data).unwrap();
    for name in ["01_tracks.csv", "01_tracksMeta.csv", "01_recordingMeta.csv"] {
        std::fs::copy(highd_sample().join(name), data.join(name)).unwrap();
    }
    // Line 3 (track 1, frame 1): its y is no number.
    let tracks = data.join("01_tracks.csv");
    let text_in = std::fs::read_to_string(&tracks).unwrap();
    let mut lines: Vec<String> = text_in.lines().map(str::to_owned).collect();
    let mut fields: Vec<String> = lines[2].split(',').map(str::to_owned).collect();
    fields[3] = "?".to_owned();
    lines[2] = fields.join(",");
    std::fs::write(&tracks, lines.join("\n") + "\n").unwrap();

    let out_dir = tmp.0.join("out");
    let data = data.to_str().unwrap();
    let out = ctrail_into(
        &["replay", "--ego", "2", "--steps", "3", "--data", data],
        &out_dir,
    );
    let (stdout, stderr) = text(&out);
    assert!(out.status.success(), "{stdout}\n{stderr}");
    assert!(
        stdout.contains("1 broken rows left out, the first:")
            && stdout.contains("01_tracks.csv:3: column y"),
        "{stdout}"
    );
    let table = rows(&stdout);
    assert_eq!(table.len(), 3, "{stdout}");
    for (k, row) in table.iter().enumerate() {
        assert_eq!(row[0], k.to_string());
        assert!(Action::from_name(row[2]).is_some(), "{stdout}");
    }
    let log: Value =
        serde_json::from_str(&std::fs::read_to_string(out_dir.join("replay.json")).unwrap())
            .unwrap();
    assert_eq!(log["skipped_rows"][0]["line"], 3);
    assert_eq!(log["skipped_rows"][0]["column"], "y");

    let strict = ctrail_into(
        &[
            "replay", "--ego", "2", "--steps", "3", "--strict", "--data", data,
        ],
        &out_dir,
    );
    let (_, stderr) = text(&strict);
    assert!(!strict.status.success());
    assert!(stderr.contains("01_tracks.csv:3: column y"), "{stderr}");

    let round = ctrail_into(&["replay", "--dataset", "round", "--ego", "0"], &out_dir);
    let (_, stderr) = text(&round);
    assert!(!round.status.success());
    assert!(stderr.contains("no lane layout"), "{stderr}");
    let missing = ctrail_into(&["replay", "--ego", "4242"], &out_dir);
    assert!(!missing.status.success());
    assert!(text(&missing).1.contains("no track 4242"));
}

#[test]
fn eval_writes_the_table_in_the_papers_shape_with_csv_json_and_figures() {
    let tmp = TempDir::new("eval");
    let out_dir = tmp.0.join("out");
    let args = [
        "eval",
        "--scenarios",
        "highway,merge",
        "--settings",
        "seen,unseen",
        "--methods",
        "ctrail,ucb1",
        "--budgets",
        "10",
        "--seeds",
        "2",
        "--episodes",
        "1",
        "--steps",
        "2",
        "--jobs",
        "2",
    ];
    let out = ctrail_into(&args, &out_dir);
    let (stdout, stderr) = text(&out);
    assert!(out.status.success(), "{stdout}\n{stderr}");
    // highway/seen, merge/seen, highway/unseen (merge has no unseen
    // setting), and the sample highD recording.
    let md = std::fs::read_to_string(out_dir.join("eval.md")).unwrap();
    for env in [
        "highway/seen",
        "merge/seen",
        "highway/unseen",
        "highd (synthetic sample)",
    ] {
        assert!(md.contains(&format!("| {env} | ADE (m)")), "{env}: {md}");
    }
    assert!(!md.contains("merge/unseen"), "{md}");
    assert!(
        md.contains("| environment | metric | C-TRAIL | UCB1 MCTS |"),
        "{md}"
    );
    for row in ["| SR (%) ↑ |", "| SR_cl (%) ↑ |", "| crash (%) ↓ |"] {
        assert_eq!(md.lines().filter(|l| l.contains(row)).count(), 4, "{md}");
    }
    assert!(stdout.contains("# ctrail eval"), "{stdout}");
    let csv = std::fs::read_to_string(out_dir.join("eval.csv")).unwrap();
    assert_eq!(csv.lines().count(), 1 + 4 * 2 * 2, "{csv}");
    let header = csv.lines().next().unwrap();
    // New columns go at the end: the older ones keep their places.
    assert!(
        header.ends_with(",cycles,spread,degraded_steps,steps,at_fault_crashes,vetoes,veto_cycles"),
        "{header}"
    );
    // C-TRAIL's profile has the shield on, UCB1 runs without one.
    for row in csv_rows(&csv) {
        let has_shield = row["method"] == "ctrail";
        assert_eq!(!row["veto_cycles"].is_empty(), has_shield, "{row:?}");
        assert_eq!(!row["vetoes"].is_empty(), has_shield, "{row:?}");
    }
    for column in [
        "environment",
        "method",
        "budget",
        "advice",
        "seed",
        "episodes",
        "crash_rate",
        "success_rate",
        "return",
        "progress",
        "ade",
        "fde",
        "sr",
    ] {
        assert!(header.split(',').any(|c| c == column), "{column}: {header}");
    }
    let json: Value =
        serde_json::from_str(&std::fs::read_to_string(out_dir.join("eval.json")).unwrap()).unwrap();
    assert_eq!(json["cells"].as_array().unwrap().len(), 8);
    assert_eq!(json["seeds"].as_array().unwrap().len(), 16);
    for figure in ["eval.svg", "eval-budget.svg", "eval-trust.svg"] {
        assert_svg(&out_dir.join(figure), "<svg");
    }
    assert_svg(&out_dir.join("eval.svg"), "<rect");

    // The same grid in three shards, merged: the same files, bit for bit.
    let mut dirs = Vec::new();
    for i in 0..3 {
        let dir = tmp.0.join(format!("shard-{i}"));
        let shard = format!("{i}/3");
        let mut sharded = args.to_vec();
        sharded.extend(["--shard", shard.as_str()]);
        let part = ctrail_into(&sharded, &dir);
        assert!(part.status.success(), "{:?}", text(&part));
        assert!(!dir.join("eval.md").exists());
        dirs.push(dir);
    }
    let merged_dir = tmp.0.join("merged");
    let mut merge = ctrail();
    merge
        .args(["eval", "merge"])
        .args(&dirs)
        .arg("--out")
        .arg(&merged_dir);
    let merged = merge.output().unwrap();
    assert!(merged.status.success(), "{:?}", text(&merged));
    for name in [
        "eval.md",
        "eval.csv",
        "eval.json",
        "eval.svg",
        "eval-budget.svg",
        "eval-trust.svg",
    ] {
        assert_eq!(
            std::fs::read(out_dir.join(name)).unwrap(),
            std::fs::read(merged_dir.join(name)).unwrap(),
            "{name}"
        );
    }
    let mut partial = ctrail();
    partial
        .args(["eval", "merge"])
        .args(&dirs[..2])
        .arg("--out")
        .arg(&merged_dir);
    let partial = partial.output().unwrap();
    assert!(!partial.status.success());
    assert!(
        text(&partial).1.contains("shard 2 is missing"),
        "{:?}",
        text(&partial)
    );

    let bad = ctrail_into(&["eval", "--no-highd", "--llm", "ftp://x"], &out_dir);
    assert!(!bad.status.success());
    assert!(text(&bad).1.contains("--llm `ftp://x`"));
}

#[test]
fn the_ablation_flags_switch_what_they_name() {
    let tmp = TempDir::new("ablation");
    // Each step's search rule and C_t.
    let plans = |flag: Option<&str>| -> Vec<(String, f64)> {
        let out_dir = tmp.0.join(flag.unwrap_or("none"));
        let mut command = ctrail();
        command
            .args(["run", "--steps", "2"])
            .args(flag)
            .arg("--out")
            .arg(&out_dir);
        let out = command.output().unwrap();
        assert!(out.status.success(), "{:?}", text(&out));
        let log = run_json(&out_dir);
        let ablation = &log["config"]["ablation"];
        assert_eq!(
            ablation["without_dirichlet"],
            flag == Some("--without-dirichlet")
        );
        assert_eq!(ablation["without_trust"], flag == Some("--without-trust"));
        assert_eq!(
            ablation["without_adaptive_update"],
            flag == Some("--without-adaptive-update")
        );
        log["steps"]
            .as_array()
            .unwrap()
            .iter()
            .map(|s| {
                (
                    s["plan"]["rule"].as_str().unwrap().to_owned(),
                    s["plan"]["c_t"].as_f64().unwrap(),
                )
            })
            .collect()
    };
    let plain = plans(None);
    assert!(
        plain.iter().all(|(r, c)| r == "TrustPuct" && *c < 1.0),
        "{plain:?}"
    );
    let ucb1 = plans(Some("--without-dirichlet"));
    assert!(ucb1.iter().all(|(r, _)| r == "Ucb1"), "{ucb1:?}");
    let trusting = plans(Some("--without-trust"));
    assert!(trusting.iter().all(|(_, c)| *c == 1.0), "{trusting:?}");
    assert_eq!(plans(Some("--without-adaptive-update")).len(), 2);
}

#[test]
fn at_the_intersection_the_planner_neither_offers_nor_plans_a_lane_change() {
    let tmp = TempDir::new("intersection");
    let out_dir = tmp.0.join("out");
    for seed in ["0", "1", "2"] {
        let out = ctrail_into(
            &[
                "run",
                "--scenario",
                "intersection",
                "--steps",
                "6",
                "--seed",
                seed,
            ],
            &out_dir,
        );
        assert!(out.status.success(), "{:?}", text(&out));
        let log = run_json(&out_dir);
        for step in log["steps"].as_array().unwrap() {
            let action = step["plan"]["action"].as_str().unwrap();
            assert!(["Idle", "Faster", "Slower"].contains(&action), "{action}");
            // highway-env's intersection-v0 offers three actions; so does
            // the prompt, and the prior puts nothing on the others.
            let prompt = step["prompt"].as_str().unwrap();
            assert!(prompt.contains("IDLE | Faster | Slower"), "{prompt}");
            assert!(!prompt.contains("Turn-Left"), "{prompt}");
            let prior = step["plan"]["prior"].as_array().unwrap();
            assert_eq!(
                (prior[0].as_f64(), prior[2].as_f64()),
                (Some(0.0), Some(0.0))
            );
            let root = step["plan"]["root"].as_array().unwrap();
            assert_eq!(root[0]["visits"], 0);
            assert_eq!(root[2]["visits"], 0);
        }
    }
}

/// The value of attribute `name` of an SVG element's line.
fn attr<'a>(element: &'a str, name: &str) -> Option<&'a str> {
    let start = element.find(&format!(" {name}=\""))? + name.len() + 3;
    let len = element.get(start..)?.find('"')?;
    element.get(start..start + len)
}

fn px(element: &str, name: &str) -> f64 {
    attr(element, name).unwrap().parse().unwrap()
}

/// The shield's marks of a trajectory figure: step, centre, whether it is
/// the square of a step with every action vetoed.
fn veto_marks(svg: &str) -> Vec<(usize, (f64, f64), bool)> {
    svg.lines()
        .filter(|l| attr(l, "class") == Some("veto"))
        .map(|l| {
            let step = attr(l, "data-step").unwrap().parse().unwrap();
            if l.starts_with("<rect") {
                let centre = (
                    px(l, "x") + px(l, "width") / 2.0,
                    px(l, "y") + px(l, "height") / 2.0,
                );
                (step, centre, true)
            } else {
                (step, (px(l, "cx"), px(l, "cy")), false)
            }
        })
        .collect()
}

#[test]
fn the_trajectory_figure_marks_the_shields_vetoes_where_the_ego_planned_them() {
    let tmp = TempDir::new("veto-marks");
    let figure = |flags: &[&str], name: &str| {
        let (dir, _) = tmp.run(name, &["--steps", "7", "--seed", "7"], flags);
        let svg = std::fs::read_to_string(dir.join("trajectory.svg")).unwrap();
        (run_json(&dir), svg)
    };
    let (log, svg) = figure(&[], "on");
    // The steps whose plan had a veto, and which of them had every one.
    let mut want = Vec::new();
    for (k, step) in log["steps"].as_array().unwrap().iter().enumerate() {
        let report = &step["plan"]["shield"];
        if !report["vetoes"].as_array().unwrap().is_empty() {
            want.push((k, report["all_vetoed"].as_bool().unwrap()));
        }
    }
    assert!(!want.is_empty(), "seed 7 plans with vetoes: {log}");
    // The score counts exactly those steps.
    assert_eq!(
        log["score"]["veto_cycles"].as_u64(),
        Some(want.len() as u64)
    );
    let marks = veto_marks(&svg);
    let got: Vec<(usize, bool)> = marks.iter().map(|m| (m.0, m.2)).collect();
    assert_eq!(got, want);
    // Each mark sits on the ego's dot of the step it planned (the start,
    // then after each step).
    let dots: Vec<(f64, f64)> = svg
        .lines()
        .filter(|l| l.starts_with("<circle") && attr(l, "r") == Some("2.50"))
        .map(|l| (px(l, "cx"), px(l, "cy")))
        .collect();
    for (step, (u, v), _) in &marks {
        let (a, b) = dots[*step];
        assert!((u - a).abs() < 0.02 && (v - b).abs() < 0.02, "step {step}");
    }
    assert!(svg.contains("RSS shield veto at the step"));
    assert!(svg.contains(r#"class="veto-label""#));
    let every = want.iter().any(|w| w.1);
    assert_eq!(svg.contains("every action vetoed (plan SLOWER)"), every);

    for (flags, name) in [
        (&["--shield", "off"][..], "off"),
        (&["--profile", "paper"][..], "paper"),
    ] {
        let (log, svg) = figure(flags, name);
        assert!(log["score"]["veto_cycles"].is_null(), "{name}");
        assert!(veto_marks(&svg).is_empty(), "{name}");
        assert!(!svg.contains("RSS shield veto"), "{name}");
        assert!(!svg.contains("veto-label"), "{name}");
    }
}

/// `eval.csv`'s rows, each a map of column to value.
fn csv_rows(csv: &str) -> Vec<std::collections::BTreeMap<String, String>> {
    let mut lines = csv.lines();
    let header: Vec<&str> = lines.next().unwrap().split(',').collect();
    lines
        .map(|l| {
            let values: Vec<&str> = l.split(',').collect();
            assert_eq!(values.len(), header.len(), "{l}");
            header
                .iter()
                .zip(values)
                .map(|(k, v)| ((*k).to_owned(), v.to_owned()))
                .collect()
        })
        .collect()
}

#[test]
fn eval_draws_the_shield_on_beside_off_only_for_a_grid_with_such_a_pair() {
    let tmp = TempDir::new("eval-shield");
    let out_dir = tmp.0.join("out");
    let eval = |extra: &[&str]| {
        let mut args = vec![
            "eval",
            "--scenarios",
            "highway",
            "--methods",
            "ctrail,ucb1",
            "--budgets",
            "10",
            "--seeds",
            "2",
            "--episodes",
            "2",
            "--steps",
            "4",
            "--no-highd",
            "--jobs",
            "2",
        ];
        args.extend_from_slice(extra);
        let out = ctrail_into(&args, &out_dir);
        let (stdout, stderr) = text(&out);
        assert!(out.status.success(), "{stdout}\n{stderr}");
        stdout
    };
    let stdout = eval(&["--shield", "both"]);
    assert!(stdout.contains("eval-shield.svg"), "{stdout}");
    let svg = std::fs::read_to_string(out_dir.join("eval-shield.svg")).unwrap();
    assert_svg(&out_dir.join("eval-shield.svg"), "<rect");
    let json: Value =
        serde_json::from_str(&std::fs::read_to_string(out_dir.join("eval.json")).unwrap()).unwrap();
    let cells = json["cells"].as_array().unwrap();
    // Two methods × shield on and off: two pairs, on then off.
    assert_eq!(cells.len(), 4);
    let values: Vec<(usize, String, String)> = svg
        .lines()
        .filter(|l| attr(l, "class") == Some("shield-value"))
        .map(|l| {
            let pair = attr(l, "data-pair").unwrap().parse().unwrap();
            let shield = attr(l, "data-shield").unwrap().to_owned();
            let value = l.rsplit_once("\">").unwrap().1.trim_end_matches("</text>");
            (pair, shield, value.to_owned())
        })
        .collect();
    // Three panels, two pairs, on and off.
    assert_eq!(values.len(), 3 * 2 * 2, "{values:?}");
    for (k, pair) in cells.chunks(2).enumerate() {
        let (on, off) = (&pair[0], &pair[1]);
        assert_eq!(on["cell"]["shield"], true);
        assert_eq!(off["cell"]["shield"], false);
        assert_eq!(on["cell"]["method"], off["cell"]["method"]);
        let of = |shield: &str| -> Vec<&str> {
            values
                .iter()
                .filter(|v| v.0 == k && v.1 == shield)
                .map(|v| v.2.as_str())
                .collect()
        };
        let per_episode = |c: &Value, key: &str, digits: usize| {
            let total = c[key].as_u64().unwrap() as f64;
            format!(
                "{:.digits$}",
                total / c["episodes"].as_u64().unwrap() as f64
            )
        };
        let crash = |c: &Value| format!("{:.0}", c["crash_rate"]["mean"].as_f64().unwrap() * 100.0);
        // Every seed has as many episodes, so the mean over seeds of the
        // per-episode figures is the cell's total over its episodes.
        assert_eq!(
            of("on"),
            [
                crash(on),
                per_episode(on, "at_fault_crashes", 2),
                per_episode(on, "vetoes", 1)
            ]
        );
        assert_eq!(
            of("off"),
            [
                crash(off),
                per_episode(off, "at_fault_crashes", 2),
                "–".to_owned()
            ]
        );
        assert!(on["vetoes"].as_u64().unwrap() > 0, "{on}");
        // Cycles with a veto: some, at most every cycle, none counted
        // with the shield off.
        let veto_cycles = on["veto_cycles"].as_u64().unwrap();
        assert!(veto_cycles > 0 && veto_cycles <= on["vetoes"].as_u64().unwrap());
        let share = on["veto_cycle_share"]["mean"].as_f64().unwrap();
        assert!(share > 0.0 && share <= 1.0, "{on}");
        assert!(off["veto_cycles"].is_null() && off["veto_cycle_share"].is_null());
    }
    // eval.csv: a row per seed, the cycles with a veto at the end.
    let csv = std::fs::read_to_string(out_dir.join("eval.csv")).unwrap();
    assert!(csv.lines().next().unwrap().ends_with(",vetoes,veto_cycles"));
    let rows = csv_rows(&csv);
    assert_eq!(rows.len(), 2 * 2 * 2, "{csv}");
    for row in &rows {
        let n = |key: &str| row[key].parse::<u64>().unwrap();
        if row["shield"] == "on" {
            let veto_cycles = n("veto_cycles");
            assert!(
                veto_cycles <= n("cycles") && veto_cycles <= n("steps"),
                "{row:?}"
            );
            assert!(veto_cycles <= n("vetoes"), "{row:?}");
            assert_eq!(veto_cycles > 0, n("vetoes") > 0, "{row:?}");
        } else {
            assert_eq!(row["shield"], "off");
            assert!(
                row["veto_cycles"].is_empty() && row["vetoes"].is_empty(),
                "{row:?}"
            );
        }
    }
    // The cell's count is its seeds'.
    for cell in cells.iter().filter(|c| c["cell"]["shield"] == true) {
        let of_cell: u64 = rows
            .iter()
            .filter(|r| r["shield"] == "on" && cell["cell"]["method"] == r["method"].as_str())
            .map(|r| r["veto_cycles"].parse::<u64>().unwrap())
            .sum();
        assert_eq!(cell["veto_cycles"].as_u64(), Some(of_cell), "{cell}");
    }
    // eval.md's goals table (G1 reads this grid): C-TRAIL's share as a
    // percentage beside its vetoes per episode.
    let md = std::fs::read_to_string(out_dir.join("eval.md")).unwrap();
    assert!(
        md.contains("| vetoes per episode | cycles with a veto (%) |"),
        "{md}"
    );
    let ctrail_on = cells
        .iter()
        .find(|c| c["cell"]["method"] == "ctrail" && c["cell"]["shield"] == true)
        .unwrap();
    let percent = format!(
        "{:.1}",
        100.0 * ctrail_on["veto_cycle_share"]["mean"].as_f64().unwrap()
    );
    // The row under the shield table's header and its rule.
    let mut lines = md
        .lines()
        .skip_while(|l| !l.contains("cycles with a veto (%)"));
    let row = lines.nth(2).unwrap_or_else(|| panic!("{md}"));
    assert!(row.starts_with("| 10 | "), "{row}");
    assert_eq!(row.split(" | ").nth(6), Some(percent.as_str()), "{row}");

    // The same folder, a grid without a pair: no figure, the old one gone.
    let stdout = eval(&[]);
    assert!(!stdout.contains("eval-shield.svg"), "{stdout}");
    assert!(!out_dir.join("eval-shield.svg").exists());
    assert!(out_dir.join("eval-budget.svg").exists());
}
