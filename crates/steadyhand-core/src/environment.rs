//! The virtual environment (VE): a probe (the "virtual pen", position x_e) coupled to the
//! reference x_mr by a virtual coupling C(s) = K_c + B_c·s, touching unilateral walls.
//!
//! The force returned to the compensator is the coupling force
//! `F_e = K_c (x_mr − x_e) + B_c (ẋ_mr − ẋ_e)`: positive along the direction in which the
//! reference leads the probe, so the device feels `−α F_e` (paper eq. 3).
//!
//! # Integration
//!
//! The probe `m_e ẍ_e = F_coupling + Σ F_wall − b_e ẋ_e` is advanced with backward (implicit)
//! Euler, solved exactly as an N×N linear system per step (Cholesky of a fixed-size SPD matrix,
//! no allocation). Backward Euler is dissipative, so the VE stays passive for any stiffness and
//! step — the assumption behind the paper's eq. (8) argument. Which walls are in contact is
//! settled by a small active-set iteration so that a wall only ever pushes.
//!
//! A wall is a half-space: the solid lies behind the plane through `position` with outward
//! normal `normal` (pointing into free space). Penetration `d = −n·(x − p)` when positive;
//! the wall pushes along `n` with `K_e d + B_e ḋ`, never pulls.

use nalgebra::SMatrix;
use serde::{Deserialize, Serialize};

use crate::error::{ParamError, finite, non_negative, positive};
use crate::model::Vector;

/// Virtual coupling C(s) between the reference x_mr and the probe.
///
/// Adams & Hannaford's condition `B_c ≥ K_c·dt/2` (for the discrete coupling to be passive
/// with a zero-order-hold device) is worth keeping; it is documented, not enforced.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[cfg_attr(feature = "schema", derive(schemars::JsonSchema))]
#[serde(deny_unknown_fields)]
pub struct CouplingParams {
    /// K_c (N/m), ≥ 0.
    pub stiffness: f64,
    /// B_c (N·s/m), ≥ 0.
    pub damping: f64,
}

impl CouplingParams {
    /// `B_c + K_c·dt` (N·s/m): how much the coupling force of one step changes per unit of
    /// reference velocity when the probe is held (against a wall) — the largest instantaneous
    /// impedance the VE shows its reference. Compensators that compute the reference from the
    /// previous step's F_e (wave variables, TDPA) have a one-step loop through it, of gain
    /// `(B_c + K_c·dt)/b` or `γ·(B_c + K_c·dt)`, which must stay below 1.
    pub fn step_impedance(&self, dt: f64) -> f64 {
        self.damping + self.stiffness * dt
    }
}

/// The probe: a small mass with viscous damping to ground.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[cfg_attr(feature = "schema", derive(schemars::JsonSchema))]
#[serde(deny_unknown_fields)]
pub struct ProbeParams {
    /// m_e (kg), > 0.
    pub mass: f64,
    /// b_e (N·s/m), ≥ 0.
    pub damping: f64,
}

/// One unilateral wall (a half-space).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[cfg_attr(feature = "schema", derive(schemars::JsonSchema))]
#[serde(deny_unknown_fields)]
pub struct WallParams {
    /// A point on the wall surface (m), one component per DOF.
    pub position: Vec<f64>,
    /// Outward normal (into free space), one component per DOF; normalized on use.
    pub normal: Vec<f64>,
    /// K_e (N/m), ≥ 0.
    pub stiffness: f64,
    /// B_e (N·s/m), ≥ 0.
    pub damping: f64,
}

impl WallParams {
    /// How far `x` lies inside the wall (m); ≤ 0 means free space. `x` has one entry per DOF.
    pub fn penetration(&self, x: &[f64]) -> f64 {
        self.penetration_given_norm(x, self.normal_norm())
    }

    /// ‖normal‖, what [`WallParams::penetration`] divides by.
    pub fn normal_norm(&self) -> f64 {
        self.normal.iter().map(|n| n * n).sum::<f64>().sqrt()
    }

