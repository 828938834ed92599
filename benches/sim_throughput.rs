//! Simulator throughput in steps per second: the whole fig4 run (trace included), and the
//! bare step loop for 1 DOF and 3 DOF, for every compensator.
//!
//! `cargo bench --bench sim_throughput`. See docs/BENCHMARKS.md.

use std::hint::black_box;
use std::time::Duration;

use criterion::{Criterion, Throughput, criterion_group, criterion_main};
use steadyhand::{CompensatorKind, Scenario, Simulator, simulate};

/// Steps per measured iteration of the step loops.
const STEPS: u64 = 10_000;

/// fig4 as a 3-DOF contact against a diagonal wall.
fn three_dof() -> Scenario {
    Scenario::preset("fig4-3dof").expect("preset")
}

fn whole_run(c: &mut Criterion) {
    let s = Scenario::preset("fig4").expect("preset");
    let mut g = c.benchmark_group("simulate_fig4_20s");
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

criterion_group! {
    name = benches;
    config = Criterion::default()
        .sample_size(10)
        .warm_up_time(Duration::from_millis(300))
        .measurement_time(Duration::from_secs(1));
    targets = whole_run, step_loops
}
criterion_main!(benches);
