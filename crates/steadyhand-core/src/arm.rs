//! A nonlinear device: a 2-link planar arm (paper footnote 3), `M(q) q̈ + C(q, q̇) q̇ + G(q) =
//! τ`, seen in Cartesian coordinates at its handle.
//!
//! The paper's proof holds for this form as it does for the mass-damper: MMSP needs a model of
//! the device, and a constant M̂ is then a model *error* that varies over the workspace, since
//! the arm's apparent Cartesian mass `Λ(q) = (J M⁻¹ Jᵀ)⁻¹` does. The arm moves in a horizontal
//! plane, or equivalently its controller cancels G(q) as real devices do: gravity is not in
//! its equations. The handle's position is `x_m = p(q) − p(q_home)` (forward kinematics p,
//! relative to the home pose, so that a scenario's walls keep their meaning), its velocity
//! `ẋ_m = J(q) q̇`, and a Cartesian force F enters as the joint torques `τ = Jᵀ F`.
//!
//! Links are uniform rods (mass m_i, length l_i, inertia m_i l_i²/12 about their centre); the
//! handle adds a point mass at the tip; each joint has viscous friction b_i (N·m·s/rad).
//! One step integrates the joint equations by classic Runge–Kutta (RK4) over `dt` with F held,
//! as the simulator holds every force over a step.

use serde::{Deserialize, Serialize};

use crate::error::{ParamError, non_negative, positive};
use crate::model::Vector;

/// A 2-link planar arm (the `[arm]` table of a scenario; `dof` must be 2).
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[cfg_attr(feature = "schema", derive(schemars::JsonSchema))]
#[serde(deny_unknown_fields)]
pub struct ArmParams {
    /// Link lengths l₁, l₂ (m), each > 0.
    #[serde(deserialize_with = "one_per_link")]
    pub lengths: [f64; 2],
    /// Link masses m₁, m₂ (kg), each > 0 (uniform rods).
    #[serde(deserialize_with = "one_per_link")]
    pub masses: [f64; 2],
    /// Point mass of the handle at the tip (kg), ≥ 0.
    #[serde(default)]
    pub handle_mass: f64,
    /// Viscous friction of each joint b₁, b₂ (N·m·s/rad), ≥ 0.
    #[serde(default, deserialize_with = "one_per_link")]
    pub joint_friction: [f64; 2],
    /// Joint angles q₁, q₂ (rad) of the home pose, where x_m = 0; q₂ away from 0 and π (a
    /// stretched or folded arm is singular).
    #[serde(deserialize_with = "one_per_link")]
    pub home: [f64; 2],
}

/// One number per link or joint, exactly two: serde's arrays take the first two of a longer
/// list and drop the rest unread (a third link length, or a negative third friction, would
/// have been ignored without a word).
fn one_per_link<'de, D: serde::Deserializer<'de>>(d: D) -> Result<[f64; 2], D::Error> {
    let values = Vec::<f64>::deserialize(d)?;
    <[f64; 2]>::try_from(values.as_slice()).map_err(|_| {
        serde::de::Error::invalid_length(values.len(), &"two numbers, one per link of the arm")
    })
}

/// |sin q₂| below this is too close to the singular stretched / folded arm.
const MIN_ELBOW_SINE: f64 = 0.1;

impl ArmParams {
    /// Rejects non-positive lengths and masses, negative friction, a non-finite or singular
    /// home pose. `field` prefixes the error path.
    pub fn validate(&self, field: &str) -> Result<(), ParamError> {
        for i in 0..2 {
            positive(&format!("{field}.lengths[{i}]"), self.lengths[i])?;
            positive(&format!("{field}.masses[{i}]"), self.masses[i])?;
            non_negative(&format!("{field}.joint_friction[{i}]"), self.joint_friction[i])?;
            crate::error::finite(&format!("{field}.home[{i}]"), self.home[i])?;
        }
        non_negative(&format!("{field}.handle_mass"), self.handle_mass)?;
        if self.home[1].sin().abs() < MIN_ELBOW_SINE {
            return Err(ParamError::Invalid {
                field: format!("{field}.home[1]"),
                reason: format!(
                    "the elbow angle {} rad leaves the arm (nearly) stretched or folded, where it \
                     cannot push along every direction",
                    self.home[1]
                ),
            });
        }
        Ok(())
    }

    /// The handle's position p(q) (m) in the arm's base frame.
    pub fn position(&self, q: [f64; 2]) -> [f64; 2] {
        let [l1, l2] = self.lengths;
        let (s12, c12) = (q[0] + q[1]).sin_cos();
        let (s1, c1) = q[0].sin_cos();
        [l1 * c1 + l2 * c12, l1 * s1 + l2 * s12]
    }

