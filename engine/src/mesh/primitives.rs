//! Closed, outward-oriented mesh generators, and [`Primitive`]: a serialisable description of
//! one of them together with its convex pieces (the parts of a parry compound).
//!
//! Conventions: every generator is centred at the origin and runs along **z** (cylinder, cone,
//! capsule, extrusion thickness), except [`lathe`] (the profile's own `(r, z)` coordinates) and
//! [`tube`] (its path). Dimensions are in metres; invalid ones are errors, never panics.
//! Rotational generators put their first vertex column at angle 0 (on +x), so a mesh with `n`
//! segments is exactly symmetric under rotations by multiples of `2π / n` about z.

use nalgebra::{Point3, UnitQuaternion, Vector3};
use serde::{Deserialize, Serialize};

use super::polygon;
use super::{MeshError, TriMesh};

/// Points whose convex hull is one convex piece of a shape, in the shape's frame.
pub type ConvexPiece = Vec<Point3<f64>>;

/// Largest angle one convex piece of a revolved, non-convex region spans: its hull's chord
/// cuts at most `r (1 − cos 7.5°) ≈ 0.9 % r` into a concave side (0.3 mm on a mug's inner wall).
const MAX_PIECE_ANGLE: f64 = 15.0 * std::f64::consts::PI / 180.0;

fn invalid(primitive: &'static str, reason: impl Into<String>) -> MeshError {
    MeshError::InvalidPrimitive {
        primitive,
        reason: reason.into(),
    }
}

fn positive(primitive: &'static str, name: &str, value: f64) -> Result<f64, MeshError> {
    if value.is_finite() && value > 0.0 {
        Ok(value)
    } else {
        Err(invalid(
            primitive,
            format!("{name} must be positive and finite, got {value}"),
        ))
    }
}

/// A serialisable description of a generated shape, so that a tool part can say what it is
/// made of and be rebuilt, exported or shown with its parameters.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(tag = "kind", rename_all = "snake_case")]
pub enum Primitive {
    /// [`box_mesh`]: full extents along x, y, z.
    Box {
        /// Size along x, y, z (m).
        size: [f64; 3],
    },
    /// [`rounded_box`]: a box whose four edges parallel to z are rounded.
    RoundedBox {
        /// Size along x, y, z (m).
        size: [f64; 3],
        /// Radius of the rounded edges (m).
        radius: f64,
        /// Arc segments per rounded edge.
        corner_segments: u32,
    },
    /// [`cylinder`] along z.
    Cylinder {
        /// Radius (m).
        radius: f64,
        /// Length along z (m).
        length: f64,
        /// Segments around the axis.
        segments: u32,
    },
    /// [`frustum`] along z (a cone when one radius is zero).
    Frustum {
        /// Radius at `z = −length/2` (m).
        bottom_radius: f64,
        /// Radius at `z = +length/2` (m).
        top_radius: f64,
        /// Length along z (m).
        length: f64,
        /// Segments around the axis.
        segments: u32,
    },
    /// [`capsule`] along z.
    Capsule {
        /// Radius (m).
        radius: f64,
        /// Length of the cylindrical middle (m); the total length is `length + 2 radius`.
        length: f64,
        /// Segments around the axis.
        segments: u32,
        /// Latitude steps per hemispherical end.
        rings: u32,
    },
    /// [`ellipsoid`] (a sphere when the radii are equal).
    Ellipsoid {
        /// Semi-axes along x, y, z (m).
        radii: [f64; 3],
        /// Segments around z.
        segments: u32,
        /// Latitude bands from pole to pole.
        rings: u32,
    },
    /// [`lathe`]: a closed `(r, z)` region revolved about z.
    Lathe {
        /// The region's boundary, `[r, z]` in metres, `r ≥ 0`.
        profile: Vec<[f64; 2]>,
        /// Segments around the axis.
        segments: u32,
    },
    /// [`extrude`]: a simple polygon in the xy plane extruded symmetrically along z.
    Extrusion {
        /// The polygon, `[x, y]` in metres.
        polygon: Vec<[f64; 2]>,
        /// Thickness along z (m).
        thickness: f64,
    },
    /// [`tube`]: a circle swept along a polyline.
    Tube {
        /// The centre line (m).
        path: Vec<[f64; 3]>,
        /// Tube radius (m).
        radius: f64,
        /// Segments around the tube.
        sides: u32,
        /// Whether the path is a closed loop (a ring) rather than an open, capped tube.
        closed: bool,
    },
    /// Another primitive scaled per axis (an oval handle is a scaled cylinder).
    Scaled {
        /// The primitive scaled.
        base: Box<Primitive>,
        /// Factors along x, y, z.
        scale: [f64; 3],
    },
}

