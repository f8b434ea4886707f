//! Round trips through a real `ctrail serve`, in each of its poll modes:
//! the time from publishing an observation to receiving its answer, for
//! the two answers that need no search — the plan of an observation sent
//! again (`resent`, the cached plan) and a refusal (a reserved byte set).
//! What the planner adds to the transport (`roundtrip`'s echo rows) is
//! its loop: how it waits between looks (`--poll`), and its checks.
//!
//! One message in flight; the bench's side busy-polls its subscriber, so
//! the rows differ only by the planner's mode. `--poll busy` keeps a core
//! spinning in the planner and this side spins on the other: run it on a
//! machine whose two cores are otherwise idle, and read the load average
//! printed before and after.
//!
//! `cargo build --release -p ctrail-host && cargo bench -p ctrail-ipc
//! --bench serve_roundtrip` (`-- --messages N`, default 2 000 per row;
//! `-- --ctrail PATH` for another binary; `-- --modes busy,sleep:1,…`).

mod common;

use common::{Summary, arg, elapsed_ns, load_average, summarise};
use core::time::Duration;
use ctrail_core::observation::{Observation, RoadObservation, Scenario, VehicleObservation};
use ctrail_ipc::link::{self, IpcArgs, Link, PlanSubscriber};
use ctrail_ipc::{ObservationMsg, PlanMsg, Status};
use std::error::Error;
use std::path::PathBuf;
use std::process::{Child, Command, Stdio};
use std::time::Instant;

type Res<T> = Result<T, Box<dyn Error>>;

const EPISODE: u64 = 0xBE7C_4000;
/// Only a hung planner takes this long.
const HUNG: Duration = Duration::from_secs(120);

fn main() -> Res<()> {
    let messages: usize = arg("--messages").map_or(Ok(2_000), |m| m.parse())?;
    let ctrail = arg("--ctrail").map_or_else(
        || PathBuf::from(env!("CARGO_MANIFEST_DIR")).join("../../target/release/ctrail"),
        PathBuf::from,
    );
    if !ctrail.exists() {
        return Err(format!(
            "{} is missing: cargo build --release -p ctrail-host",
            ctrail.display()
        )
        .into());
    }
    let modes = arg("--modes").unwrap_or_else(|| "busy,sleep:1".to_owned());
    println!(
        "planner  {} (one `ctrail serve` per mode, synthetic LLM)",
        ctrail.display()
    );
    println!("messages {messages} round trips per row, one in flight, after 50 to warm up");
    println!("load     {} (1, 5, 15 min; 2 cores)", load_average());
    let mut rows = Vec::new();
    for mode in modes.split(',') {
        let (resent, refused) = measure(&ctrail, mode, messages)?;
        rows.push((format!("--poll {mode}, cached plan re-sent"), resent));
        rows.push((format!("--poll {mode}, refusal"), refused));
    }
    println!();
    println!("ctrail serve                                  p50 µs    p99 µs   mean µs");
    for (name, r) in &rows {
        println!("{name:<44} {:>8.1}  {:>8.1}  {:>8.1}", r.p50, r.p99, r.mean);
    }
    println!("load     {} after the runs", load_average());
    Ok(())
}

/// One planner in `mode`: the round trips of a re-sent observation and of
/// a refused one.
fn measure(ctrail: &PathBuf, mode: &str, messages: usize) -> Res<(Summary, Summary)> {
    let tag = format!("{}{}", std::process::id(), mode.replace([':', '.'], ""));
    let dir = std::env::temp_dir().join(format!("ctrail-serve-roundtrip-{tag}"));
    let ipc = IpcArgs {
        ipc_prefix: format!("ctrailsrt{tag}_"),
        ipc_root: Some(dir.join("iceoryx2")),
    };
    let root = dir.join("iceoryx2").display().to_string();
    let mut serve = Command::new(ctrail)
        .args([
            "serve",
            "--poll",
            mode,
            "--deadline",
            "60",
            "--exit-when-idle",
            "30",
        ])
        .args(["--ipc-prefix", &ipc.ipc_prefix, "--ipc-root", &root])
        .stdout(Stdio::null())
        .spawn()?;
    let result = measure_with(&ipc, messages);
    stop(&mut serve)?;
    let _ = std::fs::remove_dir_all(&dir);
    for entry in std::fs::read_dir("/dev/shm")?.flatten() {
        if entry
            .file_name()
            .to_string_lossy()
            .starts_with(&ipc.ipc_prefix)
        {
            let _ = std::fs::remove_file(entry.path());
        }
    }
    result
}

