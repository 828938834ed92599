//! The physics behind the VE halves: what a VE steps every tick, for one user or several.
//!
//! A [`World`] has K **ports**, one per user. Each port is a probe (x_e, ẋ_e) that the
//! virtual coupling C(s) pulls toward that user's reference (x_mr, ẋ_mr), which the user's VE
//! half computes (MMSP: x_mr = x_h(t − τ1) − x_s, paper eq. 5); the world returns every port's
//! coupling force F_e, the force that user's device will feel. By eq. (8) each user is, at the
//! VE, a passive mass-damper (M̂ᵢ, B̂ᵢ) driven by F_hᵢ(t − τ1ᵢ): a passive world with passive
//! ports stays stable whatever each user's delays do.
//!
//! [`VirtualEnvironment`] (one probe and half-space walls) is the one-port world;
//! [`ProbeWorld`] is K such probes among the same walls. An app with its own physics
//! implements this trait and gets the VE node's session handling, plausibility checks,
//! non-finite guard, timestamp echo and smooth playout for free (`examples/own_physics.rs`).

pub mod config;

use crate::environment::{EnvironmentConfig, VirtualEnvironment};
use crate::error::ParamError;
use crate::model::Vector;

/// A probe's contact after a step, as a world that finds its own contacts reports it
/// ([`World::probe_contact`]).
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct ProbeContact {
    /// The probe pushes on something (the contact carries force).
    pub touching: bool,
    /// How deep it is in what it touches (m, ≥ 0; a touching probe may be at 0).
    pub depth: f64,
}

/// A physics world with [`World::ports`] coupling ports, stepped at the haptic rate.
///
/// Sign convention (the core's, see [`crate::EnvironmentHalf::feedback`]): F_e is the force
/// with which a port's coupling pulls its probe toward the reference,
/// `F_e = K_c (x_mr − x_e) + B_c (ẋ_mr − ẋ_e)` for the built-in coupling, so pressing into a
/// wall (x_mr beyond the probe) gives an F_e pointing into the wall; the device is pushed
/// with −α F_e, out of it.
pub trait World<const N: usize> {
    /// How many ports (users) the world has.
    fn ports(&self) -> usize;

    /// One tick: moves every probe under its coupling to `references[i]` = (x_mr, ẋ_mr) of port
    /// i, and everything else in the world, and writes each port's F_e into `f_e[i]`. Both
    /// slices have [`World::ports`] entries.
    fn step(&mut self, references: &[(Vector<N>, Vector<N>)], f_e: &mut [Vector<N>]);

    /// Puts port `port`'s probe at (x, ẋ) at the start of its user's session, moved out of
    /// any solid it would be inside (a probe never starts buried, where contact would fling it
    /// out); a parked probe ([`World::park_port`]) is back in the world after it.
    fn place_probe(&mut self, port: usize, x: &Vector<N>, v: &Vector<N>);

    /// Port `port`'s probe back to its initial state (its user's session starts over); the
    /// rest of the world is left as it is.
    fn reset_port(&mut self, port: usize);

    /// Takes port `port`'s probe out of the world because its user left (Bye, or silence): it
    /// stops touching anything and the world ignores its reference until
    /// [`World::place_probe`] puts it back for the user's next session. The default is
    /// [`World::reset_port`], right for a world whose probes never touch anything shared.
    fn park_port(&mut self, port: usize) {
        self.reset_port(port);
    }

    /// Port `port`'s probe position x_e and velocity ẋ_e.
    fn probe(&self, port: usize) -> (Vector<N>, Vector<N>);

    /// The world's own bodies (besides the probes), for drawing its scene: calls
    /// `pose(i, position, rotation)` with body i's centre (m) and orientation `[x, y, z, w]`,
    /// in the scenario's body order (a shared VE's recording draws them on `/scene`). The
    /// default, right for the probe worlds, has none.
    fn body_poses(&self, pose: &mut dyn FnMut(usize, [f64; 3], [f64; 4])) {
        let _ = pose;
    }

