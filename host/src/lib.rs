//! # ctrail-host
//!
//! The std side of ctrail: it feeds the no_std core (`ctrail-core`) and
//! carries its output away. It never re-implements a core computation.
//!
//! - [`conform`]: runs the language-neutral conformance fixtures
//!   (`SPEC §10`, `docs/fixtures.md`) against the core.
#![forbid(unsafe_code)]
#![deny(missing_docs)]

pub mod behaviour;
pub mod bridge;
pub mod conform;
pub mod cycle_input;
pub mod dataset;
pub mod episode;
pub mod eval;
pub mod fault;
pub mod llm;
pub mod metrics;
pub mod prompt;
pub mod replay;
pub mod serve;
pub mod synthetic;
