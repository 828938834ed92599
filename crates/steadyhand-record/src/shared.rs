//! The layout of a shared recording, simulated ([`crate::write_shared_trace`]) or live (a
//! shared VE node's [`crate::Recorder::create_shared`]): every user's signals under `/users/{i}/…` and, for a
//! rigid world, the scene as Foxglove `SceneUpdate` messages on [`SCENE`].
//!
//! | topic | fields |
//! |---|---|
//! | `/users/{i}/device`, `/users/{i}/ve`, `/users/{i}/forces`, `/users/{i}/delays` | user i's trace, as `/device`, `/ve`, `/forces`, `/delays` of a single-user simulation (same schemas) |
//! | `/users/{i}/link`, `/users/{i}/watchdog` | a live VE's counters of user i's link (as `/link`) |
//! | `/loop`, `/recorder`, `/packets/tx`, `/packets/rx` | the node's, once (every user's packets) |
//! | `/scene` | the bodies and probes every [`SCENE_EVERY`] steps ([`crate::scene`]) |
//!
//! The metadata record [`USERS_METADATA`] names the users (`user.{i}` → name, `users` → K).

use std::collections::BTreeMap;

use mcap::records::Metadata;
use serde_json::Value;
use steadyhand_core::Scenario;
use steadyhand_core::world::config::{RigidWorldConfig, WorldConfig};

use crate::RecordError;
use crate::scene::{SCENE, SCENE_SCHEMA_NAME, ScenePose, scene_schema, scene_update};
use crate::schema;

/// The metadata record naming a shared recording's users.
pub const USERS_METADATA: &str = "steadyhand.users";
/// The scene is written every this many steps (50 Hz at 1 kHz: smooth to the eye).
pub const SCENE_EVERY: usize = 20;

/// The topic of user `user`'s copy of a single-user topic (`/forces` → `/users/1/forces`).
pub fn user_topic(user: usize, topic: &str) -> String {
    format!("/users/{user}{topic}")
}

/// Who and what a shared recording holds: the users' names, where their probes' origins
/// are in the world, and the rigid world whose scene it draws (none for a probe world).
#[derive(Debug, Clone, PartialEq)]
pub struct SharedLayout {
    /// User i's name.
    pub names: Vec<String>,
    /// User i's origin in the world (m): their probe is drawn at `origin + x_e`.
    pub origins: Vec<[f64; 3]>,
    /// The rigid world, if the scenario has one.
    pub rigid: Option<RigidWorldConfig>,
}

impl SharedLayout {
    /// The layout of `scenario`'s users and world.
    pub fn of(scenario: &Scenario) -> Self {
        Self {
            names: scenario.user_names(),
            origins: scenario.user_origins(),
            rigid: match &scenario.world {
                Some(WorldConfig::Rigid(rigid)) => Some(rigid.clone()),
                _ => None,
            },
        }
    }

    /// The [`USERS_METADATA`] record (`user.{i}` → name, `users` → K).
    pub(crate) fn metadata(&self) -> Metadata {
        let mut who = BTreeMap::from([("users".to_owned(), self.names.len().to_string())]);
        for (i, name) in self.names.iter().enumerate() {
            who.insert(format!("user.{i}"), name.clone());
        }
        Metadata { name: USERS_METADATA.to_owned(), metadata: who }
    }
}

/// One part of a scene on its way to the writer: fixed-size, so that a live loop queues a
/// scene without allocating (each body, then each probe, then [`ScenePart::End`]).
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum ScenePart {
    /// Body `index` (in `world.bodies` order) is at `position` (m) with orientation
    /// `rotation` `[x, y, z, w]`.
    Body { index: u16, position: [f64; 3], rotation: [f64; 4] },
    /// User `user`'s probe is at `x_e` (m) from that user's origin, or, `present` false, not
    /// in the world (the user has not joined, or left): not drawn.
    Probe { user: u16, x_e: [f64; 3], present: bool },
    /// The scene is complete: write it.
    End,
}

/// The scene being assembled from [`ScenePart`]s: the newest pose of every body and probe.
pub(crate) struct SceneBuilder {
    pub(crate) channel: u16,
    world: RigidWorldConfig,
    names: Vec<String>,
    origins: Vec<[f64; 3]>,
    positions: Vec<[f64; 3]>,
    rotations: Vec<[f64; 4]>,
    probes: Vec<Option<[f64; 3]>>,
}

impl SceneBuilder {
    /// Adds the scene's schema and channel to `writer`, for a layout with a rigid world.
    pub(crate) fn open<W: std::io::Write + std::io::Seek>(
        writer: &mut mcap::Writer<W>,
        layout: &SharedLayout,
    ) -> Result<Option<Self>, RecordError> {
        let Some(world) = &layout.rigid else { return Ok(None) };
        let schema = serde_json::to_vec(&scene_schema())
            .map_err(|e| RecordError::Format(format!("scene schema: {e}")))?;
        let id = writer.add_schema(SCENE_SCHEMA_NAME, schema::JSON_SCHEMA_ENCODING, &schema)?;
        let channel = writer.add_channel(id, SCENE, schema::JSON_ENCODING, &BTreeMap::new())?;
        let n = world.bodies.len();
        Ok(Some(Self {
            channel,
            world: world.clone(),
            names: layout.names.clone(),
            origins: layout.origins.clone(),
            positions: vec![[0.0; 3]; n],
            rotations: vec![[0.0, 0.0, 0.0, 1.0]; n],
            probes: vec![None; layout.origins.len()],
        }))
    }

    /// Takes one part; whether the scene is complete (a part for a body or user the world
    /// does not have is ignored).
    pub(crate) fn add(&mut self, part: ScenePart) -> bool {
        match part {
            ScenePart::Body { index, position, rotation } => {
                let i = usize::from(index);
                if i < self.positions.len() {
                    self.positions[i] = position;
                    self.rotations[i] = rotation;
                }
                false
            }
            ScenePart::Probe { user, x_e, present } => {
                let i = usize::from(user);
                if let (Some(p), Some(o)) = (self.probes.get_mut(i), self.origins.get(i)) {
                    *p = present.then(|| [o[0] + x_e[0], o[1] + x_e[1], o[2] + x_e[2]]);
                }
                false
            }
            ScenePart::End => true,
        }
    }

    /// The `SceneUpdate` message of the scene as it is now.
    pub(crate) fn message(&self, log_time: u64) -> Value {
        let pose = ScenePose {
            body_positions: &self.positions,
            body_rotations: &self.rotations,
            probes: &self.probes,
        };
        scene_update(&self.world, &self.names, pose, log_time)
    }
}