    /// Whether port `port`'s probe touches something after the last step, and how deep, for
    /// a world that finds its own contacts (the rigid world, from its contact solver): the
    /// metrics' contact and penetration then come from it. `None`, the default, for a world
    /// whose contacts the metrics find from the VE's walls.
    fn probe_contact(&self, port: usize) -> Option<ProbeContact> {
        let _ = port;
        None
    }

    /// Brings a world whose state went non-finite ([`World::is_finite`]) back to a finite one.
    /// A VE node calls it after such a tick, once every active port has started over, so one
    /// blown-up body does not keep every user's force at zero. The default does nothing: a
    /// probe world's state is its probes', which the ports' resets already restore.
    fn recover(&mut self) {}

    /// Whether the world's state is finite (a node resets a port whose world is not).
    fn is_finite(&self) -> bool {
        (0..self.ports()).all(|i| {
            let (x, v) = self.probe(i);
            x.iter().chain(v.iter()).all(|c| c.is_finite())
        })
    }
}

/// The probe-and-walls VE as a one-port world.
impl<const N: usize> World<N> for VirtualEnvironment<N> {
    fn ports(&self) -> usize {
        1
    }

    fn step(&mut self, references: &[(Vector<N>, Vector<N>)], f_e: &mut [Vector<N>]) {
        let (x_mr, v_mr) = &references[0];
        f_e[0] = VirtualEnvironment::step(self, x_mr, v_mr);
    }

    fn place_probe(&mut self, _port: usize, x: &Vector<N>, v: &Vector<N>) {
        VirtualEnvironment::place_probe(self, x, v)
    }

    fn reset_port(&mut self, _port: usize) {
        self.x_e = Vector::zeros();
        self.v_e = Vector::zeros();
        self.wall_force = Vector::zeros();
    }

    fn probe(&self, _port: usize) -> (Vector<N>, Vector<N>) {
        (self.x_e, self.v_e)
    }

    fn is_finite(&self) -> bool {
        VirtualEnvironment::is_finite(self)
    }
}

/// K probes among the same half-space walls, one per user: the built-in shared world. The
/// probes do not touch each other; each is exactly the single-user [`VirtualEnvironment`], so
/// with K = 1 a shared simulation is the single-user one bit for bit.
#[derive(Debug, Clone)]
pub struct ProbeWorld<const N: usize> {
    probes: Vec<VirtualEnvironment<N>>,
}

impl<const N: usize> ProbeWorld<N> {
    /// `ports` probes in the VE of `config`, stepping at `dt`.
    pub fn new(config: &EnvironmentConfig, dt: f64, ports: usize) -> Result<Self, ParamError> {
        if ports == 0 {
            return Err(ParamError::Invalid {
                field: "users".into(),
                reason: "a world needs at least one port".into(),
            });
        }
        let probe = VirtualEnvironment::new(config, dt)?;
        Ok(Self { probes: vec![probe; ports] })
    }

    /// Port `port`'s VE (its probe and the walls).
    pub fn port(&self, port: usize) -> &VirtualEnvironment<N> {
        &self.probes[port]
    }
}

impl<const N: usize> World<N> for ProbeWorld<N> {
    fn ports(&self) -> usize {
        self.probes.len()
    }

    fn step(&mut self, references: &[(Vector<N>, Vector<N>)], f_e: &mut [Vector<N>]) {
        for ((probe, (x_mr, v_mr)), f) in self.probes.iter_mut().zip(references).zip(f_e) {
            *f = probe.step(x_mr, v_mr);
        }
    }

    fn place_probe(&mut self, port: usize, x: &Vector<N>, v: &Vector<N>) {
        self.probes[port].place_probe(x, v);
    }

    fn reset_port(&mut self, port: usize) {
        World::reset_port(&mut self.probes[port], 0);
    }

    fn probe(&self, port: usize) -> (Vector<N>, Vector<N>) {
        (self.probes[port].x_e, self.probes[port].v_e)
    }

    fn is_finite(&self) -> bool {
        self.probes.iter().all(VirtualEnvironment::is_finite)
    }
}
