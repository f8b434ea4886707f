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
//! refuses (a number outside its range of [`ctrail_core::validate`], which
//! the error names, or a world it cannot build); an error never
//! ends the stream, and the episode goes on with the next good request.

use crate::episode::{CycleRecord, EpisodeConfig, EpisodeWorld};
use crate::llm::LlmBackend;
use crate::serve::answer;
use ctrail_core::observation::Observation;
use ctrail_core::planner::Planner;
use serde::{Deserialize, Serialize};
use std::io::{self, BufRead, Read, Write};

/// Longest request line read, bytes (an observation of 32 neighbours is
/// about 6 KB of JSON): a longer one is answered with an error and its
/// bytes up to the next newline are dropped unread into memory.
pub const MAX_LINE_BYTES: usize = 1 << 20;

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

/// Answers every line of `input` on `output` until `input` ends. Lines
/// are read as bytes: one that is not UTF-8, is longer than
/// [`MAX_LINE_BYTES`] or is not a request is answered with an error, and
/// the stream goes on.
///
/// # Errors
/// Only when reading `input` or writing `output` fails.
pub fn bridge(
    mut input: impl BufRead,
    mut output: impl Write,
    config: &EpisodeConfig,
    backend: &mut dyn LlmBackend,
) -> io::Result<BridgeStats> {
    let mut stats = BridgeStats::default();
    let mut planner: Option<Planner<EpisodeWorld>> = None;
    let mut line = Vec::new();
    let mut number = 0u64;
    while let Some(read) = next_line(&mut input, &mut line)? {
        number += 1;
        let text = match read {
            Line::TooLong => {
                stats.refused += 1;
                to_line(&Response::Error(format!(
                    "line {number} is longer than {MAX_LINE_BYTES} bytes"
                )))
            }
            Line::Complete => match std::str::from_utf8(&line) {
                Err(e) => {
                    stats.refused += 1;
                    to_line(&Response::Error(format!(
                        "line {number} is not UTF-8 (byte {})",
                        e.valid_up_to()
                    )))
                }
                Ok(text) if text.trim().is_empty() => continue,
                Ok(text) => match serde_json::from_str::<Request>(text) {
                    Err(e) => {
                        stats.refused += 1;
                        to_line(&Response::Error(format!("not a request: {e}")))
                    }
                    Ok(request) => respond(&request, &mut planner, &mut stats, config, backend),
                },
            },
        };
        writeln!(output, "{text}")?;
        output.flush()?;
    }
    Ok(stats)
}

/// How [`next_line`] found a line.
enum Line {
    /// The whole line is in the buffer.
    Complete,
    /// It was longer than [`MAX_LINE_BYTES`]; the buffer holds its start.
    TooLong,
}

/// Reads the next line's bytes into `line` (without its `\n` or `\r\n`);
/// `None` at the end of `input`. A line over [`MAX_LINE_BYTES`] is read on
/// to its end and dropped.
fn next_line(input: &mut impl BufRead, line: &mut Vec<u8>) -> io::Result<Option<Line>> {
    line.clear();
    let limit = u64::try_from(MAX_LINE_BYTES).unwrap_or(u64::MAX);
    let read = input.by_ref().take(limit + 1).read_until(b'\n', line)?;
    if read == 0 {
        return Ok(None);
    }
    if line.last() == Some(&b'\n') {
        line.pop();
        if line.last() == Some(&b'\r') {
            line.pop();
        }
        return Ok(Some(Line::Complete));
    }
    if line.len() <= MAX_LINE_BYTES {
        return Ok(Some(Line::Complete)); // the last line, without a newline
    }
    // Drop the rest of the over-long line, a buffer at a time.
    loop {
        let (skip, done) = {
            let buf = input.fill_buf()?;
            match buf.iter().position(|&b| b == b'\n') {
                Some(k) => (k + 1, true),
                None => (buf.len(), buf.is_empty()),
            }
        };
        input.consume(skip);
        if done {
            return Ok(Some(Line::TooLong));
        }
    }
}

