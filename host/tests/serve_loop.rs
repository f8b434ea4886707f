//! `serve()` in this process against a hand-driven controller over real
//! iceoryx2 shared memory: every observation gets an answer on the plan
//! channel — a plan, the same plan again, or a refusal naming its reason
//! and field — and a refusal costs the episode nothing. Each test has its
//! own iceoryx2 prefix and root folder. Waits are on conditions, with a
//! generous limit that only a hung loop reaches; nothing here asserts a
//! duration.
#![allow(clippy::unwrap_used, clippy::indexing_slicing, clippy::panic)]

use ctrail_core::observation::{Observation, Scenario};
use ctrail_core::sim::World;
use ctrail_core::sim::planning::observe;
use ctrail_core::sim::setup::{SceneConfig, spawn_scene};
use ctrail_host::episode::{EpisodeConfig, WorldModelSource};
use ctrail_host::serve::{ServeConfig, ServeEnd, ServeEvent, serve};
use ctrail_host::synthetic::{SyntheticConfig, SyntheticLlm};
use ctrail_ipc::link::{self, IpcArgs, Link, ObservationPublisher, PlanSubscriber, Poll};
use ctrail_ipc::msg::NEIGHBOURS;
use ctrail_ipc::{Field, ObservationMsg, PlanMsg, Problem, Reason, Refusal, Status, VehicleField};
use std::sync::{Arc, Mutex};
use std::thread::{self, JoinHandle};
use std::time::{Duration, Instant};

/// Only a hung loop takes this long.
const HUNG: Duration = Duration::from_secs(120);

/// This test's files in /dev/shm.
fn shm(prefix: &str) -> Vec<String> {
    std::fs::read_dir("/dev/shm")
        .unwrap()
        .filter_map(Result::ok)
        .map(|e| e.file_name().to_string_lossy().into_owned())
        .filter(|n| n.starts_with(prefix))
        .collect()
}

/// `serve()` on a thread of its own and a controller's two ports.
struct Harness {
    prefix: String,
    dir: std::path::PathBuf,
    server: Option<JoinHandle<ServeEnd>>,
    events: Arc<Mutex<Vec<String>>>,
    publisher: Option<ObservationPublisher>,
    plans: Option<PlanSubscriber>,
    controller: Option<Link>,
    stamp: u64,
}

