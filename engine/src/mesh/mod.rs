//! Triangle meshes: the geometry of tools, props and robot links, in metres.
//!
//! A [`TriMesh`] is an indexed triangle list whose triangles wind counter-clockwise seen from
//! outside (outward normals by the right-hand rule). Everything that needs a tool's surface goes
//! through it: the CPU renderer (depth and masks for pose tracking), the simulator (parry shapes
//! built from its convex pieces), the metrics (surface samples for ADD / ADD-S) and the exporters.
//!
//! - [`primitives`]: closed, outward-oriented generators (box, cylinder, capsule, sphere,
//!   ellipsoid, frustum, lathe, extruded polygon, tube) and the [`Primitive`] description with
//!   the convex pieces of each shape.
//! - [`io`]: [`load_mesh`] for OBJ, STL, PLY and glTF/GLB in any [`LengthUnit`], and the OBJ and
//!   binary STL writers.
//! - [`polygon`]: the 2-D polygon tools behind lathes and extrusions.
//!
//! Meshes built from several closed parts (a tool's handle and head) are unions of closed
//! components: vertices are not shared between parts, so [`TriMesh::is_closed`] holds for the
//! union, and volumes add up as long as the parts do not overlap.

pub mod io;
pub mod polygon;
pub mod primitives;
mod query;
mod sample;

use std::collections::HashMap;
use std::fmt;
use std::path::PathBuf;
use std::str::FromStr;

use nalgebra::{Matrix3, Point3, Vector3};
use serde::{Deserialize, Serialize};

use crate::pose::Pose;

pub use io::{load_mesh, write_mesh, write_obj, write_stl};
pub use primitives::{ConvexPiece, Primitive};
pub use sample::SurfaceSample;

/// Errors from loading, writing, validating or generating meshes. File errors name the file.
#[derive(Debug, thiserror::Error)]
pub enum MeshError {
    /// The file does not exist.
    #[error("mesh file {} does not exist", path.display())]
    NotFound {
        /// The path given.
        path: PathBuf,
    },
    /// The file exists but could not be read.
    #[error("cannot read mesh file {}: {source}", path.display())]
    Io {
        /// The file.
        path: PathBuf,
        /// The operating system's error.
        source: std::io::Error,
    },
    /// The file could not be written.
    #[error("cannot write mesh file {}: {source}", path.display())]
    Write {
        /// The file.
        path: PathBuf,
        /// The operating system's error.
        source: std::io::Error,
    },
    /// The extension names no format this crate reads or writes.
    #[error(
        "mesh file {} has unsupported extension {extension:?}; supported: {}",
        path.display(),
        io::SUPPORTED_EXTENSIONS.join(", ")
    )]
    UnsupportedExtension {
        /// The file.
        path: PathBuf,
        /// The extension found (empty when there is none).
        extension: String,
    },
    /// The file is not valid in its format.
    #[error("cannot parse {format} file {}: {message}", path.display())]
    Parse {
        /// The file.
        path: PathBuf,
        /// The format it was read as (`"OBJ"`, `"STL"`, `"PLY"`, `"glTF"`).
        format: &'static str,
        /// What the parser reported.
        message: String,
    },
    /// The mesh has no triangles.
    #[error("{origin}: the mesh has no triangles")]
    Empty {
        /// Where the mesh came from (a file path, or a description of an in-memory mesh).
        origin: String,
    },
    /// A triangle refers to a vertex that does not exist.
    #[error("{origin}: triangle {triangle} refers to vertex {index}, but there are {vertex_count} vertices")]
    IndexOutOfRange {
        /// Where the mesh came from.
        origin: String,
        /// Index of the triangle (or face in the file).
        triangle: usize,
        /// The offending vertex index as written.
        index: i64,
        /// Number of vertices.
        vertex_count: usize,
    },
    /// A vertex coordinate is NaN or infinite.
    #[error("{origin}: vertex {index} is not finite ({value:?})")]
    NonFiniteVertex {
        /// Where the mesh came from.
        origin: String,
        /// Index of the vertex.
        index: usize,
        /// Its coordinates.
        value: [f64; 3],
    },
    /// A primitive was asked for with parameters that describe no solid.
    #[error("invalid {primitive}: {reason}")]
    InvalidPrimitive {
        /// The primitive (`"cylinder"`, `"lathe"`, …).
        primitive: &'static str,
        /// What is wrong with its parameters.
        reason: String,
    },
}

