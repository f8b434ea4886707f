//! Round trip observation → plan between two processes, without planning:
//! an echo process answers each `ObservationMsg` with a `PlanMsg`, over
//! ctrail's iceoryx2 services, and side by side over a Unix domain stream
//! socket carrying the same number of bytes each way. Prints p50 and p99.
//!
//! Fairness: on both transports both processes busy-poll (iceoryx2:
//! `receive()` in a spin loop; socket: non-blocking reads in a spin loop),
//! one message in flight. A third row shows the socket with blocking
//! reads, as most socket code runs. Run on a quiet machine:
//! `cargo bench -p ctrail-ipc --bench roundtrip` (`-- --messages N` for
//! another count; the default is 100 000 per transport).

use ctrail_core::Action;
use ctrail_core::mcts::SelectionRule;
use ctrail_core::observation::Observation;
use ctrail_core::planner::Plan;
use ctrail_ipc::link::{self, IpcArgs, Link};
use ctrail_ipc::{ObservationMsg, PlanMsg};
use std::error::Error;
use std::io::{ErrorKind, Read, Write};
use std::os::unix::net::{UnixListener, UnixStream};
use std::path::{Path, PathBuf};
use std::process::{Child, Command};
use std::time::{Duration, Instant};

type Res<T> = Result<T, Box<dyn Error>>;

const OBS_BYTES: usize = size_of::<ObservationMsg>();
const PLAN_BYTES: usize = size_of::<PlanMsg>();
/// The echo stops when it sees this sequence number.
const STOP: u64 = u64::MAX;
const WARM_UP: u64 = 2_000;

fn main() -> Res<()> {
    let args: Vec<String> = std::env::args().collect();
    let arg = |name: &str| {
        args.iter()
            .position(|a| a == name)
            .and_then(|i| args.get(i + 1))
            .cloned()
    };
    if let (Some(prefix), Some(root)) = (arg("--echo-iceoryx2"), arg("--root")) {
        return echo_iceoryx2(&ipc_args(prefix, root.into()));
    }
    if let Some(path) = arg("--echo-socket") {
        return echo_socket(Path::new(&path), arg("--blocking").is_some());
    }
    let messages: u64 = arg("--messages").map_or(Ok(100_000), |m| m.parse())?;
    let dir = std::env::temp_dir().join(format!("ctrail-roundtrip-{}", std::process::id()));
    std::fs::create_dir_all(&dir)?;
    let prefix = format!("ctrailbench{}_", std::process::id());

    println!(
        "payload  ObservationMsg {OBS_BYTES} bytes out, PlanMsg {PLAN_BYTES} bytes back (the same bytes on every transport)"
    );
    println!(
        "messages {messages} round trips per transport, one in flight, after {WARM_UP} to warm up"
    );
    println!("load     {} (1, 5, 15 min; 2 cores)", load_average());
    let iox = ping_iceoryx2(&ipc_args(prefix.clone(), dir.join("iceoryx2")), messages)?;
    let busy = ping_socket(&dir.join("busy.sock"), messages, false)?;
    let blocking = ping_socket(&dir.join("blocking.sock"), messages, true)?;
    println!();
    println!("transport                                  p50 µs    p99 µs   mean µs");
    for (name, r) in [
        ("iceoryx2 shared memory, busy-poll", &iox),
        ("Unix stream socket, busy-poll", &busy),
        ("Unix stream socket, blocking reads", &blocking),
    ] {
        println!("{name:<40} {:>8.2}  {:>8.2}  {:>8.2}", r.p50, r.p99, r.mean);
    }
    println!();
    println!(
        "ratio    socket / iceoryx2 at p50: {:.1}× (busy-poll), {:.1}× (blocking); at p99: {:.1}×, {:.1}×",
        busy.p50 / iox.p50,
        blocking.p50 / iox.p50,
        busy.p99 / iox.p99,
        blocking.p99 / iox.p99
    );
    println!("load     {} after the runs", load_average());
    let _ = std::fs::remove_dir_all(&dir);
    // Every node is gone; iceoryx2 keeps its management file per prefix,
    // and this prefix is used once.
    for entry in std::fs::read_dir("/dev/shm")?.flatten() {
        if entry.file_name().to_string_lossy().starts_with(&prefix) {
            let _ = std::fs::remove_file(entry.path());
        }
    }
    Ok(())
}