impl Harness {
    fn start(test: &str) -> Harness {
        let prefix = format!("ctrailsl{}{test}_", std::process::id());
        let dir = std::env::temp_dir().join(format!("ctrail-serve-loop-{prefix}"));
        let ipc = IpcArgs {
            ipc_prefix: prefix.clone(),
            ipc_root: Some(dir.join("iceoryx2")),
        };
        let events = Arc::new(Mutex::new(Vec::<String>::new()));
        let server = {
            let (ipc, events) = (ipc.clone(), Arc::clone(&events));
            thread::spawn(move || {
                let link = Link::open(&ipc, "test-serve").unwrap();
                let config = ServeConfig {
                    episode: EpisodeConfig {
                        world_model: WorldModelSource::Observation,
                        ..EpisodeConfig::default()
                    },
                    poll: Poll::Sleep(Duration::from_millis(1)),
                    housekeeping: Duration::from_millis(20),
                    exit_when_idle: Some(Duration::from_millis(200)),
                };
                let mut llm = SyntheticLlm::new(SyntheticConfig::default());
                serve(&link, &config, &mut llm, |e| {
                    let text = match e {
                        ServeEvent::NewEpisode { episode, sequence } => {
                            format!("episode {episode} at {sequence}")
                        }
                        ServeEvent::Refused {
                            refusal, detail, ..
                        } => {
                            format!("refused {refusal}: {detail}")
                        }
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
            assert!(start.elapsed() < HUNG, "serve did not start");
            thread::sleep(Duration::from_millis(1));
        }
        Harness {
            prefix,
            dir,
            server: Some(server),
            events,
            publisher: Some(publisher),
            plans: Some(plans),
            controller: Some(controller),
            stamp: 0,
        }
    }

    /// Publishes `msg` (stamped anew) and returns the next plan message,
    /// which must answer it.
    fn ask(&mut self, mut msg: ObservationMsg) -> PlanMsg {
        self.stamp += 1;
        msg.timestamp_ns = self.stamp;
        link::publish(self.publisher.as_ref().unwrap(), msg).unwrap();
        let start = Instant::now();
        loop {
            let mut got = Vec::new();
            link::drain(self.plans.as_ref().unwrap(), |p| got.push(p)).unwrap();
            if let Some(first) = got.first() {
                assert_eq!(got.len(), 1, "one answer per observation: {got:?}");
                assert_eq!(
                    (first.episode, first.observation),
                    (msg.episode, msg.sequence),
                    "the answer is to the observation just sent"
                );
                return *first;
            }
            assert!(
                start.elapsed() < HUNG,
                "no answer to episode {} observation {}; events {:?}",
                msg.episode,
                msg.sequence,
                self.events.lock().unwrap()
            );
            thread::sleep(Duration::from_millis(1));
        }
    }

    /// Stops the controller, lets serve go idle and exit, and checks that
    /// nothing is left.
    fn finish(mut self) -> Vec<String> {
        drop(self.publisher.take());
        assert_eq!(self.server.take().unwrap().join().unwrap(), ServeEnd::Idle);
        drop(self.plans.take());
        drop(self.controller.take());
        let left = shm(&self.prefix);
        assert!(left.iter().all(|n| n.ends_with("global_mgmt")), "{left:?}");
        self.events.lock().unwrap().clone()
    }
}

impl Drop for Harness {
    fn drop(&mut self) {
        for n in shm(&self.prefix) {
            let _ = std::fs::remove_file(std::path::Path::new("/dev/shm").join(n));
        }
        let _ = std::fs::remove_dir_all(&self.dir);
    }
}

fn scene(seed: u64, vehicles: u16) -> World {
    let config = SceneConfig {
        vehicles,
        ..SceneConfig::SEEN
    };
    spawn_scene(Scenario::Highway, &config, seed).unwrap()
}

fn refusal_of(answer: &PlanMsg) -> Refusal {
    match answer.status() {
        Ok(Status::Refused(r)) => r,
        other => panic!("not a refusal: {other:?} {answer:?}"),
    }
}

/// A message of random bytes, field by field (xorshift64*).
fn random_msg(state: &mut u64) -> ObservationMsg {
    let mut next = || {
        *state ^= *state >> 12;
        *state ^= *state << 25;
        *state ^= *state >> 27;
        state.wrapping_mul(0x2545_F491_4F6C_DD1D)
    };
    let mut m = ObservationMsg::new(0, &Observation::default(), 0, None).unwrap();
    m.episode = next();
    m.sequence = next();
    m.time = f32::from_bits(next() as u32);
    m.reward = f32::from_bits(next() as u32);
    let b = next().to_le_bytes();
    (m.has_reward, m.neighbour_count, m.reserved) = (b[0], b[1], [b[2], b[3]]);
    (m.road.scenario, m.road.lanes, m.road.reserved) = (b[4], b[5], [b[6], b[7]]);
    m.road.speed_limit = f32::from_bits(next() as u32);
    m.road.length = f32::from_bits(next() as u32);
    for v in std::iter::once(&mut m.ego).chain(m.neighbours.iter_mut()) {
        v.id = next() as u32;
        v.lane = next() as i32;
        v.target_lane = next() as i32;
        for f in [
            &mut v.x,
            &mut v.y,
            &mut v.heading,
            &mut v.speed,
            &mut v.accel,
            &mut v.target_speed,
        ] {
            *f = f32::from_bits(next() as u32);
        }
    }
    m
}

#[test]
fn every_bad_observation_gets_a_typed_refusal_and_the_episode_keeps_its_planner() {
    let mut h = Harness::start("bad");
    let world = scene(0, 15);
    let episode = 0x5EED;
    let first: Observation = observe(&world, 0).unwrap();
    let msg0 = ObservationMsg::new(episode, &first, 0, None).unwrap();
    let p0 = h.ask(msg0);
    assert_eq!(p0.status(), Ok(Status::Planned));
    assert_eq!(p0.cycle, 0);

    let mut obs1 = first.clone();
    obs1.sequence = 1;
    let good1 = ObservationMsg::new(episode, &obs1, 0, Some(0.5)).unwrap();
    type Spoil = fn(&mut ObservationMsg);
    let message = Refusal::new;
    let invalid = |field, problem| Refusal {
        reason: Reason::Invalid,
        problem: Some(problem),
        field,
    };
    let ego = Field::Ego;
    let neighbour = Field::Neighbour;
    let table: [(&str, Spoil, Refusal); 16] = [
        (
            "NaN in the ego",
            |m| m.ego.x = f32::NAN,
            invalid(ego(VehicleField::X), Problem::NonFinite),
        ),
        (
            "inf in the ego",
            |m| m.ego.speed = f32::INFINITY,
            invalid(ego(VehicleField::Speed), Problem::NonFinite),
        ),
        (
            "NaN in a neighbour",
            |m| m.neighbours[2].heading = f32::NAN,
            invalid(neighbour(2, VehicleField::Heading), Problem::NonFinite),
        ),
        (
            "-inf in a neighbour",
            |m| m.neighbours[0].y = f32::NEG_INFINITY,
            invalid(neighbour(0, VehicleField::Y), Problem::NonFinite),
        ),
        (
            "a speed above its range",
            |m| m.neighbours[1].speed = 1e30,
            invalid(neighbour(1, VehicleField::Speed), Problem::AboveRange),
        ),
        (
            "two vehicles with one id",
            |m| m.neighbours[3].id = m.ego.id,
            invalid(neighbour(3, VehicleField::Id), Problem::RepeatedId),
        ),
        (
            "neighbour count over capacity",
            |m| m.neighbour_count = 32,
            message(Reason::OverCapacity, Field::NeighbourCount),
        ),
        (
            "unknown scenario code",
            |m| m.road.scenario = 7,
            message(Reason::UnknownCode, Field::RoadScenario),
        ),
        (
            "a lane the road does not have",
            |m| m.ego.lane = 9,
            invalid(ego(VehicleField::Lane), Problem::AboveRange),
        ),
        (
            "a negative lane",
            |m| m.neighbours[4].target_lane = -1,
            invalid(neighbour(4, VehicleField::TargetLane), Problem::BelowRange),
        ),
        (
            "no lanes",
            |m| m.road.lanes = 0,
            invalid(Field::RoadLanes, Problem::BelowRange),
        ),
        (
            "has_reward neither 0 nor 1",
            |m| m.has_reward = 2,
            message(Reason::NotAFlag, Field::HasReward),
        ),
        (
            "NaN reward",
            |m| m.reward = f32::NAN,
            invalid(Field::Reward, Problem::NonFinite),
        ),
        (
            "reward over 1",
            |m| m.reward = 3.0,
            invalid(Field::Reward, Problem::AboveRange),
        ),
        (
            "a reserved byte set",
            |m| m.reserved[0] = 0xFF,
            message(Reason::ReservedNotZero, Field::Reserved),
        ),
        (
            "a road reserved byte set",
            |m| m.road.reserved[1] = 1,
            message(Reason::ReservedNotZero, Field::RoadReserved),
        ),
    ];
    for (what, spoil, expected) in table {
        let mut m = good1;
        spoil(&mut m);
        let answer = h.ask(m);
        assert_eq!(refusal_of(&answer), expected, "{what}");
        assert_eq!(
            answer.plan(),
            Err(ctrail_ipc::MsgError::Refused(refusal_of(&answer)))
        );
        assert_eq!(
            answer.cycle, 1,
            "{what}: the episode's planner made one plan"
        );
    }
    let mut rng = 0x9E37_79B9_7F4A_7C15;
    for _ in 0..20 {
        let m = random_msg(&mut rng);
        let answer = h.ask(m);
        let r = refusal_of(&answer);
        assert_ne!(r.reason, Reason::Planner, "random bytes: {r}");
    }

    // The episode goes on where it was: its planner's second plan.
    let p1 = h.ask(good1);
    assert_eq!(p1.status(), Ok(Status::Planned));
    assert_eq!(p1.cycle, 1, "the episode lost its planner");
    // The same observation again: the same plan, marked resent.
    let again = h.ask(good1);
    assert_eq!(again.status(), Ok(Status::Resent));
    assert_eq!(again.plan(), p1.plan());
    assert_eq!(again.sequence, p1.sequence);
    // Its sequence number with other contents, or one that goes back.
    let mut other = good1;
    other.ego.speed += 1.0;
    assert_eq!(
        refusal_of(&h.ask(other)),
        Refusal::new(Reason::SequenceReused, Field::Sequence)
    );
    assert_eq!(
        refusal_of(&h.ask(msg0)),
        Refusal::new(Reason::SequenceBackwards, Field::Sequence)
    );
    let mut obs2 = first.clone();
    obs2.sequence = 2;
    let p2 = h.ask(ObservationMsg::new(episode, &obs2, 0, Some(0.25)).unwrap());
    assert_eq!((p2.status(), p2.cycle), (Ok(Status::Planned), 2));

    let events = h.finish();
    assert_eq!(
        events.iter().filter(|e| e.starts_with("episode")).count(),
        1,
        "{events:?}"
    );
}

#[test]
fn a_full_observation_is_planned_for() {
    let mut h = Harness::start("full");
    // The ego and 31 others: the most a planner world holds.
    let world = scene(1, 31);
    let full: Observation = observe(&world, 0).unwrap();
    assert_eq!(full.neighbours.len(), NEIGHBOURS);
    let msg = ObservationMsg::new(1, &full, 0, None).unwrap();
    assert_eq!(usize::from(msg.neighbour_count), NEIGHBOURS);
    let answer = h.ask(msg);
    assert_eq!(answer.status(), Ok(Status::Planned), "{answer:?}");
    h.finish();
}

#[test]
fn a_new_episode_id_gets_a_fresh_planner_and_the_old_one_is_not_answered_for_it() {
    let mut h = Harness::start("two");
    let a: Observation = observe(&scene(3, 15), 0).unwrap();
    let b: Observation = observe(&scene(4, 15), 0).unwrap();
    let pa = h.ask(ObservationMsg::new(3, &a, 0, None).unwrap());
    let pb = h.ask(ObservationMsg::new(4, &b, 0, None).unwrap());
    assert_eq!((pa.episode, pb.episode), (3, 4));
    assert_eq!(
        (pa.cycle, pb.cycle),
        (0, 0),
        "a fresh planner for episode 4"
    );
    // Back to episode 3 at a later step: a fresh planner again (one
    // episode is kept at a time), and its reward is not taken.
    let mut a1 = a.clone();
    a1.sequence = 1;
    let pa1 = h.ask(ObservationMsg::new(3, &a1, 0, Some(0.5)).unwrap());
    assert_eq!((pa1.status(), pa1.cycle), (Ok(Status::Planned), 0));
    let events = h.finish();
    let episodes: Vec<&String> = events.iter().filter(|e| e.starts_with("episode")).collect();
    assert_eq!(
        episodes,
        ["episode 3 at 0", "episode 4 at 0", "episode 3 at 1"]
    );
}

#[test]
fn an_older_observation_still_waiting_is_refused_as_superseded() {
    let mut h = Harness::start("sup");
    let world = scene(0, 15);
    let obs0: Observation = observe(&world, 0).unwrap();
    let mut obs1 = obs0.clone();
    obs1.sequence = 1;
    // Both published before serve looks: it plans for the newest only.
    let m0 = ObservationMsg::new(9, &obs0, 1, None).unwrap();
    let m1 = ObservationMsg::new(9, &obs1, 2, None).unwrap();
    let publisher = h.publisher.as_ref().unwrap();
    link::publish(publisher, m0).unwrap();
    link::publish(publisher, m1).unwrap();
    let mut answers = Vec::new();
    let start = Instant::now();
    while answers.len() < 2 {
        link::drain(h.plans.as_ref().unwrap(), |p| answers.push(p)).unwrap();
        assert!(start.elapsed() < HUNG, "{answers:?}");
        thread::sleep(Duration::from_millis(1));
    }
    // serve may have seen them in one look or in two.
    let statuses: Vec<(u64, Status)> = answers
        .iter()
        .map(|p| (p.observation, p.status().unwrap()))
        .collect();
    let superseded = Status::Refused(Refusal::new(Reason::Superseded, Field::Sequence));
    assert!(
        statuses == [(0, superseded), (1, Status::Planned)]
            || statuses == [(0, Status::Planned), (1, Status::Planned)],
        "{statuses:?}"
    );
    let again = h.ask(ObservationMsg::new(9, &obs1, 3, None).unwrap());
    assert_eq!(again.status(), Ok(Status::Resent));
    h.finish();
}
