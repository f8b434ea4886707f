//! The evaluation harness on small grids: its cells and units, that every
//! method meets the same scenes, that the summary is the seeds' figures,
//! that the result depends neither on the number of workers nor on
//! sharding, and that a grid that cannot run says why.

// Helpers outside `#[test]` functions fail the test the same way.
#![allow(clippy::unwrap_used, clippy::indexing_slicing, clippy::panic)]

use ctrail_core::observation::Scenario;
use ctrail_host::dataset::{self, DatasetKind, LoadPolicy, Recording};
use ctrail_host::eval::{
    Advice, Cell, Environment, EvalError, Evaluation, Grid, Harness, MergeError, Method, Setting,
    Shard, ShieldSetting, evaluate, merge,
};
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

const HIGHWAY: Environment = Environment::Simulated(Scenario::Highway, Setting::Seen);

/// A small grid: three methods, truthful and injected advice, three seeds
/// of two 3-step episodes, K = 10 (debug builds run the tests).
fn grid(environments: Vec<Environment>) -> Grid {
    Grid {
        environments,
        methods: vec![Method::ConstantVelocity, Method::Ucb1, Method::CTrail],
        budgets: vec![10],
        advice: vec![Advice::Truthful, Advice::Injected],
        seeds: 3,
        episodes: 2,
        steps: Some(3),
        ..Grid::default()
    }
}

fn highd() -> Recording {
    let dir = Path::new(env!("CARGO_MANIFEST_DIR")).join("../fixtures/datasets/highd");
    dataset::load(DatasetKind::HighD, &dir, 1, LoadPolicy::Strict).unwrap()
}

fn run(
    grid: &Grid,
    recording: Option<&Recording>,
    workers: usize,
    shard: Option<Shard>,
) -> Evaluation {
    let seen = AtomicUsize::new(0);
    let eval = evaluate(
        grid,
        recording,
        &synthetic,
        "synthetic",
        workers,
        shard,
        &|| {
            seen.fetch_add(1, Ordering::Relaxed);
        },
    )
    .unwrap();
    let episodes: usize = eval.seeds.iter().map(|s| s.episodes.len()).sum();
    assert_eq!(seen.load(Ordering::Relaxed), episodes);
    eval
}

#[test]
fn every_cell_runs_its_episodes_on_the_same_scenes_for_every_method() {
    let g = grid(vec![HIGHWAY, Environment::HighD]);
    let r = highd();
    let eval = run(&g, Some(&r), 2, None);
    // Per environment: constant velocity once, UCB1 once (it asks no LLM),
    // C-TRAIL per advice kind.
    assert_eq!(eval.cells.len(), 2 * (1 + 1 + 2));
    assert_eq!(eval.seeds.len(), eval.cells.len() * 3);
    for s in &eval.seeds {
        assert_eq!(s.episodes.len(), 2, "{s:?}");
        for e in &s.episodes {
            assert!(e.steps >= 1 && e.steps <= 3, "{e:?}");
            assert_eq!(e.open_loop.cycles, e.steps, "{e:?}");
            assert!(e.ade().is_some_and(|a| a.is_finite() && a >= 0.0), "{e:?}");
            assert!(e.progress > 0.0 && e.progress_ref > 0.0, "{e:?}");
            assert_eq!(e.trust.is_empty(), !s.cell.method.plans(), "{e:?}");
        }
    }
    // Every method meets the same scenes (simulated) or cars (highD).
    for env in [HIGHWAY, Environment::HighD] {
        for seed in 0..3 {
            let scenes = |m: Method| -> Vec<u64> {
                eval.seeds_of(&g.headline(env, m))
                    .into_iter()
                    .find(|s| s.seed == seed)
                    .unwrap()
                    .episodes
                    .iter()
                    .map(|e| e.scene)
                    .collect()
            };
            assert_eq!(scenes(Method::CTrail), scenes(Method::Ucb1));
            assert_eq!(scenes(Method::CTrail), scenes(Method::ConstantVelocity));
            if env == HIGHWAY {
                assert_eq!(
                    scenes(Method::CTrail),
                    vec![1000 * u64::from(seed), 1000 * u64::from(seed) + 1]
                );
            }
        }
    }
    // A cell's figures are its seeds' figures.
    for cell in &eval.cells {
        let seeds = eval.seeds_of(&cell.cell);
        assert_eq!(seeds.len(), 3);
        let mean_ade = seeds.iter().map(|s| s.ade().unwrap()).sum::<f64>() / 3.0;
        let ade = cell.ade.unwrap();
        assert!((ade.mean - mean_ade).abs() < 1e-9, "{ade:?} {mean_ade}");
        assert_eq!(ade.samples, 3);
        assert!(ade.half_width >= 0.0);
        for rate in [cell.sr, cell.success_rate, cell.crash_rate] {
            assert!((0.0..=1.0).contains(&rate.unwrap().mean));
        }
        assert_eq!(cell.episodes, 6);
        let crashes = seeds
            .iter()
            .flat_map(|s| &s.episodes)
            .filter(|e| e.crashed)
            .count();
        assert_eq!(cell.crashes, crashes);
    }
    // UCB1 does not depend on the advice: both slices find the one cell.
    let ucb1 = g.headline(HIGHWAY, Method::Ucb1);
    let injected = Cell {
        advice: Some(Advice::Injected),
        ..ucb1
    };
    assert_eq!(eval.summary(&ucb1), eval.summary(&injected));
}

