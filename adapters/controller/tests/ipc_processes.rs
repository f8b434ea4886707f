//! `ctrail serve` and `ctrail-controller` as real processes over real
//! shared memory. Each test has its own iceoryx2 prefix and root folder,
//! so the tests run in parallel; every wait is on a condition (a line of
//! output, an exit) with a generous timeout, for a loaded 2-core machine.
//! The tests that compare bits assert no wall-clock property: on a
//! loaded machine the wall time varies, the bits must not. In lock-step a
//! plan's age and staleness are on the simulated clock (the vehicle waits
//! for its plan), so they are asserted exactly; the wall time a step
//! waited is only recorded.
//!
//! The `ctrail` binary is looked up beside this package's
//! `ctrail-controller` (same target folder and profile); `cargo test
//! --workspace` builds both.
// Test helpers: a failed unwrap is a failed test.
#![allow(clippy::unwrap_used, clippy::indexing_slicing, clippy::panic)]

use serde_json::Value;
use std::io::{BufRead, BufReader};
use std::path::{Path, PathBuf};
use std::process::{Child, Command, ExitStatus, Stdio};
use std::sync::{Arc, Mutex};
use std::thread;
use std::time::{Duration, Instant};

const CONTROLLER: &str = env!("CARGO_BIN_EXE_ctrail-controller");

fn ctrail() -> PathBuf {
    let path =
        Path::new(CONTROLLER).with_file_name(format!("ctrail{}", std::env::consts::EXE_SUFFIX));
    assert!(
        path.exists(),
        "{} is missing: build it with `cargo build -p ctrail-host` (cargo test --workspace does)",
        path.display()
    );
    path
}

/// One test's iceoryx2 namespace: a prefix and a root folder of its own.
struct Ipc {
    prefix: String,
    root: PathBuf,
    dir: PathBuf,
}

impl Ipc {
    fn new(test: &str) -> Ipc {
        let prefix = format!("ctrailt{}{test}_", std::process::id());
        let dir = std::env::temp_dir().join(format!("ctrail-ipc-tests-{prefix}"));
        let _ = std::fs::remove_dir_all(&dir);
        std::fs::create_dir_all(&dir).unwrap();
        Ipc {
            root: dir.join("iceoryx2"),
            prefix,
            dir,
        }
    }

    fn args(&self) -> Vec<String> {
        vec![
            "--ipc-prefix".into(),
            self.prefix.clone(),
            "--ipc-root".into(),
            self.root.display().to_string(),
        ]
    }

    /// Files of this prefix in /dev/shm.
    fn shm(&self) -> Vec<String> {
        let mut names: Vec<String> = std::fs::read_dir("/dev/shm")
            .unwrap()
            .filter_map(|e| e.ok())
            .map(|e| e.file_name().to_string_lossy().into_owned())
            .filter(|n| n.starts_with(&self.prefix))
            .collect();
        names.sort();
        names
    }

    /// Files (not folders) under the root folder.
    fn root_files(&self) -> Vec<PathBuf> {
        fn walk(dir: &Path, out: &mut Vec<PathBuf>) {
            for e in std::fs::read_dir(dir).into_iter().flatten().flatten() {
                let p = e.path();
                if p.is_dir() {
                    walk(&p, out);
                } else {
                    out.push(p);
                }
            }
        }
        let mut out = Vec::new();
        walk(&self.root, &mut out);
        out
    }

    /// After every process stopped cleanly: nothing of ours is left but
    /// iceoryx2's own global management file (one, 16 bytes), which it
    /// keeps by design; no node, service, port or data segment, and no
    /// file under the root folder.
    fn assert_clean(&self) {
        let shm = self.shm();
        let leftovers: Vec<&String> = shm.iter().filter(|n| !n.ends_with("global_mgmt")).collect();
        assert!(leftovers.is_empty(), "left in /dev/shm: {leftovers:?}");
        assert!(shm.len() <= 1, "more than one global_mgmt: {shm:?}");
        for n in &shm {
            let len = std::fs::metadata(Path::new("/dev/shm").join(n))
                .unwrap()
                .len();
            assert!(len <= 16, "{n} is {len} bytes");
        }
        let files = self.root_files();
        assert!(
            files.is_empty(),
            "left under {}: {files:?}",
            self.root.display()
        );
    }
}

