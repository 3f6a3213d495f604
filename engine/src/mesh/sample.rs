//! Deterministic, area-weighted sampling of a mesh surface: the model points of ADD / ADD-S and
//! the probes of the symmetry checks. The same seed gives the same points on every machine.

use nalgebra::{Point3, Vector3};
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;

use super::TriMesh;

/// One point drawn from a surface.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct SurfaceSample {
    /// The point, in the mesh frame.
    pub point: Point3<f64>,
    /// Unit outward normal of the triangle it lies on.
    pub normal: Vector3<f64>,
    /// Index of that triangle.
    pub triangle: usize,
}

impl TriMesh {
    /// `count` points drawn uniformly over the surface (each triangle with probability
    /// proportional to its area), reproducibly from `seed` (ChaCha8). Empty for a mesh without
    /// area.
    pub fn sample_surface(&self, count: usize, seed: u64) -> Vec<Point3<f64>> {
        self.sample_surface_with_normals(count, seed)
            .into_iter()
            .map(|s| s.point)
            .collect()
    }

    /// [`TriMesh::sample_surface`] with the normal and triangle of every point.
    pub fn sample_surface_with_normals(&self, count: usize, seed: u64) -> Vec<SurfaceSample> {
        let mut cumulative = Vec::with_capacity(self.triangles.len());
        let mut corners = Vec::with_capacity(self.triangles.len());
        let mut total = 0.0;
        for i in 0..self.triangles.len() {
            let Some(tri) = self.triangle(i) else { continue };
            let cross = (tri[1] - tri[0]).cross(&(tri[2] - tri[0]));
            let area = 0.5 * cross.norm();
            if area.is_nan() || area <= 0.0 {
                continue;
            }
            total += area;
            cumulative.push(total);
            corners.push((i, tri, cross / (2.0 * area)));
        }
        if corners.is_empty() || !total.is_finite() {
            return Vec::new();
        }
        let mut rng = ChaCha8Rng::seed_from_u64(seed);
        (0..count)
            .map(|_| {
                let x = rng.random::<f64>() * total;
                let k = cumulative.partition_point(|&c| c <= x).min(corners.len() - 1);
                let (triangle, [a, b, c], normal) = corners[k];
                // Uniform barycentric coordinates: fold the unit square onto the triangle.
                let (mut u, mut v) = (rng.random::<f64>(), rng.random::<f64>());
                if u + v > 1.0 {
                    (u, v) = (1.0 - u, 1.0 - v);
                }
                SurfaceSample {
                    point: a + (b - a) * u + (c - a) * v,
                    normal,
                    triangle,
                }
            })
            .collect()
    }
}

#[cfg(test)]
#[allow(clippy::unwrap_used, clippy::expect_used, clippy::panic)]
mod tests {
    use super::super::primitives;

    #[test]
    fn samples_are_reproducible_on_the_surface_and_area_weighted() {
        // A 1 × 1 × 0.01 slab: the two big faces hold ~98 % of the area.
        let slab = primitives::box_mesh([1.0, 1.0, 0.01]).unwrap();
        let a = slab.sample_surface_with_normals(4000, 7);
        let b = slab.sample_surface_with_normals(4000, 7);
        assert_eq!(a, b);
        assert_ne!(a, slab.sample_surface_with_normals(4000, 8));
        let on_big_faces = a.iter().filter(|s| s.normal.z.abs() > 0.99).count() as f64 / a.len() as f64;
        let expected = 2.0 / slab.surface_area();
        assert!((on_big_faces - expected).abs() < 0.01, "{on_big_faces} vs {expected}");
        for s in &a {
            assert!(slab.distance_to_surface(&s.point) < 1e-12);
            assert!(s.point.x.abs() <= 0.5 + 1e-12 && s.point.z.abs() <= 0.005 + 1e-12);
        }
        // Both halves of the big faces are hit about equally (barycentric folding is uniform).
        let left = a.iter().filter(|s| s.point.x < 0.0).count() as f64 / a.len() as f64;
        assert!((left - 0.5).abs() < 0.04, "{left}");
        assert!(crate::mesh::TriMesh::default().sample_surface(10, 1).is_empty());
    }
}