    /// [`WallParams::penetration`] with ‖normal‖ computed once beforehand
    /// ([`WallParams::normal_norm`]): for a loop over a whole trace.
    pub fn penetration_given_norm(&self, x: &[f64], normal_norm: f64) -> f64 {
        -self.normal.iter().zip(x).zip(&self.position).map(|((n, x), p)| n * (x - p)).sum::<f64>()
            / normal_norm
    }
}

/// Largest number of walls one environment can hold (the active set is a 64-bit mask).
pub const MAX_WALLS: usize = 64;

/// A whole VE description: coupling, probe and walls (none = free space).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[cfg_attr(feature = "schema", derive(schemars::JsonSchema))]
#[serde(deny_unknown_fields)]
pub struct EnvironmentConfig {
    /// Virtual coupling C(s).
    pub coupling: CouplingParams,
    /// The probe touched through the coupling.
    pub probe: ProbeParams,
    /// Unilateral walls; empty for free space.
    #[serde(default)]
    pub walls: Vec<WallParams>,
}

impl EnvironmentConfig {
    /// Checks every value for a VE with `dof` degrees of freedom; `field` prefixes errors.
    pub fn validate(&self, field: &str, dof: usize) -> Result<(), ParamError> {
        non_negative(&format!("{field}.coupling.stiffness"), self.coupling.stiffness)?;
        non_negative(&format!("{field}.coupling.damping"), self.coupling.damping)?;
        positive(&format!("{field}.probe.mass"), self.probe.mass)?;
        non_negative(&format!("{field}.probe.damping"), self.probe.damping)?;
        if self.walls.len() > MAX_WALLS {
            return Err(ParamError::Invalid {
                field: format!("{field}.walls"),
                reason: format!("at most {MAX_WALLS} walls (got {})", self.walls.len()),
            });
        }
        for (i, w) in self.walls.iter().enumerate() {
            let f = format!("{field}.walls[{i}]");
            check_vector(&format!("{f}.position"), &w.position, dof)?;
            check_vector(&format!("{f}.normal"), &w.normal, dof)?;
            let norm = w.normal.iter().map(|n| n * n).sum::<f64>().sqrt();
            if norm.is_nan() || norm < 1e-12 || norm.is_infinite() {
                return Err(ParamError::Invalid {
                    field: format!("{f}.normal"),
                    reason: "must be a non-zero, finite vector".into(),
                });
            }
            non_negative(&format!("{f}.stiffness"), w.stiffness)?;
            non_negative(&format!("{f}.damping"), w.damping)?;
        }
        Ok(())
    }
}

/// Checks that `v` has `dof` finite components.
pub(crate) fn check_vector(field: &str, v: &[f64], dof: usize) -> Result<(), ParamError> {
    if v.len() != dof {
        return Err(ParamError::WrongLength {
            field: field.to_owned(),
            expected: dof,
            got: v.len(),
        });
    }
    for (i, x) in v.iter().enumerate() {
        finite(&format!("{field}[{i}]"), *x)?;
    }
    Ok(())
}

#[derive(Debug, Clone, Copy)]
struct Wall<const N: usize> {
    point: Vector<N>,
    normal: Vector<N>,
    stiffness: f64,
    damping: f64,
    /// K_e·dt: the wall's spring in the backward-Euler right-hand side, per metre of depth.
    stiffness_dt: f64,
    /// c = dt (K_e dt + B_e): what holding the wall adds to the system matrix along n nᵀ.
    hold: f64,
    /// `(s·I + c n nᵀ)⁻¹ = (I − c n nᵀ / (s + c)) / s` (Sherman–Morrison, unit n): the
    /// solve with this wall alone held, a constant of the VE.
    alone: SMatrix<f64, N, N>,
}

impl<const N: usize> Wall<N> {
    fn depth(&self, x: &Vector<N>) -> f64 {
        -self.normal.dot(&(x - self.point))
    }
}

