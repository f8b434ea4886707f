//! Log replay on the sample highD recording (`fixtures/datasets/highd`,
//! written by `fixtures/datasets/make_samples.py`).

// Helpers outside `#[test]` functions fail the test the same way.
#![allow(clippy::unwrap_used, clippy::indexing_slicing, clippy::panic)]

use ctrail_host::dataset::{self, DatasetKind, LoadPolicy, Recording, Track, TrackState};
use ctrail_host::episode::{EgoDriver, EpisodeConfig};
use ctrail_host::replay::{
    HighwayFrame, ReplayConfig, ReplayError, ReplayLog, anchored_target_speeds, run_replay,
    segments,
};
use ctrail_host::synthetic::{SyntheticConfig, SyntheticLlm};
use std::path::Path;

fn sample(kind: DatasetKind) -> Recording {
    let dir = Path::new(env!("CARGO_MANIFEST_DIR"))
        .join("../fixtures/datasets")
        .join(kind.name());
    let id = if kind == DatasetKind::HighD { 1 } else { 0 };
    dataset::load(kind, &dir, id, LoadPolicy::Strict).unwrap()
}

fn replay(
    recording: &Recording,
    ego: u32,
    start: u32,
    steps: u32,
) -> Result<ReplayLog, ReplayError> {
    let episode = EpisodeConfig {
        steps,
        ..EpisodeConfig::default()
    };
    let config = ReplayConfig::new(episode, ego, start);
    let mut llm = SyntheticLlm::new(SyntheticConfig {
        seed: 3,
        ..SyntheticConfig::default()
    });
    run_replay(recording, &config, &mut llm, |_| {})
}

#[test]
fn the_road_frame_puts_lane_centres_at_4k_and_maps_back() {
    let r = sample(DatasetKind::HighD);
    for direction in [1u8, 2] {
        let f = HighwayFrame::new(&r.layout, direction, 420.0).unwrap();
        assert_eq!(f.lanes(), 3);
        // Lane centres, nearest the median first.
        let centres: Vec<f32> = match direction {
            1 => vec![
                (20.12 + 16.43) / 2.0,
                (16.43 + 12.59) / 2.0,
                (12.59 + 8.51) / 2.0,
            ],
            _ => vec![
                (24.96 + 28.58) / 2.0,
                (28.58 + 32.21) / 2.0,
                (32.21 + 36.17) / 2.0,
            ],
        };
        for (k, y) in centres.iter().enumerate() {
            let (_, lateral, lane) = f.to_road(100.0, *y);
            assert_eq!(lane, k);
            assert!(
                (lateral - 4.0 * k as f32).abs() < 1e-4,
                "{direction} {k}: {lateral}"
            );
        }
        // Travel is +x on the road frame either way.
        let (s0, ..) = f.to_road(100.0, centres[0]);
        let (s1, ..) = f.to_road(110.0, centres[0]);
        assert_eq!(s1 > s0, direction == 2);
        // Round trips, inside and beyond the markings.
        for &(x, y) in &[
            (50.0, 10.0),
            (300.0, 18.0),
            (5.0, 26.0),
            (400.0, 35.9),
            (60.0, 40.0),
        ] {
            let (s, lateral, _) = f.to_road(x, y);
            let (bx, by) = f.to_dataset(s, lateral);
            assert!(
                (bx - x).abs() < 1e-3 && (by - y).abs() < 1e-3,
                "{direction}: {x},{y} -> {bx},{by}"
            );
        }
        for h in [0.0f32, 0.1, -3.0, 3.1] {
            let back = f.heading_to_dataset(f.heading(h));
            let d = (back - h).rem_euclid(std::f32::consts::TAU);
            assert!(
                !(1e-5..=std::f32::consts::TAU - 1e-5).contains(&d),
                "{h} -> {back}"
            );
        }
    }
    assert!(matches!(
        HighwayFrame::new(&sample(DatasetKind::RounD).layout, 2, 100.0),
        Err(ReplayError::NoLanes)
    ));
}

