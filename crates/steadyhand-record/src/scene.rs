//! The scene of a shared world as Foxglove `SceneUpdate` messages (JSON, schema
//! `foxglove.SceneUpdate` with encoding `jsonschema`), so that Foxglove's 3D panel draws the
//! bodies and the users' probes: one entity per body (a cube, sphere or cylinder; the ground a
//! thin square) and one sphere per user's probe, in frame `world`, z up.

use serde_json::{Value, json};
use steadyhand_core::world::config::{RigidWorldConfig, ShapeConfig};

/// The topic of the scene.
pub const SCENE: &str = "/scene";
/// Its schema name, the one Foxglove's 3D panel recognizes.
pub const SCENE_SCHEMA_NAME: &str = "foxglove.SceneUpdate";
/// The frame every entity is in.
pub const FRAME: &str = "world";
/// Half the side of the square drawn for the ground (m).
const GROUND_HALF: f64 = 1.0;

/// The JSON schema of the messages on [`SCENE`]: the part of Foxglove's `SceneUpdate` this
/// writer fills (entities of cubes, spheres and cylinders with pose, size and colour).
pub fn scene_schema() -> Value {
    let vec3 = json!({"type": "object", "properties": {
        "x": {"type": "number"}, "y": {"type": "number"}, "z": {"type": "number"}}});
    let quat = json!({"type": "object", "properties": {
        "x": {"type": "number"}, "y": {"type": "number"}, "z": {"type": "number"},
        "w": {"type": "number"}}});
    let color = json!({"type": "object", "properties": {
        "r": {"type": "number"}, "g": {"type": "number"}, "b": {"type": "number"},
        "a": {"type": "number"}}});
    let time = json!({"type": "object", "properties": {
        "sec": {"type": "integer", "minimum": 0}, "nsec": {"type": "integer", "minimum": 0}}});
    let pose = json!({"type": "object", "properties": {"position": vec3, "orientation": quat}});
    let primitive = json!({"type": "object", "properties": {
        "pose": pose, "size": vec3, "color": color,
        "bottom_scale": {"type": "number"}, "top_scale": {"type": "number"}}});
    let list = |items: &Value| json!({"type": "array", "items": items});
    json!({
        "$schema": "https://json-schema.org/draft/2020-12/schema",
        "title": SCENE_SCHEMA_NAME,
        "description": "bodies and probes of a shared world (Foxglove SceneUpdate)",
        "type": "object",
        "properties": {
            "deletions": {"type": "array"},
            "entities": list(&json!({"type": "object", "properties": {
                "timestamp": time,
                "frame_id": {"type": "string"},
                "id": {"type": "string"},
                "lifetime": time,
                "frame_locked": {"type": "boolean"},
                "metadata": {"type": "array"},
                "arrows": {"type": "array"},
                "cubes": list(&primitive),
                "spheres": list(&primitive),
                "cylinders": list(&primitive),
                "lines": {"type": "array"},
                "triangles": {"type": "array"},
                "texts": {"type": "array"},
                "models": {"type": "array"},
            }})),
        },
        "required": ["deletions", "entities"],
    })
}

/// What the scene draws of one step: each body's pose and each probe's position.
#[derive(Debug, Clone, Copy)]
pub struct ScenePose<'a> {
    /// Body i's centre (m), in the order of `world.bodies`.
    pub body_positions: &'a [[f64; 3]],
    /// Body i's orientation `[x, y, z, w]`.
    pub body_rotations: &'a [[f64; 4]],
    /// User i's probe centre in the world (m); `None` for a user who is not there (not
    /// joined yet, or left), whose probe is not drawn.
    pub probes: &'a [Option<[f64; 3]>],
}

fn xyz(p: &[f64; 3]) -> Value {
    json!({"x": p[0], "y": p[1], "z": p[2]})
}

fn quaternion(q: &[f64; 4]) -> Value {
    json!({"x": q[0], "y": q[1], "z": q[2], "w": q[3]})
}

/// A distinct colour per user (a small palette, repeating).
fn user_color(i: usize) -> Value {
    const PALETTE: [[f64; 3]; 4] =
        [[0.12, 0.47, 0.71], [1.0, 0.5, 0.05], [0.17, 0.63, 0.17], [0.84, 0.15, 0.16]];
    let [r, g, b] = PALETTE[i % PALETTE.len()];
    json!({"r": r, "g": g, "b": b, "a": 1.0})
}

/// One `SceneUpdate` message for the step at log time `log_time` (ns): every body of
/// `world` at its pose, and every probe (named `probe:{user name}`) as a sphere.
pub fn scene_update(
    world: &RigidWorldConfig,
    user_names: &[String],
    pose: ScenePose<'_>,
    log_time: u64,
) -> Value {
    let stamp = json!({"sec": log_time / 1_000_000_000, "nsec": log_time % 1_000_000_000});
    let entity = |id: &str, kind: &str, primitive: Value| {
        let mut e = json!({
            "timestamp": stamp, "frame_id": FRAME, "id": id,
            "lifetime": {"sec": 0, "nsec": 0}, "frame_locked": false, "metadata": [],
            "arrows": [], "cubes": [], "spheres": [], "cylinders": [], "lines": [],
            "triangles": [], "texts": [], "models": [],
        });
        e[kind] = json!([primitive]);
        e
    };
    let grey = json!({"r": 0.6, "g": 0.6, "b": 0.6, "a": 1.0});
    let mut entities = Vec::with_capacity(world.bodies.len() + pose.probes.len());
    for (i, body) in world.bodies.iter().enumerate() {
        let (Some(p), Some(q)) = (pose.body_positions.get(i), pose.body_rotations.get(i)) else {
            continue;
        };
        let at = json!({"position": xyz(p), "orientation": quaternion(q)});
        let (kind, size) = match &body.shape {
            ShapeConfig::Box { half_extents } => {
                ("cubes", [2.0 * half_extents[0], 2.0 * half_extents[1], 2.0 * half_extents[2]])
            }
            ShapeConfig::Ball { radius } => ("spheres", [2.0 * radius; 3]),
            ShapeConfig::Cylinder { radius, half_height } => {
                ("cylinders", [2.0 * radius, 2.0 * radius, 2.0 * half_height])
            }
            ShapeConfig::Ground => {
                // A thin square whose top is the ground plane.
                let at = json!({
                    "position": xyz(&[p[0], p[1], p[2] - 0.0005]),
                    "orientation": quaternion(q),
                });
                let primitive = json!({"pose": at, "size": xyz(&[2.0 * GROUND_HALF, 2.0 * GROUND_HALF, 0.001]),
                    "color": {"r": 0.85, "g": 0.85, "b": 0.85, "a": 1.0}});
                entities.push(entity(&body.name, "cubes", primitive));
                continue;
            }
        };
        let primitive = json!({"pose": at, "size": xyz(&size), "color": grey,
            "bottom_scale": 1.0, "top_scale": 1.0});
        entities.push(entity(&body.name, kind, primitive));
    }
    let d = 2.0 * world.probe.radius;
    for (i, p) in pose.probes.iter().enumerate() {
        let Some(p) = p else { continue };
        let name = user_names.get(i).map_or_else(|| format!("user{i}"), Clone::clone);
        let primitive = json!({
            "pose": {"position": xyz(p), "orientation": quaternion(&[0.0, 0.0, 0.0, 1.0])},
            "size": xyz(&[d; 3]), "color": user_color(i),
        });
        entities.push(entity(&format!("probe:{name}"), "spheres", primitive));
    }
    json!({"deletions": [], "entities": entities})
}
