//! [`RigidWorld`]: a rapier3d-f64 world whose ports are the users' ball probes.

use rapier3d_f64::dynamics::SpringCoefficients;
use rapier3d_f64::prelude::{
    ColliderHandle, IntegrationParameters, PhysicsWorld, Pose, RigidBody, RigidBodyHandle, Vector,
};
use steadyhand_core::environment::{CouplingParams, ProbeParams};
use steadyhand_core::world::config::{RigidWorldConfig, ShapeConfig, SolverParams, WorldConfig};
use steadyhand_core::{ParamError, ProbeContact, Scenario, Vector as CoreVector, World};

use crate::convert::{to_array, to_core, to_rapier, vec3};
use crate::energy::EnergyAccount;
use crate::placement::push_out;
use crate::shapes;

/// One body of the world as the scenario named it.
#[derive(Debug, Clone)]
struct Body {
    name: String,
    shape: ShapeConfig,
    handle: RigidBodyHandle,
    /// Its pose after the last step that left it finite (at first where the scenario put
    /// it): what [`World::recover`] puts it back to.
    last_finite: Pose,
}

/// One user's port: the probe and where it sits when that user's device is at x = 0.
#[derive(Debug, Clone)]
struct Port {
    body: RigidBodyHandle,
    collider: ColliderHandle,
    origin: Vector,
    parked: bool,
    /// ṗ at the start of the current step and F_e applied in it (for the energy books).
    velocity: Vector,
    force: Vector,
}

/// Where a body should be brought (`world.target`).
#[derive(Debug, Clone, Copy)]
struct Target {
    body: usize,
    position: Vector,
    tolerance: f64,
}

/// The state of one body, for reports and recordings.
#[derive(Debug, Clone, PartialEq)]
pub struct BodyState<'a> {
    /// Its name in the scenario.
    pub name: &'a str,
    /// Its shape in the scenario.
    pub shape: &'a ShapeConfig,
    /// Position of its centre (m), world coordinates.
    pub position: [f64; 3],
    /// Orientation as a unit quaternion `[x, y, z, w]`.
    pub rotation: [f64; 4],
    /// Linear velocity of its centre (m/s).
    pub linear_velocity: [f64; 3],
}

/// A rigid-body world (rapier3d-f64, f64, z up) with one ball probe per user.
///
/// Port i's probe is a dynamic ball of radius `world.probe.radius`, mass m_e and damping b_e
/// (`environment.probe`), without gravity. Each [`World::step`] pulls it toward
/// `origin_i + x_mr` by the virtual coupling of `environment.coupling`,
/// `F_e = K_c (origin_i + x_mr − p) + B_c (ẋ_mr − ṗ)`, computed from the state at the start
/// of the step and applied, with `−b_e ṗ`, as an external force while the world steps once
/// by dt. F_e is what the port returns (the core's sign convention: it points into what the
/// probe presses on). [`World::probe`] is `(p − origin_i, ṗ)`, the probe in that user's
/// device coordinates.
pub struct RigidWorld {
    physics: PhysicsWorld,
    bodies: Vec<Body>,
    ports: Vec<Port>,
    coupling: CouplingParams,
    probe: ProbeParams,
    radius: f64,
    dt: f64,
    target: Option<Target>,
    energy: EnergyAccount,
}

impl std::fmt::Debug for RigidWorld {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("RigidWorld")
            .field("bodies", &self.bodies.len())
            .field("ports", &self.ports.len())
            .field("dt", &self.dt)
            .finish_non_exhaustive()
    }
}

/// The rapier integration parameters of `solver` at `dt`.
///
/// `iterations` is rapier's `num_solver_iterations` (its substeps); `contact_frequency` and
/// `contact_damping_ratio` set both `contact_softness` and `static_contact_softness` (the
/// same stiffness against fixed and moving bodies); `ccd = false` sets `max_ccd_substeps` to 0,
/// which turns every kind of CCD off.
pub fn integration_parameters(solver: &SolverParams, dt: f64) -> IntegrationParameters {
    let softness = SpringCoefficients::new(solver.contact_frequency, solver.contact_damping_ratio);
    IntegrationParameters {
        dt,
        num_solver_iterations: solver.iterations.max(1),
        contact_softness: softness,
        static_contact_softness: softness,
        max_ccd_substeps: usize::from(solver.ccd),
        ..IntegrationParameters::default()
    }
}