fn ipc_args(prefix: String, root: PathBuf) -> IpcArgs {
    IpcArgs {
        ipc_prefix: prefix,
        ipc_root: Some(root),
    }
}

fn load_average() -> String {
    std::fs::read_to_string("/proc/loadavg")
        .map(|s| s.split_whitespace().take(3).collect::<Vec<_>>().join(" "))
        .unwrap_or_else(|_| "unknown".to_owned())
}

/// Percentiles of round-trip times, µs.
struct Summary {
    p50: f64,
    p99: f64,
    mean: f64,
}

fn summarise(mut ns: Vec<u64>) -> Summary {
    ns.sort_unstable();
    let at = |q: f64| {
        let k = ((ns.len() as f64 - 1.0) * q).round() as usize;
        ns.get(k).copied().unwrap_or(0) as f64 / 1e3
    };
    let mean = ns.iter().sum::<u64>() as f64 / ns.len().max(1) as f64 / 1e3;
    Summary {
        p50: at(0.50),
        p99: at(0.99),
        mean,
    }
}

fn spawn_self(args: &[&str]) -> Res<Child> {
    Ok(Command::new(std::env::current_exe()?).args(args).spawn()?)
}

fn elapsed_ns(t: Instant) -> u64 {
    u64::try_from(t.elapsed().as_nanos()).unwrap_or(u64::MAX)
}

fn observation_msg(sequence: u64) -> ObservationMsg {
    let obs = Observation {
        sequence,
        ..Observation::default()
    };
    ObservationMsg::new(&obs, 0, None)
}

fn plan_msg() -> PlanMsg {
    let plan = Plan {
        cycle: 0,
        observation: 0,
        action: Action::Idle,
        c_t: 1.0,
        rule: SelectionRule::TrustPuct,
        degraded: None,
        prior: [0.2; Action::COUNT],
        root: Default::default(),
        predicted: Default::default(),
        refused_expansions: 0,
        simulations: 0,
    };
    PlanMsg::new(&plan, 0, Duration::ZERO, false)
}

fn ping_iceoryx2(ipc: &IpcArgs, messages: u64) -> Res<Summary> {
    let link = Link::open(ipc, "bench-ping")?;
    let observations = link.observation_publisher()?;
    let plans = link.plan_subscriber()?;
    let root = ipc
        .ipc_root
        .as_ref()
        .map(|p| p.display().to_string())
        .unwrap_or_default();
    let mut echo = spawn_self(&["--echo-iceoryx2", &ipc.ipc_prefix, "--root", &root])?;
    let start = Instant::now();
    while link.observation_subscribers() == 0 || link.plan_publishers() == 0 {
        if start.elapsed() > Duration::from_secs(30) {
            return Err("the echo process did not connect".into());
        }
        std::thread::sleep(Duration::from_millis(1));
    }
    // The first answer may need the echo to see this subscriber: re-send.
    let mut answered = false;
    while !answered {
        link::connect(&observations)?;
        link::publish(&observations, observation_msg(0))?;
        let t = Instant::now();
        while !answered && t.elapsed() < Duration::from_millis(100) {
            if let Some(s) = plans.receive()? {
                answered = s.payload().observation == 0;
            }
        }
        if start.elapsed() > Duration::from_secs(30) {
            return Err("the echo process does not answer".into());
        }
    }
    let mut times = Vec::with_capacity(usize::try_from(messages)?);
    let mut msg = observation_msg(0);
    for k in 1..=WARM_UP + messages {
        let t = Instant::now();
        msg.sequence = k;
        link::publish(&observations, msg)?;
        loop {
            match plans.receive()? {
                Some(s) if s.payload().observation == k => break,
                Some(_) => {}
                None => std::hint::spin_loop(),
            }
        }
        if k > WARM_UP {
            times.push(elapsed_ns(t));
        }
    }
    link::publish(&observations, observation_msg(STOP))?;
    echo.wait()?;
    Ok(summarise(times))
}

