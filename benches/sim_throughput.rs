//! Simulator throughput in steps per second: the whole fig4 run (trace included), and the
//! bare step loop for 1 DOF and 3 DOF, for every compensator; then a sweep's worth of runs:
//! 10 000 ten-second fig4 runs with MMSP, their metrics computed, on every core (one thread
//! per core taking runs in turn, as the Python `sweep` does with rayon), timed once.
//!
//! `cargo bench --bench sim_throughput`; `STEADYHAND_BENCH_SWEEP_RUNS` (default 10 000) sizes
//! the sweep. See docs/BENCHMARKS.md.

use std::hint::black_box;
use std::time::Duration;

use std::sync::atomic::{AtomicUsize, Ordering};
use std::time::Instant;

use criterion::{Criterion, Throughput, criterion_group, criterion_main};
use steadyhand::{CompensatorKind, Metrics, Scenario, Simulator, simulate};

/// Steps per measured iteration of the step loops.
const STEPS: u64 = 10_000;

/// fig4 as a 3-DOF contact against a diagonal wall.
fn three_dof() -> Scenario {
    Scenario::preset("fig4-3dof").expect("preset")
}

fn whole_run(c: &mut Criterion) {
    let s = Scenario::preset("fig4").expect("preset");
    let mut g = c.benchmark_group("simulate_fig4_20s");
    // Twice the samples and time of the other groups: a run is 1 ms, and on shared cores a
    // few slow samples move the mean of ten.
    g.sample_size(20).measurement_time(Duration::from_secs(2));
    g.throughput(Throughput::Elements(s.steps() as u64));
    for kind in CompensatorKind::ALL {
        g.bench_function(kind.name(), |b| {
            b.iter(|| black_box(simulate(black_box(&s), kind).expect("simulate")))
        });
    }
    g.finish();
}

fn step_loop<const N: usize>(c: &mut Criterion, name: &str, s: &Scenario) {
    let mut g = c.benchmark_group(name);
    g.throughput(Throughput::Elements(STEPS));
    for kind in CompensatorKind::ALL {
        g.bench_function(kind.name(), |b| {
            b.iter_batched_ref(
                || Simulator::<N>::with_compensator(s, kind).expect("simulator"),
                |sim| {
                    for _ in 0..STEPS {
                        black_box(sim.step());
                    }
                },
                criterion::BatchSize::LargeInput,
            )
        });
    }
    g.finish();
}

fn step_loops(c: &mut Criterion) {
    step_loop::<1>(c, "step_loop_1dof_fig4", &Scenario::preset("fig4").expect("preset"));
    step_loop::<3>(c, "step_loop_3dof_fig4", &three_dof());
}

/// 10 000 ten-second fig4 runs (MMSP) and their metrics on every core: the wall time, once
/// (a criterion sample would be minutes).
fn sweep(_: &mut Criterion) {
    let runs: usize = std::env::var("STEADYHAND_BENCH_SWEEP_RUNS")
        .ok()
        .and_then(|v| v.parse().ok())
        .unwrap_or(10_000);
    let mut s = Scenario::preset("fig4").expect("preset");
    s.duration = 10.0;
    let cores = std::thread::available_parallelism().map_or(1, |n| n.get());
    let next = AtomicUsize::new(0);
    let start = Instant::now();
    let bounded = std::thread::scope(|scope| {
        let workers: Vec<_> = (0..cores)
            .map(|_| {
                scope.spawn(|| {
                    let mut bounded = 0usize;
                    while next.fetch_add(1, Ordering::Relaxed) < runs {
                        let trace = simulate(&s, CompensatorKind::Mmsp).expect("simulate");
                        bounded += usize::from(black_box(Metrics::of(&trace)).bounded);
                    }
                    bounded
                })
            })
            .collect();
        workers.into_iter().map(|w| w.join().expect("worker")).sum::<usize>()
    });
    let wall = start.elapsed();
    assert_eq!(bounded, runs, "every fig4 run under MMSP is bounded");
    let steps = runs as f64 * s.steps() as f64;
    println!(
        "sweep: {runs} ten-second fig4 runs (MMSP) with metrics on {cores} cores: {:.2} s, \
         {:.1} M steps/s in all",
        wall.as_secs_f64(),
        steps / wall.as_secs_f64() / 1e6
    );
}

criterion_group! {
    name = benches;
    config = Criterion::default()
        .sample_size(10)
        .warm_up_time(Duration::from_millis(300))
        .measurement_time(Duration::from_secs(1));
    targets = whole_run, step_loops, sweep
}
criterion_main!(benches);
