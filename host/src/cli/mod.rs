//! The user-facing commands of `ctrail`: `run` (the closed loop with an
//! LLM), `replay` (the closed loop on a highD recording), `eval` (the
//! paper's tables re-run), `bridge` (the planner on standard input and
//! output), `serve` (the
//! planner as a process) and `sim` (the compact simulator on its own),
//! with what they share: argument types, errors, the configuration file
//! and the figures.

pub mod bridge;
pub mod config;
pub mod eval;
pub mod eval_figures;
pub mod eval_report;
pub mod figures;
pub mod replay;
pub mod run;
pub mod serve;
pub mod shield_marks;
pub mod sim;

use clap::ValueEnum;
use ctrail_core::config::Profile;
use ctrail_core::observation::Scenario;
use ctrail_host::episode::{EpisodeError, WorldModelSource};
use ctrail_host::llm::LlmFault;
use serde::Deserialize;
use std::fmt;

/// A scenario as the command line and the configuration file name it.
#[derive(Clone, Copy, Debug, PartialEq, Eq, ValueEnum, Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum ScenarioArg {
    /// `highway-v0`: a straight multi-lane road.
    Highway,
    /// `merge-v0`: a highway with an on-ramp.
    Merge,
    /// `roundabout-v0`.
    Roundabout,
    /// `intersection-v0`.
    Intersection,
}

impl From<ScenarioArg> for Scenario {
    fn from(s: ScenarioArg) -> Self {
        match s {
            ScenarioArg::Highway => Scenario::Highway,
            ScenarioArg::Merge => Scenario::Merge,
            ScenarioArg::Roundabout => Scenario::Roundabout,
            ScenarioArg::Intersection => Scenario::Intersection,
        }
    }
}

/// A profile of SPEC §7–§8 as the command line names it.
#[derive(Clone, Copy, Debug, PartialEq, Eq, ValueEnum)]
pub enum ProfileArg {
    /// The default: π the mean of α, no EMA, PUCT's prior blended toward
    /// uniform as trust falls.
    Ctrail,
    /// The paper to the letter: one Dirichlet draw, EMA 0.3, Eq. 7's score.
    Paper,
}

impl From<ProfileArg> for Profile {
    fn from(p: ProfileArg) -> Self {
        match p {
            ProfileArg::Ctrail => Profile::Ctrail,
            ProfileArg::Paper => Profile::Paper,
        }
    }
}

/// The RSS safety shield's switch (SPEC §11).
#[derive(Clone, Copy, Debug, PartialEq, Eq, ValueEnum)]
pub enum ShieldArg {
    /// As the profile (and the file's `[shield] enabled`) says: on under
    /// `ctrail`, off under `paper`.
    Profile,
    /// Veto the root actions that create or worsen an RSS danger.
    On,
    /// Search every action the scene offers (the paper's planner).
    Off,
    /// `ctrail eval` only: every planner cell with the shield on and off.
    Both,
}

impl ShieldArg {
    /// The shield's state where the flag fixes one (`on`, `off`); `None`
    /// where the profile decides (`profile`, and `both`: eval's axis).
    #[must_use]
    pub const fn fixed(self) -> Option<bool> {
        match self {
            ShieldArg::On => Some(true),
            ShieldArg::Off => Some(false),
            ShieldArg::Profile | ShieldArg::Both => None,
        }
    }
}

/// What the planner's search simulates.
#[derive(Clone, Copy, Debug, PartialEq, Eq, ValueEnum, Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum WorldModelArg {
    /// A copy of the simulator's true state (the paper's setting).
    Simulator,
    /// A world rebuilt from the observation alone, as on a vehicle.
    Observation,
}

impl From<WorldModelArg> for WorldModelSource {
    fn from(w: WorldModelArg) -> Self {
        match w {
            WorldModelArg::Simulator => WorldModelSource::Simulator,
            WorldModelArg::Observation => WorldModelSource::Observation,
        }
    }
}

/// Why a command failed; printed as `error: …` with a non-zero exit.
#[derive(Debug)]
pub struct CliError(pub String);

impl fmt::Display for CliError {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        f.write_str(&self.0)
    }
}

impl std::error::Error for CliError {}

impl From<EpisodeError> for CliError {
    fn from(e: EpisodeError) -> Self {
        CliError(format!("the episode stopped: {e}"))
    }
}

impl From<ctrail_core::sim::SimError> for CliError {
    fn from(e: ctrail_core::sim::SimError) -> Self {
        CliError(format!("simulator: {e}"))
    }
}

impl From<LlmFault> for CliError {
    fn from(e: LlmFault) -> Self {
        CliError(format!("LLM back-end: {e}"))
    }
}

/// `scene` with `share` of its NPCs aggressive (the paper's robustness
/// test), or unchanged for `None`.
///
/// # Errors
/// When `share` is not in `[0, 1]`.
pub fn with_aggressive(
    scene: ctrail_core::sim::setup::SceneConfig,
    share: Option<f32>,
) -> Result<ctrail_core::sim::setup::SceneConfig, CliError> {
    match share {
        Some(share) if !(0.0..=1.0).contains(&share) => Err(CliError(format!(
            "the aggressive share must lie in [0, 1], not {share}"
        ))),
        Some(share) => Ok(scene.with_aggressive(share)),
        None => Ok(scene),
    }
}

/// A file or folder of the checkout: under the working folder when it is
/// there (a checkout), else in the checkout this binary was built from.
#[must_use]
pub fn repository_file(relative: &str) -> std::path::PathBuf {
    let here = std::path::PathBuf::from(relative);
    if here.exists() {
        return here;
    }
    std::path::Path::new(env!("CARGO_MANIFEST_DIR"))
        .join("..")
        .join(relative)
}

/// An I/O error with the path it concerns.
pub fn io_error(path: &std::path::Path, e: &std::io::Error) -> CliError {
    CliError(format!("{}: {e}", path.display()))
}

/// The median of `values` (0 for none).
#[must_use]
pub fn median(values: impl IntoIterator<Item = f64>) -> f64 {
    let mut v: Vec<f64> = values.into_iter().filter(|x| x.is_finite()).collect();
    v.sort_by(f64::total_cmp);
    let n = v.len();
    match n {
        0 => 0.0,
        _ if n % 2 == 1 => v.get(n / 2).copied().unwrap_or(0.0),
        _ => {
            let a = v.get(n / 2 - 1).copied().unwrap_or(0.0);
            let b = v.get(n / 2).copied().unwrap_or(0.0);
            (a + b) / 2.0
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn medians() {
        assert_eq!(median([]), 0.0);
        assert_eq!(median([3.0, 1.0, 2.0]), 2.0);
        assert_eq!(median([4.0, 1.0, 2.0, 3.0]), 2.5);
        assert_eq!(median([f64::NAN, 5.0]), 5.0);
    }
}
