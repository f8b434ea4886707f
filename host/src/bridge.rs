//! The planner on a byte stream (`ctrail bridge`): one JSON request per
//! line in, one JSON response per line out, for a process that cannot
//! speak iceoryx2 — the driver of the real Python highway-env in
//! `adapters/highway_env/` is one.
//!
//! A request is `{"observation": <Observation>, "reward": r}`: the
//! observation in the core's serde form (units m, m/s, rad; lane 0 the
//! leftmost) and the reward of the step that led to it, in `[0, 1]`
//! (`null` or absent on an episode's first observation). `"reset": true`
//! starts a fresh planner (with the configured seed) before answering. Each
//! request is answered as `ctrail serve` answers an observation
//! ([`crate::serve`]): `update` with the reward, then recall and plan with
//! the world model rebuilt from the observation.
//!
//! A response is `{"ok": {...}}` with the plan's action, `C_t`, the rule
//! and degradation, the trust report, the plan and the stage latencies, or
//! `{"error": "..."}` for a line that is not a request or that the planner
//! refuses (non-finite numbers, a world it cannot build); an error never
//! ends the stream, and the episode goes on with the next good request.

use crate::episode::{CycleRecord, EpisodeConfig, EpisodeWorld};
use crate::llm::LlmBackend;
use crate::serve::answer;
use ctrail_core::observation::Observation;
use ctrail_core::planner::Planner;
use serde::{Deserialize, Serialize};
use std::io::{self, BufRead, Write};

/// One request line.
#[derive(Clone, Debug, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Request {
    /// What the vehicle observes now.
    pub observation: Observation,
    /// The reward of the step that led here, `[0, 1]`.
    #[serde(default)]
    pub reward: Option<f32>,
    /// Start a fresh planner first.
    #[serde(default)]
    pub reset: bool,
}

/// What one good request produced.
#[derive(Clone, Debug, Serialize)]
pub struct Answer<'a> {
    /// The request's observation sequence number.
    pub sequence: u64,
    /// The action to execute, by its SPEC name (`FASTER`, …).
    pub action: &'static str,
    /// Scalar trust of the cycle.
    pub c_t: f32,
    /// The degradation that applied, if any (`no_valid_answer`, …).
    pub degraded: Option<&'static str>,
    /// The whole cycle: prompt, replies, trust, plan, latencies.
    pub cycle: &'a CycleRecord,
}

/// A response line.
#[derive(Clone, Debug, Serialize)]
#[serde(rename_all = "lowercase")]
pub enum Response<'a> {
    /// The request was answered.
    Ok(Answer<'a>),
    /// It was not, and why.
    Error(String),
}

/// How a stream went.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq)]
pub struct BridgeStats {
    /// Requests answered with a plan.
    pub answered: u64,
    /// Lines answered with an error.
    pub refused: u64,
    /// Fresh planners started.
    pub episodes: u64,
}

/// Answers every line of `input` on `output` until `input` ends.
///
/// # Errors
/// Only when reading `input` or writing `output` fails.
pub fn bridge(
    input: impl BufRead,
    mut output: impl Write,
    config: &EpisodeConfig,
    backend: &mut dyn LlmBackend,
) -> io::Result<BridgeStats> {
    let mut stats = BridgeStats::default();
    let mut planner: Option<Planner<EpisodeWorld>> = None;
    for line in input.lines() {
        let line = line?;
        if line.trim().is_empty() {
            continue;
        }
        let text = match serde_json::from_str::<Request>(&line) {
            Err(e) => {
                stats.refused += 1;
                to_line(&Response::Error(format!("not a request: {e}")))
            }
            Ok(request) => {
                if request.reset || planner.is_none() {
                    planner = Some(Planner::new(config.core, config.ablation, config.seed));
                    stats.episodes += 1;
                }
                let Some(p) = planner.as_mut() else {
                    continue;
                };
                let reward = if request.reset { None } else { request.reward };
                match answer(config, p, backend, &request.observation, reward) {
                    Ok(cycle) => {
                        stats.answered += 1;
                        to_line(&Response::Ok(Answer {
                            sequence: request.observation.sequence,
                            action: cycle.plan.action.name(),
                            c_t: cycle.plan.c_t,
                            degraded: cycle.plan.degraded.map(|d| d.name()),
                            cycle: &cycle,
                        }))
                    }
                    Err(e) => {
                        stats.refused += 1;
                        to_line(&Response::Error(e.to_string()))
                    }
                }
            }
        };
        writeln!(output, "{text}")?;
        output.flush()?;
    }
    Ok(stats)
}

