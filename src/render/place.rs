//! Posing virtual objects in the probe frame — the marker's frame when the
//! capture found its marker (`probe.frame = "marker"`: the pose comes from
//! the marker tracker), the simulator's world otherwise (its truth).
//!
//! An object stands upright: its mesh's +Y (the OBJ/glTF convention) along
//! `up`, the centre of its bounding box's base on the point `at`, scaled so
//! that the box's diagonal is `size` metres. With R = world ← object (unit
//! axes x, y = up, z = x × y; x the world X made perpendicular to up, or Z
//! when up is near X) and s the scale, cam ← object is
//! (C·R·s, C(at) − C·R·s·b) for cam ← world C and the base centre b.

use glam::{DMat3, DVec3};

use super::mesh::Mesh;
use crate::error::Error;
use crate::geom::Rigid;

/// Object → camera and object → world (rotation only) of `mesh` standing
/// at `at` (world) along `up` (world), `size` metres across; `cam_from_world`
/// places the camera.
pub fn upright(mesh: &Mesh, size: f64, cam_from_world: &Rigid, at: DVec3, up: DVec3) -> Result<(Rigid, DMat3), Error> {
    let y = up
        .try_normalize()
        .filter(|_| up.is_finite())
        .ok_or_else(|| Error::invalid("the up direction", "must be a finite, non-zero vector"))?;
    if !(at.is_finite() && size.is_finite() && size > 0.0) {
        return Err(Error::invalid(
            "the placement",
            "the position must be finite and the size positive",
        ));
    }
    let reference = if y.x.abs() < 0.9 { DVec3::X } else { DVec3::Z };
    let x = (reference - y * reference.dot(y)).normalize();
    let world_from_object = DMat3::from_cols(x, y, x.cross(y));
    let (lo, hi) = mesh.bounds();
    let diag = (hi - lo).length() as f64;
    if !(diag.is_finite() && diag > 0.0) {
        return Err(Error::invalid(
            "the mesh",
            "it has no extent (all its vertices coincide)",
        ));
    }
    let scale = size / diag;
    let base = DVec3::new((lo.x + hi.x) as f64 / 2.0, lo.y as f64, (lo.z + hi.z) as f64 / 2.0);
    let rotation = cam_from_world.rotation * world_from_object * scale;
    Ok((
        Rigid {
            rotation,
            translation: cam_from_world.apply(at) - rotation * base,
        },
        world_from_object,
    ))
}
