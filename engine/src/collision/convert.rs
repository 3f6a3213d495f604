//! The one boundary between nalgebra (f64, used everywhere in this crate) and parry3d's glam
//! math (f32). Nothing outside this module converts between the two.

use nalgebra::{Point3, UnitQuaternion, Vector3};
use parry3d::math::{Pose as ParryPose, Rot3, Vector as ParryVector};
use parry3d::shape::SharedShape;

use crate::mesh::TriMesh;
use crate::pose::Pose;

/// A [`Pose`] as parry's pose (f32).
pub fn pose_to_parry(pose: &Pose) -> ParryPose {
    let t = pose.translation();
    let q = pose.rotation();
    let q = q.quaternion();
    let rotation = Rot3::from_xyzw(q.i as f32, q.j as f32, q.k as f32, q.w as f32).normalize();
    ParryPose::from_parts(ParryVector::new(t.x as f32, t.y as f32, t.z as f32), rotation)
}

/// A parry pose as a [`Pose`].
pub fn pose_from_parry(pose: &ParryPose) -> Pose {
    let t = pose.translation;
    let q = pose.rotation;
    Pose::from_parts(
        Vector3::new(t.x as f64, t.y as f64, t.z as f64),
        UnitQuaternion::from_quaternion(nalgebra::Quaternion::new(
            q.w as f64, q.x as f64, q.y as f64, q.z as f64,
        )),
    )
}

/// A point as a parry vector.
pub fn point_to_parry(p: &Point3<f64>) -> ParryVector {
    ParryVector::new(p.x as f32, p.y as f32, p.z as f32)
}

/// A vector as a parry vector.
pub fn vector_to_parry(v: &Vector3<f64>) -> ParryVector {
    ParryVector::new(v.x as f32, v.y as f32, v.z as f32)
}

/// A parry vector as a point.
pub fn point_from_parry(v: &ParryVector) -> Point3<f64> {
    Point3::new(v.x as f64, v.y as f64, v.z as f64)
}

/// A parry vector as a vector.
pub fn vector_from_parry(v: &ParryVector) -> Vector3<f64> {
    Vector3::new(v.x as f64, v.y as f64, v.z as f64)
}

/// Convex hull of points (computed by parry in f32) as a closed, outward-oriented mesh;
/// `None` for fewer than four points or points that span no volume.
pub fn convex_hull(points: &[Point3<f64>]) -> Option<TriMesh> {
    if points.len() < 4 {
        return None;
    }
    let parry_points: Vec<ParryVector> = points.iter().map(point_to_parry).collect();
    let (vertices, triangles) = parry3d::transformation::try_convex_hull(&parry_points).ok()?;
    if triangles.len() < 4 {
        return None;
    }
    Some(TriMesh::new(vertices.iter().map(point_from_parry).collect(), triangles))
}

/// A parry convex polyhedron: the convex hull of `points` (in the shape's frame); `None` when
/// the points span no volume.
pub fn convex_hull_shape(points: &[Point3<f64>]) -> Option<SharedShape> {
    let parry_points: Vec<ParryVector> = points.iter().map(point_to_parry).collect();
    SharedShape::convex_hull(&parry_points)
}

/// A mesh as a parry triangle-mesh shape (for distance and ray queries on the exact surface);
/// `None` when parry refuses it (no triangles, or indices out of range).
pub fn trimesh_to_parry(mesh: &TriMesh) -> Option<SharedShape> {
    if mesh.validate().is_err() {
        return None;
    }
    let vertices = mesh.vertices.iter().map(point_to_parry).collect();
    SharedShape::trimesh(vertices, mesh.triangles.clone()).ok()
}

/// A convex decomposition of a mesh (parry's V-HACD with its default parameters) as a compound;
/// `None` when the mesh is invalid or the decomposition fails (a panic inside V-HACD on a
/// degenerate mesh is caught). Slow for large meshes (seconds for 100k triangles).
pub fn convex_decomposition(mesh: &TriMesh) -> Option<SharedShape> {
    if mesh.validate().is_err() {
        return None;
    }
    let vertices: Vec<ParryVector> = mesh.vertices.iter().map(point_to_parry).collect();
    std::panic::catch_unwind(|| SharedShape::convex_decomposition(&vertices, &mesh.triangles)).ok()
}

/// A compound of shapes placed by [`Pose`]s in a common frame; `None` for no shapes (parry
/// refuses empty compounds).
pub fn compound(parts: Vec<(Pose, SharedShape)>) -> Option<SharedShape> {
    if parts.is_empty() {
        return None;
    }
    Some(SharedShape::compound(
        parts
            .into_iter()
            .map(|(pose, shape)| (pose_to_parry(&pose), shape))
            .collect(),
    ))
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn pose_round_trip_through_parry() {
        let pose = Pose::from_xyz_rpy([0.3, -0.2, 1.1], [0.4, -1.2, 2.9]);
        let back = pose_from_parry(&pose_to_parry(&pose));
        assert!(pose.translation_distance(&back) < 1e-6);
        assert!(pose.rotation_distance_deg(&back) < 1e-3);
        let p = Point3::new(0.1, 0.2, 0.3);
        let a = pose.transform_point(&p);
        let b = point_from_parry(&pose_to_parry(&pose).transform_point(point_to_parry(&p)));
        assert!((a - b).norm() < 1e-6);
    }
}
