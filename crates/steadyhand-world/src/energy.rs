//! Passivity, measured: the energy that entered the world through each port's coupling and
//! what the world holds of it.
//!
//! Per step, port i's coupling does the work `F_e · ½(ṗ_before + ṗ_after) · dt` on its probe
//! (the mean of the probe velocity before and after the step: for a free probe under a
//! constant force, symplectic Euler changes its kinetic energy by exactly this amount). The
//! world stores `E = Σ ½ m v² + ½ ωᵀ I ω − m g·c` over its dynamic bodies and probes (probes
//! feel no gravity). A passive world never holds more than entered it:
//!
//! `generated(t) = (E(t) − E(0)) − Σᵢ enteredᵢ(t) − placed(t) ≤ 0`,
//!
//! where `placed` is the energy changed by hand (a probe placed, reset, parked or unparked
//! is set to a velocity, not driven to it). `−generated` at the end is what the probe damping
//! b_e, friction, inelastic contacts and the solver's own dissipation took out. The largest
//! `generated` over a run, [`EnergyAccount::generated_max`], is the figure of merit: the
//! energy the world produced beyond what entered (0 means it never did);
//! [`EnergyAccount::burst_max`] is the same from any later state on.

/// The energy books of a world (J).
#[derive(Debug, Clone, PartialEq)]
pub struct EnergyAccount {
    initial: f64,
    stored: f64,
    entered: Vec<f64>,
    placed: f64,
    generated_max: f64,
    generated_min: f64,
    burst_max: f64,
}

impl EnergyAccount {
    /// Books for `ports` ports of a world that holds `stored` J at the start.
    pub(crate) fn new(ports: usize, stored: f64) -> Self {
        Self {
            initial: stored,
            stored,
            entered: vec![0.0; ports],
            placed: 0.0,
            generated_max: 0.0,
            generated_min: 0.0,
            burst_max: 0.0,
        }
    }

    /// Port `port`'s coupling did `work` J on its probe this step.
    pub(crate) fn enter(&mut self, port: usize, work: f64) {
        if let Some(e) = self.entered.get_mut(port) {
            *e += work;
        }
    }

    /// The world now stores `stored` J (after a step).
    pub(crate) fn settle(&mut self, stored: f64) {
        self.stored = stored;
        let g = self.generated();
        self.generated_max = self.generated_max.max(g);
        self.generated_min = self.generated_min.min(g);
        self.burst_max = self.burst_max.max(g - self.generated_min);
    }

    /// The world was brought back from a non-finite state and now stores `stored` J: the books
    /// start over from it, keeping the largest `generated` and burst seen before.
    pub(crate) fn restart(&mut self, stored: f64) {
        let (generated_max, burst_max) = (self.generated_max, self.burst_max);
        *self = Self { generated_max, burst_max, ..Self::new(self.entered.len(), stored) };
    }

    /// The stored energy went from `before` to `after` J by hand (placing a probe).
    pub(crate) fn place(&mut self, before: f64, after: f64) {
        self.placed += after - before;
        self.stored = after;
    }

    /// Energy that entered through port `port` so far (J); negative when the world did net
    /// work on that user's coupling.
    pub fn entered(&self, port: usize) -> f64 {
        self.entered.get(port).copied().unwrap_or(0.0)
    }

    /// Energy that entered through every port (J).
    pub fn total_entered(&self) -> f64 {
        self.entered.iter().sum()
    }

    /// Energy the world stores now, relative to the start (J): kinetic (translational and
    /// rotational) plus gravitational potential.
    pub fn stored(&self) -> f64 {
        self.stored - self.initial
    }

    /// Energy changed by placing, resetting, parking or unparking probes (J).
    pub fn placed(&self) -> f64 {
        self.placed
    }

    /// What the world holds beyond what entered it, now (J): ≤ 0 for a passive world.
    pub fn generated(&self) -> f64 {
        self.stored() - self.total_entered() - self.placed
    }

    /// The largest [`EnergyAccount::generated`] so far (J), 0 at the start.
    pub fn generated_max(&self) -> f64 {
        self.generated_max
    }

    /// The most energy the world produced over any interval `[t1, t2]` so far (J):
    /// `max generated(t2) − generated(t1)` over `t1 ≤ t2`, 0 at the start.
    ///
    /// Unlike [`EnergyAccount::generated_max`], which earlier dissipation can hide (a pile
    /// that settled has dissipated joules that would mask a later burst), this is passivity
    /// from every state the world passes through, not only from the first.
    pub fn burst_max(&self) -> f64 {
        self.burst_max
    }

    /// Energy dissipated so far (J): `−generated`.
    pub fn dissipated(&self) -> f64 {
        -self.generated()
    }
}