fn echo_iceoryx2(ipc: &IpcArgs) -> Res<()> {
    let link = Link::open(ipc, "bench-echo")?;
    let observations = link.observation_subscriber()?;
    let plans = link.plan_publisher()?;
    let mut answer = plan_msg();
    loop {
        match observations.receive()? {
            Some(s) => {
                let sequence = s.payload().sequence;
                drop(s);
                if sequence == STOP {
                    return Ok(());
                }
                answer.observation = sequence;
                link::publish(&plans, answer)?;
            }
            None => std::hint::spin_loop(),
        }
    }
}

/// Reads exactly `buf.len()` bytes, spinning on `WouldBlock` when the
/// socket is non-blocking.
fn read_full(stream: &mut UnixStream, buf: &mut [u8]) -> Res<()> {
    let mut filled = 0;
    while let Some(rest) = buf.get_mut(filled..).filter(|r| !r.is_empty()) {
        match stream.read(rest) {
            Ok(0) => return Err("the peer closed the socket".into()),
            Ok(n) => filled += n,
            Err(e) if e.kind() == ErrorKind::WouldBlock => std::hint::spin_loop(),
            Err(e) if e.kind() == ErrorKind::Interrupted => {}
            Err(e) => return Err(e.into()),
        }
    }
    Ok(())
}

fn sequence_of(buf: &[u8]) -> u64 {
    let mut bytes = [0u8; 8];
    if let Some(head) = buf.get(..8) {
        bytes.copy_from_slice(head);
    }
    u64::from_le_bytes(bytes)
}

fn ping_socket(path: &Path, messages: u64, blocking: bool) -> Res<Summary> {
    let _ = std::fs::remove_file(path);
    let listener = UnixListener::bind(path)?;
    let path_text = path.display().to_string();
    let mut args = vec!["--echo-socket", path_text.as_str()];
    if blocking {
        args.extend(["--blocking", "yes"]);
    }
    let mut echo = spawn_self(&args)?;
    let (mut stream, _) = listener.accept()?;
    stream.set_nonblocking(!blocking)?;
    let mut out = [0u8; OBS_BYTES];
    let mut back = [0u8; PLAN_BYTES];
    let mut times = Vec::with_capacity(usize::try_from(messages)?);
    for k in 0..WARM_UP + messages {
        let t = Instant::now();
        if let Some(head) = out.get_mut(..8) {
            head.copy_from_slice(&k.to_le_bytes());
        }
        write_all(&mut stream, &out)?;
        read_full(&mut stream, &mut back)?;
        if sequence_of(&back) != k {
            return Err("the echo answered out of order".into());
        }
        if k >= WARM_UP {
            times.push(elapsed_ns(t));
        }
    }
    if let Some(head) = out.get_mut(..8) {
        head.copy_from_slice(&STOP.to_le_bytes());
    }
    write_all(&mut stream, &out)?;
    echo.wait()?;
    let _ = std::fs::remove_file(path);
    Ok(summarise(times))
}

/// Writes all of `buf`, spinning on `WouldBlock`.
fn write_all(stream: &mut UnixStream, mut buf: &[u8]) -> Res<()> {
    while !buf.is_empty() {
        match stream.write(buf) {
            Ok(n) => buf = buf.get(n..).unwrap_or_default(),
            Err(e) if e.kind() == ErrorKind::WouldBlock => std::hint::spin_loop(),
            Err(e) if e.kind() == ErrorKind::Interrupted => {}
            Err(e) => return Err(e.into()),
        }
    }
    Ok(())
}

fn echo_socket(path: &Path, blocking: bool) -> Res<()> {
    let mut stream = UnixStream::connect(path)?;
    stream.set_nonblocking(!blocking)?;
    let mut obs = [0u8; OBS_BYTES];
    let mut answer = [0u8; PLAN_BYTES];
    loop {
        read_full(&mut stream, &mut obs)?;
        let sequence = sequence_of(&obs);
        if sequence == STOP {
            return Ok(());
        }
        if let Some(head) = answer.get_mut(..8) {
            head.copy_from_slice(&sequence.to_le_bytes());
        }
        write_all(&mut stream, &answer)?;
    }
}
