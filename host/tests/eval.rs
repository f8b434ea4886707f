//! The evaluation harness on small grids: its cells, that every method
//! meets the same scenes, that the summary is the seeds' figures, and that
//! the result does not depend on the number of workers.

// Helpers outside `#[test]` functions fail the test the same way.
#![allow(clippy::unwrap_used, clippy::indexing_slicing, clippy::panic)]

use ctrail_core::observation::Scenario;
use ctrail_host::dataset::{self, DatasetKind, LoadPolicy, Recording};
use ctrail_host::episode::EpisodeConfig;
use ctrail_host::eval::{Environment, EvalError, Evaluation, Grid, Method, Setting, evaluate};
use ctrail_host::llm::LlmBackend;
use ctrail_host::synthetic::{SyntheticConfig, SyntheticLlm};
use std::path::Path;
use std::sync::atomic::{AtomicUsize, Ordering};

fn synthetic(seed: u64) -> Result<Box<dyn LlmBackend>, String> {
    Ok(Box::new(SyntheticLlm::new(SyntheticConfig {
        seed,
        ..SyntheticConfig::default()
    })))
}

/// A small grid: two methods, three seeds of two 3-step episodes, and a
/// search of 10 simulations (debug builds run the tests).
fn grid(environments: Vec<Environment>) -> Grid {
    let mut base = EpisodeConfig {
        steps: 3,
        ..EpisodeConfig::default()
    };
    base.core.search.simulations = 10;
    Grid {
        environments,
        methods: vec![Method::CTrail, Method::WithoutDirichlet],
        seeds: 3,
        episodes: 2,
        base,
        highway_env: None,
    }
}

fn highd() -> Recording {
    let dir = Path::new(env!("CARGO_MANIFEST_DIR")).join("../fixtures/datasets/highd");
    dataset::load(DatasetKind::HighD, &dir, 1, LoadPolicy::Strict).unwrap()
}

fn run(grid: &Grid, recording: Option<&Recording>, workers: usize) -> Evaluation {
    let seen = AtomicUsize::new(0);
    let eval = evaluate(grid, recording, "synthetic", &synthetic, workers, &|_| {
        seen.fetch_add(1, Ordering::Relaxed);
    })
    .unwrap();
    assert_eq!(seen.load(Ordering::Relaxed), grid.cells().len());
    eval
}

#[test]
fn every_cell_runs_its_episodes_on_the_same_scenes_for_every_method() {
    let highway = Environment::Simulated(Scenario::Highway, Setting::Seen);
    let g = grid(vec![highway, Environment::HighD]);
    let r = highd();
    let eval = run(&g, Some(&r), 2);
    assert_eq!(eval.seeds.len(), 2 * 2 * 3);
    assert_eq!(eval.cells.len(), 4);
    for s in &eval.seeds {
        assert_eq!(s.episodes.len(), 2, "{s:?}");
        for e in &s.episodes {
            assert!(e.steps >= 1 && e.steps <= 3, "{e:?}");
            assert!(e.ade.is_some_and(|a| a.is_finite() && a >= 0.0), "{e:?}");
        }
    }
    // Every method meets the same scenes (simulated) or cars (highD).
    for env in [highway, Environment::HighD] {
        for seed in 0..3 {
            let scenes = |m: Method| -> Vec<u64> {
                eval.seeds
                    .iter()
                    .find(|s| s.environment == env && s.method == m && s.seed == seed)
                    .unwrap()
                    .episodes
                    .iter()
                    .map(|e| e.scene)
                    .collect()
            };
            assert_eq!(scenes(Method::CTrail), scenes(Method::WithoutDirichlet));
            if env == highway {
                assert_eq!(
                    scenes(Method::CTrail),
                    vec![1000 * u64::from(seed), 1000 * u64::from(seed) + 1]
                );
            }
        }
    }
    // A cell's figures are its seeds' figures.
    for cell in &eval.cells {
        let seeds: Vec<_> = eval
            .seeds
            .iter()
            .filter(|s| s.environment == cell.environment && s.method == cell.method)
            .collect();
        assert_eq!(seeds.len(), 3);
        let mean_ade = seeds.iter().map(|s| s.ade().unwrap()).sum::<f32>() / 3.0;
        let ade = cell.ade.unwrap();
        assert!((ade.mean - mean_ade).abs() < 1e-4, "{ade:?} {mean_ade}");
        assert_eq!(ade.samples, 3);
        assert!(ade.half_width >= 0.0);
        let sr = cell.sr.unwrap();
        assert!((0.0..=1.0).contains(&sr.mean));
        assert_eq!(cell.episodes, 6);
        let crashes = seeds
            .iter()
            .flat_map(|s| &s.episodes)
            .filter(|e| e.crashed)
            .count();
        assert_eq!(cell.crashes, crashes);
    }
}

#[test]
fn the_result_does_not_depend_on_the_number_of_workers() {
    let g = grid(vec![
        Environment::Simulated(Scenario::Highway, Setting::Unseen),
        Environment::Simulated(Scenario::Merge, Setting::Seen),
    ]);
    let one = run(&g, None, 1);
    let three = run(&g, None, 3);
    assert_eq!(
        serde_json::to_string(&one.seeds).unwrap(),
        serde_json::to_string(&three.seeds).unwrap()
    );
    assert_eq!(
        serde_json::to_string(&one.cells).unwrap(),
        serde_json::to_string(&three.cells).unwrap()
    );
}

#[test]
fn a_grid_that_cannot_run_says_why() {
    let g = grid(vec![Environment::HighD]);
    match evaluate(&g, None, "synthetic", &synthetic, 2, &|_| {}) {
        Err(EvalError::NoRecording) => {}
        other => panic!("{:?}", other.map(|e| e.cells.len())),
    }
    let failing = |_: u64| -> Result<Box<dyn LlmBackend>, String> { Err("no model".to_owned()) };
    let g = grid(vec![Environment::Simulated(
        Scenario::Highway,
        Setting::Seen,
    )]);
    match evaluate(&g, None, "x", &failing, 2, &|_| {}) {
        Err(e @ EvalError::Backend(_)) => assert!(e.to_string().contains("no model")),
        other => panic!("{:?}", other.map(|e| e.cells.len())),
    }
    assert!(!Setting::Unseen.applies_to(Scenario::Merge));
    assert!(Setting::Unseen.applies_to(Scenario::Highway));
    assert!(Setting::Seen.applies_to(Scenario::Intersection));
}