fn to_line(response: &Response<'_>) -> String {
    serde_json::to_string(response)
        .unwrap_or_else(|e| format!("{{\"error\":\"response not encodable: {e}\"}}"))
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::synthetic::{SyntheticConfig, SyntheticLlm};
    use ctrail_core::observation::Scenario;
    use ctrail_core::sim::planning::observe;
    use ctrail_core::sim::setup::{SceneConfig, spawn_scene};
    use serde_json::Value;

    fn observation(seed: u64, sequence: u64) -> Observation {
        let world: EpisodeWorld = spawn_scene(Scenario::Highway, &SceneConfig::SEEN, seed).unwrap();
        observe(&world, sequence).unwrap()
    }

    fn run(lines: &[String]) -> (Vec<Value>, BridgeStats) {
        let input = lines.join("\n");
        let mut out = Vec::new();
        let mut llm = SyntheticLlm::new(SyntheticConfig::default());
        let stats = bridge(
            input.as_bytes(),
            &mut out,
            &EpisodeConfig::default(),
            &mut llm,
        )
        .unwrap();
        let responses = String::from_utf8(out)
            .unwrap()
            .lines()
            .map(|l| serde_json::from_str(l).unwrap())
            .collect();
        (responses, stats)
    }

    fn request(obs: &Observation, reward: Option<f32>, reset: bool) -> String {
        serde_json::json!({ "observation": obs, "reward": reward, "reset": reset }).to_string()
    }

    #[test]
    fn every_line_gets_a_plan_or_an_error_and_the_stream_goes_on() {
        let a = observation(1, 0);
        let b = observation(1, 1);
        let mut nan = serde_json::to_value(&b).unwrap();
        nan["ego"]["speed"] = Value::from(1e39); // beyond f32: infinite
        let lines = vec![
            request(&a, None, false),
            "{not json".to_owned(),
            serde_json::json!({ "observation": nan, "reward": 0.5 }).to_string(),
            request(&b, Some(0.8), false),
            String::new(),
            request(&a, None, true),
        ];
        let (responses, stats) = run(&lines);
        assert_eq!(responses.len(), 5, "{responses:?}");
        assert_eq!(
            stats,
            BridgeStats {
                answered: 3,
                refused: 2,
                episodes: 2
            }
        );
        for k in [0, 3, 4] {
            let ok = &responses[k]["ok"];
            let action = ok["action"].as_str().unwrap();
            assert!(ctrail_core::Action::from_name(action).is_some(), "{ok}");
            assert!(ok["c_t"].as_f64().unwrap() >= 0.0);
            assert!(ok["cycle"]["plan"]["root"].is_array());
        }
        assert!(
            responses[1]["error"]
                .as_str()
                .unwrap()
                .starts_with("not a request")
        );
        // An infinite speed is the planner's refusal, not a parse error.
        let refused = responses[2]["error"].as_str().unwrap();
        assert!(refused.contains("non-finite"), "{refused}");
        assert_eq!(responses[3]["ok"]["sequence"], 1);
    }

    #[test]
    fn a_reset_replays_the_episode_bit_for_bit() {
        let first = vec![
            request(&observation(2, 0), None, false),
            request(&observation(2, 1), Some(0.7), false),
        ];
        let (a, _) = run(&first);
        let mut again = first.clone();
        again.insert(0, request(&observation(5, 0), None, false));
        again[1] = request(&observation(2, 0), None, true);
        let (b, stats) = run(&again);
        assert_eq!(stats.episodes, 2);
        for (x, y) in a.iter().zip(&b[1..]) {
            assert_eq!(x["ok"]["cycle"]["plan"], y["ok"]["cycle"]["plan"]);
            assert_eq!(x["ok"]["cycle"]["trust"], y["ok"]["cycle"]["trust"]);
        }
    }
}
