//! One world step at 1 kHz: the rigid world ([`RigidWorld`], rapier3d-f64) with 1, 2 and 8
//! users among 50 bodies resting on a floor (boxes and balls, every probe pressing on one),
//! beside the core's [`ProbeWorld`] (one probe per user on a floor wall) with the same users.
//!
//! First a timed loop per case (20 000 steps after 2 000 of warm-up, each step timed into an
//! `hdrhistogram`) prints p50/p99/max; then criterion measures the mean of each.
//!
//! `cargo bench -p steadyhand-world --bench world_step`.

use std::hint::black_box;
use std::time::{Duration, Instant};

use criterion::{Criterion, criterion_group, criterion_main};
use hdrhistogram::Histogram;
use steadyhand_core::environment::{CouplingParams, EnvironmentConfig, ProbeParams, WallParams};
use steadyhand_core::world::config::{
    BallProbeParams, BodyConfig, Motion, RigidWorldConfig, ShapeConfig,
};
use steadyhand_core::{ProbeWorld, Vector, World};
use steadyhand_world::RigidWorld;

const COUPLING: CouplingParams = CouplingParams { stiffness: 1000.0, damping: 10.0 };
const PROBE: ProbeParams = ProbeParams { mass: 0.02, damping: 0.5 };
const BODIES: usize = 50;
const USER_COUNTS: [usize; 3] = [1, 2, 8];

/// Where body i rests: a 10 × 5 grid 8 cm apart.
fn spot(i: usize) -> [f64; 2] {
    [(i % 10) as f64 * 0.08 - 0.36, (i / 10) as f64 * 0.08 - 0.16]
}

/// 50 bodies (4 cm boxes and balls of 100 g) resting on the ground, and `users` probes each
/// resting on top of a body, 6 bodies apart.
fn rigid(users: usize) -> RigidWorld {
    let ground = BodyConfig {
        name: "floor".into(),
        shape: ShapeConfig::Ground,
        motion: Motion::Static,
        mass: None,
        friction: 0.5,
        restitution: 0.0,
        position: vec![0.0; 3],
        rotation: vec![0.0; 3],
    };
    let mut bodies = vec![ground];
    for i in 0..BODIES {
        let shape = if i % 2 == 0 {
            ShapeConfig::Box { half_extents: vec![0.02; 3] }
        } else {
            ShapeConfig::Ball { radius: 0.02 }
        };
        let [x, y] = spot(i);
        bodies.push(BodyConfig {
            name: format!("body{i}"),
            shape,
            motion: Motion::Dynamic,
            mass: Some(0.1),
            friction: 0.5,
            restitution: 0.0,
            position: vec![x, y, 0.02],
            rotation: vec![0.0; 3],
        });
    }
    let config = RigidWorldConfig {
        gravity: vec![0.0, 0.0, -9.81],
        probe: BallProbeParams { radius: 0.01 },
        bodies,
        solver: steadyhand_core::presets::rigid::SOLVER,
        target: None,
    };
    let origins: Vec<[f64; 3]> = (0..users)
        .map(|u| {
            let [x, y] = spot((u * 6) % BODIES);
            [x, y, 0.05]
        })
        .collect();
    RigidWorld::new(&config, COUPLING, PROBE, 0.001, &origins).expect("rigid world")
}

/// `users` probes on a floor wall at z = 0 (the core's probe world).
fn probes(users: usize) -> ProbeWorld<3> {
    let env = EnvironmentConfig {
        coupling: COUPLING,
        probe: PROBE,
        walls: vec![WallParams {
            position: vec![0.0; 3],
            normal: vec![0.0, 0.0, 1.0],
            stiffness: 3000.0,
            damping: 2.0,
        }],
    };
    ProbeWorld::new(&env, 0.001, users).expect("probe world")
}

/// Every port's reference at step k: pressing 1 cm into what is under it (1 N more or less,
/// at 1 Hz) and sliding ±5 mm sideways, so contacts stay active.
fn references(users: usize, k: u64, out: &mut Vec<(Vector<3>, Vector<3>)>) {
    out.clear();
    let t = k as f64 * 0.001;
    let w = std::f64::consts::TAU;
    for u in 0..users {
        let phase = u as f64;
        let x = Vector::<3>::new(0.005 * (w * t + phase).sin(), 0.0, -0.01 - 0.001 * (w * t).sin());
        let v =
            Vector::<3>::new(0.005 * w * (w * t + phase).cos(), 0.0, -0.001 * w * (w * t).cos());
        out.push((x, v));
    }
}

/// A world and its step buffers.
struct Bench<W> {
    world: W,
    users: usize,
    k: u64,
    refs: Vec<(Vector<3>, Vector<3>)>,
    f_e: Vec<Vector<3>>,
}

impl<W: World<3>> Bench<W> {
    fn new(world: W, users: usize) -> Self {
        let mut b =
            Self { world, users, k: 0, refs: Vec::new(), f_e: vec![Vector::zeros(); users] };
        for _ in 0..2000 {
            b.step();
        }
        b
    }

    fn step(&mut self) {
        references(self.users, self.k, &mut self.refs);
        self.world.step(black_box(&self.refs), &mut self.f_e);
        black_box(&self.f_e);
        self.k += 1;
    }
}

/// p50, p99 and max of one step (µs) over 20 000 steps.
fn percentiles<W: World<3>>(bench: &mut Bench<W>) -> (f64, f64, f64) {
    let mut h = Histogram::<u64>::new_with_bounds(1, 1_000_000_000, 3).expect("bounds");
    for _ in 0..20_000 {
        let start = Instant::now();
        bench.step();
        h.record(start.elapsed().as_nanos().max(1) as u64).expect("in range");
    }
    let us = |ns: u64| ns as f64 / 1000.0;
    (us(h.value_at_quantile(0.5)), us(h.value_at_quantile(0.99)), us(h.max()))
}

fn table() {
    println!("world step, 1 kHz, {BODIES} bodies in the rigid world (µs per step)");
    println!("| world | users | p50 | p99 | max |");
    println!("|---|---:|---:|---:|---:|");
    for users in USER_COUNTS {
        let (p50, p99, max) = percentiles(&mut Bench::new(rigid(users), users));
        println!("| rigid ({BODIES} bodies) | {users} | {p50:.1} | {p99:.1} | {max:.1} |");
        let (p50, p99, max) = percentiles(&mut Bench::new(probes(users), users));
        println!("| probes (1 wall) | {users} | {p50:.2} | {p99:.2} | {max:.2} |");
    }
}

fn world_step(c: &mut Criterion) {
    table();
    let mut g = c.benchmark_group("world_step");
    for users in USER_COUNTS {
        let mut bench = Bench::new(rigid(users), users);
        g.bench_function(format!("rigid_{BODIES}_bodies/{users}_users"), |b| {
            b.iter(|| bench.step())
        });
        let mut bench = Bench::new(probes(users), users);
        g.bench_function(format!("probes/{users}_users"), |b| b.iter(|| bench.step()));
    }
    g.finish();
}

criterion_group! {
    name = benches;
    config = Criterion::default().measurement_time(Duration::from_secs(3)).warm_up_time(Duration::from_secs(1));
    targets = world_step
}
criterion_main!(benches);
