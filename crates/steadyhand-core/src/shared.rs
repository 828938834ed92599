//! K users in one world, in one deterministic process: the paper's shared VE.
//!
//! Each user is a [`UserLoop`] — their own device (M, B), model (M̂, B̂), α, operator,
//! compensator and delays τ1ᵢ(t), τ2ᵢ(t) — and all of them touch one [`World`] through its
//! ports. Per step k, in this order:
//! 1. every user, in index order, runs the first half of the single-user step (device half,
//!    operator, τ1, VE half → reference (x_mr, ẋ_mr)ᵢ);
//! 2. the world steps once with every port's reference and returns every port's F_e;
//! 3. every user runs the second half (VE half takes F_eᵢ, τ2, plant).
//!
//! With one user and a one-probe [`crate::ProbeWorld`] this is [`crate::Simulator`] bit for
//! bit; with more, each user's x_h still depends on that user's F_h alone (matched models,
//! eq. 4), whatever the world and the other users do.

use crate::error::ParamError;
use crate::model::Vector;
use crate::scenario::Scenario;
use crate::sim::{Row, UserLoop, UserStep, push_row};
use crate::trace::Trace;
use crate::world::World;

/// K users and a world with K ports, ready to step.
pub struct SharedSimulator<const N: usize, W: World<N>> {
    users: Vec<UserLoop<N>>,
    world: W,
    dt: f64,
    k: u64,
    steps: Vec<UserStep<N>>,
    references: Vec<(Vector<N>, Vector<N>)>,
    forces: Vec<Vector<N>>,
}

impl<const N: usize, W: World<N>> SharedSimulator<N, W> {
    /// `users` (user i drives port i) stepping at `dt` in `world`, which must have one port
    /// per user.
    pub fn new(users: Vec<UserLoop<N>>, world: W, dt: f64) -> Result<Self, ParamError> {
        if users.is_empty() {
            return Err(ParamError::Invalid {
                field: "users".into(),
                reason: "a shared simulation needs at least one user".into(),
            });
        }
        if world.ports() != users.len() {
            return Err(ParamError::Invalid {
                field: "world".into(),
                reason: format!("{} users but the world has {} ports", users.len(), world.ports()),
            });
        }
        if let Some(i) = users.iter().position(|u| u.dt() != dt) {
            return Err(ParamError::Invalid {
                field: format!("users[{i}].dt"),
                reason: format!("{} s, but the world steps at {dt} s", users[i].dt()),
            });
        }
        let k = users.len();
        Ok(Self {
            users,
            world,
            dt,
            k: 0,
            steps: Vec::with_capacity(k),
            references: vec![(Vector::zeros(), Vector::zeros()); k],
            forces: vec![Vector::zeros(); k],
        })
    }

    /// Users of the `scenarios` (one each: its device, model, α, operator and delays, with
    /// compensator `kinds[i]`) in `world`; all must share dt.
    pub fn from_scenarios(
        scenarios: &[Scenario],
        kinds: &[crate::CompensatorKind],
        world: W,
    ) -> Result<Self, ParamError> {
        if scenarios.len() != kinds.len() {
            return Err(ParamError::Invalid {
                field: "users".into(),
                reason: format!("{} scenarios but {} compensators", scenarios.len(), kinds.len()),
            });
        }
        let users = scenarios
            .iter()
            .zip(kinds)
            .map(|(s, k)| UserLoop::with_compensator(s, *k))
            .collect::<Result<Vec<_>, _>>()?;
        let dt = scenarios.first().map_or(0.0, |s| s.dt);
        Self::new(users, world, dt)
    }

    /// Advances one step; writes user i's signals into `rows[i]` (`rows` has one entry per
    /// user). Allocates nothing.
    pub fn step(&mut self, rows: &mut [Row<N>]) {
        self.steps.clear();
        for (user, reference) in self.users.iter_mut().zip(&mut self.references) {
            let step = user.begin(self.k);
            *reference = step.reference;
            self.steps.push(step);
        }
        self.world.step(&self.references, &mut self.forces);
        for (i, (user, step)) in self.users.iter_mut().zip(&self.steps).enumerate() {
            rows[i] = user.finish(step, self.forces[i], self.world.probe(i));
        }
        self.k += 1;
    }

    /// Runs `steps` steps; returns one trace per user (with `walls` for the metrics, or the
    /// probe's contact at every step from a world that finds it itself).
    pub fn run(mut self, steps: usize, walls: &[crate::environment::WallParams]) -> Vec<Trace> {
        let mut traces: Vec<Trace> = (0..self.users.len())
            .map(|_| Trace::with_capacity(N, self.dt, walls.to_vec(), steps))
            .collect();
        let mut rows = vec![Row::zero(); self.users.len()];
        for _ in 0..steps {
            self.step(&mut rows);
            self.push_rows(&mut traces, &rows);
        }
        traces
    }

    /// Appends the step just taken to each user's trace: `rows[i]` (from [`Self::step`]) and
    /// the probe's contact, from a world that finds it itself.
    pub fn push_rows(&self, traces: &mut [Trace], rows: &[Row<N>]) {
        for (i, (trace, row)) in traces.iter_mut().zip(rows).enumerate() {
            push_row(trace, row);
            if let Some(contact) = self.world.probe_contact(i) {
                trace.contacts.push(contact);
            }
        }
    }

    /// The world.
    pub fn world(&self) -> &W {
        &self.world
    }

    /// User i.
    pub fn user(&self, i: usize) -> &UserLoop<N> {
        &self.users[i]
    }
}
