//! The deterministic fixed-step simulator of the loop in docs/ARCHITECTURE.md ("The loop",
//! "Discrete time: rules and invariants").
//!
//! Per step k (t = k·dt), in this order:
//! 1. the device half reads the newest F_e sample that has come through τ2 and returns the
//!    feedback α F_e(t − τ2) and the sample (x_h, ẋ_h) for the VE;
//! 2. the operator produces F_h\[k\] from t and the device state;
//! 3. the sample is sent through τ1 (available from step k + ceil(τ1(t)/dt));
//! 4. the VE half reads the newest sample and returns x_mr; the VE steps and returns F_e\[k\];
//!    the VE half takes F_e\[k\] and its sample is sent through τ2;
//! 5. the plant advances under `F_h[k] − α F_e(t − τ2)`.
//!
//! Because the device reads τ2 before the VE produces this step's force, the loop always
//! holds one step of computational delay, even with τ2 = 0 — as a real sampled system does.
//! Nothing in [`Simulator::step`] allocates; only [`Simulator::run`] allocates, for the trace.

use crate::analysis::HandImpedance;
use crate::arm::Plant;
use crate::channel::DelayChannel;
use crate::compensator::{
    BackwardSample, BoxedDeviceHalf, BoxedEnvironmentHalf, CompensatorKind, DeviceCommand,
    DeviceHalf, EnvironmentHalf, ForwardSample, HalvesVisitor,
};
use crate::delay::DelayProfile;
use crate::environment::VirtualEnvironment;
use crate::error::ParamError;
use crate::model::Vector;
use crate::operator::Operator;
use crate::scenario::Scenario;
use crate::trace::Trace;

/// Every signal of one step.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Row<const N: usize> {
    /// Time (s).
    pub t: f64,
    /// F_h.
    pub f_h: Vector<N>,
    /// x_m.
    pub x_m: Vector<N>,
    /// ẋ_m.
    pub v_m: Vector<N>,
    /// Position sent to the VE (x_h for MMSP).
    pub x_h: Vector<N>,
    /// Its velocity.
    pub v_h: Vector<N>,
    /// x_mr.
    pub x_mr: Vector<N>,
    /// ẋ_mr.
    pub v_mr: Vector<N>,
    /// x_e.
    pub x_e: Vector<N>,
    /// ẋ_e.
    pub v_e: Vector<N>,
    /// F_e at the VE.
    pub f_e: Vector<N>,
    /// Feedback rendered at the device (α F_e(t − τ2) for MMSP and none).
    pub f_e_recv: Vector<N>,
    /// τ1 (s) for the sample sent this step.
    pub tau1: f64,
    /// τ2 (s) for the sample sent this step.
    pub tau2: f64,
    /// The online hand estimate (K̂_h, B̂_h) the device's copy used this step; none without
    /// one.
    pub hand: Option<HandImpedance>,
}

/// One user's side of the loop: device (plant M, B, operator), compensator halves and the two
/// delay channels τ1, τ2 — everything of a step except the world. [`Simulator`] is one user
/// and a [`VirtualEnvironment`]; [`crate::shared::SharedSimulator`] is K users and one world.
pub struct UserLoop<const N: usize, D = BoxedDeviceHalf<N>, E = BoxedEnvironmentHalf<N>> {
    dt: f64,
    plant: Plant<N>,
    operator: Operator<N>,
    device: D,
    environment: E,
    tau1: DelayProfile,
    tau2: DelayProfile,
    forward: DelayChannel<ForwardSample<N>>,
    backward: DelayChannel<BackwardSample<N>>,
}

/// What a user's side did in the first half of a step, before the world answers.
#[derive(Debug, Clone, Copy)]
pub struct UserStep<const N: usize> {
    t: f64,
    k: u64,
    f_h: Vector<N>,
    x_m: Vector<N>,
    v_m: Vector<N>,
    command: DeviceCommand<N>,
    tau1: f64,
    /// The reference (x_mr, ẋ_mr) this user's VE half gives the world.
    pub reference: (Vector<N>, Vector<N>),
}

impl<const N: usize> UserLoop<N> {
    /// The user of `scenario` (device, model, α, operator, delays; its VE is not used) with
    /// compensator `kind`.
    pub fn with_compensator(
        scenario: &Scenario,
        kind: CompensatorKind,
    ) -> Result<Self, ParamError> {
        scenario.validate()?;
        let params = scenario.compensator_params();
        let device = kind.device_half::<N>(&params, scenario.dt)?;
        let environment = kind.environment_half::<N>(&params, scenario.dt)?;
        Self::new(scenario, device, environment)
    }
}