/// Unit of length a mesh file is written in; loading scales it into metres.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, Default, Serialize, Deserialize)]
pub enum LengthUnit {
    /// Metres (no scaling).
    #[default]
    #[serde(rename = "m")]
    Metre,
    /// Centimetres (× 0.01).
    #[serde(rename = "cm")]
    Centimetre,
    /// Millimetres (× 0.001), the usual unit of CAD exports and BOP models.
    #[serde(rename = "mm")]
    Millimetre,
    /// Inches (× 0.0254).
    #[serde(rename = "in")]
    Inch,
}

impl LengthUnit {
    /// Every unit, in the order the CLI lists them.
    pub const ALL: [LengthUnit; 4] = [Self::Metre, Self::Centimetre, Self::Millimetre, Self::Inch];

    /// How many metres one unit is.
    pub fn metres_per_unit(self) -> f64 {
        match self {
            Self::Metre => 1.0,
            Self::Centimetre => 0.01,
            Self::Millimetre => 0.001,
            Self::Inch => 0.0254,
        }
    }

    /// The short name used in files and on the command line (`"m"`, `"cm"`, `"mm"`, `"in"`).
    pub fn symbol(self) -> &'static str {
        match self {
            Self::Metre => "m",
            Self::Centimetre => "cm",
            Self::Millimetre => "mm",
            Self::Inch => "in",
        }
    }
}

impl fmt::Display for LengthUnit {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        f.write_str(self.symbol())
    }
}

/// A length unit name that is not one of `m`, `cm`, `mm`, `in`.
#[derive(Debug, Clone, PartialEq, Eq, thiserror::Error)]
#[error("unknown length unit {given:?}; expected one of m, cm, mm, in")]
pub struct ParseLengthUnitError {
    /// The text given.
    pub given: String,
}

impl FromStr for LengthUnit {
    type Err = ParseLengthUnitError;

    /// Parses `m`, `cm`, `mm`, `in` (and the spelled-out names, in either spelling).
    fn from_str(s: &str) -> Result<Self, Self::Err> {
        match s.trim().to_ascii_lowercase().as_str() {
            "m" | "metre" | "meter" | "metres" | "meters" => Ok(Self::Metre),
            "cm" | "centimetre" | "centimeter" | "centimetres" | "centimeters" => Ok(Self::Centimetre),
            "mm" | "millimetre" | "millimeter" | "millimetres" | "millimeters" => Ok(Self::Millimetre),
            "in" | "inch" | "inches" => Ok(Self::Inch),
            _ => Err(ParseLengthUnitError { given: s.to_owned() }),
        }
    }
}

/// An axis-aligned bounding box.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct Aabb {
    /// Smallest coordinates.
    pub min: Point3<f64>,
    /// Largest coordinates.
    pub max: Point3<f64>,
}

impl Aabb {
    /// The box of a set of points; `None` when there are none.
    pub fn from_points<'a>(points: impl IntoIterator<Item = &'a Point3<f64>>) -> Option<Self> {
        let mut points = points.into_iter();
        let first = *points.next()?;
        Some(points.fold(Self { min: first, max: first }, |b, p| Self {
            min: b.min.inf(p),
            max: b.max.sup(p),
        }))
    }

    /// Size along x, y, z (m).
    pub fn extents(&self) -> Vector3<f64> {
        self.max - self.min
    }

    /// The centre of the box.
    pub fn center(&self) -> Point3<f64> {
        nalgebra::center(&self.min, &self.max)
    }

    /// The smallest box holding both.
    pub fn union(&self, other: &Aabb) -> Aabb {
        Aabb {
            min: self.min.inf(&other.min),
            max: self.max.sup(&other.max),
        }
    }
}

/// Mass, centre of mass and inertia of a solid mesh at uniform density.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct MassProperties {
    /// Mass (kg).
    pub mass_kg: f64,
    /// Centre of mass, in the mesh frame.
    pub center_of_mass: Point3<f64>,
    /// Inertia tensor about the centre of mass, in the mesh frame's axes (kg·m²).
    pub inertia_kg_m2: Matrix3<f64>,
}

impl MassProperties {
    /// Zero mass (the identity of [`MassProperties::combine`]).
    pub fn zero() -> Self {
        Self {
            mass_kg: 0.0,
            center_of_mass: Point3::origin(),
            inertia_kg_m2: Matrix3::zeros(),
        }
    }

    /// The same body seen from a parent frame: `parent_from_body` moves the centre of mass and
    /// rotates the inertia tensor.
    pub fn transformed(&self, parent_from_body: &Pose) -> Self {
        let r = parent_from_body.rotation_matrix();
        Self {
            mass_kg: self.mass_kg,
            center_of_mass: parent_from_body.transform_point(&self.center_of_mass),
            inertia_kg_m2: r * self.inertia_kg_m2 * r.transpose(),
        }
    }