impl Primitive {
    /// The primitive's mesh.
    pub fn mesh(&self) -> Result<TriMesh, MeshError> {
        match self {
            Self::Box { size } => box_mesh(*size),
            Self::RoundedBox {
                size,
                radius,
                corner_segments,
            } => rounded_box(*size, *radius, *corner_segments),
            Self::Cylinder {
                radius,
                length,
                segments,
            } => cylinder(*radius, *length, *segments),
            Self::Frustum {
                bottom_radius,
                top_radius,
                length,
                segments,
            } => frustum(*bottom_radius, *top_radius, *length, *segments),
            Self::Capsule {
                radius,
                length,
                segments,
                rings,
            } => capsule(*radius, *length, *segments, *rings),
            Self::Ellipsoid { radii, segments, rings } => ellipsoid(*radii, *segments, *rings),
            Self::Lathe { profile, segments } => lathe(profile, *segments),
            Self::Extrusion { polygon, thickness } => extrude(polygon, *thickness),
            Self::Tube {
                path,
                radius,
                sides,
                closed,
            } => tube(path, *radius, *sides, *closed),
            Self::Scaled { base, scale } => Ok(base.mesh()?.scaled(checked_scale(*scale)?)),
        }
    }

    /// Convex pieces whose union is the primitive's solid (up to the chord error of
    /// revolved concave regions, see [`lathe_convex_pieces`]). Convex primitives are one piece.
    pub fn convex_pieces(&self) -> Result<Vec<ConvexPiece>, MeshError> {
        match self {
            Self::Lathe { profile, segments } => lathe_convex_pieces(profile, *segments),
            Self::Extrusion { polygon, thickness } => extrusion_convex_pieces(polygon, *thickness),
            Self::Tube {
                path,
                radius,
                sides,
                closed,
            } => tube_convex_pieces(path, *radius, *sides, *closed),
            Self::Scaled { base, scale } => {
                let s = checked_scale(*scale)?;
                Ok(base
                    .convex_pieces()?
                    .into_iter()
                    .map(|piece| {
                        piece
                            .into_iter()
                            .map(|p| Point3::new(p.x * s[0], p.y * s[1], p.z * s[2]))
                            .collect()
                    })
                    .collect())
            }
            // Boxes, cylinders, frusta, capsules, ellipsoids and rounded boxes are convex.
            convex => Ok(vec![convex.mesh()?.vertices]),
        }
    }
}

fn checked_scale(scale: [f64; 3]) -> Result<[f64; 3], MeshError> {
    if scale.iter().all(|s| s.is_finite() && *s != 0.0) {
        Ok(scale)
    } else {
        Err(invalid(
            "scaled primitive",
            format!("scale factors must be finite and non-zero, got {scale:?}"),
        ))
    }
}

/// A box with full extents `size` (m), centred at the origin: 8 vertices, 12 triangles.
pub fn box_mesh(size: [f64; 3]) -> Result<TriMesh, MeshError> {
    let h = [
        positive("box", "size x", size[0])? / 2.0,
        positive("box", "size y", size[1])? / 2.0,
        positive("box", "size z", size[2])? / 2.0,
    ];
    // Vertex i has x = +h when bit 0 is set, y when bit 1, z when bit 2.
    let vertices = (0..8u32)
        .map(|i| {
            let s = |bit: u32, k: usize| if i & bit != 0 { h[k] } else { -h[k] };
            Point3::new(s(1, 0), s(2, 1), s(4, 2))
        })
        .collect();
    let triangles = vec![
        [0, 2, 1],
        [1, 2, 3], // -z
        [4, 5, 6],
        [5, 7, 6], // +z
        [0, 1, 4],
        [1, 5, 4], // -y
        [2, 6, 3],
        [3, 6, 7], // +y
        [0, 4, 2],
        [2, 4, 6], // -x
        [1, 3, 5],
        [3, 7, 5], // +x
    ];
    Ok(TriMesh::new(vertices, triangles))
}

/// A box of `size` (m) whose four edges parallel to z are rounded to `radius` (a soap bar, a
/// knife handle): the extrusion of a rounded rectangle.
pub fn rounded_box(size: [f64; 3], radius: f64, corner_segments: u32) -> Result<TriMesh, MeshError> {
    positive("rounded box", "size x", size[0])?;
    positive("rounded box", "size y", size[1])?;
    if !(radius.is_finite() && radius >= 0.0) {
        return Err(invalid(
            "rounded box",
            format!("radius must be finite and ≥ 0, got {radius}"),
        ));
    }
    extrude(
        &polygon::rounded_rectangle(size[0], size[1], radius, corner_segments),
        size[2],
    )
}

/// A cylinder of `radius` and `length` (m) along z, centred, with flat caps.
pub fn cylinder(radius: f64, length: f64, segments: u32) -> Result<TriMesh, MeshError> {
    let r = positive("cylinder", "radius", radius)?;
    let h = positive("cylinder", "length", length)? / 2.0;
    lathe(&[[0.0, -h], [r, -h], [r, h], [0.0, h]], segments)
}

/// A truncated cone along z, centred: `bottom_radius` at `z = −length/2`, `top_radius` at
/// `+length/2`; either radius may be zero (a cone), not both.
pub fn frustum(bottom_radius: f64, top_radius: f64, length: f64, segments: u32) -> Result<TriMesh, MeshError> {
    let h = positive("frustum", "length", length)? / 2.0;
    for (name, r) in [("bottom radius", bottom_radius), ("top radius", top_radius)] {
        if !(r.is_finite() && r >= 0.0) {
            return Err(invalid("frustum", format!("{name} must be finite and ≥ 0, got {r}")));
        }
    }
    if bottom_radius <= 0.0 && top_radius <= 0.0 {
        return Err(invalid("frustum", "at least one radius must be positive"));
    }
    lathe(&[[0.0, -h], [bottom_radius, -h], [top_radius, h], [0.0, h]], segments)
}