#[test]
fn the_result_does_not_depend_on_the_number_of_workers() {
    let g = grid(vec![
        Environment::Simulated(Scenario::Highway, Setting::Unseen),
        Environment::Simulated(Scenario::Merge, Setting::Seen),
    ]);
    let one = run(&g, None, 1, None);
    let three = run(&g, None, 3, None);
    assert_eq!(
        serde_json::to_string(&one).unwrap(),
        serde_json::to_string(&three).unwrap()
    );
}

#[test]
fn shards_merge_into_the_evaluation_of_one_run() {
    let g = Grid {
        seeds: 2,
        episodes: 1,
        ..grid(vec![HIGHWAY, Environment::HighD])
    };
    let r = highd();
    let whole = run(&g, Some(&r), 2, None);
    let parts: Vec<Evaluation> = (0..3)
        .map(|i| run(&g, Some(&r), 1, Some(Shard { index: i, count: 3 })))
        .collect();
    assert!(parts.iter().all(|p| p.seeds.len() < whole.seeds.len()));
    // Through their part files (postcard: every float's bits), in any
    // order.
    let read = |e: &Evaluation| -> Evaluation {
        let bytes = postcard::to_allocvec(e).unwrap();
        let back: Evaluation = postcard::from_bytes(&bytes).unwrap();
        assert_eq!(&back, e);
        back
    };
    let shuffled = vec![read(&parts[2]), read(&parts[0]), read(&parts[1])];
    let merged = merge(shuffled).unwrap();
    // C-TRAIL's shield (on in its profile) counted its cycles with a veto,
    // so the comparison below covers them.
    assert!(
        merged.seeds.iter().any(|s| s.veto_cycles().is_some()),
        "{merged:?}"
    );
    assert_eq!(
        serde_json::to_string_pretty(&merged).unwrap(),
        serde_json::to_string_pretty(&whole).unwrap()
    );
    // Missing, doubled and foreign parts are refused.
    assert_eq!(
        merge(vec![parts[0].clone(), parts[1].clone()]).err(),
        Some(MergeError::Missing(2))
    );
    assert_eq!(
        merge(vec![parts[0].clone(), parts[0].clone(), parts[1].clone()]).err(),
        Some(MergeError::Twice(0))
    );
    let mut other = parts[1].clone();
    other.grid.seeds = 4;
    assert_eq!(
        merge(vec![parts[0].clone(), other, parts[2].clone()]).err(),
        Some(MergeError::OtherGrid(1))
    );
    assert_eq!(merge(Vec::new()).err(), Some(MergeError::Nothing));
}

#[test]
fn episodes_end_where_highway_envs_do() {
    let g = Grid {
        environments: vec![
            Environment::Simulated(Scenario::Roundabout, Setting::Seen),
            Environment::Simulated(Scenario::Intersection, Setting::Seen),
        ],
        methods: vec![Method::ConstantVelocity],
        seeds: 1,
        episodes: 3,
        highd: None,
        ..Grid::default()
    };
    let eval = run(&g, None, 2, None);
    for s in &eval.seeds {
        let most = match s.cell.environment.scenario() {
            Scenario::Roundabout => 11,
            _ => 13,
        };
        for e in &s.episodes {
            assert!(e.steps <= most, "{:?}: {e:?}", s.cell.environment);
            // Where the episode did not crash or arrive, it ran to the end.
            if !e.crashed && !e.off_road && e.arrived != Some(true) {
                assert_eq!(e.steps, most, "{e:?}");
            }
            assert_eq!(
                e.arrived.is_some(),
                s.cell.environment.scenario() == Scenario::Intersection
            );
        }
    }
}