/// The constants of the backward-Euler velocity update in free space,
/// `s·ẋ_e⁺ = m ẋ_e + K_c dt (x_mr − x_e) + B_c dt ẋ_mr`, computed once per VE: the step is a
/// chain of dependent operations from one tick to the next, and a division in it costs as
/// much as the rest of the solve.
#[derive(Debug, Clone, Copy)]
struct System {
    /// s = m + dt (B_c + b_e) + dt² K_c.
    s: f64,
    /// 1/s.
    inv_s: f64,
    /// K_c·dt.
    coupling_stiffness_dt: f64,
    /// B_c·dt.
    coupling_damping_dt: f64,
}

/// The running VE: probe state plus walls, stepped once per tick with the reference.
#[derive(Debug, Clone)]
pub struct VirtualEnvironment<const N: usize> {
    coupling: CouplingParams,
    probe: ProbeParams,
    walls: Vec<Wall<N>>,
    dt: f64,
    /// The backward-Euler system's constants ([`VirtualEnvironment::solve`]).
    system: System,
    /// Probe position x_e (m).
    pub x_e: Vector<N>,
    /// Probe velocity ẋ_e (m/s).
    pub v_e: Vector<N>,
    /// Total force the walls exerted on the probe during the last step (N).
    pub wall_force: Vector<N>,
}

impl<const N: usize> VirtualEnvironment<N> {
    /// Builds the VE from a validated description, probe at rest at the origin.
    pub fn new(config: &EnvironmentConfig, dt: f64) -> Result<Self, ParamError> {
        positive("dt", dt)?;
        config.validate("environment", N)?;
        let CouplingParams { stiffness: kc, damping: bc } = config.coupling;
        let ProbeParams { mass: m, damping: be } = config.probe;
        let s = m + dt * (bc + be) + dt * dt * kc;
        let system = System {
            s,
            inv_s: 1.0 / s,
            coupling_stiffness_dt: kc * dt,
            coupling_damping_dt: bc * dt,
        };
        let walls = config
            .walls
            .iter()
            .map(|w| {
                let normal = Vector::<N>::from_column_slice(&w.normal);
                let normal = normal / normal.norm();
                let hold = dt * (w.stiffness * dt + w.damping);
                let alone = (SMatrix::<f64, N, N>::identity()
                    - normal * normal.transpose() * (hold / (s + hold)))
                    / s;
                Wall {
                    point: Vector::<N>::from_column_slice(&w.position),
                    normal,
                    stiffness: w.stiffness,
                    damping: w.damping,
                    stiffness_dt: w.stiffness * dt,
                    hold,
                    alone,
                }
            })
            .collect();
        Ok(Self {
            coupling: config.coupling,
            probe: config.probe,
            walls,
            dt,
            system,
            x_e: Vector::zeros(),
            v_e: Vector::zeros(),
            wall_force: Vector::zeros(),
        })
    }

    /// Puts the probe at `x` with velocity `v` (e.g. at the first reference of a new
    /// session, so the coupling does not start stretched across the workspace). A point inside
    /// a wall is moved out to its surface (and the velocity into it removed): a probe never
    /// starts inside a solid, where the wall would fling it out.
    pub fn place_probe(&mut self, x: &Vector<N>, v: &Vector<N>) {
        self.x_e = *x;
        self.v_e = *v;
        for w in &self.walls {
            let depth = w.depth(&self.x_e);
            if depth > 0.0 {
                self.x_e += w.normal * depth;
                let into = -w.normal.dot(&self.v_e);
                if into > 0.0 {
                    self.v_e += w.normal * into;
                }
            }
        }
        self.wall_force = Vector::zeros();
    }

    /// Whether the probe state is finite (it always is for finite references).
    pub fn is_finite(&self) -> bool {
        self.x_e.iter().chain(self.v_e.iter()).all(|c| c.is_finite())
    }