/// A cone of base `radius` at `z = −length/2` and apex at `+length/2`.
pub fn cone(radius: f64, length: f64, segments: u32) -> Result<TriMesh, MeshError> {
    frustum(radius, 0.0, length, segments)
}

/// A capsule along z, centred: a cylinder of `radius` and `length` (m) with hemispherical ends
/// (`rings` latitude steps each), total length `length + 2 radius`.
pub fn capsule(radius: f64, length: f64, segments: u32, rings: u32) -> Result<TriMesh, MeshError> {
    let r = positive("capsule", "radius", radius)?;
    if !(length.is_finite() && length >= 0.0) {
        return Err(invalid(
            "capsule",
            format!("length must be finite and ≥ 0, got {length}"),
        ));
    }
    let h = length / 2.0;
    let rings = rings.max(1);
    let mut profile = Vec::with_capacity(2 * rings as usize + 2);
    for k in 0..=rings {
        let a = std::f64::consts::FRAC_PI_2 * f64::from(k) / f64::from(rings);
        profile.push([r * a.sin(), -h - r * a.cos()]);
    }
    for k in 0..=rings {
        let a = std::f64::consts::FRAC_PI_2 * f64::from(k) / f64::from(rings);
        profile.push([r * a.cos(), h + r * a.sin()]);
    }
    lathe(&profile, segments)
}

/// A UV sphere of `radius` (m): `segments` around z, `rings` latitude bands pole to pole.
pub fn uv_sphere(radius: f64, segments: u32, rings: u32) -> Result<TriMesh, MeshError> {
    let r = positive("sphere", "radius", radius)?;
    let rings = rings.max(2);
    let profile: Vec<[f64; 2]> = (0..=rings)
        .map(|k| {
            let a = std::f64::consts::PI * f64::from(k) / f64::from(rings);
            [r * a.sin(), -r * a.cos()]
        })
        .collect();
    lathe(&profile, segments)
}

/// An ellipsoid with semi-axes `radii` (m): a unit UV sphere scaled.
pub fn ellipsoid(radii: [f64; 3], segments: u32, rings: u32) -> Result<TriMesh, MeshError> {
    for (k, r) in radii.iter().enumerate() {
        positive("ellipsoid", ["radius x", "radius y", "radius z"][k], *r)?;
    }
    Ok(uv_sphere(1.0, segments, rings)?.scaled(radii))
}

/// The profile of a lathe, validated: deduplicated, `r ≥ 0` with axis points snapped to 0,
/// simple, counter-clockwise in the `(r, z)` plane.
fn lathe_profile(profile: &[[f64; 2]]) -> Result<Vec<[f64; 2]>, MeshError> {
    if let Some(p) = profile.iter().find(|p| !p[0].is_finite() || !p[1].is_finite()) {
        return Err(invalid("lathe", format!("profile point {p:?} is not finite")));
    }
    let size = profile
        .iter()
        .flat_map(|p| p.iter().map(|c| c.abs()))
        .fold(0.0, f64::max);
    let eps = 1e-12 * size.max(f64::MIN_POSITIVE);
    if let Some(p) = profile.iter().find(|p| p[0] < -eps) {
        return Err(invalid("lathe", format!("profile point {p:?} has a negative radius")));
    }
    let snapped: Vec<[f64; 2]> = profile
        .iter()
        .map(|p| [if p[0] <= eps { 0.0 } else { p[0] }, p[1]])
        .collect();
    let mut out = polygon::dedup(&snapped);
    if out.len() < 3 {
        return Err(invalid(
            "lathe",
            format!("the profile needs at least 3 distinct points, got {}", out.len()),
        ));
    }
    if !polygon::is_simple(&out) {
        return Err(invalid("lathe", "the profile crosses itself or encloses no area"));
    }
    if polygon::signed_area(&out) < 0.0 {
        out.reverse();
    }
    Ok(out)
}

/// Angle of segment `s` of `n`.
fn segment_angle(s: u32, n: u32) -> f64 {
    std::f64::consts::TAU * f64::from(s % n) / f64::from(n)
}