impl Drop for Ipc {
    fn drop(&mut self) {
        for n in self.shm() {
            let _ = std::fs::remove_file(Path::new("/dev/shm").join(n));
        }
        let _ = std::fs::remove_dir_all(&self.dir);
    }
}

/// A child process whose output lines are collected as they come.
struct Proc {
    name: &'static str,
    child: Child,
    lines: Arc<Mutex<Vec<String>>>,
}

impl Proc {
    fn spawn(name: &'static str, program: &Path, args: &[String]) -> Proc {
        let mut child = Command::new(program)
            .args(args)
            .stdout(Stdio::piped())
            .stderr(Stdio::piped())
            .spawn()
            .unwrap_or_else(|e| panic!("{name}: {e}"));
        let lines = Arc::new(Mutex::new(Vec::new()));
        let out = child.stdout.take().unwrap();
        let err = child.stderr.take().unwrap();
        for (stream, tag) in [
            (Box::new(out) as Box<dyn std::io::Read + Send>, ""),
            (Box::new(err), "stderr: "),
        ] {
            let lines = Arc::clone(&lines);
            thread::spawn(move || {
                for line in BufReader::new(stream).lines().map_while(Result::ok) {
                    lines.lock().unwrap().push(format!("{tag}{line}"));
                }
            });
        }
        Proc { name, child, lines }
    }

    fn output(&self) -> String {
        self.lines.lock().unwrap().join("\n")
    }

    fn count(&self, pred: impl Fn(&str) -> bool) -> usize {
        self.lines
            .lock()
            .unwrap()
            .iter()
            .filter(|l| pred(l))
            .count()
    }

    /// Waits until `n` lines satisfy `pred`.
    fn wait_for(&self, n: usize, what: &str, pred: impl Fn(&str) -> bool, timeout: Duration) {
        let start = Instant::now();
        while self.count(&pred) < n {
            assert!(
                start.elapsed() < timeout,
                "{}: no {n}× `{what}` within {timeout:?}; output:\n{}",
                self.name,
                self.output()
            );
            thread::sleep(Duration::from_millis(20));
        }
    }

    fn signal(&self, signal: &str) {
        let ok = Command::new("kill")
            .args([signal, &self.child.id().to_string()])
            .status()
            .unwrap()
            .success();
        assert!(ok, "kill {signal} {}", self.name);
    }

    fn wait_exit(&mut self, timeout: Duration) -> ExitStatus {
        let start = Instant::now();
        loop {
            if let Some(status) = self.child.try_wait().unwrap() {
                return status;
            }
            assert!(
                start.elapsed() < timeout,
                "{} did not exit within {timeout:?}; output:\n{}",
                self.name,
                self.output()
            );
            thread::sleep(Duration::from_millis(20));
        }
    }

    /// Waits for the exit and for the stream to deliver `last`.
    fn wait_exit_with(&mut self, last: &str, timeout: Duration) -> ExitStatus {
        let status = self.wait_exit(timeout);
        self.wait_for(1, last, |l| l.starts_with(last), Duration::from_secs(10));
        status
    }
}

impl Drop for Proc {
    fn drop(&mut self) {
        if self.child.try_wait().ok().flatten().is_none() {
            let _ = self.child.kill();
            let _ = self.child.wait();
        }
    }
}

const LONG: Duration = Duration::from_secs(120);

fn serve(ipc: &Ipc, extra: &[&str]) -> Proc {
    let mut args: Vec<String> = vec!["serve".into()];
    args.extend(ipc.args());
    args.extend(extra.iter().map(|s| (*s).to_owned()));
    let p = Proc::spawn("ctrail serve", &ctrail(), &args);
    p.wait_for(1, "its node", |l| l.starts_with("ipc "), LONG);
    p
}

fn controller(ipc: &Ipc, extra: &[&str]) -> Proc {
    let mut args = ipc.args();
    args.extend(extra.iter().map(|s| (*s).to_owned()));
    Proc::spawn("ctrail-controller", Path::new(CONTROLLER), &args)
}

/// Runs a lock-step controller to its end (a plan timeout no loaded
/// machine reaches); returns the path of its JSON.
fn lockstep_episode(ipc: &Ipc, extra: &[&str]) -> PathBuf {
    let json = ipc.dir.join("controller.json");
    let out = json.display().to_string();
    let mut args = vec!["--plan-timeout-ms", "60000", "--out", &out];
    args.extend_from_slice(extra);
    let mut c = controller(ipc, &args);
    let status = c.wait_exit_with("done", LONG);
    assert!(status.success(), "{}", c.output());
    json
}