fn invalid(field: &str, reason: impl Into<String>) -> ParamError {
    ParamError::Invalid { field: field.into(), reason: reason.into() }
}

impl RigidWorld {
    /// The rigid world of `scenario`: its `[world]` (which must be `kind = "rigid"`), one
    /// port per user at `users[i].origin`, the coupling and probe of `[environment]`, and
    /// `dt`. The scenario is validated first; errors are one line.
    pub fn from_scenario(scenario: &Scenario) -> Result<Self, ParamError> {
        scenario.validate()?;
        let config = match &scenario.world {
            Some(WorldConfig::Rigid(config)) => config,
            Some(other) => {
                return Err(invalid(
                    "world.kind",
                    format!("a rigid world needs kind = \"rigid\" (got \"{}\")", other.kind()),
                ));
            }
            None => {
                return Err(invalid(
                    "world.kind",
                    "a rigid world needs a [world] table with kind = \"rigid\" (there is none)",
                ));
            }
        };
        if scenario.dof != 3 {
            return Err(invalid(
                "world.kind",
                format!("a rigid world needs 3-DOF users (the scenario has {})", scenario.dof),
            ));
        }
        Self::new(
            config,
            scenario.environment.coupling,
            scenario.environment.probe,
            scenario.dt,
            &scenario.user_origins(),
        )
    }

    /// A world of `config` stepping at `dt`, with one port per entry of `origins` (world
    /// positions of the probes at x = 0), coupling C(s) = `coupling` and probes of
    /// `probe`'s mass and damping. `config` is validated.
    pub fn new(
        config: &RigidWorldConfig,
        coupling: CouplingParams,
        probe: ProbeParams,
        dt: f64,
        origins: &[[f64; 3]],
    ) -> Result<Self, ParamError> {
        config.validate()?;
        if !(dt.is_finite() && dt > 0.0) {
            return Err(ParamError::NotPositive { field: "dt".into(), value: dt });
        }
        if origins.is_empty() {
            return Err(invalid("users", "a world needs at least one port"));
        }
        if !(probe.mass.is_finite() && probe.mass > 0.0) {
            return Err(ParamError::NotPositive {
                field: "environment.probe.mass".into(),
                value: probe.mass,
            });
        }
        let finite = [coupling.stiffness, coupling.damping, probe.damping];
        if finite.iter().any(|x| !x.is_finite() || *x < 0.0) {
            return Err(invalid(
                "environment",
                "coupling gains and probe damping must be non-negative and finite",
            ));
        }
        if let Some(i) = origins.iter().position(|o| o.iter().any(|c| !c.is_finite())) {
            return Err(invalid(&format!("users[{i}].origin"), "must be finite"));
        }
        let mut physics = PhysicsWorld::new();
        physics.gravity = vec3(&config.gravity);
        physics.integration_parameters = integration_parameters(&config.solver, dt);
        let ccd = config.solver.ccd;
        let bodies = config
            .bodies
            .iter()
            .map(|b| {
                let (handle, _) = physics.insert(shapes::rigid_body(b, ccd), shapes::collider(b));
                let last_finite =
                    physics.bodies.get(handle).map(|rb| *rb.position()).unwrap_or_default();
                Body { name: b.name.clone(), shape: b.shape.clone(), handle, last_finite }
            })
            .collect();
        let radius = config.probe.radius;
        let ports = origins
            .iter()
            .map(|o| {
                let origin = Vector::new(o[0], o[1], o[2]);
                let (body, collider) = shapes::probe(origin, radius, probe.mass, ccd);
                let (body, collider) = physics.insert(body, collider);
                Port {
                    body,
                    collider,
                    origin,
                    parked: false,
                    velocity: Vector::ZERO,
                    force: Vector::ZERO,
                }
            })
            .collect();
        let target = config.target.as_ref().and_then(|t| {
            Some(Target {
                body: config.body_index(&t.body)?,
                position: vec3(&t.position),
                tolerance: t.tolerance,
            })
        });
        let mut world = Self {
            physics,
            bodies,
            ports,
            coupling,
            probe,
            radius,
            dt,
            target,
            energy: EnergyAccount::new(origins.len(), 0.0),
        };
        for port in 0..world.ports.len() {
            world.move_probe(port, world.ports[port].origin, Vector::ZERO);
        }
        world.energy = EnergyAccount::new(origins.len(), world.stored_energy());
        Ok(world)
    }

