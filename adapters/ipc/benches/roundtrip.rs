//! Round trip observation → plan between two processes, without planning:
//! an echo process answers each `ObservationMsg` with a `PlanMsg`, over
//! ctrail's iceoryx2 services, and side by side over a Unix domain stream
//! socket carrying the same number of bytes each way. Prints p50 and p99.
//!
//! Fairness: on both transports both processes busy-poll (iceoryx2:
//! `receive()` in a spin loop; socket: non-blocking reads in a spin loop),
//! one message in flight, neither pinned to a core. A third row shows the
//! socket with blocking reads, as most socket code runs; it depends on the
//! load more than the others (on an idle 2-vCPU guest a blocked reader's
//! vCPU halts and is woken through the host: tens of µs; on a busy one a
//! few µs).
//!
//! Three floors follow, to tell iceoryx2's cost from the machine's:
//! iceoryx2 with an 8-byte `u64` each way (same quality of service as
//! ctrail's services), iceoryx2 with both ends in one thread (its own
//! instructions, no cross-core traffic at all), and two threads handing
//! one cache line back and forth (no library: the hardware's floor). On
//! the 2-vCPU KVM guest of this project they were 1.3–1.6 µs, 0.48–0.54
//! µs and 0.27–0.30 µs, while ctrail's payloads took 1.4–1.5 µs: the
//! payload size costs nothing measurable (zero copy), and iceoryx2's own
//! instructions (about 5 000 per round trip, by callgrind) already exceed a
//! tenth of the busy-polling socket's 4.2–4.5 µs. The rest is cache lines
//! crossing cores: loaning reclaims chunks the peer released, sending
//! pushes into the queue the peer polls, receiving reads the queue, the
//! chunk and returns it. Tightening the services (at most 2 publishers,
//! subscribers and nodes, one loan) saves about 20 ns per round trip alone
//! in a thread and nothing measurable between processes; writing the
//! payload in place instead of `write_payload` and pinning the two
//! processes to the two cores made no difference either.
//!
//! Run on a quiet machine: `cargo bench -p ctrail-ipc --bench roundtrip`
//! (`-- --messages N` for another count; the default is 100 000 per row).
//! Busy-polling needs both cores: the load average is printed before and
//! after.

mod common;

use common::{Summary, arg, elapsed_ns, load_average, summarise};
use core::sync::atomic::{AtomicU64, Ordering};
use ctrail_core::Action;
use ctrail_core::mcts::SelectionRule;
use ctrail_core::observation::Observation;
use ctrail_core::planner::Plan;
use ctrail_ipc::link::{self, IpcArgs, Link};
use ctrail_ipc::{ObservationMsg, PlanMsg};
use iceoryx2::config::Config;
use iceoryx2::node::{Node, NodeBuilder};
use iceoryx2::port::update_connections::UpdateConnections;
use iceoryx2::prelude::{
    FileName, LogLevel, PortFactory as _, SemanticString, ServiceName, set_log_level_from_env_or,
};
use iceoryx2::service::port_factory::publish_subscribe::PortFactory;
use std::error::Error;
use std::io::{ErrorKind, Read, Write};
use std::os::unix::net::{UnixListener, UnixStream};
use std::path::{Path, PathBuf};
use std::process::{Child, Command};
use std::sync::Arc;
use std::time::{Duration, Instant};

type Res<T> = Result<T, Box<dyn Error>>;

const OBS_BYTES: usize = size_of::<ObservationMsg>();
const PLAN_BYTES: usize = size_of::<PlanMsg>();
/// The echo stops when it sees this sequence number.
const STOP: u64 = u64::MAX;
const WARM_UP: u64 = 2_000;