/// A solid of revolution: the closed region bounded by `profile` (`[r, z]` points, `r ≥ 0`,
/// implicitly closed, either orientation) revolved about z in `segments` steps. Vertices on the
/// axis become poles and edges along the axis disappear, so a profile that reaches the axis
/// gives a solid (a handle, a bowl with a bottom), one that does not gives a ring. Closed and
/// outward-oriented by construction.
///
/// ```
/// use p2pt_engine::mesh::primitives::lathe;
/// // A mug: 80 mm across, 95 mm tall, 4 mm wall, 6 mm bottom.
/// let mug = lathe(&[[0.0, 0.0], [0.04, 0.0], [0.04, 0.095], [0.036, 0.095], [0.036, 0.006], [0.0, 0.006]], 48).unwrap();
/// assert!(mug.is_closed_and_oriented() && mug.signed_volume() > 0.0);
/// ```
pub fn lathe(profile: &[[f64; 2]], segments: u32) -> Result<TriMesh, MeshError> {
    let profile = lathe_profile(profile)?;
    let n = segments.max(3);
    let mut vertices = Vec::new();
    // First vertex of each profile point, and whether it is a pole.
    let mut first = Vec::with_capacity(profile.len());
    for p in &profile {
        first.push(vertices.len() as u32);
        if p[0] == 0.0 {
            vertices.push(Point3::new(0.0, 0.0, p[1]));
        } else {
            for s in 0..n {
                let a = segment_angle(s, n);
                vertices.push(Point3::new(p[0] * a.cos(), p[0] * a.sin(), p[1]));
            }
        }
    }
    let mut triangles = Vec::new();
    let m = profile.len();
    for i in 0..m {
        let j = (i + 1) % m;
        let (pole_i, pole_j) = (profile[i][0] == 0.0, profile[j][0] == 0.0);
        let a = |s: u32| first[i] + s % n;
        let b = |s: u32| first[j] + s % n;
        for s in 0..n {
            match (pole_i, pole_j) {
                (true, true) => {}
                (false, false) => {
                    triangles.push([a(s), a(s + 1), b(s + 1)]);
                    triangles.push([a(s), b(s + 1), b(s)]);
                }
                (false, true) => triangles.push([a(s), a(s + 1), first[j]]),
                (true, false) => triangles.push([first[i], b(s + 1), b(s)]),
            }
        }
    }
    Ok(TriMesh::new(vertices, triangles))
}

/// [`lathe`] of the solid under a radius profile: `profile` lists `[r, z]` from one end to the
/// other, and the region is closed along the axis (flat caps where an end has `r > 0`).
pub fn lathe_solid(profile: &[[f64; 2]], segments: u32) -> Result<TriMesh, MeshError> {
    lathe(&close_on_axis(profile)?, segments)
}

/// [`lathe_solid`]'s profile closed along the axis.
pub fn close_on_axis(profile: &[[f64; 2]]) -> Result<Vec<[f64; 2]>, MeshError> {
    let (Some(first), Some(last)) = (profile.first(), profile.last()) else {
        return Err(invalid("lathe", "the profile is empty"));
    };
    let mut out = Vec::with_capacity(profile.len() + 2);
    out.push([0.0, first[1]]);
    out.extend_from_slice(profile);
    out.push([0.0, last[1]]);
    Ok(out)
}

/// Convex pieces of a [`lathe`]: the profile is split into convex polygons; a polygon that lies
/// against the axis over its whole height revolves into one convex piece, any other is cut into
/// angular sectors of at most 15° (their hulls fill the concave side by under 1 % of the radius).
pub fn lathe_convex_pieces(profile: &[[f64; 2]], segments: u32) -> Result<Vec<ConvexPiece>, MeshError> {
    let profile = lathe_profile(profile)?;
    let n = segments.max(3);
    let parts =
        polygon::convex_partition(&profile).ok_or_else(|| invalid("lathe", "the profile cannot be triangulated"))?;
    let step = (MAX_PIECE_ANGLE / (std::f64::consts::TAU / f64::from(n)))
        .floor()
        .max(1.0) as u32;
    let revolve = |p: [f64; 2], s: u32| {
        let a = segment_angle(s, n);
        Point3::new(p[0] * a.cos(), p[0] * a.sin(), p[1])
    };
    let mut pieces = Vec::new();
    for part in parts {
        let pts: Vec<[f64; 2]> = part.iter().map(|&i| profile[i]).collect();
        let (zmin, zmax) = pts.iter().fold((f64::INFINITY, f64::NEG_INFINITY), |(a, b), p| {
            (a.min(p[1]), b.max(p[1]))
        });
        let on_axis: Vec<f64> = pts.iter().filter(|p| p[0] == 0.0).map(|p| p[1]).collect();
        let tol = 1e-9 * (zmax - zmin).abs().max(f64::MIN_POSITIVE);
        let against_axis = on_axis.len() >= 2
            && on_axis.iter().copied().fold(f64::INFINITY, f64::min) <= zmin + tol
            && on_axis.iter().copied().fold(f64::NEG_INFINITY, f64::max) >= zmax - tol;
        let sectors: Vec<(u32, u32)> = if against_axis {
            vec![(0, n - 1)]
        } else {
            (0..n).step_by(step as usize).map(|s| (s, (s + step).min(n))).collect()
        };
        for (from, to) in sectors {
            let mut piece = Vec::new();
            for p in &pts {
                if p[0] == 0.0 {
                    piece.push(Point3::new(0.0, 0.0, p[1]));
                } else {
                    piece.extend((from..=to).map(|s| revolve(*p, s)));
                }
            }
            pieces.push(piece);
        }
    }
    Ok(pieces)
}

/// An extrusion's polygon, validated and counter-clockwise.
fn extrusion_polygon(polygon: &[[f64; 2]], thickness: f64) -> Result<Vec<[f64; 2]>, MeshError> {
    positive("extrusion", "thickness", thickness)?;
    let mut p = polygon::dedup(polygon);
    if p.len() < 3 {
        return Err(invalid(
            "extrusion",
            format!("the polygon needs at least 3 distinct points, got {}", p.len()),
        ));
    }
    if !polygon::is_simple(&p) {
        return Err(invalid(
            "extrusion",
            "the polygon crosses itself, is not finite or encloses no area",
        ));
    }
    if polygon::signed_area(&p) < 0.0 {
        p.reverse();
    }
    Ok(p)
}