    /// Mass properties of two bodies taken together (parallel-axis theorem); both must be
    /// expressed in the same frame.
    pub fn combine(&self, other: &MassProperties) -> Self {
        let mass = self.mass_kg + other.mass_kg;
        if mass <= 0.0 {
            return Self::zero();
        }
        let com = Point3::from(
            (self.center_of_mass.coords * self.mass_kg + other.center_of_mass.coords * other.mass_kg) / mass,
        );
        let shifted = |m: &MassProperties| {
            let d = m.center_of_mass - com;
            m.inertia_kg_m2 + m.mass_kg * (Matrix3::identity() * d.norm_squared() - d * d.transpose())
        };
        Self {
            mass_kg: mass,
            center_of_mass: com,
            inertia_kg_m2: shifted(self) + shifted(other),
        }
    }
}

/// Edge statistics of a mesh, from which closedness and orientation follow.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub struct Topology {
    /// Distinct undirected edges.
    pub edges: usize,
    /// Edges used by exactly one triangle (holes in the surface).
    pub boundary_edges: usize,
    /// Edges used by more than two triangles.
    pub non_manifold_edges: usize,
    /// Edges of two triangles that traverse them in the same direction (flipped neighbours).
    pub misoriented_edges: usize,
    /// Edges not traversed equally often in each direction, whatever their triangle count. With
    /// none, the surface is a closed cycle that encloses a volume (the divergence theorem holds)
    /// even where closed parts touch and share edges after welding.
    pub unbalanced_edges: usize,
}

/// An indexed triangle mesh in metres, triangles wound counter-clockwise seen from outside.
#[derive(Debug, Clone, Default, PartialEq)]
pub struct TriMesh {
    /// Vertex positions (m), in the mesh's own frame.
    pub vertices: Vec<Point3<f64>>,
    /// Triangles as indices into `vertices`, counter-clockwise seen from outside.
    pub triangles: Vec<[u32; 3]>,
}

/// Crease angle of the shared shading normals (degrees): faces meeting at more than this stay sharp.
pub const CREASE_ANGLE_DEG: f64 = 40.0;

impl TriMesh {
    /// Shading normals for the three corners of every triangle (`None` for a triangle with an
    /// index out of range): each corner's normal is the mean of the normals of the triangles
    /// around its vertex that meet its own within `crease_deg`, weighted by their angle at the
    /// vertex (so how a quad was split does not tilt it). Curved surfaces look smooth, edges
    /// stay sharp; a zero-area triangle gets its neighbours' normal or zero.
    pub fn corner_normals(&self, crease_deg: f64) -> Vec<Option<[Vector3<f64>; 3]>> {
        let unit: Vec<Vector3<f64>> = (0..self.triangles.len())
            .map(|i| {
                self.triangle(i)
                    .and_then(|[a, b, c]| (b - a).cross(&(c - a)).try_normalize(0.0))
                    .unwrap_or_else(Vector3::zeros)
            })
            .collect();
        // For each vertex: (triangle, that triangle's angle at the vertex).
        let mut around: Vec<Vec<(usize, f64)>> = vec![Vec::new(); self.vertices.len()];
        for (f, triangle) in self.triangles.iter().enumerate() {
            let Some(points) = self.triangle(f) else {
                continue;
            };
            for k in 0..3 {
                let (p, next, prev) = (points[k], points[(k + 1) % 3], points[(k + 2) % 3]);
                let angle = (next - p).angle(&(prev - p));
                if let Some(list) = around.get_mut(triangle[k] as usize)
                    && angle.is_finite()
                {
                    list.push((f, angle));
                }
            }
        }
        let crease_cos = crease_deg.to_radians().cos();
        self.triangles
            .iter()
            .enumerate()
            .map(|(f, triangle)| {
                self.triangle(f)?;
                let own = unit[f];
                Some(triangle.map(|v| {
                    let mut sum = Vector3::zeros();
                    for &(g, angle) in around.get(v as usize).map(Vec::as_slice).unwrap_or_default() {
                        if let Some(u) = unit.get(g)
                            && u.dot(&own) >= crease_cos
                        {
                            sum += u * angle;
                        }
                    }
                    sum.try_normalize(0.0).unwrap_or(own)
                }))
            })
            .collect()
    }