fn measure_with(ipc: &IpcArgs, messages: usize) -> Res<(Summary, Summary)> {
    let link = Link::open(ipc, "bench-controller")?;
    let publisher = link.observation_publisher()?;
    let plans = link.plan_subscriber()?;
    let start = Instant::now();
    while link.observation_subscribers() == 0 || link.plan_publishers() == 0 {
        if start.elapsed() > HUNG {
            return Err("ctrail serve did not start".into());
        }
        std::thread::sleep(Duration::from_millis(5));
    }
    let mut msg = ObservationMsg::new(EPISODE, &scene(), 0, None)?;
    // The first answer is a search; the repeats are its cached plan.
    let first = ask(&publisher, &plans, msg)?;
    if first.status()? != Status::Planned {
        return Err(format!("the warm-up observation was not planned: {first:?}").into());
    }
    let mut resent = Vec::with_capacity(messages);
    for k in 0..50 + messages {
        msg.timestamp_ns = k as u64 + 1;
        let t = Instant::now();
        let answer = ask(&publisher, &plans, msg)?;
        if k >= 50 {
            resent.push(elapsed_ns(t));
        }
        if answer.status()? != Status::Resent {
            return Err(format!("not a re-sent plan: {answer:?}").into());
        }
    }
    let mut refused = Vec::with_capacity(messages);
    let mut bad = msg;
    bad.reserved[0] = 1;
    for k in 0..50 + messages {
        bad.sequence = k as u64 + 1;
        let t = Instant::now();
        let answer = ask(&publisher, &plans, bad)?;
        if k >= 50 {
            refused.push(elapsed_ns(t));
        }
        if !matches!(answer.status()?, Status::Refused(_)) {
            return Err(format!("not a refusal: {answer:?}").into());
        }
    }
    Ok((summarise(resent), summarise(refused)))
}

/// Publishes `msg` and spins until its answer (the next plan message).
fn ask(
    publisher: &link::ObservationPublisher,
    plans: &PlanSubscriber,
    msg: ObservationMsg,
) -> Res<PlanMsg> {
    let start = Instant::now();
    link::publish(publisher, msg)?;
    loop {
        if let Some(sample) = plans.receive()? {
            let answer = *sample.payload();
            if answer.episode == EPISODE && answer.observation == msg.sequence {
                return Ok(answer);
            }
        }
        if start.elapsed() > HUNG {
            return Err("ctrail serve does not answer".into());
        }
        link::connect(publisher)?;
        std::hint::spin_loop();
    }
}

fn stop(serve: &mut Child) -> Res<()> {
    Command::new("kill")
        .args(["-TERM", &serve.id().to_string()])
        .status()?;
    let status = serve.wait()?;
    if status.success() {
        Ok(())
    } else {
        Err(format!("ctrail serve exited {status}").into())
    }
}

/// The highway scene of the minimal client: the ego and one car ahead.
fn scene() -> Observation {
    let car = |id, x: f32| VehicleObservation {
        id,
        x,
        y: 4.0,
        speed: 25.0,
        lane: 1,
        target_lane: 1,
        target_speed: 25.0,
        ..Default::default()
    };
    let mut obs = Observation {
        road: RoadObservation {
            scenario: Scenario::Highway,
            lanes: 4,
            speed_limit: 30.0,
            length: 10_000.0,
        },
        ego: car(0, 100.0),
        ..Default::default()
    };
    // One neighbour always fits.
    let _ = obs.neighbours.push(car(1, 130.0));
    obs
}
