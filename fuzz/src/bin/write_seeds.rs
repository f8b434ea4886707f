//! Writes the committed seed corpora of every fuzz target into
//! `fuzz/seeds/<target>/`. Built with the targets' own instrumented build
//! (so it costs no second build of the host), run from the repository
//! root:
//!
//! ```text
//! (cd fuzz && RUSTC_BOOTSTRAP=1 cargo fuzz build -O -a write_seeds)
//! $CARGO_TARGET_DIR/x86_64-unknown-linux-gnu/release/write_seeds
//! ```
//! Every seed is a real input: scenes the simulator spawns in every
//! scenario and setting, the synthetic LLM's replies to them, the parse
//! fixtures' replies, and the highD sample's rows; a few broken ones beside.

use ctrail_core::Action;
use ctrail_core::observation::{Observation, Scenario};
use ctrail_core::sim::SimError;
use ctrail_core::sim::planning::observe;
use ctrail_core::sim::setup::{SceneConfig, spawn_scene};
use ctrail_host::cycle_input::CycleInput;
use ctrail_host::episode::EpisodeWorld;
use ctrail_host::llm::{LlmBackend, LlmRequest};
use ctrail_host::prompt::commonsense_prompt;
use ctrail_host::synthetic::{SyntheticConfig, SyntheticLlm};
use ctrail_ipc::ObservationMsg;
use std::fs;
use std::path::{Path, PathBuf};

// The instrumented build's coverage hooks live in libFuzzer's runtime.
use libfuzzer_sys as _;

type Result<T> = std::result::Result<T, Box<dyn std::error::Error>>;

fn folder(target: &str) -> Result<PathBuf> {
    let dir = Path::new("fuzz/seeds").join(target);
    if dir.exists() {
        fs::remove_dir_all(&dir)?;
    }
    fs::create_dir_all(&dir)?;
    Ok(dir)
}

/// The core's errors are `Display` only (it is `no_std`).
fn sim(e: SimError) -> Box<dyn std::error::Error> {
    e.to_string().into()
}

/// Observations of whole short episodes: the first three steps of seeds
/// 0..3 of every scenario, seen and unseen.
fn scenes() -> Result<Vec<(String, Observation)>> {
    let mut out = Vec::new();
    for scenario in Scenario::ALL {
        for (setting, scene) in [("seen", SceneConfig::SEEN), ("unseen", SceneConfig::UNSEEN)] {
            for seed in 0..3u64 {
                let mut world: EpisodeWorld = spawn_scene(scenario, &scene, seed).map_err(sim)?;
                for step in 0..3u64 {
                    let name = format!("{}-{setting}-{seed}-{step}", scenario.name());
                    out.push((name, observe(&world, step).map_err(sim)?));
                    world.step(Action::Idle).map_err(sim)?;
                }
            }
        }
    }
    Ok(out)
}

fn replies(llm: &mut SyntheticLlm, obs: &Observation, cycle: u64) -> Vec<Vec<u8>> {
    let prompt = commonsense_prompt(obs, &ctrail_core::Config::default().relation);
    let request = LlmRequest {
        prompt: &prompt,
        samples: 5,
        temperature: 1.0,
        max_tokens: 256,
        cycle,
        observation: obs,
    };
    llm.query(&request)
        .answers
        .into_iter()
        .filter_map(|a| a.text.ok())
        .map(String::into_bytes)
        .collect()
}