fn read_json(path: &Path) -> Value {
    let text = std::fs::read_to_string(path).unwrap_or_else(|e| panic!("{}: {e}", path.display()));
    serde_json::from_str(&text).unwrap()
}

fn stop_cleanly(mut p: Proc) {
    p.signal("-TERM");
    let status = p.wait_exit_with("stopped", LONG);
    assert!(
        status.success(),
        "{} exited {status}:\n{}",
        p.name,
        p.output()
    );
    assert!(p.output().contains("stopped  by SIGTERM"), "{}", p.output());
}

#[test]
fn a_lockstep_episode_over_shared_memory_equals_ctrail_run() {
    let ipc = Ipc::new("a");
    // A seed whose episode runs all 10 steps (no crash).
    let seed = "2";
    // A deadline no loaded machine misses: the comparison must be exact.
    let planner = serve(&ipc, &["--seed", seed, "--deadline", "60"]);
    let json = lockstep_episode(&ipc, &["--seed", seed, "--steps", "10"]);
    let two = read_json(&json);
    let one = ctrail_run(&ipc, seed, "10");
    let (two_steps, one_steps) = (
        two["steps"].as_array().unwrap(),
        one["steps"].as_array().unwrap(),
    );
    assert_eq!(two_steps.len(), 10);
    assert_eq!(two_steps.len(), one_steps.len());

    // Every observation got its plan, in order. A slow plan may have been
    // asked for again; the repeat is the same plan, taken as `old`.
    let received = two["plans_received"].as_array().unwrap();
    let pair = |r: &Value| {
        (
            r["sequence"].as_u64().unwrap(),
            r["observation"].as_u64().unwrap(),
        )
    };
    let accepted: Vec<(u64, u64)> = received
        .iter()
        .filter(|r| r["taken_as"] == "accepted")
        .map(pair)
        .collect();
    assert!(received.iter().all(|r| r["episode"] == two["episode"]));
    assert_eq!(accepted, (0..10).map(|k| (k, k)).collect::<Vec<_>>());
    for r in received.iter().filter(|r| r["taken_as"] != "accepted") {
        assert_eq!(r["taken_as"], "old", "{r}");
        assert!(accepted.contains(&pair(r)), "{r}");
    }

    for (k, (a, b)) in two_steps.iter().zip(one_steps).enumerate() {
        let applied = a["applied"].as_array().unwrap();
        assert_eq!(applied.len(), 1, "step {k}");
        assert_eq!(applied[0]["tick"], 0, "step {k}");
        assert_eq!(applied[0]["observation"], k, "step {k}");
        // Applied on arrival at tick 0, aged on the simulated clock:
        // fresh, however long the wait (the wall time) was.
        assert_eq!(applied[0]["age_ms"], 0.0, "step {k}");
        assert_eq!(applied[0]["plan"]["observation"], k, "step {k}");
        assert_eq!(a["stale"], false, "step {k}");
        assert!(a["waited_ms"].as_f64().unwrap() >= 0.0, "step {k}");
        assert_eq!(a["timed_out"], false);
        assert_eq!(a["refused"], false);
        // The same action, the same plan field for field, the same ego
        // position (f32 written the same way by both: equal bits).
        assert_eq!(a["action"], b["plan"]["action"], "step {k}");
        assert_eq!(applied[0]["plan"], b["plan"], "step {k}");
        assert_eq!(a["ego"]["x"], b["ego"][0], "step {k}");
        assert_eq!(a["ego"]["y"], b["ego"][1], "step {k}");
        assert_eq!(a["reward"], b["reward"], "step {k}");
    }
    planner.wait_for(10, "plan", |l| l.starts_with("plan "), LONG);
    assert_eq!(planner.count(|l| l.starts_with("plan ")), 10);
    stop_cleanly(planner);
    ipc.assert_clean();
}

/// `ctrail run --world-model observation --seed SEED --steps STEPS`'s
/// `run.json`.
fn ctrail_run(ipc: &Ipc, seed: &str, steps: &str) -> Value {
    let run_dir = ipc.dir.join(format!("run-{seed}-{steps}"));
    let run = Command::new(ctrail())
        .args([
            "run",
            "--world-model",
            "observation",
            "--seed",
            seed,
            "--steps",
            steps,
        ])
        .arg("--out")
        .arg(&run_dir)
        .output()
        .unwrap();
    assert!(
        run.status.success(),
        "{}",
        String::from_utf8_lossy(&run.stderr)
    );
    read_json(&run_dir.join("run.json"))
}