impl<const N: usize, D: DeviceHalf<N>, E: EnvironmentHalf<N>> UserLoop<N, D, E> {
    /// The user of `scenario` with any pair of halves. `scenario.dof` must equal N.
    pub fn new(scenario: &Scenario, device: D, environment: E) -> Result<Self, ParamError> {
        scenario.validate()?;
        if scenario.dof != N {
            return Err(ParamError::Invalid {
                field: "dof".into(),
                reason: format!("scenario has {} DOF, simulator was built for {N}", scenario.dof),
            });
        }
        let (dt, steps) = (scenario.dt, scenario.steps() as u64);
        Ok(Self {
            dt,
            plant: Plant::of(scenario)?,
            operator: Operator::new(&scenario.operator)?,
            device,
            environment,
            tau1: scenario.delays.tau1.clone(),
            tau2: scenario.delays.tau2.clone(),
            forward: DelayChannel::for_run(dt, scenario.delays.tau1.max_delay(), steps)?,
            backward: DelayChannel::for_run(dt, scenario.delays.tau2.max_delay(), steps)?,
        })
    }

    /// Steps 1–4a of the module docs at step `k`: the device half, the operator, τ1, and the
    /// VE half's reference for the world.
    pub fn begin(&mut self, k: u64) -> UserStep<N> {
        let t = k as f64 * self.dt;
        let (x_m, v_m) = (self.plant.x(), self.plant.v());

        let received = self.backward.receive(k);
        let command = self.device.step(&x_m, &v_m, received);
        let f_h = self.operator.force(t, &x_m, &v_m);

        let tau1 = self.tau1.at(t);
        self.forward.send(k, tau1, command.sample);
        let reference = self.environment.reference(self.forward.receive(k));
        UserStep { t, k, f_h, x_m, v_m, command, tau1, reference }
    }

    /// Steps 4b–5 with the world's answer F_e and the probe (x_e, ẋ_e): the VE half takes
    /// F_e, τ2, and the plant advances. Returns the step's signals.
    pub fn finish(
        &mut self,
        step: &UserStep<N>,
        f_e: Vector<N>,
        probe: (Vector<N>, Vector<N>),
    ) -> Row<N> {
        let reply = self.environment.feedback(&f_e);
        let tau2 = self.tau2.at(step.t);
        self.backward.send(step.k, tau2, reply);

        self.plant.step(&(step.f_h - step.command.f_e_recv));
        let (x_mr, v_mr) = step.reference;
        Row {
            t: step.t,
            f_h: step.f_h,
            x_m: step.x_m,
            v_m: step.v_m,
            x_h: step.command.sample.x,
            v_h: step.command.sample.v,
            x_mr,
            v_mr,
            x_e: probe.0,
            v_e: probe.1,
            f_e,
            f_e_recv: step.command.f_e_recv,
            tau1: step.tau1,
            tau2,
            hand: step.command.sample.hand,
        }
    }

    /// The step dt (s).
    pub fn dt(&self) -> f64 {
        self.dt
    }

    /// The device half (e.g. to inspect its model state).
    pub fn device_half(&self) -> &D {
        &self.device
    }

    /// The VE half (e.g. to read its energy observers).
    pub fn environment_half(&self) -> &E {
        &self.environment
    }
}

impl<const N: usize> Row<N> {
    /// All zeros (a row to be overwritten).
    pub fn zero() -> Self {
        let z = Vector::zeros();
        Row {
            t: 0.0,
            f_h: z,
            x_m: z,
            v_m: z,
            x_h: z,
            v_h: z,
            x_mr: z,
            v_mr: z,
            x_e: z,
            v_e: z,
            f_e: z,
            f_e_recv: z,
            tau1: 0.0,
            tau2: 0.0,
            hand: None,
        }
    }
}

/// A scenario wired to a compensator, ready to step: one [`UserLoop`] and the scenario's VE.
pub struct Simulator<const N: usize, D = BoxedDeviceHalf<N>, E = BoxedEnvironmentHalf<N>> {
    scenario: Scenario,
    k: u64,
    user: UserLoop<N, D, E>,
    env: VirtualEnvironment<N>,
}

impl<const N: usize> Simulator<N> {
    /// The scenario with the compensator `kind`, built from the scenario's M̂, B̂, α.
    pub fn with_compensator(
        scenario: &Scenario,
        kind: CompensatorKind,
    ) -> Result<Self, ParamError> {
        Self::around(scenario, UserLoop::with_compensator(scenario, kind)?)
    }
}

impl<const N: usize, D: DeviceHalf<N>, E: EnvironmentHalf<N>> Simulator<N, D, E> {
    /// The scenario with any pair of compensator halves. `scenario.dof` must equal N.
    pub fn new(scenario: &Scenario, device: D, environment: E) -> Result<Self, ParamError> {
        Self::around(scenario, UserLoop::new(scenario, device, environment)?)
    }

    /// `user` in the scenario's VE.
    fn around(scenario: &Scenario, user: UserLoop<N, D, E>) -> Result<Self, ParamError> {
        Ok(Self {
            k: 0,
            user,
            env: VirtualEnvironment::new(&scenario.environment, scenario.dt)?,
            scenario: scenario.clone(),
        })
    }

