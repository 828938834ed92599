//! Fuzz target `scenario_toml`: scenario files (`steadyhand_core::scenario`), the input as
//! UTF-8 TOML text (other inputs are skipped).
//!
//! [`Scenario::from_toml_str`] parses and validates; it must never panic, whatever the text.
//! For a scenario it accepts, asserts what the CLI and the simulator rely on next:
//! - it survives the round trip through [`Scenario::to_toml_string`] unchanged (the docs
//!   promise that `from_toml_str` reads back what `to_toml_string` writes);
//! - each of its users ([`Scenario::user_scenarios`], one for a single-user scenario)
//!   validates on its own and builds an MMSP [`Simulator`] of the scenario's DOF, which
//!   runs its first steps without panicking: validation is the only gate before a run, so
//!   a validated scenario that a constructor refuses or that panics is a bug.
#![no_main]

use libfuzzer_sys::fuzz_target;
use steadyhand_core::{CompensatorKind, Scenario, Simulator};

/// Steps each user's simulator runs.
const STEPS: usize = 16;

fn simulate<const N: usize>(user: &Scenario) {
    let mut sim = Simulator::<N>::with_compensator(user, CompensatorKind::Mmsp)
        .unwrap_or_else(|e| panic!("a validated scenario builds no simulator: {e}"));
    for _ in 0..STEPS.min(user.steps()) {
        sim.step();
    }
}

fuzz_target!(|data: &[u8]| {
    let Ok(text) = std::str::from_utf8(data) else { return };
    let Ok(scenario) = Scenario::from_toml_str(text) else { return };

    let written = scenario.to_toml_string().expect("a valid scenario serialises");
    let back = Scenario::from_toml_str(&written).unwrap_or_else(|e| {
        panic!("to_toml_string wrote what from_toml_str refuses: {e}\n{written}")
    });
    assert_eq!(back, scenario, "the TOML round trip changed the scenario:\n{written}");

    let _ = scenario.compensator_params();
    let users = scenario.user_scenarios().expect("a validated scenario has its users");
    assert!(!users.is_empty());
    for user in &users {
        user.validate().unwrap_or_else(|e| panic!("user {} does not validate: {e}", user.name));
        match user.dof {
            1 => simulate::<1>(user),
            2 => simulate::<2>(user),
            3 => simulate::<3>(user),
            4 => simulate::<4>(user),
            5 => simulate::<5>(user),
            6 => simulate::<6>(user),
            d => panic!("a validated scenario with {d} DOF"),
        }
    }
});
