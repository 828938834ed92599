//! Linear analysis of the delayed loop (paper §2 and §4.1): Padé approximation of the
//! delays, the closed-loop characteristic polynomials of eq. (1) (no compensation), eq. (2)/(7)
//! (MMSP with model error) and of the classic Smith predictor, their roots, the stability
//! verdict and margin, and the stability map over model errors (paper figure 7), with the
//! paper's force input or an impedance hand — or over the hand estimate of operator-aware MMSP
//! ([`MapAxes::Hand`]).
//!
//! ```
//! use steadyhand_core::analysis::{DelayApproximation, LinearLoop, LoopStability};
//! use steadyhand_core::{CompensatorKind, Scenario};
//! let lp = LinearLoop::from_scenario(&Scenario::preset("fig4").unwrap()).unwrap();
//! let pade4 = DelayApproximation::Pade { order: 4 };
//! assert!(LoopStability::of(&lp, CompensatorKind::Mmsp, pade4).unwrap().stable);
//! assert!(!LoopStability::of(&lp, CompensatorKind::None, pade4).unwrap().stable);
//! ```

pub mod linear_loop;
pub mod pade;
pub mod poly;
pub mod stability;

pub use linear_loop::{HandImpedance, LinearEnvironment, LinearLoop};
pub use pade::{DelayApproximation, pade_coefficients};
pub use poly::Poly;
pub use stability::{LoopStability, MODEL_RATIO, MapAxes, StabilityMap, log_space};
