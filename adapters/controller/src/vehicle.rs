//! `ctrail-controller --vehicle-stdio`: the reference controller's vehicle
//! alone — the same scene, the same simulator, no link — stepped over
//! standard input and output, so that a controller written in another
//! language can drive exactly the vehicle this one drives and compare its
//! episode with this one's bit for bit (`adapters/python` does).
//!
//! One JSON object per line. Out first: `{"observation": O}` (sequence 0).
//! Then, for each line in `{"action": A}` (A the SPEC §1 code, 0–4), the
//! step is run as the lock-step controller runs it (the meta-action at
//! frame 0) and out goes `{"reward": r, "crashed": b, "on_road": b,
//! "ends": b, "observation": O}` with the next observation. `O` is the
//! core's `Observation` in its serde form with every `f32` written as the
//! `f64` of the same value, so a reader that parses decimals into doubles
//! (Python, JavaScript) and rounds them to `f32` gets the very bits. A bad
//! line gets `{"error": "…"}` and changes nothing; end of input ends it.

use ctrail_core::Action;
use ctrail_core::observation::Observation;
use ctrail_core::observation::Scenario;
use ctrail_core::sim::planning::observe;
use ctrail_core::sim::setup::{SceneConfig, spawn_scene};
use ctrail_core::sim::{SimError, World};
use serde::Deserialize;
use serde_json::{Value, json};
use std::io::{self, BufRead, Write};

/// Why the vehicle stopped.
#[derive(Debug)]
pub enum VehicleError {
    /// The scene could not be built or stepped.
    Sim(SimError),
    /// Reading or writing a line failed.
    Io(io::Error),
    /// An observation could not be written as JSON.
    Json(serde_json::Error),
}

impl std::fmt::Display for VehicleError {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        match self {
            VehicleError::Sim(e) => write!(f, "simulator: {e}"),
            VehicleError::Io(e) => write!(f, "standard input or output: {e}"),
            VehicleError::Json(e) => write!(f, "JSON: {e}"),
        }
    }
}

impl std::error::Error for VehicleError {}

impl From<SimError> for VehicleError {
    fn from(e: SimError) -> Self {
        VehicleError::Sim(e)
    }
}

impl From<io::Error> for VehicleError {
    fn from(e: io::Error) -> Self {
        VehicleError::Io(e)
    }
}

impl From<serde_json::Error> for VehicleError {
    fn from(e: serde_json::Error) -> Self {
        VehicleError::Json(e)
    }
}

#[derive(Deserialize)]
#[serde(deny_unknown_fields)]
struct Command {
    action: u8,
}

/// `observation` as JSON with every float an `f64` of the same value
/// (serde_json's `Value` holds numbers as `f64`).
fn observation_json(observation: &Observation) -> Result<Value, serde_json::Error> {
    serde_json::to_value(observation)
}

/// Runs the vehicle of `scenario`, `scene` and `seed` over `input` and
/// `output` until the input ends.
///
/// # Errors
/// The scene cannot be built or stepped, or the streams fail.
pub fn run(
    scenario: Scenario,
    scene: &SceneConfig,
    seed: u64,
    input: impl BufRead,
    mut output: impl Write,
) -> Result<(), VehicleError> {
    let mut world: World = spawn_scene(scenario, scene, seed)?;
    let mut sequence = 0u64;
    let first: Observation = observe(&world, sequence)?;
    writeln!(
        output,
        "{}",
        json!({ "observation": observation_json(&first)? })
    )?;
    output.flush()?;
    for line in input.lines() {
        let line = line?;
        let command = serde_json::from_str::<Command>(&line)
            .map_err(|e| e.to_string())
            .and_then(|c| {
                Action::from_index(usize::from(c.action))
                    .ok_or_else(|| format!("unknown action code {}", c.action))
            });
        let reply = match command {
            Ok(action) => {
                let outcome = world.step(action)?;
                sequence += 1;
                let next: Observation = observe(&world, sequence)?;
                json!({
                    "reward": outcome.reward,
                    "crashed": outcome.crashed,
                    "on_road": outcome.on_road,
                    "ends": outcome.ends_episode(),
                    "observation": observation_json(&next)?,
                })
            }
            Err(e) => json!({ "error": e }),
        };
        writeln!(output, "{reply}")?;
        output.flush()?;
    }
    Ok(())
}

#[cfg(test)]
mod tests {
    #![allow(clippy::unwrap_used, clippy::indexing_slicing)]
    use super::*;

    #[test]
    fn floats_go_out_as_the_doubles_of_the_same_value() {
        let mut obs = Observation::default();
        obs.ego.x = 24.03;
        obs.ego.speed = f32::from_bits(0x3F80_0001);
        let v = observation_json(&obs).unwrap();
        for (value, expected) in [
            (&v["ego"]["x"], obs.ego.x),
            (&v["ego"]["speed"], obs.ego.speed),
        ] {
            let text = value.to_string();
            let back: f64 = text.parse().unwrap();
            assert_eq!(back, f64::from(expected), "{text}");
            assert_eq!((back as f32).to_bits(), expected.to_bits());
        }
    }

    #[test]
    fn a_session_steps_the_scene_and_refuses_bad_lines() {
        let input = b"{\"action\": 3}\nnot json\n{\"action\": 9}\n{\"action\": 1}\n";
        let mut out = Vec::new();
        run(
            Scenario::Highway,
            &SceneConfig::SEEN,
            2,
            &input[..],
            &mut out,
        )
        .unwrap();
        let text = String::from_utf8(out).unwrap();
        let raw: Vec<&str> = text.lines().collect();
        let lines: Vec<Value> = raw
            .iter()
            .map(|l| serde_json::from_str(l).unwrap())
            .collect();
        assert_eq!(lines.len(), 5);
        assert_eq!(lines[0]["observation"]["sequence"], 0);
        assert_eq!(lines[1]["observation"]["sequence"], 1);
        assert!(lines[2]["error"].is_string());
        assert_eq!(lines[3]["error"], "unknown action code 9");
        assert_eq!(lines[4]["observation"]["sequence"], 2);
        // The same as stepping the scene here (compared as text: serde_json's
        // own parser is not correctly rounded, Python's and Rust's `parse`
        // are).
        let mut world: World = spawn_scene(Scenario::Highway, &SceneConfig::SEEN, 2).unwrap();
        world.step(Action::Faster).unwrap();
        let outcome = world.step(Action::Idle).unwrap();
        let obs: Observation = observe(&world, 2).unwrap();
        let expected = json!({
            "reward": outcome.reward,
            "crashed": outcome.crashed,
            "on_road": outcome.on_road,
            "ends": outcome.ends_episode(),
            "observation": observation_json(&obs).unwrap(),
        });
        assert_eq!(raw[4], expected.to_string());
    }
}