    /// Advances one step and returns its signals.
    pub fn step(&mut self) -> Row<N> {
        let step = self.user.begin(self.k);
        let (x_mr, v_mr) = step.reference;
        let f_e = self.env.step(&x_mr, &v_mr);
        self.k += 1;
        self.user.finish(&step, f_e, (self.env.x_e, self.env.v_e))
    }

    /// Runs the scenario's whole duration and returns the trace.
    pub fn run(mut self) -> Trace {
        let steps = self.scenario.steps();
        let mut trace = Trace::with_capacity(
            N,
            self.scenario.dt,
            self.scenario.environment.walls.clone(),
            steps,
        );
        // Rows are stepped into a small batch and then appended column by column
        // ([`push_rows`]): one length update per column and batch instead of per row.
        let mut batch = [Row::zero(); ROW_BATCH];
        let mut left = steps;
        while left > 0 {
            let n = left.min(ROW_BATCH);
            for row in &mut batch[..n] {
                *row = self.step();
            }
            push_rows(&mut trace, &batch[..n]);
            left -= n;
        }
        trace
    }

    /// The device half (e.g. to inspect its model state).
    pub fn device_half(&self) -> &D {
        self.user.device_half()
    }

    /// The VE half (e.g. to read its energy observers).
    pub fn environment_half(&self) -> &E {
        self.user.environment_half()
    }
}

/// Rows [`Simulator::run`] steps before appending them to the trace.
const ROW_BATCH: usize = 64;

/// Appends one row to a trace of the same DOF.
pub fn push_row<const N: usize>(trace: &mut Trace, row: &Row<N>) {
    push_rows(trace, std::slice::from_ref(row));
}

/// Appends rows to a trace of the same DOF, one column at a time: each column grows once, by
/// an iterator of known length, so the copy is a tight loop without a capacity check per value.
pub fn push_rows<const N: usize>(trace: &mut Trace, rows: &[Row<N>]) {
    let scalar = |column: &mut Vec<f64>, value: fn(&Row<N>) -> f64| {
        column.extend(rows.iter().map(value));
    };
    scalar(&mut trace.t, |r| r.t);
    scalar(&mut trace.tau1, |r| r.tau1);
    scalar(&mut trace.tau2, |r| r.tau2);
    let vector = |column: &mut Vec<f64>, value: fn(&Row<N>) -> &Vector<N>| {
        column.extend((0..rows.len() * N).map(|j| value(&rows[j / N])[j % N]));
    };
    vector(&mut trace.f_h, |r| &r.f_h);
    vector(&mut trace.x_m, |r| &r.x_m);
    vector(&mut trace.v_m, |r| &r.v_m);
    vector(&mut trace.x_h, |r| &r.x_h);
    vector(&mut trace.v_h, |r| &r.v_h);
    vector(&mut trace.x_mr, |r| &r.x_mr);
    vector(&mut trace.v_mr, |r| &r.v_mr);
    vector(&mut trace.x_e, |r| &r.x_e);
    vector(&mut trace.v_e, |r| &r.v_e);
    vector(&mut trace.f_e, |r| &r.f_e);
    vector(&mut trace.f_e_recv, |r| &r.f_e_recv);
    trace.hand.extend(rows.iter().filter_map(|r| r.hand));
}

fn simulate_n<const N: usize>(
    scenario: &Scenario,
    kind: CompensatorKind,
) -> Result<Trace, ParamError> {
    /// Runs the scenario with the halves it is given, compiled for their types.
    struct Run<'a>(&'a Scenario);

    impl<const N: usize> HalvesVisitor<N> for Run<'_> {
        type Output = Result<Trace, ParamError>;

        fn visit<D, E>(self, device: D, environment: E) -> Self::Output
        where
            D: DeviceHalf<N> + Send + 'static,
            E: EnvironmentHalf<N> + Send + 'static,
        {
            Ok(Simulator::<N, D, E>::new(self.0, device, environment)?.run())
        }
    }

    kind.with_halves::<N, _>(&scenario.compensator_params(), scenario.dt, Run(scenario))?
}

/// Simulates the single-user `scenario` with compensator `kind` for its whole duration,
/// whatever its DOF. A shared scenario (`[[users]]` or `[world]`) is an error: its users are
/// simulated together by `steadyhand_world::simulate` (or a [`crate::SharedSimulator`]).
pub fn simulate(scenario: &Scenario, kind: CompensatorKind) -> Result<Trace, ParamError> {
    scenario.validate()?;
    scenario.require_single_user(
        "the single-user simulator (shared scenarios run in steadyhand_world::simulate)",
    )?;
    match scenario.dof {
        1 => simulate_n::<1>(scenario, kind),
        2 => simulate_n::<2>(scenario, kind),
        3 => simulate_n::<3>(scenario, kind),
        4 => simulate_n::<4>(scenario, kind),
        5 => simulate_n::<5>(scenario, kind),
        6 => simulate_n::<6>(scenario, kind),
        n => Err(ParamError::Invalid {
            field: "dof".into(),
            reason: format!("must be 1..={} (got {n})", crate::MAX_DOF),
        }),
    }
}