    /// The Jacobian J(q) = ∂p/∂q, rows x, y.
    pub fn jacobian(&self, q: [f64; 2]) -> [[f64; 2]; 2] {
        let [l1, l2] = self.lengths;
        let (s12, c12) = (q[0] + q[1]).sin_cos();
        let (s1, c1) = q[0].sin_cos();
        [[-l1 * s1 - l2 * s12, -l2 * s12], [l1 * c1 + l2 * c12, l2 * c12]]
    }

    /// The joint-space mass matrix M(q) and the Coriolis/centrifugal coefficient
    /// h(q) = (m₂ l₁ l₂/2 + m_h l₁ l₂) sin q₂, with `C(q, q̇) q̇ = (−h (2 q̇₁ q̇₂ + q̇₂²), h q̇₁²)`.
    pub fn mass_matrix(&self, q: [f64; 2]) -> ([[f64; 2]; 2], f64) {
        let ([l1, l2], [m1, m2], mh) = (self.lengths, self.masses, self.handle_mass);
        let (i1, i2) = (m1 * l1 * l1 / 12.0, m2 * l2 * l2 / 12.0);
        let (lc1, lc2) = (l1 / 2.0, l2 / 2.0);
        let (s2, c2) = q[1].sin_cos();
        let k = m2 * l1 * lc2 + mh * l1 * l2;
        let m22 = i2 + m2 * lc2 * lc2 + mh * l2 * l2;
        let m12 = m22 + k * c2;
        let m11 = i1 + m1 * lc1 * lc1 + m2 * l1 * l1 + mh * l1 * l1 + m22 + 2.0 * k * c2;
        ([[m11, m12], [m12, m22]], k * s2)
    }

    /// The apparent Cartesian mass Λ(q) = (J M⁻¹ Jᵀ)⁻¹ (kg), what the handle weighs when pushed
    /// along each direction at pose q.
    pub fn apparent_mass(&self, q: [f64; 2]) -> [[f64; 2]; 2] {
        let (m, _) = self.mass_matrix(q);
        let j = self.jacobian(q);
        let m_inv = inverse(m);
        // A = J M⁻¹ Jᵀ, Λ = A⁻¹.
        let jm = mul(j, m_inv);
        inverse(mul(jm, transpose(j)))
    }

    /// The extreme apparent masses at pose q (kg): the eigenvalues of Λ(q), smallest first.
    pub fn apparent_mass_range(&self, q: [f64; 2]) -> (f64, f64) {
        let l = self.apparent_mass(q);
        let (mean, half) = ((l[0][0] + l[1][1]) / 2.0, ((l[0][0] - l[1][1]) / 2.0).hypot(l[0][1]));
        (mean - half, mean + half)
    }

    /// The pose whose handle is at distance `reach` from the base at angle `angle` (rad), elbow
    /// on the positive side; none out of reach or too close to the singular poses.
    pub fn pose_at(&self, reach: f64, angle: f64) -> Option<[f64; 2]> {
        let [l1, l2] = self.lengths;
        let c2 = (reach * reach - l1 * l1 - l2 * l2) / (2.0 * l1 * l2);
        if c2.is_nan() || c2.abs() > 1.0 {
            return None;
        }
        let q2 = c2.acos();
        if q2.sin() < MIN_ELBOW_SINE {
            return None;
        }
        let q1 = angle - (l2 * q2.sin()).atan2(l1 + l2 * q2.cos());
        Some([q1, q2])
    }
}

fn mul(a: [[f64; 2]; 2], b: [[f64; 2]; 2]) -> [[f64; 2]; 2] {
    let mut r = [[0.0; 2]; 2];
    for i in 0..2 {
        for j in 0..2 {
            r[i][j] = a[i][0] * b[0][j] + a[i][1] * b[1][j];
        }
    }
    r
}

fn transpose(a: [[f64; 2]; 2]) -> [[f64; 2]; 2] {
    [[a[0][0], a[1][0]], [a[0][1], a[1][1]]]
}

fn inverse(a: [[f64; 2]; 2]) -> [[f64; 2]; 2] {
    let det = a[0][0] * a[1][1] - a[0][1] * a[1][0];
    [[a[1][1] / det, -a[0][1] / det], [-a[1][0] / det, a[0][0] / det]]
}

/// The arm with its state (joint angles q and rates q̇), seen at the handle.
#[derive(Debug, Clone)]
pub struct Arm {
    params: ArmParams,
    dt: f64,
    origin: [f64; 2],
    /// Joint angles q (rad).
    pub q: [f64; 2],
    /// Joint rates q̇ (rad/s).
    pub qd: [f64; 2],
}

impl Arm {
    /// The arm at rest in its home pose, stepping with `dt` seconds.
    pub fn new(params: ArmParams, dt: f64) -> Result<Self, ParamError> {
        params.validate("arm")?;
        positive("dt", dt)?;
        Ok(Self { params, dt, origin: params.position(params.home), q: params.home, qd: [0.0; 2] })
    }

