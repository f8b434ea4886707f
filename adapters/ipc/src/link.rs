//! The iceoryx2 set-up both processes share, so that the planner and the
//! controller cannot disagree on it: the file prefix and root folder, the
//! log level, dead-node clean-up, and the two services with one set of
//! quality-of-service settings.
//!
//! Services: [`OBSERVATION_SERVICE`] (controller → planner) carries
//! [`ObservationMsg`], [`PLAN_SERVICE`] (planner → controller) carries
//! [`PlanMsg`]. Both keep a history of one sample, so a planner that
//! (re)starts mid-episode is handed the latest observation and answers it
//! at once; readers must therefore tell messages apart by episode id and
//! sequence number (a new plan subscriber is first handed the last plan
//! sent, which may answer another controller's episode).

use crate::msg::{ObservationMsg, PlanMsg};
use core::fmt;
use core::time::Duration;
use iceoryx2::config::Config;
use iceoryx2::node::{Node, NodeBuilder};
use iceoryx2::port::publisher::Publisher;
use iceoryx2::port::subscriber::Subscriber;
use iceoryx2::port::update_connections::UpdateConnections;
use iceoryx2::prelude::{
    FileName, LogLevel, NodeName, Path, PortFactory as _, SemanticString, ServiceName,
    SignalHandlingMode, ZeroCopySend, set_log_level_from_env_or,
};
use iceoryx2::service::ipc;
use iceoryx2::service::port_factory::publish_subscribe::PortFactory;
use iceoryx2_bb_posix::signal::{NonFatalFetchableSignal, SignalHandler};
use std::path::PathBuf;
use std::str::FromStr;

/// The service observations travel on.
pub const OBSERVATION_SERVICE: &str = "ctrail/observation";
/// The service plans travel on.
pub const PLAN_SERVICE: &str = "ctrail/plan";
/// The default prefix of ctrail's iceoryx2 files (`/dev/shm/ctrail_…`).
pub const DEFAULT_PREFIX: &str = "ctrail_";
/// Samples a late subscriber is handed on connecting.
pub const HISTORY: usize = 1;
/// Samples a subscriber buffers; when full the oldest is dropped (a
/// reader wants the newest observation or plan, not a backlog).
pub const BUFFER: usize = 2;

/// The iceoryx2 service variant: processes on one machine.
pub type Service = ipc::Service;
/// Publishes observations.
pub type ObservationPublisher = Publisher<Service, ObservationMsg, ()>;
/// Receives observations.
pub type ObservationSubscriber = Subscriber<Service, ObservationMsg, ()>;
/// Publishes plans.
pub type PlanPublisher = Publisher<Service, PlanMsg, ()>;
/// Receives plans.
pub type PlanSubscriber = Subscriber<Service, PlanMsg, ()>;

/// Where the processes meet: both must give the same values.
#[derive(Clone, Debug, PartialEq, Eq, clap::Args)]
pub struct IpcArgs {
    /// Prefix of every iceoryx2 file this process creates (in /dev/shm and
    /// the root folder); planner and controller must give the same one.
    #[arg(long, default_value = DEFAULT_PREFIX)]
    pub ipc_prefix: String,
    /// Folder of iceoryx2's node and service records [default: iceoryx2's
    /// own, /tmp/iceoryx2/].
    #[arg(long)]
    pub ipc_root: Option<PathBuf>,
}

impl Default for IpcArgs {
    fn default() -> Self {
        IpcArgs {
            ipc_prefix: DEFAULT_PREFIX.to_owned(),
            ipc_root: None,
        }
    }
}

/// Why an IPC operation failed. iceoryx2's own error is kept as text.
#[derive(Clone, Debug, PartialEq, Eq)]
pub enum IpcError {
    /// The prefix, root folder, node or service name is not valid for
    /// iceoryx2.
    Config(String),
    /// The node could not be created.
    Node(String),
    /// A service could not be opened or created (e.g. another build's
    /// payload type under the same name: `IncompatibleTypes`).
    Service(String),
    /// A publisher or subscriber could not be created.
    Port(String),
    /// A sample could not be loaned or sent.
    Send(String),
    /// A sample could not be received.
    Receive(String),
}

