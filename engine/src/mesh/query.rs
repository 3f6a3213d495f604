//! Brute-force geometric queries on a [`TriMesh`]: rays, closest points, inside tests and plane
//! sections. Each visits every triangle (O(n)); they are meant for building and checking tools
//! (a few thousand triangles), not for inner loops, where parry's accelerated shapes are used.

use nalgebra::{Point3, Vector3};

use super::TriMesh;

/// Distance along a ray to a triangle (Möller–Trumbore, both sides), if it is hit at `t > 0`.
fn ray_triangle(origin: &Point3<f64>, dir: &Vector3<f64>, [a, b, c]: &[Point3<f64>; 3]) -> Option<f64> {
    let e1 = b - a;
    let e2 = c - a;
    let p = dir.cross(&e2);
    let det = e1.dot(&p);
    let scale = e1.norm() * e2.norm() * dir.norm();
    if det.abs() <= 1e-14 * scale {
        return None;
    }
    let inv = 1.0 / det;
    let s = origin - a;
    let u = s.dot(&p) * inv;
    if !(-1e-12..=1.0 + 1e-12).contains(&u) {
        return None;
    }
    let q = s.cross(&e1);
    let v = dir.dot(&q) * inv;
    if v < -1e-12 || u + v > 1.0 + 1e-12 {
        return None;
    }
    let t = e2.dot(&q) * inv;
    (t > 0.0).then_some(t)
}

/// Closest point of triangle `abc` to `p` (Ericson, *Real-Time Collision Detection*, 5.1.5).
fn closest_on_triangle(p: &Point3<f64>, [a, b, c]: &[Point3<f64>; 3]) -> Point3<f64> {
    let ab = b - a;
    let ac = c - a;
    let ap = p - a;
    let d1 = ab.dot(&ap);
    let d2 = ac.dot(&ap);
    if d1 <= 0.0 && d2 <= 0.0 {
        return *a;
    }
    let bp = p - b;
    let d3 = ab.dot(&bp);
    let d4 = ac.dot(&bp);
    if d3 >= 0.0 && d4 <= d3 {
        return *b;
    }
    let vc = d1 * d4 - d3 * d2;
    if vc <= 0.0 && d1 >= 0.0 && d3 <= 0.0 {
        return a + ab * (d1 / (d1 - d3));
    }
    let cp = p - c;
    let d5 = ab.dot(&cp);
    let d6 = ac.dot(&cp);
    if d6 >= 0.0 && d5 <= d6 {
        return *c;
    }
    let vb = d5 * d2 - d1 * d6;
    if vb <= 0.0 && d2 >= 0.0 && d6 <= 0.0 {
        return a + ac * (d2 / (d2 - d6));
    }
    let va = d3 * d6 - d5 * d4;
    if va <= 0.0 && (d4 - d3) >= 0.0 && (d5 - d6) >= 0.0 {
        return b + (c - b) * ((d4 - d3) / ((d4 - d3) + (d5 - d6)));
    }
    let denom = va + vb + vc;
    if denom.abs() < f64::MIN_POSITIVE {
        return *a;
    }
    a + ab * (vb / denom) + ac * (vc / denom)
}

impl TriMesh {
    /// Distances `t > 0` at which the ray `origin + t·dir` crosses the surface, sorted.
    pub fn ray_hits(&self, origin: &Point3<f64>, dir: &Vector3<f64>) -> Vec<f64> {
        let mut hits: Vec<f64> = self
            .triangle_corners()
            .filter_map(|tri| ray_triangle(origin, dir, &tri))
            .collect();
        hits.sort_by(f64::total_cmp);
        hits
    }

    /// Distance along `dir` (in units of `|dir|`) to the first surface crossing, if any.
    pub fn cast_ray(&self, origin: &Point3<f64>, dir: &Vector3<f64>) -> Option<f64> {
        self.triangle_corners()
            .filter_map(|tri| ray_triangle(origin, dir, &tri))
            .min_by(f64::total_cmp)
    }

    /// The point of the surface closest to `p` and its distance; `None` for an empty mesh.
    pub fn closest_point(&self, p: &Point3<f64>) -> Option<(Point3<f64>, f64)> {
        self.triangle_corners()
            .map(|tri| {
                let q = closest_on_triangle(p, &tri);
                (q, (q - p).norm())
            })
            .min_by(|a, b| a.1.total_cmp(&b.1))
    }