#[test]
fn a_highd_replay_plans_every_step_and_scores_against_the_log() {
    let r = sample(DatasetKind::HighD);
    for (ego, direction) in [(2u32, 2.0f32), (8, -1.0)] {
        let log = replay(&r, ego, 25, 8).unwrap();
        // Every step until the end, or until a logged car the ego closed
        // in on: logged cars do not react (docs/replay.md). Track 2, free
        // to keep its logged speed and more since its target speeds are
        // anchored there, meets car 5 (23 m/s, one lane change) at step 7.
        let path: Vec<_> = log
            .steps
            .iter()
            .map(|s| (s.cycle.plan.action, s.crashed, s.collided_with))
            .collect();
        assert!(log.steps.len() >= 6, "ego {ego}: {path:?}");
        assert!(!log.off_road, "ego {ego}: {path:?}");
        if log.steps.len() < 8 {
            let last = log.steps.last().unwrap();
            assert!(
                log.crashed && last.collided_with.is_some(),
                "ego {ego}: {path:?}"
            );
        }
        let ade = log.score.ade().unwrap();
        let fde = log.score.fde().unwrap();
        assert!(ade.is_finite() && ade >= 0.0 && fde >= 0.0, "{ade} {fde}");
        let track = r.track(ego).unwrap();
        for (k, s) in log.steps.iter().enumerate() {
            assert_eq!(s.frame, 25 + 25 * k as u32);
            let logged = track.at(s.frame + 25).unwrap();
            assert_eq!(s.logged, [logged.x, logged.y]);
            assert!(s.cycle.plan.degraded.is_none(), "{:?}", s.cycle.plan);
            assert!(s.observation.neighbours.iter().all(|n| n.id != ego));
        }
        // The ego drives the way its carriageway does, at highway speed.
        let first = log.steps[0].ego[0];
        let last = log.steps.last().unwrap().ego[0];
        assert!(direction * (last - first) > 7.0 * 18.0, "{first} -> {last}");
        // The planner observes its neighbours from the same carriageway.
        let obs = &log.steps[0].observation;
        assert!(!obs.neighbours.is_empty());
        for n in &obs.neighbours {
            assert_eq!(
                r.track(n.id).unwrap().driving_direction,
                track.driving_direction
            );
        }
    }
}

#[test]
fn a_replay_is_deterministic_bit_for_bit() {
    let r = sample(DatasetKind::HighD);
    let run = || {
        let log = replay(&r, 6, 25, 6).unwrap();
        let steps: Vec<_> = log
            .steps
            .iter()
            .map(|s| {
                (
                    s.cycle.plan.clone(),
                    s.cycle.trust.clone(),
                    s.ego.map(f32::to_bits),
                )
            })
            .collect();
        (steps, log.score.ade().map(f64::to_bits))
    };
    assert_eq!(run(), run());
}

#[test]
fn a_logged_vehicle_driving_into_the_ego_is_a_collision_that_ends_the_replay() {
    let mut r = sample(DatasetKind::HighD);
    // Three wrong-way cars side by side across ego 1's carriageway, 120 m
    // ahead of it at frame 25 and closing at 30 m/s: no lane escapes them.
    let ego = r.track(1).unwrap().at(25).copied().unwrap();
    let template = r.track(1).unwrap().clone();
    for (id, lane_y) in [(99u32, 26.77f32), (100, 30.395), (101, 34.19)] {
        let states = (0..400u32)
            .map(|frame| {
                let t = (frame as f32 - 25.0) / 25.0;
                TrackState {
                    frame,
                    x: ego.x + 120.0 - 30.0 * t,
                    y: lane_y,
                    vx: -30.0,
                    heading: std::f32::consts::PI,
                    ..ego
                }
            })
            .collect();
        r.tracks.push(Track {
            id,
            states,
            ..template.clone()
        });
    }
    let log = replay(&r, 1, 25, 10).unwrap();
    assert!(log.crashed);
    assert!(!log.score.success);
    let last = log.steps.last().unwrap();
    assert!(last.crashed && last.reward == 0.0, "{last:?}");
    assert!(
        matches!(last.collided_with, Some(99..=101)),
        "{:?}",
        last.collided_with
    );
    // The cars meet after about 120 / (30 + 25) s: the replay ends there.
    assert!((1..=3).contains(&last.step), "{}", last.step);
    assert_eq!(log.steps.iter().filter(|s| s.crashed).count(), 1);
}

#[test]
fn bad_replays_are_typed_errors() {
    let r = sample(DatasetKind::HighD);
    assert!(matches!(
        replay(&r, 12345, 25, 3),
        Err(ReplayError::NoTrack(12345))
    ));
    assert!(matches!(
        replay(&r, 1, 100_000, 3),
        Err(ReplayError::NotAtStart {
            ego: 1,
            frame: 100_000
        })
    ));
    let round = sample(DatasetKind::RounD);
    assert!(matches!(
        replay(&round, 0, 10, 3),
        Err(ReplayError::NoLanes)
    ));
}

#[test]
fn segments_are_cars_whose_track_covers_the_replay() {
    let r = sample(DatasetKind::HighD);
    let all = segments(&r, 10, 100);
    assert!(!all.is_empty());
    for &(ego, start) in &all {
        let t = r.track(ego).unwrap();
        assert_eq!(t.class, dataset::VehicleClass::Car);
        assert!(
            t.at(start).is_some() && t.at(start + 250).is_some(),
            "{ego} {start}"
        );
    }
    assert!(
        all.iter().all(|&(ego, _)| ego != 3 && ego != 9),
        "trucks: {all:?}"
    );
    let two = segments(&r, 10, 2);
    assert_eq!(two.len(), 2);
    assert_eq!(two, segments(&r, 10, 2));
    assert!(two.iter().all(|s| all.contains(s)));
}