impl fmt::Display for IpcError {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        match self {
            IpcError::Config(e) => write!(f, "iceoryx2 configuration: {e}"),
            IpcError::Node(e) => write!(f, "iceoryx2 node: {e}"),
            IpcError::Service(e) => write!(f, "iceoryx2 service: {e}"),
            IpcError::Port(e) => write!(f, "iceoryx2 port: {e}"),
            IpcError::Send(e) => write!(f, "sending: {e}"),
            IpcError::Receive(e) => write!(f, "receiving: {e}"),
        }
    }
}

impl std::error::Error for IpcError {}

/// How a loop waits between looks at a service (`--poll busy|sleep:MS`).
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Poll {
    /// Look again at once: the lowest latency (a round trip in
    /// microseconds), at the price of a core kept busy.
    Busy,
    /// Sleep this long between looks: an answer waits up to one period
    /// (and the scheduler's wake-up) before the loop sees its question.
    Sleep(Duration),
}

impl Default for Poll {
    fn default() -> Self {
        Poll::Sleep(Duration::from_millis(1))
    }
}

impl FromStr for Poll {
    type Err = String;

    /// `busy`, or `sleep:MS` with MS a number of milliseconds in
    /// `(0, 1000]` (fractions allowed: `sleep:0.2`).
    fn from_str(text: &str) -> Result<Poll, String> {
        if text == "busy" {
            return Ok(Poll::Busy);
        }
        let bad = || format!("`{text}`: give busy or sleep:MS (0 < MS <= 1000, e.g. sleep:1)");
        let ms: f64 = text
            .strip_prefix("sleep:")
            .and_then(|ms| ms.parse().ok())
            .ok_or_else(bad)?;
        if ms > 0.0 && ms <= 1000.0 {
            Ok(Poll::Sleep(Duration::from_secs_f64(ms / 1e3)))
        } else {
            Err(bad())
        }
    }
}

impl fmt::Display for Poll {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        match self {
            Poll::Busy => f.write_str("busy"),
            Poll::Sleep(d) => write!(f, "sleep:{}", d.as_secs_f64() * 1e3),
        }
    }
}

/// The process was asked to stop.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Stop {
    /// SIGINT (Ctrl-C).
    Interrupt,
    /// SIGTERM.
    Terminate,
}

impl fmt::Display for Stop {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        f.write_str(match self {
            Stop::Interrupt => "SIGINT",
            Stop::Terminate => "SIGTERM",
        })
    }
}

/// One process's node and the two services.
pub struct Link {
    node: Node<Service>,
    observations: PortFactory<Service, ObservationMsg, ()>,
    plans: PortFactory<Service, PlanMsg, ()>,
    cleaned_at_start: u64,
}

impl Link {
    /// Creates the node `name` under `args`, first removing what dead
    /// nodes left behind (their shared memory, their ports in the
    /// services), then opens or creates both services. iceoryx2's own log
    /// is quiet unless `IOX2_LOG_LEVEL` says otherwise.
    ///
    /// # Errors
    /// An invalid prefix, root or name; a node or service iceoryx2 refuses.
    pub fn open(args: &IpcArgs, name: &str) -> Result<Link, IpcError> {
        set_log_level_from_env_or(LogLevel::Error);
        let mut config = Config::global_config().clone();
        config.global.prefix = FileName::new(args.ipc_prefix.as_bytes())
            .map_err(|e| IpcError::Config(format!("prefix `{}`: {e:?}", args.ipc_prefix)))?;
        if let Some(root) = &args.ipc_root {
            let mut text = root.to_string_lossy().into_owned();
            if !text.ends_with('/') {
                text.push('/');
            }
            let path = Path::new(text.as_bytes())
                .map_err(|e| IpcError::Config(format!("root `{text}`: {e:?}")))?;
            config.global.set_root_path(&path);
        }
        // Cleaned explicitly below, to report how many were removed.
        config.global.node.cleanup_dead_nodes_on_creation = false;
        let node_name = NodeName::new(name)
            .map_err(|e| IpcError::Config(format!("node name `{name}`: {e:?}")))?;
        let node = NodeBuilder::new()
            .name(&node_name)
            .config(&config)
            .signal_handling_mode(SignalHandlingMode::HandleTerminationRequests)
            .create::<Service>()
            .map_err(|e| IpcError::Node(format!("{e:?}")))?;
        // iceoryx2 installs its SIGINT/SIGTERM handler on first use: use
        // it now, so a signal from here on is recorded for `wait`, not
        // fatal.
        let _ = SignalHandler::last_signal();
        let cleaned_at_start = node.try_cleanup_dead_nodes().cleanups;
        let observations = open_service::<ObservationMsg>(&node, OBSERVATION_SERVICE)?;
        let plans = open_service::<PlanMsg>(&node, PLAN_SERVICE)?;
        Ok(Link {
            node,
            observations,
            plans,
            cleaned_at_start,
        })
    }