    /// Unsigned distance from `p` to the surface (m); infinite for an empty mesh.
    pub fn distance_to_surface(&self, p: &Point3<f64>) -> f64 {
        self.closest_point(p).map_or(f64::INFINITY, |(_, d)| d)
    }

    /// True when `p` is inside the closed surface: the parity of ray crossings, voted over three
    /// skew directions so that a ray grazing an edge does not decide alone.
    pub fn contains_point(&self, p: &Point3<f64>) -> bool {
        const DIRECTIONS: [[f64; 3]; 3] = [
            [0.577_215, 0.327_043, 0.748_291],
            [-0.443_568_25, 0.820_437_7, -0.360_925_5],
            [0.123_456_79, -0.653_212_4, -0.747_110_3],
        ];
        let inside_votes = DIRECTIONS
            .iter()
            .filter(|d| self.ray_hits(p, &Vector3::from(**d)).len() % 2 == 1)
            .count();
        inside_votes >= 2
    }

    /// Where the plane through `point` with normal `normal` cuts the surface: the end points of
    /// the section segments (two per cut triangle), in no particular order.
    pub fn plane_section_points(&self, point: &Point3<f64>, normal: &Vector3<f64>) -> Vec<Point3<f64>> {
        let mut out = Vec::new();
        for tri in self.triangle_corners() {
            let d = tri.map(|v| (v - point).dot(normal));
            for k in 0..3 {
                let (i, j) = (k, (k + 1) % 3);
                if (d[i] < 0.0) != (d[j] < 0.0) {
                    let s = d[i] / (d[i] - d[j]);
                    out.push(tri[i] + (tri[j] - tri[i]) * s);
                }
            }
        }
        out
    }
}

#[cfg(test)]
#[allow(clippy::unwrap_used, clippy::expect_used, clippy::panic)]
mod tests {
    use super::super::primitives;
    use super::*;
    use approx::assert_relative_eq;

    #[test]
    fn rays_inside_tests_and_distances_on_a_box() {
        let b = primitives::box_mesh([0.2, 0.1, 0.04]).unwrap();
        let o = Point3::new(-1.0, 0.01, 0.005);
        let hits = b.ray_hits(&o, &Vector3::x());
        assert_eq!(hits.len(), 2);
        assert_relative_eq!(hits[0], 0.9, epsilon = 1e-12);
        assert_relative_eq!(hits[1], 1.1, epsilon = 1e-12);
        assert_relative_eq!(
            b.cast_ray(&Point3::origin(), &Vector3::z()).unwrap(),
            0.02,
            epsilon = 1e-12
        );
        assert!(b.cast_ray(&o, &-Vector3::x()).is_none());
        assert!(b.contains_point(&Point3::new(0.09, -0.04, 0.019)));
        assert!(!b.contains_point(&Point3::new(0.11, 0.0, 0.0)));
        assert_relative_eq!(
            b.distance_to_surface(&Point3::new(0.0, 0.0, 0.05)),
            0.03,
            epsilon = 1e-12
        );
        assert_relative_eq!(
            b.distance_to_surface(&Point3::new(0.0, 0.0, 0.0)),
            0.02,
            epsilon = 1e-12
        );
        assert_relative_eq!(
            b.distance_to_surface(&Point3::new(0.13, 0.09, 0.0)),
            0.05,
            epsilon = 1e-12
        );
    }

    #[test]
    fn plane_section_of_a_cylinder_is_its_circle() {
        let c = primitives::cylinder(0.02, 0.1, 32).unwrap();
        let points = c.plane_section_points(&Point3::new(0.0, 0.0, 0.013), &Vector3::z());
        assert!(points.len() >= 64);
        for p in points {
            assert_relative_eq!(p.z, 0.013, epsilon = 1e-12);
            let r = (p.x * p.x + p.y * p.y).sqrt();
            assert!(r <= 0.02 + 1e-12 && r >= 0.02 * (std::f64::consts::PI / 32.0).cos() - 1e-12);
        }
    }
}
