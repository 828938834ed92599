//! The physics behind the VE half: what a VE node steps every tick.
//!
//! A [`World`] holds the probe (x_e, ẋ_e) that the virtual coupling C(s) pulls toward the
//! reference (x_mr, ẋ_mr) the VE half computes (MMSP: x_mr = x_h(t − τ1) − x_s, paper eq. 5),
//! and returns the coupling force F_e the device will feel. [`VirtualEnvironment`] (probe and
//! half-space walls) is the built-in one; an app with its own physics implements this trait
//! and gets the VE node's session handling, plausibility checks, non-finite guard, timestamp
//! echo and smooth playout for free (`examples/own_physics.rs`).

use crate::environment::VirtualEnvironment;
use crate::model::Vector;

/// One port of a physics world, stepped at the haptic rate.
///
/// Sign convention (the core's, see [`crate::EnvironmentHalf::feedback`]): F_e is the force
/// with which the coupling pulls the probe toward the reference,
/// `F_e = K_c (x_mr − x_e) + B_c (ẋ_mr − ẋ_e)` for the built-in coupling, so pressing into a
/// wall (x_mr beyond the probe) gives an F_e pointing into the wall; the device is pushed
/// with −α F_e, out of it.
pub trait World<const N: usize> {
    /// One tick: moves the probe under the coupling to (x_mr, ẋ_mr) and everything else in
    /// the world; returns F_e.
    fn step(&mut self, x_mr: &Vector<N>, v_mr: &Vector<N>) -> Vector<N>;

    /// Puts the probe at (x, ẋ) at the start of a session, moved out of any solid it would be
    /// inside (a probe never starts buried, where contact would fling it out).
    fn place_probe(&mut self, x: &Vector<N>, v: &Vector<N>);

    /// Back to the initial state (a new device session starts from scratch).
    fn reset(&mut self);

    /// Probe position x_e and velocity ẋ_e.
    fn probe(&self) -> (Vector<N>, Vector<N>);

    /// Whether the world's state is finite (a node resets a world that is not).
    fn is_finite(&self) -> bool {
        let (x, v) = self.probe();
        x.iter().chain(v.iter()).all(|c| c.is_finite())
    }
}

impl<const N: usize> World<N> for VirtualEnvironment<N> {
    fn step(&mut self, x_mr: &Vector<N>, v_mr: &Vector<N>) -> Vector<N> {
        VirtualEnvironment::step(self, x_mr, v_mr)
    }

    fn place_probe(&mut self, x: &Vector<N>, v: &Vector<N>) {
        VirtualEnvironment::place_probe(self, x, v)
    }

    fn reset(&mut self) {
        self.x_e = Vector::zeros();
        self.v_e = Vector::zeros();
        self.wall_force = Vector::zeros();
    }

    fn probe(&self) -> (Vector<N>, Vector<N>) {
        (self.x_e, self.v_e)
    }

    fn is_finite(&self) -> bool {
        VirtualEnvironment::is_finite(self)
    }
}