/// A simple polygon in the xy plane (`[x, y]` in metres, either orientation, concave allowed)
/// extruded from `z = −thickness/2` to `+thickness/2`: knife blades, spatula heads, wrench jaws.
pub fn extrude(polygon: &[[f64; 2]], thickness: f64) -> Result<TriMesh, MeshError> {
    let p = extrusion_polygon(polygon, thickness)?;
    let tris = polygon::triangulate(&p).ok_or_else(|| invalid("extrusion", "the polygon cannot be triangulated"))?;
    let n = p.len() as u32;
    let h = thickness / 2.0;
    let mut vertices: Vec<Point3<f64>> = p.iter().map(|q| Point3::new(q[0], q[1], -h)).collect();
    vertices.extend(p.iter().map(|q| Point3::new(q[0], q[1], h)));
    let mut triangles = Vec::with_capacity(2 * tris.len() + 2 * p.len());
    for t in &tris {
        let [a, b, c] = t.map(|i| i as u32);
        triangles.push([a, c, b]);
        triangles.push([n + a, n + b, n + c]);
    }
    for i in 0..n {
        let j = (i + 1) % n;
        triangles.push([i, j, n + j]);
        triangles.push([i, n + j, n + i]);
    }
    Ok(TriMesh::new(vertices, triangles))
}

/// Convex pieces of an [`extrude`]d polygon: prisms over its convex partition.
pub fn extrusion_convex_pieces(polygon: &[[f64; 2]], thickness: f64) -> Result<Vec<ConvexPiece>, MeshError> {
    let p = extrusion_polygon(polygon, thickness)?;
    let parts =
        polygon::convex_partition(&p).ok_or_else(|| invalid("extrusion", "the polygon cannot be triangulated"))?;
    let h = thickness / 2.0;
    Ok(parts
        .into_iter()
        .map(|part| {
            part.iter()
                .flat_map(|&i| [Point3::new(p[i][0], p[i][1], -h), Point3::new(p[i][0], p[i][1], h)])
                .collect()
        })
        .collect())
}

/// Centre line, unit tangents and transported normals of a tube.
struct TubeFrames {
    points: Vec<Point3<f64>>,
    tangents: Vec<Vector3<f64>>,
    normals: Vec<Vector3<f64>>,
}

fn tube_frames(path: &[[f64; 3]], radius: f64, closed: bool) -> Result<TubeFrames, MeshError> {
    positive("tube", "radius", radius)?;
    if let Some(p) = path.iter().find(|p| p.iter().any(|c| !c.is_finite())) {
        return Err(invalid("tube", format!("path point {p:?} is not finite")));
    }
    let mut points: Vec<Point3<f64>> = Vec::with_capacity(path.len());
    let size = path.iter().flatten().map(|c| c.abs()).fold(0.0, f64::max).max(radius);
    let eps = 1e-12 * size;
    for p in path {
        let p = Point3::from(*p);
        if points.last().is_none_or(|q: &Point3<f64>| (p - q).norm() > eps) {
            points.push(p);
        }
    }
    if closed
        && points.len() > 1
        && points
            .first()
            .zip(points.last())
            .is_some_and(|(a, b)| (a - b).norm() <= eps)
    {
        points.pop();
    }
    let m = points.len();
    if m < 2 || (closed && m < 3) {
        return Err(invalid(
            "tube",
            format!(
                "the path needs at least {} distinct points, got {m}",
                if closed { 3 } else { 2 }
            ),
        ));
    }
    let segment = |i: usize| (points[(i + 1) % m] - points[i]).normalize();
    let mut tangents = Vec::with_capacity(m);
    for i in 0..m {
        let t = match (closed, i) {
            (false, 0) => segment(0),
            (false, i) if i == m - 1 => segment(m - 2),
            (_, i) => segment((i + m - 1) % m) + segment(i),
        };
        let t = t
            .try_normalize(1e-9)
            .ok_or_else(|| invalid("tube", format!("the path turns back on itself at point {i}")))?;
        tangents.push(t);
    }
    // A normal perpendicular to the first tangent, then parallel transport (no twist).
    let t0 = tangents[0];
    let axis = [Vector3::x(), Vector3::y(), Vector3::z()]
        .into_iter()
        .min_by(|a, b| a.dot(&t0).abs().total_cmp(&b.dot(&t0).abs()))
        .unwrap_or_else(Vector3::x);
    let transport = |n: &Vector3<f64>, from: &Vector3<f64>, to: &Vector3<f64>| {
        let q = UnitQuaternion::rotation_between(from, to).unwrap_or_else(UnitQuaternion::identity);
        let n = q * n;
        (n - to * to.dot(&n)).normalize()
    };
    let mut normals = vec![(axis - t0 * t0.dot(&axis)).normalize()];
    for i in 1..m {
        let n = transport(&normals[i - 1], &tangents[i - 1], &tangents[i]);
        normals.push(n);
    }
    if closed {
        // Spread the holonomy of the loop evenly so that the last ring meets the first.
        let back = transport(&normals[m - 1], &tangents[m - 1], &t0);
        let twist = normals[0].cross(&back).dot(&t0).atan2(normals[0].dot(&back));
        for i in 1..m {
            let q = UnitQuaternion::from_axis_angle(
                &nalgebra::Unit::new_normalize(tangents[i]),
                -twist * i as f64 / m as f64,
            );
            normals[i] = q * normals[i];
        }
    }
    Ok(TubeFrames {
        points,
        tangents,
        normals,
    })
}