    /// The parameters this arm was built with.
    pub fn params(&self) -> ArmParams {
        self.params
    }

    /// The handle's position x_m = p(q) − p(q_home) (m).
    pub fn x(&self) -> [f64; 2] {
        let p = self.params.position(self.q);
        [p[0] - self.origin[0], p[1] - self.origin[1]]
    }

    /// The handle's velocity ẋ_m = J(q) q̇ (m/s).
    pub fn v(&self) -> [f64; 2] {
        let j = self.params.jacobian(self.q);
        [j[0][0] * self.qd[0] + j[0][1] * self.qd[1], j[1][0] * self.qd[0] + j[1][1] * self.qd[1]]
    }

    /// q̈ under the Cartesian force `f` at state (q, q̇): `M(q) q̈ = Jᵀ f − b q̇ − C(q, q̇) q̇`.
    fn acceleration(&self, q: [f64; 2], qd: [f64; 2], f: [f64; 2]) -> [f64; 2] {
        let j = self.params.jacobian(q);
        let (m, h) = self.params.mass_matrix(q);
        let b = self.params.joint_friction;
        let tau = [
            j[0][0] * f[0] + j[1][0] * f[1] - b[0] * qd[0]
                + h * (2.0 * qd[0] * qd[1] + qd[1] * qd[1]),
            j[0][1] * f[0] + j[1][1] * f[1] - b[1] * qd[1] - h * qd[0] * qd[0],
        ];
        let m_inv = inverse(m);
        [m_inv[0][0] * tau[0] + m_inv[0][1] * tau[1], m_inv[1][0] * tau[0] + m_inv[1][1] * tau[1]]
    }

    /// Advances the arm by one step under the Cartesian force `f` (N), held over the step (RK4
    /// on the joint equations).
    pub fn step(&mut self, f: [f64; 2]) {
        let dt = self.dt;
        let add = |a: [f64; 2], b: [f64; 2], s: f64| [a[0] + s * b[0], a[1] + s * b[1]];
        let (q, qd) = (self.q, self.qd);
        let a1 = self.acceleration(q, qd, f);
        let (q2, qd2) = (add(q, qd, dt / 2.0), add(qd, a1, dt / 2.0));
        let a2 = self.acceleration(q2, qd2, f);
        let (q3, qd3) = (add(q, qd2, dt / 2.0), add(qd, a2, dt / 2.0));
        let a3 = self.acceleration(q3, qd3, f);
        let (q4, qd4) = (add(q, qd3, dt), add(qd, a3, dt));
        let a4 = self.acceleration(q4, qd4, f);
        for i in 0..2 {
            self.q[i] += dt / 6.0 * (qd[i] + 2.0 * qd2[i] + 2.0 * qd3[i] + qd4[i]);
            self.qd[i] += dt / 6.0 * (a1[i] + 2.0 * a2[i] + 2.0 * a3[i] + a4[i]);
        }
    }
}

/// The device a scenario simulates: the mass-damper `device` (M, B), or the arm of `[arm]`.
#[derive(Debug, Clone)]
pub enum Plant<const N: usize> {
    /// `M ẍ_m + B ẋ_m = F` (paper eq. 3).
    MassDamper(crate::model::MassDamper<N>),
    /// The 2-link planar arm (N = 2).
    Arm(Arm),
}

impl<const N: usize> Plant<N> {
    /// The plant of `scenario`: its arm if it has one (then N must be 2), else its device.
    pub fn of(scenario: &crate::Scenario) -> Result<Self, ParamError> {
        match scenario.arm {
            Some(arm) if N == 2 => Ok(Self::Arm(Arm::new(arm, scenario.dt)?)),
            Some(_) => Err(ParamError::Invalid {
                field: "arm".into(),
                reason: format!("the 2-link arm moves in 2 DOF, the scenario has {N}"),
            }),
            None => {
                Ok(Self::MassDamper(crate::model::MassDamper::new(scenario.device, scenario.dt)?))
            }
        }
    }

    /// The handle's position x_m (m).
    #[inline]
    pub fn x(&self) -> Vector<N> {
        match self {
            Self::MassDamper(p) => p.x,
            Self::Arm(a) => Vector::<N>::from_iterator(a.x()),
        }
    }

    /// The handle's velocity ẋ_m (m/s).
    #[inline]
    pub fn v(&self) -> Vector<N> {
        match self {
            Self::MassDamper(p) => p.v,
            Self::Arm(a) => Vector::<N>::from_iterator(a.v()),
        }
    }

    /// Advances by one step under the force `u` (N) at the handle, held over the step.
    #[inline]
    pub fn step(&mut self, u: &Vector<N>) {
        match self {
            Self::MassDamper(p) => p.step(u),
            Self::Arm(a) => a.step([u[0], u[1]]),
        }
    }
}
