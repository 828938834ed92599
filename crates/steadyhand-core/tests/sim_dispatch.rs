//! `simulate` runs each compensator compiled for its own pair of halves
//! (`CompensatorKind::with_halves`) and writes the trace into recycled columns; the step
//! loop of `Simulator::with_compensator` drives the boxed halves (`device_half`,
//! `environment_half`). Both are the same simulation: these tests hold the two tables of
//! halves to each other and the recycled columns to a fresh trace, bit for bit.

use steadyhand_core::sim::push_row;
use steadyhand_core::{CompensatorKind, Scenario, Simulator, Trace, simulate};

/// The scenario stepped one row at a time through the boxed halves into a fresh trace.
fn stepped<const N: usize>(s: &Scenario, kind: CompensatorKind) -> Trace {
    let mut sim = Simulator::<N>::with_compensator(s, kind).expect("simulator");
    let mut trace = Trace::with_capacity(N, s.dt, s.environment.walls.clone(), 0);
    for _ in 0..s.steps() {
        push_row(&mut trace, &sim.step());
    }
    trace
}

fn preset(name: &str, duration: f64) -> Scenario {
    let mut s = Scenario::preset(name).expect("preset");
    s.duration = duration;
    s
}

#[test]
fn every_compensator_runs_as_its_boxed_halves_step() {
    // A constant and a varying delay, 1 and 3 DOF, and an online hand estimate (the trace's
    // hand column); runs of 2.5 s, not a whole number of batches of rows.
    for (name, duration) in
        [("fig4", 2.5), ("fig5-both", 2.5), ("fig4-3dof", 2.5), ("hand-contact-online", 2.5)]
    {
        let s = preset(name, duration);
        for kind in CompensatorKind::ALL {
            let run = simulate(&s, kind).expect("simulate");
            let step = match s.dof {
                1 => stepped::<1>(&s, kind),
                3 => stepped::<3>(&s, kind),
                n => panic!("{name} has {n} DOF"),
            };
            assert_eq!(run.len(), s.steps(), "{name}/{kind}");
            assert_eq!(run.x_h.len(), s.steps() * s.dof, "{name}/{kind}");
            assert!(run == step, "{name}/{kind}: simulate differs from the step loop");
        }
        if name == "hand-contact-online" {
            let run = simulate(&s, CompensatorKind::Mmsp).expect("simulate");
            assert_eq!(run.hand.len(), s.steps(), "one hand estimate per step");
        }
    }
}

#[test]
fn a_trace_on_recycled_columns_holds_only_its_own_run() {
    // A long run dropped, then a shorter one and another compensator on its columns, then a
    // 3-DOF run: each the same as the run computed first on fresh memory.
    let (long, short) = (preset("fig4", 3.0), preset("fig4", 1.2));
    let wide = preset("fig4-3dof", 1.2);
    let first_short = stepped::<1>(&short, CompensatorKind::Mmsp);
    let first_tdpa = stepped::<1>(&short, CompensatorKind::Tdpa);
    let first_wide = stepped::<3>(&wide, CompensatorKind::Mmsp);
    for _ in 0..3 {
        drop(simulate(&long, CompensatorKind::Mmsp).expect("simulate"));
        assert!(simulate(&short, CompensatorKind::Mmsp).expect("simulate") == first_short);
        assert!(simulate(&short, CompensatorKind::Tdpa).expect("simulate") == first_tdpa);
        let wide_run = simulate(&wide, CompensatorKind::Mmsp).expect("simulate");
        assert_eq!(wide_run.x_e.len(), wide.steps() * 3);
        assert!(wide_run == first_wide);
    }
    // Traces kept alive side by side never share a column.
    let (a, b) = (
        simulate(&short, CompensatorKind::Mmsp).expect("simulate"),
        simulate(&short, CompensatorKind::Mmsp).expect("simulate"),
    );
    assert_ne!(a.x_h.as_ptr(), b.x_h.as_ptr());
    assert!(a == b);
}
