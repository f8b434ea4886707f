//! `serve()` in this process against a hand-driven controller over real
//! iceoryx2 shared memory: what it does with malformed and non-finite
//! observations, and that a refused observation does not cost the episode
//! its planner.
#![allow(clippy::unwrap_used, clippy::indexing_slicing, clippy::panic)]

use ctrail_core::observation::Observation;
use ctrail_core::sim::planning::observe;
use ctrail_host::episode::{EpisodeConfig, WorldModelSource, spawn_world};
use ctrail_host::serve::{ServeConfig, ServeEnd, ServeEvent, serve};
use ctrail_host::synthetic::{SyntheticConfig, SyntheticLlm};
use ctrail_ipc::link::{self, IpcArgs, Link};
use ctrail_ipc::{ObservationMsg, PlanMsg};
use std::sync::{Arc, Mutex};
use std::thread;
use std::time::{Duration, Instant};

fn wait_for_plan(plans: &link::PlanSubscriber, observation: u64) -> PlanMsg {
    let start = Instant::now();
    loop {
        let mut found = None;
        link::drain(plans, |p| {
            if p.observation == observation {
                found = Some(p);
            }
        })
        .unwrap();
        if let Some(p) = found {
            return p;
        }
        assert!(
            start.elapsed() < Duration::from_secs(60),
            "no plan for {observation}"
        );
        thread::sleep(Duration::from_millis(1));
    }
}

/// This test's files in /dev/shm.
fn shm(prefix: &str) -> Vec<String> {
    std::fs::read_dir("/dev/shm")
        .unwrap()
        .filter_map(Result::ok)
        .map(|e| e.file_name().to_string_lossy().into_owned())
        .filter(|n| n.starts_with(prefix))
        .collect()
}

/// Removes the test's files however it ends.
struct Cleanup(String, std::path::PathBuf);

impl Drop for Cleanup {
    fn drop(&mut self) {
        for n in shm(&self.0) {
            let _ = std::fs::remove_file(std::path::Path::new("/dev/shm").join(n));
        }
        let _ = std::fs::remove_dir_all(&self.1);
    }
}

#[test]
fn refused_observations_are_skipped_and_the_episode_keeps_its_planner() {
    let dir = std::env::temp_dir().join(format!("ctrail-serve-loop-{}", std::process::id()));
    let ipc = IpcArgs {
        ipc_prefix: format!("ctrailsl{}_", std::process::id()),
        ipc_root: Some(dir.join("iceoryx2")),
    };
    let _cleanup = Cleanup(ipc.ipc_prefix.clone(), dir.clone());
    let episode = EpisodeConfig {
        world_model: WorldModelSource::Observation,
        ..EpisodeConfig::default()
    };
    let events = Arc::new(Mutex::new(Vec::<String>::new()));
    let server = {
        let (ipc, episode, events) = (ipc.clone(), episode.clone(), Arc::clone(&events));
        thread::spawn(move || {
            let link = Link::open(&ipc, "test-serve").unwrap();
            let config = ServeConfig {
                episode,
                poll: Duration::from_millis(1),
                housekeeping: Duration::from_millis(20),
                exit_when_idle: Some(Duration::from_millis(200)),
            };
            let mut llm = SyntheticLlm::new(SyntheticConfig::default());
            serve(&link, &config, &mut llm, |e| {
                let text = match e {
                    ServeEvent::Planned { msg, .. } => {
                        format!("planned {} cycle {}", msg.observation, msg.cycle)
                    }
                    ServeEvent::Skipped { sequence, why } => format!("skipped {sequence}: {why}"),
                    ServeEvent::NewEpisode(k) => format!("episode {k}"),
                    other => format!("{other:?}"),
                };
                events.lock().unwrap().push(text);
            })
            .unwrap()
        })
    };

    let controller = Link::open(&ipc, "test-controller").unwrap();
    let publisher = controller.observation_publisher().unwrap();
    let plans = controller.plan_subscriber().unwrap();
    let start = Instant::now();
    while controller.observation_subscribers() == 0 || controller.plan_publishers() == 0 {
        assert!(
            start.elapsed() < Duration::from_secs(60),
            "serve did not start"
        );
        thread::sleep(Duration::from_millis(1));
    }

    let world = spawn_world(&episode).unwrap();
    let first: Observation = observe(&world, 0).unwrap();
    let mut bad = ObservationMsg::new(&first, 1, None);
    bad.road.scenario = 9;
    link::publish(&publisher, bad).unwrap();
    // Sent one at a time: the planner answers only the newest waiting.
    let wait_event = |what: &str| {
        let start = Instant::now();
        while !events.lock().unwrap().iter().any(|e| e.starts_with(what)) {
            assert!(
                start.elapsed() < Duration::from_secs(60),
                "no `{what}` in {:?}",
                events.lock().unwrap()
            );
            thread::sleep(Duration::from_millis(1));
        }
    };
    wait_event("skipped 0: malformed observation: unknown scenario code 9");

    link::publish(&publisher, ObservationMsg::new(&first, 2, None)).unwrap();
    let p0 = wait_for_plan(&plans, 0);
    assert_eq!(p0.cycle, 0);

    let mut nan = first.clone();
    nan.sequence = 1;
    nan.ego.speed = f32::NAN;
    link::publish(&publisher, ObservationMsg::new(&nan, 3, Some(0.5))).unwrap();
    wait_event("skipped 1: planner:");

    let mut next = first.clone();
    next.sequence = 1;
    link::publish(&publisher, ObservationMsg::new(&next, 4, Some(0.5))).unwrap();
    let p1 = wait_for_plan(&plans, 1);
    assert_eq!(p1.cycle, 1, "the episode lost its planner");
    assert_eq!(p1.sequence, 1);

    drop(publisher);
    assert_eq!(server.join().unwrap(), ServeEnd::Idle);
    let events = events.lock().unwrap().clone();
    assert_eq!(
        events.iter().filter(|e| e.starts_with("episode")).count(),
        1,
        "{events:?}"
    );
    drop(plans);
    drop(controller);
    // Both nodes gone: only iceoryx2's own management file may remain.
    let left = shm(&ipc.ipc_prefix);
    assert!(left.iter().all(|n| n.ends_with("global_mgmt")), "{left:?}");
}