    /// Dead nodes whose resources [`Link::open`] removed.
    #[must_use]
    pub fn cleaned_at_start(&self) -> u64 {
        self.cleaned_at_start
    }

    /// Removes what dead nodes left behind (a killed peer's ports stay
    /// registered until someone does); returns how many were removed.
    pub fn cleanup_dead_nodes(&self) -> u64 {
        self.node.try_cleanup_dead_nodes().cleanups
    }

    /// Sleeps `dt`, or returns why the process must stop.
    ///
    /// # Errors
    /// SIGINT or SIGTERM arrived since the last call (before or during the
    /// sleep).
    pub fn wait(&self, dt: Duration) -> Result<(), Stop> {
        // Not `Node::wait`: it reports either signal as the same failure.
        // The node's signal handler (installed when it was created)
        // records which one came.
        std::thread::sleep(dt);
        stop_requested()
    }

    /// Waits as `poll` says before the next look, or returns why the
    /// process must stop.
    ///
    /// # Errors
    /// SIGINT or SIGTERM arrived since the last call.
    pub fn pause(&self, poll: Poll) -> Result<(), Stop> {
        match poll {
            Poll::Sleep(dt) => self.wait(dt),
            Poll::Busy => {
                std::hint::spin_loop();
                stop_requested()
            }
        }
    }

    /// Publishers connected to the observation service (controllers).
    #[must_use]
    pub fn observation_publishers(&self) -> usize {
        self.observations.dynamic_config().number_of_publishers()
    }

    /// Subscribers connected to the observation service (planners).
    #[must_use]
    pub fn observation_subscribers(&self) -> usize {
        self.observations.dynamic_config().number_of_subscribers()
    }

    /// Publishers connected to the plan service (planners).
    #[must_use]
    pub fn plan_publishers(&self) -> usize {
        self.plans.dynamic_config().number_of_publishers()
    }

    /// A publisher of observations.
    ///
    /// # Errors
    /// iceoryx2 refuses the port (e.g. too many publishers).
    pub fn observation_publisher(&self) -> Result<ObservationPublisher, IpcError> {
        self.observations
            .publisher_builder()
            .create()
            .map_err(|e| IpcError::Port(format!("{OBSERVATION_SERVICE} publisher: {e:?}")))
    }

    /// A subscriber of observations.
    ///
    /// # Errors
    /// iceoryx2 refuses the port.
    pub fn observation_subscriber(&self) -> Result<ObservationSubscriber, IpcError> {
        self.observations
            .subscriber_builder()
            .create()
            .map_err(|e| IpcError::Port(format!("{OBSERVATION_SERVICE} subscriber: {e:?}")))
    }

    /// A publisher of plans.
    ///
    /// # Errors
    /// iceoryx2 refuses the port.
    pub fn plan_publisher(&self) -> Result<PlanPublisher, IpcError> {
        self.plans
            .publisher_builder()
            .create()
            .map_err(|e| IpcError::Port(format!("{PLAN_SERVICE} publisher: {e:?}")))
    }

