//! # ctrail-core
//!
//! The `#![no_std]`, allocation-free core of C-TRAIL: the vocabulary, the
//! kinematic relation oracle, the LLM-reply parser, trust (commonsense,
//! kinematic, gate, update), the Dirichlet trust policy, the search's
//! selection rules, the RSS safety distances and the evaluation metrics.
//! Every equation is the one of `SPEC.md`, cited as `SPEC §N` where it is
//! implemented.
//!
//! Rules the whole crate keeps:
//! - no heap, no `unsafe`, no panic on any input: bad input is a typed
//!   error (`enum` with `Display`), and capacities are const generics or
//!   constants with their memory cost documented;
//! - every float function goes through [`math`] (`libm`, or `micromath`
//!   with the feature of that name), so a seeded run is bit-for-bit the same
//!   on every platform;
//! - units are SI (m, m/s, m/s², rad, s) unless a type says otherwise.
#![cfg_attr(not(test), no_std)]
#![forbid(unsafe_code)]
#![deny(missing_docs)]

pub mod config;
pub mod math;
pub mod mcts;
pub mod metrics;
pub mod observation;
pub mod parse;
pub mod planner;
pub mod policy;
pub mod relation;
pub mod rng;
pub mod rss;
pub mod shield;
pub mod sim;
pub mod trust;
pub mod validate;
pub mod vocab;

pub use config::Config;
pub use vocab::{Action, ActionSet, Relation, VehicleId};
