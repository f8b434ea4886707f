//! Digests of simulator states, for checking that a change to the
//! simulator leaves every state bit for bit as it was
//! (`scripts/sim_digest_compare.sh REV` runs it on `REV` and here).
//!
//! ```sh
//! cargo run --release -p ctrail-core --example sim_digest -- 400 25
//! ```
//!
//! For each scenario, both paper settings and seeds `0..SEEDS`: the scene
//! stepped `STEPS` policy steps with seeded random meta-actions, and beside
//! it the same scene with the ego on the IDM reference driver. After each
//! step one line, `scenario setting seed step digest`, the digest chaining
//! (FNV-1a, 64 bits) the step's outcome and every float of every vehicle
//! (as bits), its lanes, route, command, crash state and driver. Only
//! fields every version of the simulator has are read, so the digests of
//! two versions compare.

use std::fmt::Write as _;

use ctrail_core::Action;
use ctrail_core::observation::Scenario;
use ctrail_core::rng::{Pcg32, uniform01};
use ctrail_core::sim::World;
use ctrail_core::sim::kinematics::Driver;
use ctrail_core::sim::planning::{reference_step, reference_world};
use ctrail_core::sim::setup::{SceneConfig, spawn_scene};

/// FNV-1a over `text`, continuing from `hash`.
fn fnv(hash: &mut u64, text: &str) {
    for b in text.bytes() {
        *hash ^= u64::from(b);
        *hash = hash.wrapping_mul(0x0100_0000_01b3);
    }
}

/// Every state of `world` a step can change, floats as their bits.
fn state(world: &World) -> String {
    let mut s = String::new();
    let _ = write!(s, "t{:08x} f{} ", world.time().to_bits(), world.frames());
    for v in world.vehicles() {
        let floats = [
            v.position.x,
            v.position.y,
            v.position_carry.x,
            v.position_carry.y,
            v.heading,
            v.direction().x,
            v.direction().y,
            v.speed,
            v.target_speed,
            v.action.steering,
            v.action.acceleration,
        ];
        let _ = write!(s, "[{}", v.id);
        for x in floats {
            let _ = write!(s, " {:08x}", x.to_bits());
        }
        let impact = v.impact.map(|i| (i.x.to_bits(), i.y.to_bits()));
        let _ = write!(
            s,
            " {} {} {:?} {} {impact:?} ",
            v.lane.0, v.target_lane.0, v.route, v.crashed
        );
        match v.driver {
            Driver::Mdp(m) => {
                let _ = write!(s, "mdp{}]", m.speed_index);
            }
            Driver::Idm(i) => {
                let _ = write!(
                    s,
                    "idm{:016x} {:08x} {} {:?}]",
                    i.timer.to_bits(),
                    i.delta.to_bits(),
                    i.enable_lane_change,
                    i.yielding
                );
            }
        }
    }
    for o in world.objects() {
        let _ = write!(s, "o{}", o.crashed);
    }
    s
}

fn main() {
    let mut args = std::env::args().skip(1).map(|a| a.parse::<u64>());
    let seeds = args.next().and_then(Result::ok).unwrap_or(400);
    let steps = args.next().and_then(Result::ok).unwrap_or(25);
    let settings = [("seen", SceneConfig::SEEN), ("unseen", SceneConfig::UNSEEN)];
    for scenario in Scenario::ALL {
        for (name, setting) in &settings {
            for seed in 0..seeds {
                let mut world: World = match spawn_scene(scenario, setting, seed) {
                    Ok(w) => w,
                    Err(e) => {
                        println!("{} {name} {seed} spawn: {e}", scenario.name());
                        continue;
                    }
                };
                let mut reference = reference_world(&world).ok();
                let mut rng = Pcg32::new(seed, 99);
                let mut hash = 0xcbf2_9ce4_8422_2325u64;
                fnv(&mut hash, &state(&world));
                for step in 0..steps {
                    let k = (uniform01(&mut rng) * Action::COUNT as f32) as usize;
                    let action =
                        Action::from_index(k.min(Action::COUNT - 1)).unwrap_or(Action::Idle);
                    let outcome = world.step(action);
                    fnv(&mut hash, &format!("{outcome:?}"));
                    fnv(&mut hash, &state(&world));
                    if let Some(r) = reference.as_mut() {
                        reference_step(r);
                        fnv(&mut hash, &state(r));
                    }
                    println!("{} {name} {seed} {step} {hash:016x}", scenario.name());
                }
            }
        }
    }
}
