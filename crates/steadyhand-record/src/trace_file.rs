//! Writing a whole simulated run at once: [`write_trace`] (one user's trace) and
//! [`write_shared_trace`] (a shared run: every user's trace and the rigid bodies' paths), on
//! an [`McapSink`] in the caller's thread.

use std::io::{Seek, Write};
use std::path::Path;

use steadyhand_core::{Scenario, Trace};

use crate::schema::{DelayRecord, DeviceRecord, DofVec, EnvironmentRecord, ForceRecord, Record};
use crate::shared::{SCENE_EVERY, ScenePart, SharedLayout};
use crate::writer::{McapSink, RecordingStats};
use crate::{Compression, RecordError, SessionInfo};

/// `round(t · 10⁹)` as the log time of step time `t` (s); negative or non-finite times give 0.
pub fn log_time_of(t: f64) -> u64 {
    let ns = (t * 1e9).round();
    if ns.is_finite() && ns > 0.0 { ns as u64 } else { 0 }
}

/// Writes a whole simulated trace to `path`: for every step one message on each of
/// [`crate::schema::DEVICE`], [`crate::schema::ENVIRONMENT`], [`crate::schema::FORCES`] and [`crate::schema::DELAYS`], with
/// log time `round(t · 10⁹)` ns. [`crate::Recording::trace`] reads it back exactly.
pub fn write_trace(
    path: &Path,
    trace: &Trace,
    session: &SessionInfo,
    compression: Compression,
) -> Result<RecordingStats, RecordError> {
    if usize::from(session.dof) != trace.dof {
        return Err(RecordError::Format(format!(
            "session says {} DOF, trace has {}",
            session.dof, trace.dof
        )));
    }
    let mut sink = McapSink::create(path, session, compression)?;
    write_trace_to(&mut sink, trace)?;
    sink.finish(0, 0)
}

/// Writes every row of `trace` to `sink` (see [`write_trace`]).
pub fn write_trace_to<W: Write + Seek>(
    sink: &mut McapSink<W>,
    trace: &Trace,
) -> Result<(), RecordError> {
    for k in 0..trace.len() {
        let log_time = log_time_of(trace.t[k]);
        for r in &step_records(trace, k)? {
            sink.write(log_time, r)?;
        }
    }
    Ok(())
}

/// The [`crate::schema::DEVICE`], [`crate::schema::ENVIRONMENT`], [`crate::schema::FORCES`] and [`crate::schema::DELAYS`]
/// records of step `k` of `trace`.
pub(crate) fn step_records(trace: &Trace, k: usize) -> Result<[Record; 4], RecordError> {
    let short = |name: &str| RecordError::Format(format!("trace column {name} is too short"));
    let vec = |name: &str| -> Result<DofVec, RecordError> {
        trace.at(name, k).map(DofVec::new).ok_or_else(|| short(name))
    };
    let t = *trace.t.get(k).ok_or_else(|| short("t"))?;
    Ok([
        Record::Device(DeviceRecord {
            t,
            x_m: vec("x_m")?,
            v_m: vec("v_m")?,
            x_h: vec("x_h")?,
            v_h: vec("v_h")?,
        }),
        Record::Environment(EnvironmentRecord {
            t,
            x_mr: vec("x_mr")?,
            v_mr: vec("v_mr")?,
            x_e: vec("x_e")?,
            v_e: vec("v_e")?,
        }),
        Record::Forces(ForceRecord {
            t,
            f_h: Some(vec("f_h")?),
            f_e: Some(vec("f_e")?),
            f_e_recv: Some(vec("f_e_recv")?),
            force: None,
            gain: None,
        }),
        Record::Delays(DelayRecord {
            t,
            tau1: Some(*trace.tau1.get(k).ok_or_else(|| short("tau1"))?),
            tau2: Some(*trace.tau2.get(k).ok_or_else(|| short("tau2"))?),
        }),
    ])
}

/// One body's path through a run, in the order of `world.bodies`.
#[derive(Debug, Clone, Copy)]
pub struct BodyPath<'a> {
    /// Its centre after each step (m).
    pub positions: &'a [[f64; 3]],
    /// Its orientation `[x, y, z, w]` after each step.
    pub rotations: &'a [[f64; 4]],
}

/// Writes a shared run of `scenario` to `path`: `users[i]` is user i's trace (all of one
/// length), `bodies` the rigid world's body paths (empty for a probe world). See
/// [`crate::shared`] for the topics.
pub fn write_shared_trace(
    path: &Path,
    scenario: &Scenario,
    users: &[Trace],
    bodies: &[BodyPath<'_>],
    session: &SessionInfo,
    compression: Compression,
) -> Result<RecordingStats, RecordError> {
    let steps = users.first().map_or(0, Trace::len);
    if users.iter().any(|u| u.len() != steps || u.dof != usize::from(session.dof)) {
        return Err(RecordError::Format("the users' traces differ in length or DOF".into()));
    }
    if bodies.iter().any(|b| b.positions.len() < steps || b.rotations.len() < steps) {
        return Err(RecordError::Format("a body path is shorter than the traces".into()));
    }
    let layout = SharedLayout::of(scenario);
    if layout.names.len() != users.len() {
        return Err(RecordError::Format(format!(
            "{} traces for the scenario's {} users",
            users.len(),
            layout.names.len()
        )));
    }
    let mut sink = McapSink::create_shared(path, session, &layout, compression)?;
    for k in 0..steps {
        let log_time = log_time_of(users[0].t[k]);
        for (i, trace) in users.iter().enumerate() {
            for record in &step_records(trace, k)? {
                sink.write_user(i, log_time, record)?;
            }
        }
        if layout.rigid.is_some() && k % SCENE_EVERY == 0 {
            for (index, b) in (0u16..).zip(bodies) {
                let (position, rotation) = (b.positions[k], b.rotations[k]);
                sink.write_scene(log_time, ScenePart::Body { index, position, rotation })?;
            }
            for (user, trace) in (0u16..).zip(users) {
                let x_e = trace.at("x_e", k).and_then(|x| x.try_into().ok()).unwrap_or([0.0; 3]);
                let part = ScenePart::Probe { user, x_e, present: true };
                sink.write_scene(log_time, part)?;
            }
            sink.write_scene(log_time, ScenePart::End)?;
        }
    }
    sink.finish(0, 0)
}
