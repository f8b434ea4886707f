//! The smallest controller: one observation out, its answer back
//! (docs/ipc.md, "A minimal client in Rust"). Start `ctrail serve`, then
//! `cargo run -p ctrail-ipc --example minimal_client`.
use ctrail_core::observation::{Observation, RoadObservation, Scenario, VehicleObservation};
use ctrail_ipc::link::{self, IpcArgs, Link};
use ctrail_ipc::{ObservationMsg, Status};
use std::time::{Duration, Instant};

fn main() -> Result<(), Box<dyn std::error::Error>> {
    let link = Link::open(&IpcArgs::default(), "minimal-client")?;
    let publisher = link.observation_publisher()?;
    let plans = link.plan_subscriber()?;
    // A 4-lane highway, the ego in lane 1 at 25 m/s, one car 30 m ahead.
    let car = |id, x, lane: i32| VehicleObservation {
        id,
        x,
        y: 4.0 * lane as f32,
        speed: 25.0,
        lane,
        target_lane: lane,
        target_speed: 25.0,
        ..Default::default()
    };
    let mut observation = Observation {
        road: RoadObservation {
            scenario: Scenario::Highway,
            lanes: 4,
            speed_limit: 30.0,
            length: 10_000.0,
        },
        ego: car(0, 100.0, 1),
        ..Default::default()
    };
    observation
        .neighbours
        .push(car(1, 130.0, 1))
        .map_err(|_| "no room for a neighbour")?;
    let episode = 0x0123_4567_89ab_cdef; // pick a fresh random one per episode
    let msg = ObservationMsg::new(episode, &observation, 0, None)?;
    let start = Instant::now();
    while start.elapsed() < Duration::from_secs(30) {
        link::connect(&publisher)?; // a planner that subscribed late gets the history
        if link.observation_subscribers() > 0 {
            break;
        }
        std::thread::sleep(Duration::from_millis(10));
    }
    link::publish(&publisher, msg)?;
    while start.elapsed() < Duration::from_secs(30) {
        let mut answer = None;
        link::drain(&plans, |p| {
            // Someone else's plan (another episode, an old one) is not ours.
            if p.episode == episode && p.observation == msg.sequence {
                answer = Some(p);
            }
        })?;
        if let Some(p) = answer {
            match p.status()? {
                Status::Refused(why) => println!("refused: {why}"),
                _ => println!("action {} (C_t {:.3})", p.action()?.name(), p.c_t),
            }
            return Ok(());
        }
        std::thread::sleep(Duration::from_micros(200));
    }
    Err("no answer within 30 s: is `ctrail serve` running with the same prefix?".into())
}