    /// A mesh from its buffers, unchecked (see [`TriMesh::validate`]).
    pub fn new(vertices: Vec<Point3<f64>>, triangles: Vec<[u32; 3]>) -> Self {
        Self { vertices, triangles }
    }

    /// True when there are no triangles.
    pub fn is_empty(&self) -> bool {
        self.triangles.is_empty()
    }

    /// The three corners of triangle `index`, `None` when the index or one of its vertex
    /// indices is out of range.
    pub fn triangle(&self, index: usize) -> Option<[Point3<f64>; 3]> {
        let t = self.triangles.get(index)?;
        Some([
            *self.vertices.get(t[0] as usize)?,
            *self.vertices.get(t[1] as usize)?,
            *self.vertices.get(t[2] as usize)?,
        ])
    }

    /// Iterates over the corners of every triangle whose indices are in range.
    pub fn triangle_corners(&self) -> impl Iterator<Item = [Point3<f64>; 3]> + '_ {
        (0..self.triangles.len()).filter_map(|i| self.triangle(i))
    }

    /// Checks that the mesh is usable: it has triangles, every index is in range and every
    /// vertex is finite. `origin` names the mesh in the error (a file path, a part name).
    pub fn validate_as(&self, origin: &str) -> Result<(), MeshError> {
        if self.triangles.is_empty() {
            return Err(MeshError::Empty {
                origin: origin.to_owned(),
            });
        }
        if let Some((index, v)) = self
            .vertices
            .iter()
            .enumerate()
            .find(|(_, v)| !v.coords.iter().all(|c| c.is_finite()))
        {
            return Err(MeshError::NonFiniteVertex {
                origin: origin.to_owned(),
                index,
                value: [v.x, v.y, v.z],
            });
        }
        let n = self.vertices.len();
        for (triangle, t) in self.triangles.iter().enumerate() {
            if let Some(&index) = t.iter().find(|&&i| i as usize >= n) {
                return Err(MeshError::IndexOutOfRange {
                    origin: origin.to_owned(),
                    triangle,
                    index: i64::from(index),
                    vertex_count: n,
                });
            }
        }
        Ok(())
    }

    /// [`TriMesh::validate_as`] for an in-memory mesh.
    pub fn validate(&self) -> Result<(), MeshError> {
        self.validate_as("in-memory mesh")
    }

    /// The mesh with every vertex mapped by `parent_from_mesh` (a rigid map keeps the winding).
    pub fn transformed(&self, parent_from_mesh: &Pose) -> TriMesh {
        TriMesh {
            vertices: self
                .vertices
                .iter()
                .map(|v| parent_from_mesh.transform_point(v))
                .collect(),
            triangles: self.triangles.clone(),
        }
    }

    /// Maps every vertex by `parent_from_mesh`, in place.
    pub fn transform(&mut self, parent_from_mesh: &Pose) {
        for v in &mut self.vertices {
            *v = parent_from_mesh.transform_point(v);
        }
    }

    /// The mesh scaled per axis about the origin. A mirroring scale (odd number of negative
    /// factors) reverses the winding so that normals stay outward.
    pub fn scaled(&self, scale: [f64; 3]) -> TriMesh {
        let mut out = TriMesh {
            vertices: self
                .vertices
                .iter()
                .map(|v| Point3::new(v.x * scale[0], v.y * scale[1], v.z * scale[2]))
                .collect(),
            triangles: self.triangles.clone(),
        };
        if scale[0] * scale[1] * scale[2] < 0.0 {
            out.flip_winding();
        }
        out
    }

    /// Reverses every triangle (turns outward normals inward and back).
    pub fn flip_winding(&mut self) {
        for t in &mut self.triangles {
            t.swap(1, 2);
        }
    }

    /// Appends another mesh's vertices and triangles (its indices shifted).
    pub fn append(&mut self, other: &TriMesh) {
        let offset = self.vertices.len() as u32;
        self.vertices.extend_from_slice(&other.vertices);
        self.triangles.extend(
            other
                .triangles
                .iter()
                .map(|t| [t[0] + offset, t[1] + offset, t[2] + offset]),
        );
    }

    /// One mesh holding all of the given meshes.
    pub fn merged<'a>(meshes: impl IntoIterator<Item = &'a TriMesh>) -> TriMesh {
        let mut out = TriMesh::default();
        for m in meshes {
            out.append(m);
        }
        out
    }

    /// The axis-aligned bounding box of the vertices; `None` for a mesh without vertices.
    pub fn bounds(&self) -> Option<Aabb> {
        Aabb::from_points(&self.vertices)
    }

    /// Unit normal of each triangle (right-hand rule); zero for degenerate triangles.
    pub fn face_normals(&self) -> Vec<Vector3<f64>> {
        (0..self.triangles.len())
            .map(|i| {
                self.triangle(i)
                    .map(|[a, b, c]| {
                        (b - a)
                            .cross(&(c - a))
                            .try_normalize(0.0)
                            .unwrap_or_else(Vector3::zeros)
                    })
                    .unwrap_or_else(Vector3::zeros)
            })
            .collect()
    }

    /// Unit normal at each vertex: the area-weighted mean of the normals of the triangles that
    /// use it (zero for unused vertices). Sharp edges are averaged; use
    /// [`TriMesh::face_normals`] for flat shading.
    pub fn vertex_normals(&self) -> Vec<Vector3<f64>> {
        let mut normals = vec![Vector3::zeros(); self.vertices.len()];
        for (i, t) in self.triangles.iter().enumerate() {
            if let Some([a, b, c]) = self.triangle(i) {
                let n = (b - a).cross(&(c - a));
                for &k in t {
                    normals[k as usize] += n;
                }
            }
        }
        normals
            .into_iter()
            .map(|n| n.try_normalize(0.0).unwrap_or_else(Vector3::zeros))
            .collect()
    }

    /// Total area of the triangles (m²).
    pub fn surface_area(&self) -> f64 {
        self.triangle_corners()
            .map(|[a, b, c]| 0.5 * (b - a).cross(&(c - a)).norm())
            .sum()
    }

    /// A reference point near the mesh, subtracted before summing tetrahedra so that volume
    /// integrals of a mesh far from its origin do not lose precision.
    fn reference_point(&self) -> Point3<f64> {
        self.bounds().map(|b| b.center()).unwrap_or_else(Point3::origin)
    }

    /// Volume enclosed (m³) by the divergence theorem: positive for a closed mesh with outward
    /// normals, negative when it is inside out; meaningless for open meshes.
    pub fn signed_volume(&self) -> f64 {
        let r = self.reference_point();
        self.triangle_corners()
            .map(|[a, b, c]| (a - r).dot(&(b - r).cross(&(c - r))) / 6.0)
            .sum()
    }

    /// Centre of volume of a closed mesh (the centre of mass at uniform density); `None` when the
    /// enclosed volume is (nearly) zero.
    pub fn centroid(&self) -> Option<Point3<f64>> {
        let r = self.reference_point();
        let mut volume = 0.0;
        let mut moment = Vector3::zeros();
        for [a, b, c] in self.triangle_corners() {
            let (a, b, c) = (a - r, b - r, c - r);
            let det = a.dot(&b.cross(&c));
            volume += det / 6.0;
            moment += det / 24.0 * (a + b + c);
        }
        let scale = self.bounds().map(|b| b.extents().norm()).unwrap_or(0.0);
        if volume.is_nan() || volume.abs() <= 1e-12 * scale.powi(3) {
            return None;
        }
        Some(r + moment / volume)
    }

    /// Area-weighted centre of the surface; `None` for a mesh without area.
    pub fn surface_centroid(&self) -> Option<Point3<f64>> {
        let mut area = 0.0;
        let mut sum = Vector3::zeros();
        for [a, b, c] in self.triangle_corners() {
            let w = 0.5 * (b - a).cross(&(c - a)).norm();
            area += w;
            sum += w * (a.coords + b.coords + c.coords) / 3.0;
        }
        (area > 0.0).then(|| Point3::from(sum / area))
    }

    /// Mass, centre of mass and inertia about it of the solid at `density_kg_m3`, by the
    /// divergence theorem over signed tetrahedra; `None` when the enclosed volume is not positive
    /// (open or inside-out meshes).
    pub fn mass_properties(&self, density_kg_m3: f64) -> Option<MassProperties> {
        let r = self.reference_point();
        let mut volume = 0.0;
        let mut moment = Vector3::zeros();
        let mut second = Matrix3::zeros();
        for [a, b, c] in self.triangle_corners() {
            let (a, b, c) = (a - r, b - r, c - r);
            let det = a.dot(&b.cross(&c));
            let s = a + b + c;
            volume += det / 6.0;
            moment += det / 24.0 * s;
            // ∫ x xᵀ dV over the tetrahedron (0, a, b, c).
            second += det / 120.0 * (a * a.transpose() + b * b.transpose() + c * c.transpose() + s * s.transpose());
        }
        let scale = self.bounds().map(|b| b.extents().norm()).unwrap_or(0.0);
        if volume.is_nan() || volume <= 1e-12 * scale.powi(3) {
            return None;
        }
        let com = moment / volume;
        let central = second - volume * com * com.transpose();
        let inertia = density_kg_m3 * (Matrix3::identity() * central.trace() - central);
        Some(MassProperties {
            mass_kg: density_kg_m3 * volume,
            center_of_mass: r + com,
            inertia_kg_m2: inertia,
        })
    }

    /// Largest distance between two vertices (m): the object diameter of BOP's `models_info`,
    /// which normalises the ADD/ADD-S thresholds. Exact for meshes of up to 4096 vertices;
    /// larger meshes are measured on their convex hull's vertices (f32 precision).
    pub fn diameter(&self) -> f64 {
        fn brute(points: &[Point3<f64>]) -> f64 {
            let mut best = 0.0f64;
            for (i, a) in points.iter().enumerate() {
                for b in &points[i + 1..] {
                    best = best.max((a - b).norm_squared());
                }
            }
            best.sqrt()
        }
        if self.vertices.len() <= 4096 {
            return brute(&self.vertices);
        }
        match crate::collision::convert::convex_hull(&self.vertices) {
            Some(hull) => brute(&hull.vertices),
            None => brute(&self.vertices),
        }
    }

    /// Counts of boundary, non-manifold and misoriented edges (edges are vertex-index pairs).
    pub fn topology(&self) -> Topology {
        // Per undirected edge: how many triangles use it, and the balance of directions.
        let mut edges: HashMap<(u32, u32), (u32, i32)> = HashMap::with_capacity(self.triangles.len() * 3 / 2);
        for t in &self.triangles {
            for k in 0..3 {
                let (a, b) = (t[k], t[(k + 1) % 3]);
                let (key, dir) = if a < b { ((a, b), 1) } else { ((b, a), -1) };
                let e = edges.entry(key).or_insert((0, 0));
                e.0 += 1;
                e.1 += dir;
            }
        }
        let mut topo = Topology {
            edges: edges.len(),
            ..Topology::default()
        };
        for &(count, balance) in edges.values() {
            if balance != 0 {
                topo.unbalanced_edges += 1;
            }
            match count {
                1 => topo.boundary_edges += 1,
                2 if balance != 0 => topo.misoriented_edges += 1,
                2 => {}
                _ => topo.non_manifold_edges += 1,
            }
        }
        topo
    }

    /// True when the mesh is watertight: it has triangles and every edge is shared by exactly
    /// two triangles.
    pub fn is_closed(&self) -> bool {
        let t = self.topology();
        !self.triangles.is_empty() && t.boundary_edges == 0 && t.non_manifold_edges == 0
    }

    /// True when the mesh is closed and every edge is traversed once in each direction, so that
    /// all normals point to the same side (outward when [`TriMesh::signed_volume`] is positive).
    pub fn is_closed_and_oriented(&self) -> bool {
        self.is_closed() && self.topology().misoriented_edges == 0
    }

    /// True when the surface is closed in the weaker sense that matters for volumes: every edge
    /// is traversed as often in one direction as in the other (see [`Topology::unbalanced_edges`]).
    /// Holds for [`TriMesh::is_closed_and_oriented`] meshes and for unions of them whose touching
    /// parts share vertices.
    pub fn encloses_volume(&self) -> bool {
        !self.triangles.is_empty() && self.topology().unbalanced_edges == 0
    }

    /// The mesh with vertices closer than `tolerance` (m) merged (a grid hash, so vertices just
    /// across a cell boundary may stay apart when `tolerance` is not much larger than their
    /// distance) and triangles that collapse removed. Loaders that produce one vertex per corner
    /// (STL, unindexed glTF) are welded exactly with `tolerance = 0`.
    pub fn welded(&self, tolerance: f64) -> TriMesh {
        let mut map: HashMap<[i64; 3], u32> = HashMap::with_capacity(self.vertices.len());
        let mut remap = Vec::with_capacity(self.vertices.len());
        let mut vertices = Vec::new();
        for v in &self.vertices {
            let key = if tolerance > 0.0 {
                [
                    (v.x / tolerance).round() as i64,
                    (v.y / tolerance).round() as i64,
                    (v.z / tolerance).round() as i64,
                ]
            } else {
                // `+ 0.0` turns −0.0 into +0.0, so that the two zeros weld.
                [
                    (v.x + 0.0).to_bits() as i64,
                    (v.y + 0.0).to_bits() as i64,
                    (v.z + 0.0).to_bits() as i64,
                ]
            };
            let index = *map.entry(key).or_insert_with(|| {
                vertices.push(*v);
                (vertices.len() - 1) as u32
            });
            remap.push(index);
        }
        let triangles = self
            .triangles
            .iter()
            .filter_map(|t| {
                let m = [
                    *remap.get(t[0] as usize)?,
                    *remap.get(t[1] as usize)?,
                    *remap.get(t[2] as usize)?,
                ];
                (m[0] != m[1] && m[1] != m[2] && m[0] != m[2]).then_some(m)
            })
            .collect();
        TriMesh { vertices, triangles }
    }
}