    /// A subscriber of plans.
    ///
    /// # Errors
    /// iceoryx2 refuses the port.
    pub fn plan_subscriber(&self) -> Result<PlanSubscriber, IpcError> {
        self.plans
            .subscriber_builder()
            .create()
            .map_err(|e| IpcError::Port(format!("{PLAN_SERVICE} subscriber: {e:?}")))
    }
}

/// Whether SIGINT or SIGTERM arrived since the last look.
fn stop_requested() -> Result<(), Stop> {
    match SignalHandler::last_signal() {
        Some(NonFatalFetchableSignal::Interrupt) => Err(Stop::Interrupt),
        Some(NonFatalFetchableSignal::Terminate) => Err(Stop::Terminate),
        _ => Ok(()),
    }
}

fn open_service<T: fmt::Debug + ZeroCopySend + 'static>(
    node: &Node<Service>,
    name: &str,
) -> Result<PortFactory<Service, T, ()>, IpcError> {
    let service_name = ServiceName::new(name)
        .map_err(|e| IpcError::Config(format!("service name `{name}`: {e:?}")))?;
    node.service_builder(&service_name)
        .publish_subscribe::<T>()
        .history_size(HISTORY)
        .subscriber_max_buffer_size(BUFFER)
        .open_or_create()
        .map_err(|e| IpcError::Service(format!("{name}: {e:?}")))
}

/// Writes `value` into a loaned sample and sends it; returns how many
/// subscribers it reached.
///
/// # Errors
/// No sample could be loaned, or sending failed.
pub fn publish<T: fmt::Debug + ZeroCopySend + 'static>(
    publisher: &Publisher<Service, T, ()>,
    value: T,
) -> Result<usize, IpcError> {
    publisher
        .loan_uninit()
        .map_err(|e| IpcError::Send(format!("loan: {e:?}")))?
        .write_payload(value)
        .send()
        .map_err(|e| IpcError::Send(format!("{e:?}")))
}

/// Connects subscribers that arrived since the last send (and hands them
/// the history) without sending anything.
///
/// # Errors
/// iceoryx2 could not update its connections.
pub fn connect<T: fmt::Debug + ZeroCopySend + 'static>(
    publisher: &Publisher<Service, T, ()>,
) -> Result<(), IpcError> {
    publisher
        .update_connections()
        .map_err(|e| IpcError::Send(format!("connecting: {e:?}")))
}

/// Every sample waiting, oldest first, copied out of shared memory (each
/// sample is released at once, so the subscriber never runs out of
/// borrows).
///
/// # Errors
/// iceoryx2 could not receive.
pub fn drain<T: fmt::Debug + ZeroCopySend + Copy + 'static>(
    subscriber: &Subscriber<Service, T, ()>,
    mut each: impl FnMut(T),
) -> Result<usize, IpcError> {
    let mut n = 0;
    while let Some(sample) = subscriber
        .receive()
        .map_err(|e| IpcError::Receive(format!("{e:?}")))?
    {
        each(*sample.payload());
        n += 1;
    }
    Ok(n)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn poll_modes_parse_and_print_back() {
        assert_eq!("busy".parse(), Ok(Poll::Busy));
        assert_eq!("sleep:1".parse(), Ok(Poll::Sleep(Duration::from_millis(1))));
        assert_eq!(
            "sleep:0.25".parse(),
            Ok(Poll::Sleep(Duration::from_micros(250)))
        );
        for bad in [
            "",
            "sleep",
            "sleep:",
            "sleep:0",
            "sleep:-1",
            "sleep:2000",
            "spin",
            "sleep:NaN",
        ] {
            assert!(bad.parse::<Poll>().is_err(), "{bad}");
        }
        for p in [Poll::Busy, Poll::Sleep(Duration::from_micros(1500))] {
            assert_eq!(p.to_string().parse(), Ok(p));
        }
        assert_eq!(Poll::default().to_string(), "sleep:1");
    }
}
