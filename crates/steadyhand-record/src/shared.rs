//! Recording a shared run: every user's trace under `/users/{i}/…` and, for a rigid world,
//! the scene as Foxglove `SceneUpdate` messages on [`SCENE`].
//!
//! | topic | fields |
//! |---|---|
//! | `/users/{i}/device`, `/users/{i}/ve`, `/users/{i}/forces`, `/users/{i}/delays` | user i's trace, as `/device`, `/ve`, `/forces`, `/delays` of a single-user simulation (same schemas) |
//! | `/scene` | the bodies and probes every [`SCENE_EVERY`] steps ([`crate::scene`]) |
//!
//! The metadata record [`USERS_METADATA`] names the users (`user.{i}` → name, `users` → K).

use std::collections::BTreeMap;
use std::fs::File;
use std::io::BufWriter;
use std::path::Path;

use mcap::records::{MessageHeader, Metadata};
use steadyhand_core::world_config::WorldConfig;
use steadyhand_core::{Scenario, Trace};

use crate::scene::{SCENE, SCENE_SCHEMA_NAME, ScenePose, scene_schema, scene_update};
use crate::schema::{self, TOPICS};
use crate::writer::{RECORDER_METADATA, RecordingStats, SESSION_METADATA, log_time_of};
use crate::writer::{mcap_options, step_records};
use crate::{Compression, RecordError, SessionInfo};

/// The metadata record naming a shared recording's users.
pub const USERS_METADATA: &str = "steadyhand.users";
/// The scene is written every this many steps (50 Hz at 1 kHz: smooth to the eye).
pub const SCENE_EVERY: usize = 20;

/// The topic of user `user`'s copy of a single-user topic (`/forces` → `/users/1/forces`).
pub fn user_topic(user: usize, topic: &str) -> String {
    format!("/users/{user}{topic}")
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
/// length), `bodies` the rigid world's body paths (empty for a probe world). See the module
/// docs for the topics.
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
    let file =
        File::create(path).map_err(|source| RecordError::Io { path: path.to_owned(), source })?;
    let mut writer = mcap_options(compression).create(BufWriter::new(file))?;
    writer.write_metadata(&Metadata {
        name: SESSION_METADATA.to_owned(),
        metadata: session.to_metadata(),
    })?;
    let names = scenario.user_names();
    let mut who = BTreeMap::from([("users".to_owned(), users.len().to_string())]);
    for (i, name) in names.iter().enumerate() {
        who.insert(format!("user.{i}"), name.clone());
    }
    writer.write_metadata(&Metadata { name: USERS_METADATA.to_owned(), metadata: who })?;

    // One schema per single-user topic, one channel per user and topic.
    let per_step = &TOPICS[..4];
    let dof = usize::from(session.dof);
    let mut channels = vec![[0u16; 4]; users.len()];
    for (j, topic) in per_step.iter().enumerate() {
        let schema = serde_json::to_vec(&topic.json_schema(dof))
            .map_err(|e| RecordError::Format(format!("schema of {}: {e}", topic.name)))?;
        let schema_id =
            writer.add_schema(topic.schema_name, schema::JSON_SCHEMA_ENCODING, &schema)?;
        for (i, c) in channels.iter_mut().enumerate() {
            c[j] = writer.add_channel(
                schema_id,
                &user_topic(i, topic.name),
                schema::JSON_ENCODING,
                &BTreeMap::new(),
            )?;
        }
    }
    let rigid = match &scenario.world {
        Some(WorldConfig::Rigid(rigid)) => Some(rigid),
        _ => None,
    };
    let scene_channel = match rigid {
        Some(_) => {
            let schema = serde_json::to_vec(&scene_schema())
                .map_err(|e| RecordError::Format(format!("scene schema: {e}")))?;
            let id = writer.add_schema(SCENE_SCHEMA_NAME, schema::JSON_SCHEMA_ENCODING, &schema)?;
            Some(writer.add_channel(id, SCENE, schema::JSON_ENCODING, &BTreeMap::new())?)
        }
        None => None,
    };

    let origins = scenario.user_origins();
    let mut buf = Vec::with_capacity(1024);
    let mut sequence = 0u32;
    let mut written = 0u64;
    let mut write = |writer: &mut mcap::Writer<_>, channel_id, log_time, buf: &[u8]| {
        sequence = sequence.wrapping_add(1);
        let header = MessageHeader { channel_id, sequence, log_time, publish_time: log_time };
        written += 1;
        writer.write_to_known_channel(&header, buf)
    };
    let (mut positions, mut rotations, mut probes) = (Vec::new(), Vec::new(), Vec::new());
    for k in 0..steps {
        let log_time = log_time_of(users[0].t[k]);
        for (i, trace) in users.iter().enumerate() {
            for (j, record) in step_records(trace, k)?.iter().enumerate() {
                buf.clear();
                record.encode(&mut buf).map_err(|e| {
                    RecordError::Format(format!("encoding a {} record: {e}", record.topic()))
                })?;
                write(&mut writer, channels[i][j], log_time, &buf)?;
            }
        }
        if let (Some(world), Some(channel)) = (rigid, scene_channel)
            && k % SCENE_EVERY == 0
        {
            positions.clear();
            rotations.clear();
            probes.clear();
            positions.extend(bodies.iter().map(|b| b.positions[k]));
            rotations.extend(bodies.iter().map(|b| b.rotations[k]));
            for (i, trace) in users.iter().enumerate() {
                let x_e = trace.at("x_e", k).unwrap_or(&[0.0; 3]);
                let o = origins.get(i).copied().unwrap_or_default();
                probes.push([o[0] + x_e[0], o[1] + x_e[1], o[2] + x_e[2]]);
            }
            let pose = ScenePose {
                body_positions: &positions,
                body_rotations: &rotations,
                probes: &probes,
            };
            buf.clear();
            serde_json::to_writer(&mut buf, &scene_update(world, &names, pose, log_time))
                .map_err(|e| RecordError::Format(format!("encoding the scene: {e}")))?;
            write(&mut writer, channel, log_time, &buf)?;
        }
    }
    writer.write_metadata(&Metadata {
        name: RECORDER_METADATA.to_owned(),
        metadata: BTreeMap::from([
            ("written".to_owned(), written.to_string()),
            ("dropped".to_owned(), "0".to_owned()),
        ]),
    })?;
    writer.finish()?;
    Ok(RecordingStats { written, dropped: 0 })
}