    /// One VE tick: moves the probe under the coupling to (x_mr, ẋ_mr) and the walls, and
    /// returns the coupling force F_e.
    // Always inlined: the simulator's step is a chain of dependent operations through the
    // VE, and the call (its arguments and the probe state through memory) cost a tenth of
    // a whole run.
    #[inline(always)]
    pub fn step(&mut self, x_mr: &Vector<N>, v_mr: &Vector<N>) -> Vector<N> {
        let dt = self.dt;
        let predicted = self.x_e + self.v_e * dt;
        let mut active = 0u64;
        for (i, w) in self.walls.iter().enumerate() {
            if w.depth(&predicted) > 0.0 {
                active |= 1 << i;
            }
        }
        let mut v_next = self.solve(x_mr, v_mr, active);
        // Active-set refinement: a wall that would pull, or that the probe has left, is
        // dropped; one newly penetrated is added. Converges in a couple of passes; the pass
        // that finds nothing to change has each held wall's push at the new state already.
        let mut settled = None;
        for _ in 0..4 {
            let x_next = self.x_e + v_next * dt;
            let mut refined = 0u64;
            let mut wall_force = Vector::zeros();
            for (i, w) in self.walls.iter().enumerate() {
                let depth = w.depth(&x_next);
                let push = w.stiffness * depth - w.damping * w.normal.dot(&v_next);
                let held = active & (1 << i) != 0;
                if depth > 0.0 && (!held || push >= 0.0) {
                    refined |= 1 << i;
                    if held {
                        wall_force += w.normal * push;
                    }
                }
            }
            if refined == active {
                settled = Some(wall_force);
                break;
            }
            active = refined;
            v_next = self.solve(x_mr, v_mr, active);
        }
        self.v_e = v_next;
        self.x_e += v_next * dt;
        self.wall_force = settled.unwrap_or_else(|| self.held_wall_force(active));
        self.coupling_force(x_mr, v_mr)
    }

    /// The force of the walls in `active` on the probe at its state: each pushes along its
    /// normal with `K_e d − B_e n·ẋ_e`, never pulls.
    fn held_wall_force(&self, active: u64) -> Vector<N> {
        let mut force = Vector::zeros();
        for (i, w) in self.walls.iter().enumerate() {
            if active & (1 << i) != 0 {
                let push = w.stiffness * w.depth(&self.x_e) - w.damping * w.normal.dot(&self.v_e);
                force += w.normal * push.max(0.0);
            }
        }
        force
    }

    /// Backward-Euler velocity update with the walls in `active` held as springs-dampers:
    /// solves `(s·I + Σ c_i n_i n_iᵀ) ẋ_e⁺ = rhs`, with `s = m + dt (B_c + b_e) + dt² K_c` and
    /// `c_i = dt (K_i dt + B_i)` for each held wall i (unit normal n_i). In free space that is
    /// a product with 1/s, with one wall held a product with that wall's constant inverse
    /// (the matrix is a rank-one update of s·I, inverted once by Sherman–Morrison when the VE
    /// is built); only two or more walls at once (a corner) take a Cholesky factorization.
    /// (The simulator runs ten million steps a second through here: the constant inverses
    /// keep divisions out of the chain from one step to the next.)
    #[inline]
    fn solve(&self, x_mr: &Vector<N>, v_mr: &Vector<N>, active: u64) -> Vector<N> {
        let System { s, inv_s, coupling_stiffness_dt, coupling_damping_dt } = self.system;
        let mut rhs = self.v_e * self.probe.mass
            + (x_mr - self.x_e) * coupling_stiffness_dt
            + v_mr * coupling_damping_dt;
        if active == 0 {
            return rhs * inv_s;
        }
        let held = || self.walls.iter().enumerate().filter(move |(i, _)| active & (1 << i) != 0);
        for (_, w) in held() {
            rhs += w.normal * (w.stiffness_dt * w.depth(&self.x_e));
        }
        if active.is_power_of_two() {
            let w = &self.walls[active.trailing_zeros() as usize];
            return w.alone * rhs;
        }
        let mut a = SMatrix::<f64, N, N>::identity() * s;
        for (_, w) in held() {
            a += w.normal * w.normal.transpose() * w.hold;
        }
        match a.cholesky() {
            Some(c) => c.solve(&rhs),
            // `a` is SPD by construction (m > 0); keep the probe still rather than panic.
            None => Vector::zeros(),
        }
    }

