//! Moving a probe out of the solids it would be inside: a probe never starts buried, where
//! the contact solver would fling it out (and the jolt would reach its user as F_e).

use rapier3d_f64::parry::query;
use rapier3d_f64::parry::shape::Ball;
use rapier3d_f64::prelude::{ColliderHandle, PhysicsWorld, Pose, Vector};

/// Passes over the colliders before giving up (a probe wedged between solids that push it
/// into each other stays where the last pass left it).
const PASSES: usize = 16;

/// Where a ball of `radius` at `center`, moving at `velocity`, ends up when pushed out of
/// every enabled collider other than `own` along the contact normals; the velocity into
/// each surface it touches is removed. Positions are read from the bodies (current even
/// before the next step).
pub(crate) fn push_out(
    physics: &PhysicsWorld,
    own: ColliderHandle,
    radius: f64,
    mut center: Vector,
    mut velocity: Vector,
) -> (Vector, Vector) {
    let ball = Ball::new(radius);
    for _ in 0..PASSES {
        let mut moved = false;
        for (handle, co) in physics.colliders.iter() {
            if handle == own {
                continue;
            }
            let pose = match co.parent() {
                Some(parent) => match physics.bodies.get(parent) {
                    Some(body) if body.is_enabled() => {
                        *body.position() * co.position_wrt_parent().copied().unwrap_or_default()
                    }
                    _ => continue,
                },
                None if co.is_enabled() => *co.position(),
                None => continue,
            };
            // The solid first: parry 0.31 gets the sign of a ball-first half-space contact
            // wrong (it reports a ball above the plane as buried).
            let at = Pose::from_translation(center);
            let Ok(Some(contact)) = query::contact(&pose, co.shape(), &at, &ball, 0.0) else {
                continue;
            };
            if contact.dist < 0.0 && contact.normal1.is_finite() {
                // normal1 points out of the solid, toward the ball.
                let n = contact.normal1;
                center += n * (-contact.dist);
                let into = -velocity.dot(n);
                if into > 0.0 {
                    velocity += n * into;
                }
                moved = true;
            }
        }
        if !moved {
            break;
        }
    }
    (center, velocity)
}