fn tube_rings(frames: &TubeFrames, radius: f64, sides: u32) -> Vec<Point3<f64>> {
    let mut out = Vec::with_capacity(frames.points.len() * sides as usize);
    for ((p, t), n) in frames.points.iter().zip(&frames.tangents).zip(&frames.normals) {
        let b = t.cross(n);
        for k in 0..sides {
            let a = segment_angle(k, sides);
            out.push(p + radius * (a.cos() * n + a.sin() * b));
        }
    }
    out
}

/// A circle of `radius` (m, `sides` segments) swept along the polyline `path`: a closed ring
/// when `closed` (scissor loops), otherwise an open tube with flat end caps (whisk wires, mug
/// handles). Rings stay perpendicular to the mean tangent and are transported without twist,
/// so bends should be gentle compared with the radius.
pub fn tube(path: &[[f64; 3]], radius: f64, sides: u32, closed: bool) -> Result<TriMesh, MeshError> {
    let frames = tube_frames(path, radius, closed)?;
    let sides = sides.max(3);
    let mut vertices = tube_rings(&frames, radius, sides);
    let m = frames.points.len() as u32;
    let ring = |i: u32, k: u32| (i % m) * sides + k % sides;
    let mut triangles = Vec::new();
    let spans = if closed { m } else { m - 1 };
    for i in 0..spans {
        for k in 0..sides {
            triangles.push([ring(i, k), ring(i, k + 1), ring(i + 1, k + 1)]);
            triangles.push([ring(i, k), ring(i + 1, k + 1), ring(i + 1, k)]);
        }
    }
    if !closed {
        let start = vertices.len() as u32;
        vertices.push(frames.points[0]);
        let end = vertices.len() as u32;
        vertices.push(frames.points[(m - 1) as usize]);
        for k in 0..sides {
            triangles.push([start, ring(0, k + 1), ring(0, k)]);
            triangles.push([ring(m - 1, k), ring(m - 1, k + 1), end]);
        }
    }
    Ok(TriMesh::new(vertices, triangles))
}

/// Convex pieces of a [`tube`]: the hull of each pair of consecutive rings.
pub fn tube_convex_pieces(
    path: &[[f64; 3]],
    radius: f64,
    sides: u32,
    closed: bool,
) -> Result<Vec<ConvexPiece>, MeshError> {
    let frames = tube_frames(path, radius, closed)?;
    let sides = sides.max(3) as usize;
    let rings = tube_rings(&frames, radius, sides as u32);
    let m = frames.points.len();
    let spans = if closed { m } else { m - 1 };
    Ok((0..spans)
        .map(|i| {
            let j = (i + 1) % m;
            rings[i * sides..(i + 1) * sides]
                .iter()
                .chain(&rings[j * sides..(j + 1) * sides])
                .copied()
                .collect()
        })
        .collect())
}

#[cfg(test)]
#[allow(clippy::unwrap_used, clippy::expect_used, clippy::panic)]
mod tests {
    use super::*;
    use approx::assert_relative_eq;
    use std::f64::consts::{PI, TAU};

    /// Closed, consistently oriented, outward (positive volume), finite.
    fn assert_solid(mesh: &TriMesh) {
        mesh.validate().unwrap();
        let topo = mesh.topology();
        assert!(mesh.is_closed_and_oriented(), "{topo:?}");
        assert!(mesh.signed_volume() > 0.0);
    }

    /// For a convex mesh, every face normal points away from the centroid.
    fn assert_outward_convex(mesh: &TriMesh) {
        let c = mesh.centroid().unwrap();
        for (i, n) in mesh.face_normals().iter().enumerate() {
            let [a, b, d] = mesh.triangle(i).unwrap();
            let mid = Point3::from((a.coords + b.coords + d.coords) / 3.0);
            assert!(n.dot(&(mid - c)) > 0.0, "triangle {i} faces inward");
        }
    }

    /// Area of the regular n-gon inscribed in a circle of radius r.
    fn ngon_area(r: f64, n: u32) -> f64 {
        0.5 * f64::from(n) * r * r * (TAU / f64::from(n)).sin()
    }

    #[test]
    fn box_is_exact() {
        let b = box_mesh([0.3, 0.2, 0.1]).unwrap();
        assert_solid(&b);
        assert_outward_convex(&b);
        assert_relative_eq!(b.signed_volume(), 0.006, epsilon = 1e-15);
        assert_relative_eq!(b.surface_area(), 2.0 * (0.06 + 0.03 + 0.02), epsilon = 1e-15);
        assert_relative_eq!(b.diameter(), (0.09f64 + 0.04 + 0.01).sqrt(), epsilon = 1e-15);
        assert!(box_mesh([0.1, 0.0, 0.1]).is_err());
        assert!(box_mesh([0.1, f64::NAN, 0.1]).is_err());
    }

