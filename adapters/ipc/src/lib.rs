//! # ctrail-ipc
//!
//! What ctrail's planner (`ctrail serve`) and a co-located controller
//! share over iceoryx2's zero-copy shared memory (`docs/ipc.md` is the
//! interface control document):
//!
//! - [`msg`]: the payloads, [`ObservationMsg`] and [`PlanMsg`] —
//!   `#[repr(C)]`, fixed size, plain data — with lossless conversions to
//!   and from the core's `Observation` and `Plan` and typed errors for
//!   bytes that are not valid values;
//! - [`status`]: how a plan message answers its observation (planned,
//!   resent, refused) and the codes of a refusal's reason and field;
//! - [`link`]: the node and service set-up both sides use, so they cannot
//!   disagree on it.
//!
//! iceoryx2 stays out of `ctrail-core`: the core remains `no_std` and
//! knows nothing of processes.
#![deny(missing_docs)]

pub mod link;
pub mod msg;
pub mod status;

pub use link::{IpcArgs, IpcError, Link, Stop};
pub use msg::{MsgError, ObservationMsg, PlanMsg};
pub use status::{Field, Problem, Reason, Refusal, Status, VehicleField};