fn main() -> Res<()> {
    if let (Some(prefix), Some(root)) = (arg("--echo-iceoryx2"), arg("--root")) {
        return echo_iceoryx2(&ipc_args(prefix, root.into()));
    }
    if let (Some(prefix), Some(root)) = (arg("--echo-tiny"), arg("--root")) {
        return echo_tiny(&ipc_args(prefix, root.into()));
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
    let tiny = ping_tiny(&ipc_args(prefix.clone(), dir.join("iceoryx2")), messages)?;
    let solo = solo_tiny(&ipc_args(prefix.clone(), dir.join("solo")), messages)?;
    let threads = ping_threads(messages)?;
    println!();
    println!("transport                                  p50 µs    p99 µs   mean µs");
    for (name, r) in [
        ("iceoryx2 shared memory, busy-poll", &iox),
        ("Unix stream socket, busy-poll", &busy),
        ("Unix stream socket, blocking reads", &blocking),
    ] {
        println!("{name:<40} {:>8.2}  {:>8.2}  {:>8.2}", r.p50, r.p99, r.mean);
    }
    println!("floors, not ctrail's payload:");
    for (name, r) in [
        ("iceoryx2, an 8-byte u64 each way", &tiny),
        ("iceoryx2, 8 bytes, both ends one thread", &solo),
        ("two threads, one cache line each way", &threads),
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

fn spawn_self(args: &[&str]) -> Res<Child> {
    Ok(Command::new(std::env::current_exe()?).args(args).spawn()?)
}

fn observation_msg(sequence: u64) -> Res<ObservationMsg> {
    let obs = Observation {
        sequence,
        ..Observation::default()
    };
    Ok(ObservationMsg::new(1, &obs, 0, None)?)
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
        shield: None,
    };
    PlanMsg::planned(1, &plan, 0, Duration::ZERO, false)
}

fn ping_iceoryx2(ipc: &IpcArgs, messages: u64) -> Res<Summary> {
    let link = Link::open(ipc, "bench-ping")?;
    let observations = link.observation_publisher()?;
    let plans = link.plan_subscriber()?;
    let mut echo = spawn_echo("--echo-iceoryx2", ipc)?;
    let start = Instant::now();
    while link.observation_subscribers() == 0 || link.plan_publishers() == 0 {
        if start.elapsed() > Duration::from_secs(30) {
            return Err("the echo process did not connect".into());
        }
        std::thread::sleep(Duration::from_millis(1));
    }
    let mut msg = observation_msg(0)?;
    let times = ping_loop(
        messages,
        || link::connect(&observations).map_err(Into::into),
        |k| {
            msg.sequence = k;
            link::publish(&observations, msg)?;
            Ok(())
        },
        || Ok(plans.receive()?.map(|s| s.payload().observation)),
    )?;
    link::publish(&observations, observation_msg(STOP)?)?;
    echo.wait()?;
    Ok(summarise(times))
}

fn echo_iceoryx2(ipc: &IpcArgs) -> Res<()> {
    let link = Link::open(ipc, "bench-echo")?;
    let observations = link.observation_subscriber()?;
    let plans = link.plan_publisher()?;
    let mut answer = plan_msg();
    echo_loop(
        || Ok(observations.receive()?.map(|s| s.payload().sequence)),
        |sequence| {
            answer.observation = sequence;
            link::publish(&plans, answer)?;
            Ok(())
        },
    )
}

fn spawn_echo(flag: &str, ipc: &IpcArgs) -> Res<Child> {
    let root = ipc
        .ipc_root
        .as_ref()
        .map(|p| p.display().to_string())
        .unwrap_or_default();
    spawn_self(&[flag, &ipc.ipc_prefix, "--root", &root])
}

/// The ping side of an iceoryx2 row: `send` publishes sequence `k`,
/// `receive` returns the sequence an answer carries, if one is waiting.
/// Until the echo has answered once, `connect` runs and the first
/// message is re-sent (it may have gone out before the echo's subscriber
/// was seen).
fn ping_loop(
    messages: u64,
    mut connect: impl FnMut() -> Res<()>,
    mut send: impl FnMut(u64) -> Res<()>,
    mut receive: impl FnMut() -> Res<Option<u64>>,
) -> Res<Vec<u64>> {
    let start = Instant::now();
    let mut answered = false;
    while !answered {
        connect()?;
        send(0)?;
        let t = Instant::now();
        while !answered && t.elapsed() < Duration::from_millis(100) {
            answered = receive()? == Some(0);
        }
        if start.elapsed() > Duration::from_secs(30) {
            return Err("the echo process does not answer".into());
        }
    }
    let mut times = Vec::with_capacity(usize::try_from(messages)?);
    for k in 1..=WARM_UP + messages {
        let t = Instant::now();
        send(k)?;
        loop {
            match receive()? {
                Some(s) if s == k => break,
                Some(_) => {}
                None => std::hint::spin_loop(),
            }
        }
        if k > WARM_UP {
            times.push(elapsed_ns(t));
        }
    }
    Ok(times)
}

/// The echo side of an iceoryx2 row: answers every sequence until
/// [`STOP`].
fn echo_loop(
    mut receive: impl FnMut() -> Res<Option<u64>>,
    mut answer: impl FnMut(u64) -> Res<()>,
) -> Res<()> {
    loop {
        match receive()? {
            Some(STOP) => return Ok(()),
            Some(sequence) => answer(sequence)?,
            None => std::hint::spin_loop(),
        }
    }
}

/// Both directions of the tiny-payload row: a bare `u64` sequence number,
/// with ctrail's quality of service.
struct TinyServices {
    node: Node<link::Service>,
    out: PortFactory<link::Service, u64, ()>,
    back: PortFactory<link::Service, u64, ()>,
}

fn tiny_services(ipc: &IpcArgs) -> Res<TinyServices> {
    set_log_level_from_env_or(LogLevel::Error);
    let mut config = Config::global_config().clone();
    config.global.prefix = FileName::new(ipc.ipc_prefix.as_bytes())?;
    if let Some(root) = &ipc.ipc_root {
        let text = format!("{}/", root.display());
        config
            .global
            .set_root_path(&iceoryx2::prelude::Path::new(text.as_bytes())?);
    }
    let node = NodeBuilder::new()
        .config(&config)
        .create::<link::Service>()?;
    let service = |name: &str| -> Res<PortFactory<link::Service, u64, ()>> {
        Ok(node
            .service_builder(&ServiceName::new(name)?)
            .publish_subscribe::<u64>()
            .history_size(link::HISTORY)
            .subscriber_max_buffer_size(link::BUFFER)
            .open_or_create()?)
    };
    let out = service("ctrail-bench/tiny-out")?;
    let back = service("ctrail-bench/tiny-back")?;
    Ok(TinyServices { node, out, back })
}

fn ping_tiny(ipc: &IpcArgs, messages: u64) -> Res<Summary> {
    let tiny = tiny_services(ipc)?;
    let out = tiny.out.publisher_builder().create()?;
    let back = tiny.back.subscriber_builder().create()?;
    let mut echo = spawn_echo("--echo-tiny", ipc)?;
    let start = Instant::now();
    while tiny.out.dynamic_config().number_of_subscribers() == 0
        || tiny.back.dynamic_config().number_of_publishers() == 0
    {
        if start.elapsed() > Duration::from_secs(30) {
            return Err("the echo process did not connect".into());
        }
        std::thread::sleep(Duration::from_millis(1));
    }
    let times = ping_loop(
        messages,
        || Ok(out.update_connections()?),
        |k| {
            out.loan_uninit()?.write_payload(k).send()?;
            Ok(())
        },
        || Ok(back.receive()?.map(|s| *s.payload())),
    )?;
    out.loan_uninit()?.write_payload(STOP).send()?;
    echo.wait()?;
    drop(tiny.node);
    Ok(summarise(times))
}

fn echo_tiny(ipc: &IpcArgs) -> Res<()> {
    let tiny = tiny_services(ipc)?;
    let out = tiny.out.subscriber_builder().create()?;
    let back = tiny.back.publisher_builder().create()?;
    echo_loop(
        || Ok(out.receive()?.map(|s| *s.payload())),
        |sequence| {
            back.loan_uninit()?.write_payload(sequence).send()?;
            Ok(())
        },
    )
}

/// iceoryx2's own cost without any cross-core traffic: one thread
/// publishes, receives, answers and receives the answer, on the
/// tiny-payload services.
fn solo_tiny(ipc: &IpcArgs, messages: u64) -> Res<Summary> {
    let tiny = tiny_services(ipc)?;
    let (out, out_sub) = (
        tiny.out.publisher_builder().create()?,
        tiny.out.subscriber_builder().create()?,
    );
    let (back, back_sub) = (
        tiny.back.publisher_builder().create()?,
        tiny.back.subscriber_builder().create()?,
    );
    let mut times = Vec::with_capacity(usize::try_from(messages)?);
    for k in 1..=WARM_UP + messages {
        let t = Instant::now();
        out.loan_uninit()?.write_payload(k).send()?;
        let seen = out_sub.receive()?.map(|s| *s.payload());
        back.loan_uninit()?
            .write_payload(seen.unwrap_or(0))
            .send()?;
        if back_sub.receive()?.map(|s| *s.payload()) != Some(k) {
            return Err("a sample went missing within one thread".into());
        }
        if k > WARM_UP {
            times.push(elapsed_ns(t));
        }
    }
    Ok(summarise(times))
}

/// One cache line, aligned so that the two flags never share one.
#[repr(align(64))]
struct Line(AtomicU64);

/// The hardware's floor: two threads of this process hand a sequence
/// number back and forth through one cache line each way, spinning.
fn ping_threads(messages: u64) -> Res<Summary> {
    let lines = Arc::new([Line(AtomicU64::new(0)), Line(AtomicU64::new(0))]);
    let theirs = Arc::clone(&lines);
    let echo = std::thread::spawn(move || {
        let [ping, pong] = &*theirs;
        let mut last = 0;
        while last != STOP {
            let k = ping.0.load(Ordering::Acquire);
            if k == last {
                std::hint::spin_loop();
            } else {
                last = k;
                pong.0.store(k, Ordering::Release);
            }
        }
    });
    let [ping, pong] = &*lines;
    let mut times = Vec::with_capacity(usize::try_from(messages)?);
    for k in 1..=WARM_UP + messages {
        let t = Instant::now();
        ping.0.store(k, Ordering::Release);
        while pong.0.load(Ordering::Acquire) != k {
            std::hint::spin_loop();
        }
        if k > WARM_UP {
            times.push(elapsed_ns(t));
        }
    }
    ping.0.store(STOP, Ordering::Release);
    echo.join().map_err(|_| "the echo thread panicked")?;
    Ok(summarise(times))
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