#[cfg(test)]
#[allow(clippy::unwrap_used, clippy::expect_used, clippy::panic)]
mod tests {
    use super::*;
    use approx::assert_relative_eq;

    fn tetrahedron() -> TriMesh {
        TriMesh::new(
            vec![
                Point3::new(0.0, 0.0, 0.0),
                Point3::new(1.0, 0.0, 0.0),
                Point3::new(0.0, 1.0, 0.0),
                Point3::new(0.0, 0.0, 1.0),
            ],
            vec![[0, 2, 1], [0, 1, 3], [0, 3, 2], [1, 2, 3]],
        )
    }

    #[test]
    fn tetrahedron_volume_centroid_and_closedness() {
        let t = tetrahedron();
        assert!(t.is_closed_and_oriented());
        assert_relative_eq!(t.signed_volume(), 1.0 / 6.0, epsilon = 1e-12);
        let c = t.centroid().unwrap();
        assert_relative_eq!(c, Point3::new(0.25, 0.25, 0.25), epsilon = 1e-12);
        let mut flipped = t.clone();
        flipped.flip_winding();
        assert_relative_eq!(flipped.signed_volume(), -1.0 / 6.0, epsilon = 1e-12);
        assert!(flipped.mass_properties(1.0).is_none());
    }

    #[test]
    fn open_and_misoriented_meshes_are_detected() {
        let mut open = tetrahedron();
        open.triangles.pop();
        assert!(!open.is_closed());
        assert_eq!(open.topology().boundary_edges, 3);
        let mut bad = tetrahedron();
        bad.triangles[3].swap(1, 2);
        assert!(bad.is_closed());
        assert!(!bad.is_closed_and_oriented());
        assert!(!bad.encloses_volume());
        assert!(!open.encloses_volume());
        assert!(!TriMesh::default().is_closed());
    }

