//! The bodies of a `[world]` table as rapier bodies and colliders: one job, the translation
//! from [`BodyConfig`] to the engine.
//!
//! z is up. A cylinder's axis is the body's z (rapier's cylinders stand along y, so the
//! collider is turned by +90° about x); the ground is the half-space below the horizontal
//! plane through the body's position, whatever its rotation.

use rapier3d_f64::prelude::{
    CoefficientCombineRule, ColliderBuilder, RigidBodyBuilder, SharedShape, Vector,
};
use steadyhand_core::world::config::{BodyConfig, Motion, ShapeConfig};

use crate::convert::vec3;

/// Rapier's cylinder axis (y) turned onto the body's z: +90° about x.
fn cylinder_along_z() -> rapier3d_f64::math::Pose {
    rapier3d_f64::math::Pose::new(Vector::ZERO, Vector::X * std::f64::consts::FRAC_PI_2)
}

/// The rigid body of `body`: fixed or dynamic, at its pose. CCD on dynamic bodies when `ccd`.
pub(crate) fn rigid_body(body: &BodyConfig, ccd: bool) -> RigidBodyBuilder {
    let builder = match body.motion {
        Motion::Static => RigidBodyBuilder::fixed(),
        Motion::Dynamic => RigidBodyBuilder::dynamic().ccd_enabled(ccd),
    };
    let builder = builder.translation(vec3(&body.position));
    match body.shape {
        ShapeConfig::Ground => builder,
        _ => builder.rotation(vec3(&body.rotation)),
    }
}

/// The collider of `body`: its shape, mass (dynamic bodies), friction and restitution.
///
/// A contact between two bodies uses the mean of their coefficients (rapier's default rule).
pub(crate) fn collider(body: &BodyConfig) -> ColliderBuilder {
    let builder = match &body.shape {
        ShapeConfig::Box { half_extents } => {
            let h = vec3(half_extents);
            ColliderBuilder::cuboid(h.x, h.y, h.z)
        }
        ShapeConfig::Ball { radius } => ColliderBuilder::ball(*radius),
        ShapeConfig::Cylinder { radius, half_height } => {
            ColliderBuilder::cylinder(*half_height, *radius).position(cylinder_along_z())
        }
        ShapeConfig::Ground => ColliderBuilder::new(SharedShape::halfspace(Vector::Z)),
    };
    let builder = builder.friction(body.friction).restitution(body.restitution);
    match body.mass {
        Some(mass) if body.motion == Motion::Dynamic => builder.mass(mass),
        _ => builder,
    }
}

/// A user's probe: a dynamic ball of `radius` and `mass` that gravity does not act on, never
/// asleep (the coupling drives it every step), with CCD when `ccd`. It only translates (a
/// 3-DOF device renders no torque), so friction at its contacts grips instead of rolling it.
///
/// Its friction and restitution are 0 under rapier's `Max` rule, so a contact of a probe
/// with a body has that body's coefficients (and two probes slide on each other without
/// bouncing).
pub(crate) fn probe(
    position: Vector,
    radius: f64,
    mass: f64,
    ccd: bool,
) -> (RigidBodyBuilder, ColliderBuilder) {
    let body = RigidBodyBuilder::dynamic()
        .translation(position)
        .gravity_scale(0.0)
        .can_sleep(false)
        .lock_rotations()
        .ccd_enabled(ccd);
    let collider = ColliderBuilder::ball(radius)
        .mass(mass)
        .friction(0.0)
        .friction_combine_rule(CoefficientCombineRule::Max)
        .restitution(0.0)
        .restitution_combine_rule(CoefficientCombineRule::Max);
    (body, collider)
}
