//! Stable resting poses on a table: a face of the convex hull that the centre of mass projects
//! into, turned down onto the plane z = 0.

use nalgebra::{Point3, UnitQuaternion, Vector2, Vector3};

use crate::collision::convert;
use crate::mesh::TriMesh;
use crate::pose::Pose;

/// A planar face of the convex hull.
struct HullFace {
    /// Outward unit normal.
    normal: Vector3<f64>,
    /// Plane offset: `normal · x = offset` on the face.
    offset: f64,
    /// The hull vertices on the face.
    points: Vec<Point3<f64>>,
}

/// Orthonormal `(u, w)` spanning the plane perpendicular to `n`.
fn plane_basis(n: &Vector3<f64>) -> (Vector3<f64>, Vector3<f64>) {
    let helper = if n.x.abs() < 0.9 { Vector3::x() } else { Vector3::y() };
    let u = n.cross(&helper).normalize();
    (u, n.cross(&u))
}

/// Convex hull of 2-D points (Andrew's monotone chain), counter-clockwise.
fn hull_2d(points: &mut [Vector2<f64>]) -> Vec<Vector2<f64>> {
    points.sort_by(|a, b| a.x.total_cmp(&b.x).then(a.y.total_cmp(&b.y)));
    let cross = |o: &Vector2<f64>, a: &Vector2<f64>, b: &Vector2<f64>| (a - o).perp(&(b - o));
    let mut lower: Vec<Vector2<f64>> = Vec::new();
    for p in points.iter() {
        while lower.len() >= 2 && cross(&lower[lower.len() - 2], &lower[lower.len() - 1], p) <= 0.0 {
            lower.pop();
        }
        lower.push(*p);
    }
    let mut upper: Vec<Vector2<f64>> = Vec::new();
    for p in points.iter().rev() {
        while upper.len() >= 2 && cross(&upper[upper.len() - 2], &upper[upper.len() - 1], p) <= 0.0 {
            upper.pop();
        }
        upper.push(*p);
    }
    lower.pop();
    upper.pop();
    lower.extend(upper);
    lower
}

/// Signed distance from `q` to the boundary of the counter-clockwise convex polygon (positive
/// inside); `-∞` for a degenerate polygon.
pub(crate) fn inside_margin(polygon: &[Vector2<f64>], q: &Vector2<f64>) -> f64 {
    if polygon.len() < 3 {
        return f64::NEG_INFINITY;
    }
    (0..polygon.len())
        .map(|i| {
            let a = polygon[i];
            let b = polygon[(i + 1) % polygon.len()];
            let e = b - a;
            let len = e.norm();
            if len > 0.0 {
                e.perp(&(q - a)) / len
            } else {
                f64::INFINITY
            }
        })
        .fold(f64::INFINITY, f64::min)
}

/// The support polygon of a face and the centre of mass projected into its plane.
fn support(face: &HullFace, com: &Point3<f64>) -> (Vec<Vector2<f64>>, Vector2<f64>) {
    let (u, w) = plane_basis(&face.normal);
    let mut pts: Vec<Vector2<f64>> = face
        .points
        .iter()
        .map(|p| Vector2::new(p.coords.dot(&u), p.coords.dot(&w)))
        .collect();
    (hull_2d(&mut pts), Vector2::new(com.coords.dot(&u), com.coords.dot(&w)))
}

fn hull_faces(mesh: &TriMesh, scale: f64) -> Option<Vec<HullFace>> {
    let hull = convert::convex_hull(&mesh.vertices)?;
    let mut faces: Vec<HullFace> = Vec::new();
    for [a, b, c] in hull.triangle_corners() {
        let Some(n) = (b - a).cross(&(c - a)).try_normalize(1e-12) else {
            continue;
        };
        let offset = n.dot(&a.coords);
        match faces
            .iter_mut()
            .find(|f| f.normal.dot(&n) > 1.0 - 1e-5 && (f.offset - offset).abs() <= 1e-5 * scale)
        {
            Some(f) => f.points.extend([a, b, c]),
            None => faces.push(HullFace {
                normal: n,
                offset,
                points: vec![a, b, c],
            }),
        }
    }
    (!faces.is_empty()).then_some(faces)
}

/// The plane through the mesh vertices touching a face, refitted in f64 (the hull is computed
/// in f32): the normal of the best-fit plane of the contact vertices, oriented like `normal`.
fn refine_normal(mesh: &TriMesh, normal: &Vector3<f64>, scale: f64) -> Vector3<f64> {
    let support = mesh
        .vertices
        .iter()
        .map(|v| normal.dot(&v.coords))
        .fold(f64::NEG_INFINITY, f64::max);
    let contact: Vec<Vector3<f64>> = mesh
        .vertices
        .iter()
        .filter(|v| normal.dot(&v.coords) >= support - 1e-6 * scale)
        .map(|v| v.coords)
        .collect();
    if contact.len() < 3 {
        return *normal;
    }
    let mean = contact.iter().sum::<Vector3<f64>>() / contact.len() as f64;
    let cov = contact.iter().fold(nalgebra::Matrix3::zeros(), |m, p| {
        m + (p - mean) * (p - mean).transpose()
    });
    let eig = cov.symmetric_eigen();
    let (k, _) = eig.eigenvalues.iter().enumerate().fold(
        (0, f64::INFINITY),
        |best, (i, &v)| if v < best.1 { (i, v) } else { best },
    );
    // A contact set spread along a line (a cylinder's generator) has no plane of its own.
    let mut sorted = [eig.eigenvalues[0], eig.eigenvalues[1], eig.eigenvalues[2]];
    sorted.sort_by(f64::total_cmp);
    if sorted[1] <= 1e-9 * sorted[2] {
        return *normal;
    }
    let n = eig.eigenvectors.column(k).into_owned();
    let n = if n.dot(normal) < 0.0 { -n } else { n };
    if n.dot(normal) > 1.0 - 1e-6 {
        n.normalize()
    } else {
        *normal
    }
}