    #[test]
    fn validation_names_the_problem() {
        let mut m = tetrahedron();
        m.triangles.push([0, 1, 9]);
        match m.validate_as("part 'blade'") {
            Err(MeshError::IndexOutOfRange {
                origin,
                triangle,
                index,
                vertex_count,
            }) => {
                assert_eq!(
                    (origin.as_str(), triangle, index, vertex_count),
                    ("part 'blade'", 4, 9, 4)
                );
            }
            other => panic!("unexpected {other:?}"),
        }
        let mut m = tetrahedron();
        m.vertices[2].y = f64::NAN;
        let err = m.validate().unwrap_err();
        assert!(matches!(err, MeshError::NonFiniteVertex { index: 2, .. }), "{err}");
        assert!(matches!(TriMesh::default().validate(), Err(MeshError::Empty { .. })));
        assert!(tetrahedron().validate().is_ok());
    }

    #[test]
    fn transform_keeps_volume_and_moves_centroid() {
        let t = tetrahedron();
        let pose = Pose::from_xyz_rpy([1.0, -2.0, 0.5], [0.3, 0.2, -1.0]);
        let moved = t.transformed(&pose);
        assert_relative_eq!(moved.signed_volume(), t.signed_volume(), epsilon = 1e-12);
        assert_relative_eq!(
            moved.centroid().unwrap(),
            pose.transform_point(&t.centroid().unwrap()),
            epsilon = 1e-12
        );
        let mirrored = t.scaled([-2.0, 1.0, 1.0]);
        assert_relative_eq!(mirrored.signed_volume(), 2.0 / 6.0, epsilon = 1e-12);
    }