fn main() -> Result<()> {
    let scenes = scenes()?;
    let mut llm = SyntheticLlm::new(SyntheticConfig {
        format_error_rate: 0.3,
        prose_rate: 0.5,
        ..SyntheticConfig::default()
    });

    // observation_cycle: every scene with its replies; every third one
    // with a broken number too.
    let dir = folder("observation_cycle")?;
    for (k, (name, obs)) in scenes.iter().enumerate() {
        let replies = replies(&mut llm, obs, k as u64);
        let input = CycleInput {
            observation: obs.clone(),
            deadline_missed: k % 5 == 4,
            reward: Some(0.8),
            replies,
        };
        fs::write(dir.join(name), input.encode()?)?;
        if obs.road.scenario == Scenario::Intersection && name.ends_with("-2") {
            // The issue's slow input: speeds of ±1e30 and x of 5.6e22,
            // finite, so only the ranges refuse them.
            let mut absurd = input.clone();
            for (j, n) in absurd.observation.neighbours.iter_mut().enumerate() {
                n.speed = if j % 2 == 0 { 1e30 } else { -1e30 };
                if j % 3 == 0 {
                    n.x = 5.6e22;
                }
            }
            fs::write(dir.join(format!("{name}-absurd")), absurd.encode()?)?;
        }
        if k % 3 == 0 {
            let mut broken = input.clone();
            broken.observation.road.speed_limit = -1.0;
            if let Some(n) = broken.observation.neighbours.first_mut() {
                n.speed = 1e30;
            }
            fs::write(dir.join(format!("{name}-broken")), broken.encode()?)?;
        }
    }

    // parse_reply: the parse fixtures' replies and the synthetic LLM's.
    let dir = folder("parse_reply")?;
    let mut fixtures: Vec<PathBuf> = fs::read_dir("fixtures/parse")?
        .map(|e| e.map(|e| e.path()))
        .collect::<std::result::Result<_, _>>()?;
    fixtures.sort();
    for path in fixtures {
        let fixture: serde_json::Value = serde_json::from_str(&fs::read_to_string(&path)?)?;
        if let Some(reply) = fixture["input"]["reply"].as_str() {
            let stem = path
                .file_stem()
                .and_then(|s| s.to_str())
                .unwrap_or("fixture");
            fs::write(dir.join(stem), reply)?;
        }
    }
    for (k, (name, obs)) in scenes.iter().enumerate().step_by(4) {
        for (j, r) in replies(&mut llm, obs, k as u64).into_iter().enumerate() {
            fs::write(dir.join(format!("{name}-{j}")), r)?;
        }
    }

    // bridge_line: each scenario's episode as request lines (a reset
    // first, rewards after), and a stream of bad lines around good ones.
    let dir = folder("bridge_line")?;
    for chunk in scenes.chunks(3) {
        let mut text = String::new();
        for (k, (_, obs)) in chunk.iter().enumerate() {
            let request = serde_json::json!({
                "observation": obs,
                "reward": if k == 0 { None } else { Some(0.7) },
                "reset": k == 0,
            });
            text.push_str(&request.to_string());
            text.push('\n');
        }
        fs::write(dir.join(&chunk[0].0), text)?;
    }
    let good = serde_json::json!({ "observation": scenes[0].1 }).to_string();
    let mut bad = format!("{{not json\n{good}\n").into_bytes();
    bad.extend_from_slice(b"\xff\xfe\n\r\n   \n");
    bad.extend_from_slice(good.replace("\"lanes\":4", "\"lanes\":0").as_bytes());
    bad.push(b'\n');
    fs::write(dir.join("bad-lines"), bad)?;

    // observation_msg: the scenes as a controller publishes them.
    let dir = folder("observation_msg")?;
    for (k, (name, obs)) in scenes.iter().enumerate() {
        let reward = (k % 2 == 1).then_some(0.5);
        // Three steps of one episode each.
        let msg = ObservationMsg::new(k as u64 / 3, obs, 1_000 * k as u64, reward)
            .map_err(|e| e.to_string())?;
        fs::write(dir.join(name), message_bytes(&msg))?;
    }

    // highd_row: the sample's rows in runs of 40, and a few broken runs.
    let dir = folder("highd_row")?;
    let tracks = fs::read_to_string("fixtures/datasets/highd/01_tracks.csv")?;
    let rows: Vec<&str> = tracks.lines().skip(1).collect();
    for (k, run) in rows.chunks(40).enumerate().step_by(6) {
        fs::write(dir.join(format!("rows-{k:03}")), run.join("\n") + "\n")?;
        let broken = run
            .iter()
            .enumerate()
            .map(|(j, r)| match j % 7 {
                0 => r.replacen(',', ",\"", 1),
                3 => r.replacen(",", ",3.4e38,", 1),
                5 => r.split(',').take(9).collect::<Vec<_>>().join(","),
                _ => (*r).to_owned(),
            })
            .collect::<Vec<_>>()
            .join("\r\n");
        fs::write(dir.join(format!("broken-{k:03}")), broken)?;
    }
    println!("wrote fuzz/seeds/*");
    Ok(())
}

/// The message's bytes, as they lie in shared memory.
fn message_bytes(msg: &ObservationMsg) -> Vec<u8> {
    let size = std::mem::size_of::<ObservationMsg>();
    // SAFETY: `ObservationMsg` is `#[repr(C)]` plain data with explicit,
    // zeroed padding fields (`ObservationMsg::new` writes them), so all
    // `size` bytes behind the reference are initialised.
    let bytes =
        unsafe { std::slice::from_raw_parts((msg as *const ObservationMsg).cast::<u8>(), size) };
    bytes.to_vec()
}