/// Issue 16's first defect: a second controller was first handed the
/// first one's last plan (the plan service keeps one for a late
/// subscriber), which answered the same sequence number, applied it and
/// dropped its own. With episode ids it takes only its own.
#[test]
fn a_second_controller_in_a_row_applies_its_own_plan_not_the_first_ones() {
    let ipc = Ipc::new("f");
    let planner = serve(&ipc, &["--seed", "4", "--deadline", "60"]);
    let first = read_json(&lockstep_episode(&ipc, &["--seed", "3", "--steps", "1"]));
    let second = read_json(&lockstep_episode(&ipc, &["--seed", "4", "--steps", "1"]));
    assert_ne!(first["episode"], second["episode"]);
    let one = ctrail_run(&ipc, "4", "1");
    let first_plan = &first["steps"][0]["applied"][0]["plan"];
    let own_plan = &one["steps"][0]["plan"];
    // The two scenes' plans differ, so taking the wrong one would show.
    assert_ne!(first_plan, own_plan);
    let applied = second["steps"][0]["applied"].as_array().unwrap();
    assert_eq!(applied.len(), 1, "{second}");
    assert_eq!(&applied[0]["plan"], own_plan);
    assert_eq!(second["steps"][0]["ego"]["x"], one["steps"][0]["ego"][0]);
    for r in second["plans_received"].as_array().unwrap() {
        if r["episode"] == first["episode"] {
            assert_eq!(r["taken_as"], "foreign", "{r}");
        } else {
            assert_eq!(r["episode"], second["episode"], "{r}");
        }
    }
    stop_cleanly(planner);
    ipc.assert_clean();
}

#[test]
fn a_killed_planner_leaves_the_last_plan_in_force_then_stale_until_a_new_one_answers() {
    let ipc = Ipc::new("b");
    let first = serve(&ipc, &[]);
    let json = ipc.dir.join("controller.json");
    let mut c = controller(
        &ipc,
        &[
            "--mode",
            "realtime",
            "--period-ms",
            "400",
            "--stale-after-ms",
            "2000",
            "--steps",
            "1000",
            "--run-past-end",
            "--out",
            &json.display().to_string(),
        ],
    );
    let applied = |l: &str| l.starts_with("apply") || l.starts_with("resumed");
    c.wait_for(3, "apply", applied, LONG);
    let mut first = first;
    first.child.kill().unwrap();
    first.child.wait().unwrap();
    let before = c.count(applied);

    c.wait_for(1, "stale", |l| l.starts_with("stale"), LONG);
    let second = serve(&ipc, &[]);
    assert!(
        second
            .output()
            .contains("removed stale resources of 1 dead node(s)"),
        "{}",
        second.output()
    );
    c.wait_for(1, "resumed", |l| l.starts_with("resumed"), LONG);
    c.wait_for(before + 3, "apply after resuming", applied, LONG);
    c.signal("-INT");
    let status = c.wait_exit_with("done", LONG);
    assert!(status.success(), "{}", c.output());

    let result = read_json(&json);
    assert_eq!(result["ended"], "signal");
    let steps = result["steps"].as_array().unwrap();
    let stale_at = steps.iter().position(|s| s["stale"] == true).unwrap();
    let resumed_at = (stale_at..steps.len())
        .find(|&k| !steps[k]["applied"].as_array().unwrap().is_empty())
        .unwrap();
    // Before the kill plans were applied; between the kill and the new
    // planner's first plan the last plan stayed in force and went stale.
    assert!(stale_at >= 2);
    let kept = &steps[stale_at]["plan_in_force"];
    assert!(kept.is_u64(), "{kept}");
    for s in &steps[stale_at..resumed_at] {
        assert_eq!(&s["plan_in_force"], kept);
        assert_eq!(s["stale"], true);
        assert!(s["applied"].as_array().unwrap().is_empty());
    }
    // The new planner's plans count from 0 again and are applied fresh.
    let after = &steps[resumed_at + 1..];
    assert!(
        after
            .iter()
            .any(|s| s["stale"] == false && !s["applied"].as_array().unwrap().is_empty()),
        "{}",
        c.output()
    );
    let ages: Vec<f64> = steps
        .iter()
        .flat_map(|s| s["applied"].as_array().unwrap().clone())
        .map(|a| a["age_ms"].as_f64().unwrap())
        .collect();
    assert!(
        !ages.is_empty() && ages.iter().all(|a| (0.0..60_000.0).contains(a)),
        "{ages:?}"
    );
    stop_cleanly(second);
    ipc.assert_clean();
}