    #[test]
    fn merge_bounds_area_and_diameter() {
        let a = tetrahedron();
        let b = a.transformed(&Pose::from_translation(3.0, 0.0, 0.0));
        let m = TriMesh::merged([&a, &b]);
        assert_eq!(m.vertices.len(), 8);
        assert!(m.is_closed_and_oriented());
        assert_relative_eq!(m.signed_volume(), 2.0 / 6.0, epsilon = 1e-12);
        let bb = m.bounds().unwrap();
        assert_relative_eq!(bb.extents(), Vector3::new(4.0, 1.0, 1.0), epsilon = 1e-12);
        assert_relative_eq!(m.diameter(), (16.0f64 + 1.0).sqrt(), epsilon = 1e-12);
        assert_relative_eq!(a.surface_area(), 1.5 + 3f64.sqrt() / 2.0, epsilon = 1e-12);
    }

    #[test]
    fn normals_point_outward() {
        let t = tetrahedron();
        let c = t.centroid().unwrap();
        for (i, n) in t.face_normals().iter().enumerate() {
            let [a, b, d] = t.triangle(i).unwrap();
            let mid = Point3::from((a.coords + b.coords + d.coords) / 3.0);
            assert!(n.dot(&(mid - c)) > 0.0);
            assert_relative_eq!(n.norm(), 1.0, epsilon = 1e-12);
        }
        for (v, n) in t.vertices.iter().zip(t.vertex_normals()) {
            assert!(n.dot(&(v - c)) > 0.0);
        }
    }

