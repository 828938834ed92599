//! # steadyhand-world
//!
//! A rigid-body world for the shared VE of the paper *Stable shared virtual environment
//! haptic interaction under time-varying delay*: boxes, balls, cylinders and a ground under
//! gravity (rapier3d-f64, f64 throughout, z up), touched by K users at once, one port each.
//!
//! ## The model
//!
//! Each user is a **port**: a ball probe at `p` that the virtual coupling C(s) pulls toward
//! that user's reference, `origin_i + x_mr`, with
//! `F_e = K_c (origin_i + x_mr − p) + B_c (ẋ_mr − ṗ)`. The user's VE half computes x_mr
//! from x_h(t − τ1) (MMSP, eq. 5) and returns F_e through τ2 to the device. By eq. (8), with
//! MMSP the VE sees each user as the passive mass-damper (M̂ᵢ, B̂ᵢ) driven by the exogenous
//! F_hᵢ(t − τ1ᵢ): the delays have left the loop that closes through the world. A passive
//! world with passive ports is therefore stable whatever each user's τ1ᵢ(t), τ2ᵢ(t) do. The
//! world's passivity is not assumed here but **measured** ([`EnergyAccount`]): the energy
//! that entered through the couplings, Σ F_e·ṗ dt, against what the world stores.
//!
//! - [`RigidWorld`] implements the core's `World<3>`: build it from a scenario with
//!   `[world] kind = "rigid"` ([`RigidWorld::from_scenario`]), step it with every port's
//!   (x_mr, ẋ_mr), read every port's F_e. Users can leave and come back
//!   ([`RigidWorld::park`], [`RigidWorld::unpark`]) without the others feeling it.
//! - [`simulate`] runs a whole shared scenario, rigid or probe world, and returns each
//!   user's trace with the bodies' paths, the energy books and the target distance.
//!
//! ## One step
//!
//! From the state at the start of the step, each port's F_e is computed and applied to its
//! probe as an external force together with the probe damping `−b_e ṗ`; then the world steps
//! once by dt (explicit in the coupling: for m_e = 0.02 kg, K_c = 1000 N/m, B_c = 10 N·s/m at
//! dt = 1 ms the free probe's update has eigenvalues 0.89 and 0.53, well inside the unit
//! circle). The probe translates only (a 3-DOF device renders no torque), so friction at its
//! contacts grips instead of rolling it, and gravity does not act on it (it is a virtual
//! pen). A probe–body contact has the body's friction and restitution.
//!
//! ## Solver settings, measured
//!
//! `world.solver` maps onto rapier 0.36's `IntegrationParameters`
//! ([`rigid::integration_parameters`]): `iterations` → `num_solver_iterations`,
//! `contact_frequency` / `contact_damping_ratio` → `contact_softness` and
//! `static_contact_softness` (both), `ccd` → CCD on probes and dynamic bodies
//! (`max_ccd_substeps` 1, or 0 to turn every CCD off). The rigid presets use **8 iterations,
//! CCD, 250 Hz, ζ = 5** (`steadyhand_core::presets::rigid::SOLVER`, also the defaults of
//! `SolverParams`), chosen on these
//! measurements (dt = 1 ms, probe radius 1 cm, the presets' coupling and probe):
//!
//! | contact frequency | a probe pressed with its reference 5 cm behind the top of a static 1 cm plate: sinks | F_e | ripple (peak-to-peak after 2 s) |
//! |---:|---:|---:|---:|
//! | 60 Hz | 13.0 mm | 37.0 N | < 1e-6 N |
//! | 120 Hz | 4.0 mm | 46.0 N | < 1e-6 N |
//! | **250 Hz** (`SolverParams` default) | **1.0 mm** | **49.0 N** | **< 1e-6 N** |
//! | 500 Hz | 0.25 mm | 49.7 N | < 1e-6 N |
//! | 1000 Hz | 0.06 mm | 49.9 N | < 1e-6 N |
//!
//! A soft contact's stiffness is the probe's mass times (2π f)², so at 60 Hz a
//! 20 g probe yields 2.8 kN/m and a 37 N press sinks it deeper than the plate is thick;
//! 250 Hz gives 49 kN/m, stiffer than the 1 kN/m coupling it is in series with. The damping
//! ratio (1–5) and the iterations (2–8) change none of these numbers; no setting buzzed.
//! Neither does anything tunnel: a step of the reference 35 cm under the plate (400 N, the
//! probe hits at 25 m/s) leaves the probe on top, sunk 6 mm. Only forces of ≈ 1 kN, far
//! beyond any haptic device, push a probe through a 1 cm plate; CCD made no difference at
//! these speeds (rapier's predictive contacts already catch the probe). Stiffer than 250 Hz
//! costs energy accuracy: in the random pile below the solver gives back up to 33 mJ at
//! 1 kHz against 2.4 mJ at 250 Hz.
//!
//! ## Energy, measured
//!
//! [`EnergyAccount::generated_max`] (stored − Σ entered, largest over the run) is 0 J for
//! both rigid presets and in a random pile of 12 boxes, balls and cylinders stirred by 4
//! probes for 2.5 s: the world never held more than entered it. [`EnergyAccount::burst_max`]
//! (the same from any later state on) is 2.3 µJ for `shared-push`, 0.56 mJ for
//! `shared-squeeze` (against 1.2 J and 0.14 J entered) and 0.5–2.4 mJ in the random pile
//! (2–7 J entered): the contact solver's position correction, bounded at 5 mJ by the tests.
//! With MMSP the presets' peak ‖F_e‖ stays at 1.0–1.6 times the operator's peak force;
//! without compensation it reaches 13–87 times it and the devices are thrown metres away.
#![deny(missing_docs)]

mod convert;
pub mod energy;
mod placement;
pub mod rigid;
pub mod run;
mod shapes;

pub use energy::EnergyAccount;
pub use rigid::{BodyState, RigidWorld};
pub use run::{BodyTrack, EnergyReport, SharedRun, TargetReport, simulate};