    /// Puts port `port`'s probe at `position` (world) with `velocity`, moved out of solids.
    fn move_probe(&mut self, port: usize, position: Vector, velocity: Vector) {
        let Some(p) = self.ports.get(port) else { return };
        let (position, velocity) = if position.is_finite() && velocity.is_finite() {
            push_out(&self.physics, p.collider, self.radius, position, velocity)
        } else {
            push_out(&self.physics, p.collider, self.radius, p.origin, Vector::ZERO)
        };
        if let Some(body) = self.physics.bodies.get_mut(p.body) {
            body.set_translation(position, true);
            body.set_linvel(velocity, true);
            body.set_angvel(Vector::ZERO, true);
            body.reset_forces(true);
        }
    }

    /// [`RigidWorld::move_probe`] with the energy it changes booked as placed.
    fn place(&mut self, port: usize, position: Vector, velocity: Vector) {
        let before = self.stored_energy();
        self.move_probe(port, position, velocity);
        let after = self.stored_energy();
        self.energy.place(before, after);
    }

    /// Kinetic energy (with rotation) plus gravitational potential of every enabled dynamic
    /// body and probe (J).
    fn stored_energy(&self) -> f64 {
        let g = self.physics.gravity;
        self.physics
            .bodies
            .iter()
            .filter(|(_, b)| b.is_dynamic() && b.is_enabled())
            .map(|(_, b)| {
                b.kinetic_energy() - b.mass() * b.gravity_scale() * g.dot(b.center_of_mass())
            })
            .sum()
    }

    /// The user who drove port `port` has left: their probe stops colliding and moving, its
    /// F_e is 0 from now on, and the other ports are not touched ([`World::park_port`]).
    pub fn park(&mut self, port: usize) {
        let Some(p) = self.ports.get(port) else { return };
        if p.parked {
            return;
        }
        let before = self.stored_energy();
        if let Some(body) = self.physics.bodies.get_mut(p.body) {
            body.set_linvel(Vector::ZERO, false);
            body.set_angvel(Vector::ZERO, false);
            body.reset_forces(false);
            body.set_enabled(false);
        }
        self.ports[port].parked = true;
        self.ports[port].force = Vector::ZERO;
        let after = self.stored_energy();
        self.energy.place(before, after);
    }

    /// Port `port`'s user is back: the probe is enabled again at its origin, at rest, moved
    /// out of solids. (The core's [`World::place_probe`] also brings a parked probe back, at
    /// the place it is given.)
    pub fn unpark(&mut self, port: usize) {
        if self.is_parked(port) && port < self.ports.len() {
            let origin = self.ports[port].origin;
            self.bring_back(port, origin, Vector::ZERO);
        }
    }

    /// Enables port `port`'s probe (if parked) and places it at `position` with `velocity`.
    fn bring_back(&mut self, port: usize, position: Vector, velocity: Vector) {
        let Some(p) = self.ports.get_mut(port) else { return };
        if p.parked {
            p.parked = false;
            if let Some(body) = self.physics.bodies.get_mut(p.body) {
                body.set_enabled(true);
            }
        }
        self.place(port, position, velocity);
    }

    /// Whether port `port` is parked (an unknown port counts as parked).
    pub fn is_parked(&self, port: usize) -> bool {
        self.ports.get(port).is_none_or(|p| p.parked)
    }