    #[test]
    fn mass_properties_of_a_unit_cube() {
        let cube = primitives::box_mesh([1.0, 2.0, 3.0])
            .unwrap()
            .transformed(&Pose::from_translation(5.0, 0.0, 0.0));
        let m = cube.mass_properties(10.0).unwrap();
        assert_relative_eq!(m.mass_kg, 60.0, epsilon = 1e-9);
        assert_relative_eq!(m.center_of_mass, Point3::new(5.0, 0.0, 0.0), epsilon = 1e-12);
        // I_xx = m (b² + c²) / 12.
        assert_relative_eq!(m.inertia_kg_m2[(0, 0)], 60.0 * (4.0 + 9.0) / 12.0, epsilon = 1e-9);
        assert_relative_eq!(m.inertia_kg_m2[(1, 1)], 60.0 * (1.0 + 9.0) / 12.0, epsilon = 1e-9);
        assert_relative_eq!(m.inertia_kg_m2[(2, 2)], 60.0 * (1.0 + 4.0) / 12.0, epsilon = 1e-9);
        assert_relative_eq!(m.inertia_kg_m2[(0, 1)], 0.0, epsilon = 1e-9);
        // Splitting the cube in two and recombining gives the same result.
        let half = primitives::box_mesh([1.0, 2.0, 1.5]).unwrap();
        let lo = half
            .transformed(&Pose::from_translation(5.0, 0.0, -0.75))
            .mass_properties(10.0)
            .unwrap();
        let hi = half
            .transformed(&Pose::from_translation(5.0, 0.0, 0.75))
            .mass_properties(10.0)
            .unwrap();
        let both = lo.combine(&hi);
        assert_relative_eq!(both.inertia_kg_m2, m.inertia_kg_m2, epsilon = 1e-9);
        assert_relative_eq!(both.center_of_mass, m.center_of_mass, epsilon = 1e-12);
    }

    #[test]
    fn welding_merges_duplicate_corners() {
        let t = tetrahedron();
        let mut soup = TriMesh::default();
        for [a, b, c] in t.triangle_corners() {
            let n = soup.vertices.len() as u32;
            soup.vertices.extend([a, b, c]);
            soup.triangles.push([n, n + 1, n + 2]);
        }
        assert!(!soup.is_closed());
        let welded = soup.welded(0.0);
        assert_eq!(welded.vertices.len(), 4);
        assert!(welded.is_closed_and_oriented());
        // Two tetrahedra sharing a face, welded: non-manifold, yet still enclosing their volume.
        let t = tetrahedron();
        let pair = TriMesh::merged([&t, &t.scaled([1.0, 1.0, -1.0])]).welded(0.0);
        assert!(!pair.is_closed());
        assert!(pair.encloses_volume());
        assert_relative_eq!(pair.signed_volume(), 2.0 / 6.0, epsilon = 1e-12);
    }

    #[test]
    fn length_units_parse_and_scale() {
        for unit in LengthUnit::ALL {
            assert_eq!(unit.symbol().parse::<LengthUnit>().unwrap(), unit);
            assert_eq!(unit.to_string(), unit.symbol());
            let json = serde_json::to_string(&unit).unwrap();
            assert_eq!(json, format!("\"{}\"", unit.symbol()));
        }
        assert_eq!("Millimeter".parse::<LengthUnit>().unwrap(), LengthUnit::Millimetre);
        assert_relative_eq!(LengthUnit::Inch.metres_per_unit(), 0.0254);
        let err = "furlong".parse::<LengthUnit>().unwrap_err();
        assert!(err.to_string().contains("furlong") && err.to_string().contains("mm"));
    }
}
