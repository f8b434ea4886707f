//! Benchmarks of the compact simulator (issue 3, item 3): policy steps per
//! second on highway-v0 with 8, 16 and 32 vehicles, and the cost of forking
//! a world (`World::clone`, what the search does per simulation).
//!
//! ```sh
//! cargo bench -p ctrail-core --bench sim
//! ```
//!
//! Worlds come from the sim's seeded highway spawner with highway-v0's
//! defaults (4 lanes, density 1) but `vehicles_count = n - 1`, so that `n`
//! counts the ego too (16 vehicles: highway-env's `vehicles_count 15` plus
//! the ego). All three fit the default capacity `World` (`N = 32`).
//! One policy step is 15 frames; throughput is printed in policy steps per
//! second (`elem/s`). Each iteration forks one of eight spawned worlds
//! (outside the timing) and plays a fixed, seeded sequence of
//! [`STEPS`] meta-actions on it.

use std::hint::black_box;
use std::time::Duration;

use criterion::{BatchSize, BenchmarkId, Criterion, Throughput, criterion_group, criterion_main};
use ctrail_core::Action;
use ctrail_core::sim::scenario::spawn_highway;
use ctrail_core::sim::{HighwayConfig, SimConfig, World};

/// Policy steps per iteration.
const STEPS: usize = 10;
/// Spawned worlds per vehicle count.
const WORLDS: u64 = 8;

/// A xorshift stream of uniform variates in `[0, 1)`.
fn uniform(seed: u64) -> impl FnMut() -> f32 {
    let mut s = seed.wrapping_mul(0x9E37_79B9_7F4A_7C15) | 1;
    move || {
        s ^= s << 13;
        s ^= s >> 7;
        s ^= s << 17;
        (s >> 40) as f32 / (1u64 << 24) as f32
    }
}

/// Seeded highway-v0 worlds of `vehicles` vehicles, the ego included.
fn worlds(vehicles: u16) -> Vec<World> {
    let cfg = HighwayConfig {
        vehicles_count: vehicles.saturating_sub(1),
        ..HighwayConfig::default()
    };
    (1..=WORLDS)
        .filter_map(|seed| spawn_highway(&cfg, SimConfig::default(), &mut uniform(seed)).ok())
        .collect()
}

/// A fixed sequence of uniformly drawn meta-actions.
fn actions() -> [Action; STEPS] {
    let mut u = uniform(42);
    core::array::from_fn(|_| {
        let k = (u() * Action::ALL.len() as f32) as usize;
        Action::ALL.get(k).copied().unwrap_or(Action::Idle)
    })
}

fn policy_steps(c: &mut Criterion) {
    let plan = actions();
    let mut group = c.benchmark_group("highway policy steps");
    group.throughput(Throughput::Elements(STEPS as u64));
    group.sample_size(30);
    group.warm_up_time(Duration::from_secs(1));
    group.measurement_time(Duration::from_secs(4));
    for vehicles in [8u16, 16, 32] {
        let pool = worlds(vehicles);
        if pool.is_empty() {
            eprintln!("spawning {vehicles} vehicles failed: skipped");
            continue;
        }
        group.bench_with_input(BenchmarkId::new("vehicles", vehicles), &pool, |b, pool| {
            let mut next = pool.iter().cycle();
            b.iter_batched(
                || next.next().cloned(),
                |world| {
                    if let Some(mut w) = world {
                        for &a in &plan {
                            let _ = black_box(w.step(a));
                        }
                        black_box(w);
                    }
                },
                BatchSize::SmallInput,
            );
        });
    }
    group.finish();
}

fn fork(c: &mut Criterion) {
    let mut group = c.benchmark_group("world clone");
    group.throughput(Throughput::Elements(1));
    group.sample_size(30);
    group.warm_up_time(Duration::from_secs(1));
    group.measurement_time(Duration::from_secs(2));
    eprintln!(
        "size_of::<World>() = {} bytes (N = 32 vehicles, L = 32 lanes)",
        core::mem::size_of::<World>()
    );
    for vehicles in [8u16, 16, 32] {
        let Some(world) = worlds(vehicles).into_iter().next() else {
            continue;
        };
        group.bench_with_input(BenchmarkId::new("vehicles", vehicles), &world, |b, w| {
            b.iter(|| {
                // Built in place, as a search forks its root.
                let fork = black_box(w).clone();
                black_box(&fork);
            });
        });
    }
    group.finish();
}

criterion_group!(benches, policy_steps, fork);
criterion_main!(benches);