    /// The number of bodies (as in `world.bodies`).
    pub fn body_count(&self) -> usize {
        self.bodies.len()
    }

    /// Body `index` (in `world.bodies` order) now, or `None` past the end.
    pub fn body(&self, index: usize) -> Option<BodyState<'_>> {
        let b = self.bodies.get(index)?;
        let rb = self.physics.bodies.get(b.handle)?;
        let q = *rb.rotation();
        Some(BodyState {
            name: &b.name,
            shape: &b.shape,
            position: to_array(rb.translation()),
            rotation: [q.x, q.y, q.z, q.w],
            linear_velocity: to_array(rb.linvel()),
        })
    }

    /// Every body now, in `world.bodies` order.
    pub fn bodies(&self) -> impl Iterator<Item = BodyState<'_>> + '_ {
        (0..self.bodies.len()).filter_map(|i| self.body(i))
    }

    /// The index of the body called `name`.
    pub fn body_index(&self, name: &str) -> Option<usize> {
        self.bodies.iter().position(|b| b.name == name)
    }

    /// Port `port`'s probe position in world coordinates (m): `origin + x_e`.
    pub fn probe_position(&self, port: usize) -> Option<[f64; 3]> {
        let p = self.ports.get(port)?;
        Some(to_array(self.physics.bodies.get(p.body)?.translation()))
    }

    /// Port `port`'s origin in world coordinates (m).
    pub fn origin(&self, port: usize) -> Option<[f64; 3]> {
        self.ports.get(port).map(|p| to_array(p.origin))
    }

    /// The probes' radius (m).
    pub fn probe_radius(&self) -> f64 {
        self.radius
    }

    /// The step dt (s).
    pub fn dt(&self) -> f64 {
        self.dt
    }

    /// The horizontal (x, y) distance (m) of `world.target.body` to `world.target.position`,
    /// if a target is configured.
    pub fn target_distance(&self) -> Option<f64> {
        let t = self.target?;
        let b = self.bodies.get(t.body)?;
        let p = self.physics.bodies.get(b.handle)?.translation();
        Some(((p.x - t.position.x).powi(2) + (p.y - t.position.y).powi(2)).sqrt())
    }

    /// `world.target.tolerance` (m), if a target is configured.
    pub fn target_tolerance(&self) -> Option<f64> {
        self.target.map(|t| t.tolerance)
    }

    /// The energy books ([`EnergyAccount`]).
    pub fn energy(&self) -> &EnergyAccount {
        &self.energy
    }

    /// rapier's world itself, to read what this API does not say.
    pub fn physics(&self) -> &PhysicsWorld {
        &self.physics
    }

    /// rapier's world, for an app that changes it between ticks (an impulse on a body, a
    /// body of its own). What it does there is the world's state like any other: a state
    /// made non-finite is caught by the VE node's guard and undone by [`World::recover`];
    /// energy it adds by hand shows in the books as generated.
    pub fn physics_mut(&mut self) -> &mut PhysicsWorld {
        &mut self.physics
    }
}

impl World<3> for RigidWorld {
    fn ports(&self) -> usize {
        self.ports.len()
    }

    /// Touching: some contact point of the probe's ball took a normal impulse in the last
    /// step (rapier's contact solver pushed on it); depth: the deepest of those points.
    fn probe_contact(&self, port: usize) -> Option<ProbeContact> {
        let p = self.ports.get(port)?;
        let mut contact = ProbeContact::default();
        if p.parked {
            return Some(contact);
        }
        let pairs = self.physics.narrow_phase.contact_pairs_with(p.collider);
        let points = pairs.flat_map(|pair| pair.manifolds().iter().flat_map(|m| m.points.iter()));
        for point in points.filter(|point| point.data.impulse > 0.0) {
            contact.touching = true;
            contact.depth = contact.depth.max(-point.dist);
        }
        Some(contact)
    }

    fn body_poses(&self, pose: &mut dyn FnMut(usize, [f64; 3], [f64; 4])) {
        for i in 0..self.bodies.len() {
            if let Some(body) = self.body(i) {
                pose(i, body.position, body.rotation);
            }
        }
    }