    #[test]
    fn cylinder_volume_matches_the_inscribed_prism_and_the_analytic_bound() {
        let (r, l, n) = (0.025, 0.4, 48);
        let c = cylinder(r, l, n).unwrap();
        assert_solid(&c);
        assert_outward_convex(&c);
        assert_relative_eq!(c.signed_volume(), ngon_area(r, n) * l, max_relative = 1e-12);
        let analytic = PI * r * r * l;
        let bound = 1.0 - (TAU / f64::from(n)).sin() / (TAU / f64::from(n));
        let rel = (analytic - c.signed_volume()) / analytic;
        assert!(rel > 0.0 && rel <= bound + 1e-12 && rel < 0.01, "{rel}");
        let bb = c.bounds().unwrap();
        assert_relative_eq!(bb.min.z, -0.2, epsilon = 1e-15);
        assert_relative_eq!(bb.max.x, r, epsilon = 1e-15);
        assert_relative_eq!(c.centroid().unwrap(), Point3::origin(), epsilon = 1e-12);
    }

    #[test]
    fn sphere_ellipsoid_and_capsule_volumes() {
        let s = uv_sphere(0.05, 64, 32).unwrap();
        assert_solid(&s);
        assert_outward_convex(&s);
        let v = 4.0 / 3.0 * PI * 0.05f64.powi(3);
        let rel = (v - s.signed_volume()) / v;
        assert!(rel > 0.0 && rel < 0.01, "{rel}");
        let e = ellipsoid([0.03, 0.02, 0.01], 64, 32).unwrap();
        assert_solid(&e);
        let ve = 4.0 / 3.0 * PI * 0.03 * 0.02 * 0.01;
        assert!(((ve - e.signed_volume()) / ve).abs() < 0.01);
        let cap = capsule(0.01, 0.05, 48, 12).unwrap();
        assert_solid(&cap);
        assert_outward_convex(&cap);
        let vc = PI * 1e-4 * 0.05 + 4.0 / 3.0 * PI * 1e-6;
        assert!(((vc - cap.signed_volume()) / vc).abs() < 0.01);
        assert_relative_eq!(cap.bounds().unwrap().extents().z, 0.07, epsilon = 1e-12);
        assert_solid(&capsule(0.01, 0.0, 16, 4).unwrap());
    }

    #[test]
    fn cone_and_frustum_volumes() {
        let (r, l, n) = (0.02, 0.06, 64);
        let c = cone(r, l, n).unwrap();
        assert_solid(&c);
        assert_outward_convex(&c);
        assert_relative_eq!(c.signed_volume(), ngon_area(r, n) * l / 3.0, max_relative = 1e-12);
        let f = frustum(0.03, 0.01, 0.05, n).unwrap();
        assert_solid(&f);
        let k = ngon_area(1.0, n);
        let exact = k * 0.05 / 3.0 * (0.03f64.powi(2) + 0.03 * 0.01 + 0.01f64.powi(2));
        assert_relative_eq!(f.signed_volume(), exact, max_relative = 1e-12);
        assert!(frustum(0.0, 0.0, 0.1, 8).is_err());
    }

    #[test]
    fn lathe_of_a_hollow_mug_and_a_ring() {
        let profile = [
            [0.0, 0.0],
            [0.04, 0.0],
            [0.04, 0.095],
            [0.036, 0.095],
            [0.036, 0.006],
            [0.0, 0.006],
        ];
        let n = 48;
        let mug = lathe(&profile, n).unwrap();
        assert_solid(&mug);
        let expected = ngon_area(1.0, n) * (0.04f64.powi(2) * 0.095 - 0.036f64.powi(2) * 0.089);
        assert_relative_eq!(mug.signed_volume(), expected, max_relative = 1e-12);
        // Reversed profile: same solid.
        let mut rev = profile.to_vec();
        rev.reverse();
        assert_relative_eq!(lathe(&rev, n).unwrap().signed_volume(), expected, max_relative = 1e-12);
        // A torus-like ring (square section not touching the axis).
        let ring = lathe(&[[0.03, 0.0], [0.04, 0.0], [0.04, 0.01], [0.03, 0.01]], 32).unwrap();
        assert_solid(&ring);
        assert_relative_eq!(
            ring.signed_volume(),
            ngon_area(1.0, 32) * (0.0016 - 0.0009) * 0.01,
            max_relative = 1e-12
        );
        assert!(lathe(&[[0.0, 0.0], [-0.1, 0.0], [0.0, 0.1]], 8).is_err());
        assert!(lathe(&[[0.0, 0.0], [0.1, 0.1], [0.1, 0.0], [0.0, 0.1]], 8).is_err());
    }