/// A stable resting pose `table_from_tool` for a tool with surface `mesh` and centre of mass
/// `com` (tool frame): the hull face the tool rests on is the stable one (centre of mass
/// projecting inside it) whose outward normal is closest to `preferred_down` (tool frame), or,
/// without a preference, the stable face with the lowest centre of mass. The face is turned to
/// −z, the tool's x axis (else y) towards +x, the centre of mass over the origin and the lowest
/// vertex to z = 0.
pub(crate) fn rest_pose(
    mesh: &TriMesh,
    com: &Point3<f64>,
    preferred_down: Option<&Vector3<f64>>,
) -> Result<Pose, String> {
    let bounds = mesh.bounds().ok_or("the mesh has no vertices")?;
    let scale = bounds.extents().norm();
    let faces = hull_faces(mesh, scale).ok_or("the mesh has no 3-D convex hull")?;
    let scored: Vec<(usize, f64, f64)> = faces
        .iter()
        .enumerate()
        .map(|(i, f)| {
            let (polygon, q) = support(f, com);
            (i, inside_margin(&polygon, &q), f.offset - f.normal.dot(&com.coords))
        })
        .collect();
    let stable: Vec<&(usize, f64, f64)> = scored.iter().filter(|s| s.1 > 1e-6 * scale).collect();
    let chosen = match (preferred_down.and_then(|d| d.try_normalize(1e-12)), stable.is_empty()) {
        (Some(down), false) => stable
            .iter()
            .max_by(|a, b| {
                faces[a.0]
                    .normal
                    .dot(&down)
                    .total_cmp(&faces[b.0].normal.dot(&down))
                    .then(a.1.total_cmp(&b.1))
            })
            .map(|s| s.0),
        (None, false) => stable.iter().min_by(|a, b| a.2.total_cmp(&b.2)).map(|s| s.0),
        // Some face is always stable in exact arithmetic (the one of least potential energy);
        // with rounding, fall back to it.
        (_, true) => scored.iter().min_by(|a, b| a.2.total_cmp(&b.2)).map(|s| s.0),
    }
    .ok_or("no hull face found")?;
    let normal = refine_normal(mesh, &faces[chosen].normal, scale);
    let down = -Vector3::z();
    let tilt = UnitQuaternion::rotation_between(&normal, &down)
        .unwrap_or_else(|| UnitQuaternion::from_axis_angle(&Vector3::x_axis(), std::f64::consts::PI));
    let heading = [Vector3::x(), Vector3::y()]
        .into_iter()
        .map(|a| tilt * a)
        .find(|v| v.xy().norm() > 0.3)
        .unwrap_or_else(Vector3::x);
    let yaw = UnitQuaternion::from_axis_angle(&Vector3::z_axis(), -heading.y.atan2(heading.x));
    let rotation = yaw * tilt;
    let rotated = Pose::from_rotation(rotation);
    let min_z = mesh
        .vertices
        .iter()
        .map(|v| rotated.transform_point(v).z)
        .fold(f64::INFINITY, f64::min);
    let c = rotated.transform_point(com);
    Ok(Pose::from_parts(Vector3::new(-c.x, -c.y, -min_z), rotation))
}

#[cfg(test)]
#[allow(clippy::unwrap_used, clippy::expect_used, clippy::panic)]
mod tests {
    use super::*;
    use crate::mesh::primitives;
    use approx::assert_relative_eq;

    #[test]
    fn a_box_rests_on_its_largest_face_or_the_preferred_one() {
        let b = primitives::box_mesh([0.2, 0.1, 0.04])
            .unwrap()
            .transformed(&Pose::from_xyz_rpy([0.3, 0.1, -0.2], [0.4, 0.2, 0.1]));
        let com = b.centroid().unwrap();
        let rest = rest_pose(&b, &com, None).unwrap();
        let placed = b.transformed(&rest);
        let bb = placed.bounds().unwrap();
        assert_relative_eq!(bb.min.z, 0.0, epsilon = 1e-12);
        assert_relative_eq!(bb.max.z, 0.04, epsilon = 1e-9);
        let c = rest.transform_point(&com);
        assert_relative_eq!(c.x, 0.0, epsilon = 1e-12);
        assert_relative_eq!(c.y, 0.0, epsilon = 1e-12);
        // Asking for the box's own −x side down stands it on its end.
        let local_minus_x = Pose::from_xyz_rpy([0.3, 0.1, -0.2], [0.4, 0.2, 0.1]).transform_vector(&-Vector3::x());
        let standing = b.transformed(&rest_pose(&b, &com, Some(&local_minus_x)).unwrap());
        assert_relative_eq!(standing.bounds().unwrap().max.z, 0.2, epsilon = 1e-9);
        let on_table = standing.vertices.iter().filter(|v| v.z.abs() < 1e-9).count();
        assert_eq!(on_table, 4);
    }

    #[test]
    fn margins_of_a_square() {
        let square = [
            Vector2::new(0.0, 0.0),
            Vector2::new(1.0, 0.0),
            Vector2::new(1.0, 1.0),
            Vector2::new(0.0, 1.0),
        ];
        assert_relative_eq!(inside_margin(&square, &Vector2::new(0.5, 0.25)), 0.25);
        assert!(inside_margin(&square, &Vector2::new(1.5, 0.5)) < 0.0);
    }
}