/// Answers one parsed request (a fresh planner first when it asks for one,
/// or when none runs yet).
fn respond(
    request: &Request,
    planner: &mut Option<Planner<EpisodeWorld>>,
    stats: &mut BridgeStats,
    config: &EpisodeConfig,
    backend: &mut dyn LlmBackend,
) -> String {
    let p = match planner {
        Some(p) if !request.reset => p,
        _ => {
            stats.episodes += 1;
            planner.insert(Planner::new(config.core, config.ablation, config.seed))
        }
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
        run_bytes(lines.join("\n").as_bytes())
    }

    fn run_bytes(input: &[u8]) -> (Vec<Value>, BridgeStats) {
        let mut out = Vec::new();
        let mut llm = SyntheticLlm::new(SyntheticConfig::default());
        let stats = bridge(input, &mut out, &EpisodeConfig::default(), &mut llm).unwrap();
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
        // An infinite speed is the planner's refusal, naming the field,
        // not a parse error.
        let refused = responses[2]["error"].as_str().unwrap();
        assert!(refused.contains("ego.speed is not finite"), "{refused}");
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

    /// The issue's reproducer (defect 1): a speed limit of -1 with one
    /// neighbour panicked the core, so `ctrail bridge` exited 101 and
    /// answered nothing after it.
    const NEGATIVE_LIMIT: &str = r#"{"observation":{"sequence":0,"time":0.0,"road":{"scenario":"Highway","lanes":4,"speed_limit":-1.0,"length":1000.0},"ego":{"id":0,"x":100.0,"y":4.0,"heading":0.0,"speed":25.0,"accel":0.0,"lane":1,"target_lane":1,"target_speed":25.0},"neighbours":[{"id":1,"x":150.0,"y":4.0,"heading":0.0,"speed":25.0,"accel":0.0,"lane":1,"target_lane":1,"target_speed":25.0}]}}"#;

    #[test]
    fn a_negative_speed_limit_is_answered_with_the_field_and_the_stream_goes_on() {
        let good = request(&observation(1, 0), None, false);
        let (responses, stats) = run(&[NEGATIVE_LIMIT.to_owned(), good]);
        assert_eq!(responses.len(), 2, "{responses:?}");
        let refused = responses[0]["error"].as_str().unwrap();
        assert!(
            refused.contains("road.speed_limit is below its range [0, 100]"),
            "{refused}"
        );
        assert!(responses[1]["ok"]["action"].is_string(), "{}", responses[1]);
        assert_eq!((stats.answered, stats.refused), (1, 1));
    }

    /// Defect 2: one line of invalid UTF-8 ended the bridge ("stream did
    /// not contain valid UTF-8", exit 1).
    #[test]
    fn a_line_of_invalid_utf8_is_answered_and_the_stream_goes_on() {
        let good = request(&observation(1, 0), None, false);
        let mut input = b"{\"observation\": \xff\xfe}\r\n".to_vec();
        input.extend_from_slice(good.as_bytes());
        input.extend_from_slice(b"\r\n\xc3\n");
        input.extend_from_slice(good.as_bytes());
        let (responses, stats) = run_bytes(&input);
        assert_eq!(responses.len(), 4, "{responses:?}");
        assert_eq!(
            responses[0]["error"].as_str(),
            Some("line 1 is not UTF-8 (byte 16)")
        );
        assert!(responses[1]["ok"].is_object(), "{}", responses[1]);
        assert_eq!(
            responses[2]["error"].as_str(),
            Some("line 3 is not UTF-8 (byte 0)")
        );
        assert!(responses[3]["ok"].is_object(), "{}", responses[3]);
        assert_eq!((stats.answered, stats.refused), (2, 2));
    }

    #[test]
    fn an_endless_line_is_refused_without_holding_it() {
        let good = request(&observation(1, 0), None, false);
        let mut input = vec![b' '; MAX_LINE_BYTES];
        input.extend_from_slice(b"x\n");
        input.extend_from_slice(good.as_bytes());
        let (responses, stats) = run_bytes(&input);
        assert_eq!(responses.len(), 2, "{responses:?}");
        let refused = responses[0]["error"].as_str().unwrap();
        assert!(refused.starts_with("line 1 is longer than"), "{refused}");
        assert!(responses[1]["ok"].is_object());
        assert_eq!(stats.refused, 1);
        // A line of exactly the limit is read (and here is blank).
        let mut input = vec![b' '; MAX_LINE_BYTES];
        input.push(b'\n');
        assert_eq!(run_bytes(&input).0.len(), 0);
    }
}