    /// F_e = K_c (x_mr − x_e) + B_c (ẋ_mr − ẋ_e) with the current probe state.
    pub fn coupling_force(&self, x_mr: &Vector<N>, v_mr: &Vector<N>) -> Vector<N> {
        (x_mr - self.x_e) * self.coupling.stiffness + (v_mr - self.v_e) * self.coupling.damping
    }

    /// The deepest penetration of the probe into any wall (m), 0 in free space.
    pub fn penetration(&self) -> f64 {
        self.walls.iter().map(|w| w.depth(&self.x_e)).fold(0.0, f64::max)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn wall_1d(k: f64) -> EnvironmentConfig {
        EnvironmentConfig {
            coupling: CouplingParams { stiffness: 1000.0, damping: 5.0 },
            probe: ProbeParams { mass: 0.02, damping: 0.1 },
            walls: vec![WallParams {
                position: vec![0.2],
                normal: vec![-1.0],
                stiffness: k,
                damping: 0.0,
            }],
        }
    }

    /// The backward-Euler system of `solve`, factored by Cholesky whatever the walls held.
    fn solve_by_cholesky<const N: usize>(
        ve: &VirtualEnvironment<N>,
        x_mr: &Vector<N>,
        v_mr: &Vector<N>,
        active: u64,
    ) -> Vector<N> {
        let dt = ve.dt;
        let (kc, bc) = (ve.coupling.stiffness, ve.coupling.damping);
        let (m, be) = (ve.probe.mass, ve.probe.damping);
        let mut a = SMatrix::<f64, N, N>::identity() * (m + dt * (bc + be) + dt * dt * kc);
        let mut rhs = ve.v_e * m + (kc * (x_mr - ve.x_e) + v_mr * bc) * dt;
        for (i, w) in ve.walls.iter().enumerate() {
            if active & (1 << i) != 0 {
                a += w.normal * w.normal.transpose() * (dt * (w.stiffness * dt + w.damping));
                rhs += w.normal * (w.stiffness * w.depth(&ve.x_e) * dt);
            }
        }
        a.cholesky().unwrap().solve(&rhs)
    }

    #[test]
    fn the_closed_form_solves_are_the_factored_system() {
        let corner = EnvironmentConfig {
            coupling: CouplingParams { stiffness: 1000.0, damping: 5.0 },
            probe: ProbeParams { mass: 0.02, damping: 0.1 },
            walls: vec![
                WallParams {
                    position: vec![0.2, 0.0, 0.0],
                    normal: vec![-1.0, 0.3, 0.0],
                    stiffness: 3000.0,
                    damping: 2.0,
                },
                WallParams {
                    position: vec![0.0, 0.15, 0.0],
                    normal: vec![0.0, -1.0, 0.2],
                    stiffness: 10_000.0,
                    damping: 0.0,
                },
            ],
        };
        let mut ve = VirtualEnvironment::<3>::new(&corner, 0.001).unwrap();
        ve.x_e = Vector::<3>::new(0.21, 0.16, -0.01);
        ve.v_e = Vector::<3>::new(0.3, -0.2, 0.05);
        let (x_mr, v_mr) = (Vector::<3>::new(0.25, 0.2, 0.0), Vector::<3>::new(0.1, 0.0, -0.4));
        // Free space, each wall alone (the closed forms) and both (Cholesky).
        for active in [0b00, 0b01, 0b10, 0b11] {
            let got = ve.solve(&x_mr, &v_mr, active);
            let want = solve_by_cholesky(&ve, &x_mr, &v_mr, active);
            assert!((got - want).norm() <= 1e-12 * want.norm(), "{active:b}: {got} vs {want}");
        }
        // And in one DOF, where a held wall only adds to the diagonal.
        let mut ve = VirtualEnvironment::<1>::new(&wall_1d(3000.0), 0.001).unwrap();
        ve.x_e = Vector::<1>::new(0.203);
        let (x_mr, v_mr) = (Vector::<1>::new(0.25), Vector::<1>::new(0.5));
        for active in [0, 1] {
            let got = ve.solve(&x_mr, &v_mr, active);
            let want = solve_by_cholesky(&ve, &x_mr, &v_mr, active);
            assert!((got - want).norm() <= 1e-12 * want.norm(), "{active}: {got} vs {want}");
        }
    }

    #[test]
    fn probe_follows_reference_in_free_space() {
        let mut cfg = wall_1d(3000.0);
        cfg.walls.clear();
        let mut ve = VirtualEnvironment::<1>::new(&cfg, 0.001).unwrap();
        let x = Vector::<1>::new(0.1);
        for _ in 0..5000 {
            ve.step(&x, &Vector::zeros());
        }
        assert!((ve.x_e[0] - 0.1).abs() < 1e-6);
        assert!(ve.coupling_force(&x, &Vector::zeros())[0].abs() < 1e-3);
    }

    #[test]
    fn static_contact_splits_like_springs_in_series() {
        // Reference 1 cm inside a wall: K_c (x_mr − x_e) = K_e (x_e − 0.2) at rest.
        let (kc, ke) = (1000.0, 3000.0);
        let mut ve = VirtualEnvironment::<1>::new(&wall_1d(ke), 0.001).unwrap();
        let x_mr = Vector::<1>::new(0.21);
        for _ in 0..20000 {
            ve.step(&x_mr, &Vector::zeros());
        }
        let expected_xe = (kc * 0.21 + ke * 0.2) / (kc + ke);
        assert!((ve.x_e[0] - expected_xe).abs() < 1e-7, "{}", ve.x_e[0]);
        let f = ve.coupling_force(&x_mr, &Vector::zeros())[0];
        assert!((f - kc * ke / (kc + ke) * 0.01).abs() < 1e-4, "{f}");
        assert!((ve.penetration() - (expected_xe - 0.2)).abs() < 1e-7);
    }

    #[test]
    fn wall_never_pulls_the_probe_back() {
        // Heavily damped wall; the reference jumps out of it: the probe must leave freely.
        let mut cfg = wall_1d(3000.0);
        cfg.walls[0].damping = 500.0;
        let mut ve = VirtualEnvironment::<1>::new(&cfg, 0.001).unwrap();
        for _ in 0..2000 {
            ve.step(&Vector::<1>::new(0.21), &Vector::zeros());
        }
        assert!(ve.wall_force[0] < -1.0, "the wall pushes the probe out (−x)");
        for _ in 0..2000 {
            ve.step(&Vector::<1>::new(0.0), &Vector::zeros());
            assert!(ve.wall_force[0] <= 0.0, "wall pulled the probe: {}", ve.wall_force[0]);
            if ve.penetration() <= 0.0 {
                assert_eq!(ve.wall_force[0], 0.0);
            }
        }
        assert!(ve.x_e[0].abs() < 0.01, "the probe left the wall and settled: {}", ve.x_e[0]);
    }

    #[test]
    fn a_probe_placed_inside_a_wall_starts_on_its_surface() {
        let mut ve = VirtualEnvironment::<1>::new(&wall_1d(3000.0), 0.001).unwrap();
        ve.place_probe(&Vector::<1>::new(0.7), &Vector::<1>::new(0.3));
        assert_eq!(ve.x_e[0], 0.2);
        assert_eq!(ve.v_e[0], 0.0, "no velocity into the wall");
        ve.place_probe(&Vector::<1>::new(0.1), &Vector::<1>::new(0.3));
        assert_eq!((ve.x_e[0], ve.v_e[0]), (0.1, 0.3), "free space: placed as asked");
    }

    #[test]
    fn rejects_bad_walls() {
        let mut cfg = wall_1d(3000.0);
        cfg.walls[0].normal = vec![0.0];
        assert!(VirtualEnvironment::<1>::new(&cfg, 0.001).is_err());
        let cfg = wall_1d(3000.0);
        assert!(matches!(
            VirtualEnvironment::<3>::new(&cfg, 0.001),
            Err(ParamError::WrongLength { .. })
        ));
        let mut cfg = wall_1d(-1.0);
        cfg.walls[0].stiffness = -1.0;
        assert!(VirtualEnvironment::<1>::new(&cfg, 0.001).is_err());
    }
}