    #[test]
    fn lathe_convex_pieces_cover_the_solid() {
        let profile = [
            [0.0, 0.0],
            [0.04, 0.0],
            [0.04, 0.095],
            [0.036, 0.095],
            [0.036, 0.006],
            [0.0, 0.006],
        ];
        let pieces = lathe_convex_pieces(&profile, 48).unwrap();
        // Bottom slab: one piece; wall: 15° sectors (24 of 2 segments each) per wall polygon.
        assert!(pieces.len() >= 25 && pieces.len() <= 1 + 2 * 24, "{}", pieces.len());
        let mug = lathe(&profile, 48).unwrap();
        // Every vertex of the mesh is a point of some piece, and pieces lie within the mug's bounds.
        let bb = mug.bounds().unwrap();
        for v in &mug.vertices {
            assert!(pieces.iter().any(|p| p.iter().any(|q| (q - v).norm() < 1e-12)));
        }
        for p in pieces.iter().flatten() {
            assert!(p.x.abs() <= bb.max.x + 1e-12 && p.z >= bb.min.z - 1e-12 && p.z <= bb.max.z + 1e-12);
        }
        // A solid handle revolves into a single piece.
        let handle = close_on_axis(&[[0.012, 0.0], [0.015, 0.01], [0.015, 0.09], [0.012, 0.1]]).unwrap();
        assert_eq!(lathe_convex_pieces(&handle, 32).unwrap().len(), 1);
    }

    #[test]
    fn extrusion_of_a_concave_polygon() {
        let comb = [
            [0.0, 0.0],
            [0.05, 0.0],
            [0.05, 0.04],
            [0.04, 0.04],
            [0.04, 0.01],
            [0.03, 0.01],
            [0.03, 0.04],
            [0.02, 0.04],
            [0.02, 0.01],
            [0.01, 0.01],
            [0.01, 0.04],
            [0.0, 0.04],
        ];
        let m = extrude(&comb, 0.003).unwrap();
        assert_solid(&m);
        let area = 0.05 * 0.01 + 3.0 * 0.01 * 0.03;
        assert_relative_eq!(m.signed_volume(), area * 0.003, max_relative = 1e-12);
        let mut cw = comb.to_vec();
        cw.reverse();
        assert_relative_eq!(
            extrude(&cw, 0.003).unwrap().signed_volume(),
            area * 0.003,
            max_relative = 1e-12
        );
        let pieces = extrusion_convex_pieces(&comb, 0.003).unwrap();
        assert!(pieces.len() >= 3);
        assert!(pieces.iter().all(|p| p.len() >= 6));
        let rb = rounded_box([0.085, 0.055, 0.025], 0.01, 6).unwrap();
        assert_solid(&rb);
        assert_outward_convex(&rb);
        assert!(extrude(&[[0.0, 0.0], [1.0, 1.0], [1.0, 0.0], [0.0, 1.0]], 0.1).is_err());
    }

    #[test]
    fn tubes_open_and_closed() {
        let path: Vec<[f64; 3]> = (0..=16)
            .map(|k| {
                let a = PI * f64::from(k) / 16.0;
                [0.03 * a.sin(), 0.0, 0.04 * a.cos()]
            })
            .collect();
        let handle = tube(&path, 0.005, 12, false).unwrap();
        assert_solid(&handle);
        let length: f64 = path
            .windows(2)
            .map(|w| (Point3::from(w[1]) - Point3::from(w[0])).norm())
            .sum();
        let v = PI * 0.005f64.powi(2) * length;
        assert!(
            ((handle.signed_volume() - v) / v).abs() < 0.05,
            "{} vs {v}",
            handle.signed_volume()
        );
        let loop_path: Vec<[f64; 3]> = (0..24)
            .map(|k| {
                let a = TAU * f64::from(k) / 24.0;
                [0.02 * a.cos(), 0.015 * a.sin(), 0.0]
            })
            .collect();
        let ring = tube(&loop_path, 0.003, 8, true).unwrap();
        assert_solid(&ring);
        assert_eq!(tube_convex_pieces(&loop_path, 0.003, 8, true).unwrap().len(), 24);
        assert!(tube(&[[0.0; 3], [0.0; 3]], 0.01, 8, false).is_err());
        // A twisted, non-planar closed loop still closes up.
        let helix: Vec<[f64; 3]> = (0..40)
            .map(|k| {
                let a = TAU * f64::from(k) / 40.0;
                [0.05 * a.cos(), 0.05 * a.sin(), 0.01 * (3.0 * a).sin()]
            })
            .collect();
        assert_solid(&tube(&helix, 0.004, 10, true).unwrap());
    }

    #[test]
    fn primitive_descriptions_round_trip_and_scale() {
        let p = Primitive::Scaled {
            base: Box::new(Primitive::Cylinder {
                radius: 0.015,
                length: 0.3,
                segments: 32,
            }),
            scale: [1.0, 0.8, 1.0],
        };
        let json = serde_json::to_string(&p).unwrap();
        let back: Primitive = serde_json::from_str(&json).unwrap();
        assert_eq!(back, p);
        let m = p.mesh().unwrap();
        assert_solid(&m);
        assert_relative_eq!(m.bounds().unwrap().extents().y, 0.024, epsilon = 1e-9);
        let pieces = p.convex_pieces().unwrap();
        assert_eq!(pieces.len(), 1);
        assert!(pieces[0].iter().all(|q| q.y.abs() <= 0.012 + 1e-12));
        let mirrored = Primitive::Scaled {
            base: Box::new(Primitive::Box { size: [1.0, 1.0, 1.0] }),
            scale: [-1.0, 1.0, 1.0],
        };
        assert_solid(&mirrored.mesh().unwrap());
    }
}