    fn step(&mut self, references: &[(CoreVector<3>, CoreVector<3>)], f_e: &mut [CoreVector<3>]) {
        let CouplingParams { stiffness: kc, damping: bc } = self.coupling;
        let be = self.probe.damping;
        for (i, port) in self.ports.iter_mut().enumerate() {
            let out = f_e.get_mut(i);
            let body = self.physics.bodies.get_mut(port.body);
            let (Some(body), Some((x_mr, v_mr)), false) = (body, references.get(i), port.parked)
            else {
                port.force = Vector::ZERO;
                port.velocity = Vector::ZERO;
                if let Some(out) = out {
                    *out = CoreVector::zeros();
                }
                continue;
            };
            let (p, v) = (body.translation(), body.linvel());
            let force = (port.origin + to_rapier(x_mr) - p) * kc + (to_rapier(v_mr) - v) * bc;
            if let Some(out) = out {
                *out = to_core(force);
            }
            // A non-finite reference moves nothing (the node resets the port on F_e).
            port.force = if force.is_finite() { force } else { Vector::ZERO };
            port.velocity = v;
            body.reset_forces(false);
            body.add_force(port.force - v * be, true);
        }
        self.physics.step();
        for (i, port) in self.ports.iter().enumerate() {
            if port.parked {
                continue;
            }
            if let Some(body) = self.physics.bodies.get(port.body) {
                let mean = (port.velocity + body.linvel()) * 0.5;
                self.energy.enter(i, port.force.dot(mean) * self.dt);
            }
        }
        for body in &mut self.bodies {
            if let Some(rb) = self.physics.bodies.get(body.handle)
                && is_finite_body(rb)
            {
                body.last_finite = *rb.position();
            }
        }
        let stored = self.stored_energy();
        self.energy.settle(stored);
    }

    fn place_probe(&mut self, port: usize, x: &CoreVector<3>, v: &CoreVector<3>) {
        if let Some(p) = self.ports.get(port) {
            let origin = p.origin;
            self.bring_back(port, origin + to_rapier(x), to_rapier(v));
        }
    }

    /// A parked port stays parked (its user's next session starts with
    /// [`World::place_probe`]).
    fn reset_port(&mut self, port: usize) {
        if !self.is_parked(port) {
            let origin = self.ports[port].origin;
            self.place(port, origin, Vector::ZERO);
        }
    }

    fn park_port(&mut self, port: usize) {
        self.park(port);
    }

    fn probe(&self, port: usize) -> (CoreVector<3>, CoreVector<3>) {
        let state = self.ports.get(port).and_then(|p| {
            let body = self.physics.bodies.get(p.body)?;
            Some((to_core(body.translation() - p.origin), to_core(body.linvel())))
        });
        state.unwrap_or((CoreVector::zeros(), CoreVector::zeros()))
    }

    fn is_finite(&self) -> bool {
        self.physics.bodies.iter().all(|(_, b)| is_finite_body(b))
    }

    /// Every body whose state is not finite goes back to its pose after the last step that
    /// left it finite, at rest; every such probe back to its origin; the energy books start
    /// over (keeping their maxima). The rest of the world is left as it is.
    fn recover(&mut self) {
        for body in &self.bodies {
            if let Some(rb) = self.physics.bodies.get_mut(body.handle)
                && !is_finite_body(rb)
            {
                rb.set_position(body.last_finite, true);
                rb.set_linvel(Vector::ZERO, true);
                rb.set_angvel(Vector::ZERO, true);
                rb.reset_forces(true);
            }
        }
        for port in 0..self.ports.len() {
            let p = &self.ports[port];
            if self.physics.bodies.get(p.body).is_some_and(|rb| !is_finite_body(rb)) {
                let origin = p.origin;
                self.move_probe(port, origin, Vector::ZERO);
            }
        }
        self.energy.restart(self.stored_energy());
    }
}

fn is_finite_body(b: &RigidBody) -> bool {
    b.translation().is_finite() && b.linvel().is_finite() && b.angvel().is_finite()
}