#[test]
fn a_killed_controller_leaves_the_planner_idle_and_sigterm_stops_it_cleanly() {
    let ipc = Ipc::new("c");
    let planner = serve(&ipc, &[]);
    planner.wait_for(1, "idle", |l| l.starts_with("idle"), LONG);
    let json = ipc.dir.join("controller.json").display().to_string();
    let mut c = controller(
        &ipc,
        &[
            "--out",
            &json,
            "--mode",
            "realtime",
            "--period-ms",
            "200",
            "--steps",
            "100000",
            "--run-past-end",
        ],
    );
    planner.wait_for(1, "a plan", |l| l.starts_with("plan "), LONG);
    c.child.kill().unwrap();
    c.child.wait().unwrap();
    planner.wait_for(
        1,
        "dead node removed",
        |l| l.contains("removed stale resources of 1 dead node(s)"),
        LONG,
    );
    planner.wait_for(2, "idle", |l| l.starts_with("idle"), LONG);
    let lines = planner.output();
    let idle = lines.rfind("idle     no controller").unwrap();
    assert!(
        !lines[idle..].contains("\nplan "),
        "planned while idle:\n{lines}"
    );
    stop_cleanly(planner);
    ipc.assert_clean();
}

#[test]
fn an_llm_that_never_answers_costs_the_plan_its_deadline_not_more() {
    // A server that accepts and never replies.
    let listener = std::net::TcpListener::bind("127.0.0.1:0").unwrap();
    let url = format!("http://{}/v1", listener.local_addr().unwrap());
    thread::spawn(move || {
        let mut held = Vec::new();
        for stream in listener.incoming().map_while(Result::ok) {
            held.push(stream);
        }
    });
    let ipc = Ipc::new("d");
    let planner = serve(&ipc, &["--llm", &url, "--deadline", "1", "--samples", "2"]);
    // Each plan takes longer (the 1 s deadline) than the controller's
    // stale age, which is longer than a step's last tick (900 ms): in
    // lock-step the vehicle waits for its plan, so it is still fresh.
    let json = lockstep_episode(&ipc, &["--steps", "3", "--stale-after-ms", "950"]);
    planner.wait_for(3, "plan", |l| l.starts_with("plan "), LONG);
    let lines = planner.output();
    for line in lines.lines().filter(|l| l.starts_with("plan ")) {
        assert!(line.contains("missed its deadline"), "{line}");
        let llm_ms: f64 = line
            .split("LLM")
            .nth(1)
            .and_then(|rest| rest.split_whitespace().next())
            .and_then(|v| v.parse().ok())
            .unwrap();
        assert!((990.0..6000.0).contains(&llm_ms), "{line}");
    }
    let result = read_json(&json);
    for s in result["steps"].as_array().unwrap() {
        let plan = &s["applied"][0]["plan"];
        assert_eq!(plan["degraded"], "NoValidAnswer", "{plan}");
        assert_eq!(plan["rule"], "Ucb1");
        assert!(s["waited_ms"].as_f64().unwrap() >= 990.0, "{s}");
        assert_eq!(s["applied"][0]["age_ms"], 0.0, "{s}");
        assert_eq!(s["stale"], false, "{s}");
    }
    stop_cleanly(planner);
    ipc.assert_clean();
}

#[test]
fn a_planner_told_to_exit_when_idle_exits_cleanly_without_a_controller() {
    let ipc = Ipc::new("e");
    let mut planner = serve(&ipc, &["--exit-when-idle", "0.5"]);
    let status = planner.wait_exit_with("stopped", LONG);
    assert!(status.success(), "{}", planner.output());
    let out = planner.output();
    assert!(out.contains("idle     no controller"), "{out}");
    assert!(
        out.contains("stopped  no controller for the --exit-when-idle time"),
        "{out}"
    );
    ipc.assert_clean();
}