#[test]
fn one_cell_runs_from_the_library() {
    let g = grid(vec![HIGHWAY]);
    let harness = Harness {
        grid: &g,
        recording: None,
        llm: &synthetic,
    };
    let cell = Cell {
        advice: Some(Advice::Garbage),
        ..g.headline(HIGHWAY, Method::CTrail)
    };
    let seeds = harness.run_cell(&cell, 7..9).unwrap();
    assert_eq!(seeds.iter().map(|s| s.seed).collect::<Vec<_>>(), vec![7, 8]);
    for s in &seeds {
        assert_eq!(s.cell.advice, Some(Advice::Garbage));
        // Garbage: every cycle degrades.
        for e in &s.episodes {
            assert_eq!(e.degraded, e.steps, "{e:?}");
            assert!(e.trust.iter().all(|c| *c == 0.0), "{e:?}");
        }
    }
}

#[test]
fn the_shield_axis_runs_each_planner_with_the_shield_on_and_off() {
    let g = Grid {
        methods: vec![Method::ConstantVelocity, Method::CTrail],
        advice: vec![Advice::Truthful],
        shields: vec![ShieldSetting::On, ShieldSetting::Off],
        seeds: 2,
        episodes: 1,
        steps: Some(4),
        ..grid(vec![HIGHWAY])
    };
    let eval = run(&g, None, 2, None);
    let mut seen = (0, 0);
    for s in &eval.seeds {
        for e in &s.episodes {
            // At-fault is measured on every simulated episode.
            assert!(e.at_fault_crashes.is_some(), "{:?}", s.cell);
            assert!(e.at_fault_crashes <= Some(u32::from(e.crashed)));
        }
        let vetoes: Vec<Option<u32>> = s.episodes.iter().map(|e| e.vetoes).collect();
        let veto_cycles: Vec<Option<u32>> = s.episodes.iter().map(|e| e.veto_cycles).collect();
        match (s.cell.method, s.cell.shield) {
            (Method::CTrail, Some(true)) => {
                seen.0 += 1;
                assert!(vetoes.iter().all(Option::is_some), "{vetoes:?}");
                for e in &s.episodes {
                    let (n, cycles) = (e.veto_cycles.unwrap(), e.planning_cycles());
                    assert!(n <= cycles && cycles <= e.steps, "{e:?}");
                    // A cycle with a veto has at least one.
                    assert!(n <= e.vetoes.unwrap(), "{e:?}");
                    assert_eq!(n > 0, e.vetoes > Some(0), "{e:?}");
                }
                let share = s.veto_cycle_share().unwrap();
                assert!((0.0..=1.0).contains(&share), "{share}");
            }
            (Method::CTrail, Some(false)) => {
                seen.1 += 1;
                assert!(vetoes.iter().all(Option::is_none), "{vetoes:?}");
                assert!(veto_cycles.iter().all(Option::is_none), "{veto_cycles:?}");
                assert_eq!(s.veto_cycle_share(), None);
            }
            (Method::ConstantVelocity, None) => {
                assert!(vetoes.iter().all(Option::is_none));
                assert!(veto_cycles.iter().all(Option::is_none));
            }
            other => panic!("unexpected cell {other:?}"),
        }
    }
    assert_eq!(seen, (2, 2));
}

#[test]
fn a_grid_that_cannot_run_says_why() {
    let g = grid(vec![Environment::HighD]);
    match evaluate(&g, None, &synthetic, "synthetic", 2, None, &|| {}) {
        Err(EvalError::NoRecording) => {}
        other => panic!("{:?}", other.map(|e| e.cells.len())),
    }
    let failing = |_: u64| -> Result<Box<dyn LlmBackend>, String> { Err("no model".to_owned()) };
    let g = Grid {
        advice: vec![Advice::Llm],
        ..grid(vec![HIGHWAY])
    };
    match evaluate(&g, None, &failing, "x", 2, None, &|| {}) {
        Err(e @ EvalError::Backend(_)) => assert!(e.to_string().contains("no model")),
        other => panic!("{:?}", other.map(|e| e.cells.len())),
    }
    assert!(!Setting::Unseen.applies_to(Scenario::Merge));
    assert!(Setting::Unseen.applies_to(Scenario::Highway));
    assert!(Setting::Seen.applies_to(Scenario::Intersection));
}