/// An LLM whose every answer fails, as a dead server's do.
struct DeadLlm;

impl ctrail_host::llm::LlmBackend for DeadLlm {
    fn name(&self) -> String {
        "dead".to_owned()
    }

    fn query(&mut self, request: &ctrail_host::llm::LlmRequest<'_>) -> ctrail_host::llm::LlmCycle {
        let fault = ctrail_host::llm::LlmFault::Connection("refused".to_owned());
        ctrail_host::llm::LlmCycle {
            answers: (0..request.samples)
                .map(|_| {
                    ctrail_host::llm::LlmAnswer::failed(fault.clone(), std::time::Duration::ZERO, 1)
                })
                .collect(),
            elapsed: std::time::Duration::ZERO,
            deadline_missed: false,
            faults: vec![fault],
        }
    }
}

#[test]
fn a_dead_llm_degrades_every_replay_step_and_the_replay_still_scores() {
    let r = sample(DatasetKind::HighD);
    let episode = EpisodeConfig {
        steps: 4,
        ..EpisodeConfig::default()
    };
    let log = run_replay(&r, &ReplayConfig::new(episode, 8, 25), &mut DeadLlm, |_| {}).unwrap();
    assert_eq!(log.steps.len(), 4);
    for s in &log.steps {
        assert_eq!(
            s.cycle.plan.degraded.map(|d| d.name()),
            Some("no_valid_answer"),
            "{:?}",
            s.cycle.plan
        );
        assert_eq!(s.cycle.trust.c_t, 0.0);
        assert_eq!(s.cycle.faults.len(), 1);
    }
    assert!(log.score.ade().is_some_and(f64::is_finite));
}

#[test]
fn open_loop_hits_use_the_configured_delta() {
    let r = sample(DatasetKind::HighD);
    let with_delta = |delta: f32| {
        let mut episode = EpisodeConfig {
            steps: 4,
            ..EpisodeConfig::default()
        };
        episode.core.metrics.delta = delta;
        let mut llm = SyntheticLlm::new(SyntheticConfig::default());
        let log = run_replay(&r, &ReplayConfig::new(episode, 8, 25), &mut llm, |_| {}).unwrap();
        assert!(!log.crashed && !log.off_road);
        (log.score.open_loop.hits, log.score.open_loop.cycles)
    };
    assert_eq!(with_delta(1.0e6), (4, 4));
    assert_eq!(with_delta(0.0), (0, 4));
}

#[test]
fn the_replayed_ego_keeps_its_logged_speed_on_idle() {
    // The grid around the logged speed, highway-env's 5 m/s apart.
    let grid = anchored_target_speeds(35.0).unwrap();
    assert_eq!(grid.as_slice(), &[25.0, 30.0, 35.0, 40.0, 45.0]);
    assert_eq!(
        anchored_target_speeds(7.0).unwrap().as_slice(),
        &[2.0, 7.0, 12.0, 17.0]
    );
    assert_eq!(
        anchored_target_speeds(3.0).unwrap().as_slice(),
        &[3.0, 8.0, 13.0]
    );
    assert!(anchored_target_speeds(f32::NAN).is_err());
    // Constant velocity (IDLE every step) on the sample's track 1: the ego
    // stays at its logged start speed, not highway-env's nearest 20, 25 or
    // 30 m/s.
    let r = sample(DatasetKind::HighD);
    let start = r.track(1).unwrap().at(25).unwrap().speed();
    let episode = EpisodeConfig {
        steps: 6,
        driver: EgoDriver::ConstantVelocity,
        ..EpisodeConfig::default()
    };
    let mut llm = SyntheticLlm::new(SyntheticConfig::default());
    let log = run_replay(&r, &ReplayConfig::new(episode, 1, 25), &mut llm, |_| {}).unwrap();
    assert!(log.steps.is_empty(), "a baseline keeps no planner steps");
    assert_eq!(log.target_speeds.get(2).copied(), Some(start));
    assert!(
        (log.score.speed - f64::from(start)).abs() < 0.5,
        "{} vs {start}",
        log.score.speed
    );
    assert_eq!(log.score.open_loop.cycles, log.score.steps);
}

#[test]
fn the_idm_driver_replays_as_a_baseline() {
    let r = sample(DatasetKind::HighD);
    let episode = EpisodeConfig {
        steps: 6,
        driver: EgoDriver::Idm,
        ..EpisodeConfig::default()
    };
    let mut llm = SyntheticLlm::new(SyntheticConfig::default());
    let log = run_replay(&r, &ReplayConfig::new(episode, 2, 25), &mut llm, |_| {}).unwrap();
    let s = &log.score;
    assert!(s.steps >= 1 && s.trust.is_empty());
    assert_eq!(s.open_loop.cycles, s.steps);
    assert!(s.progress > 10.0 * f64::from(s.steps), "{s:?}");
    assert!(s.total_reward > 0.0, "{s:?}");
}
