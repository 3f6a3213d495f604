//! Reading and writing mesh files.
//!
//! [`load_mesh`] dispatches on the extension: Wavefront OBJ (polygons triangulated), STL (ASCII
//! and binary, corners welded into an indexed mesh), PLY (ASCII and binary, polygons fanned),
//! glTF 2.0 (`.gltf` with external or embedded buffers, and binary `.glb`; every triangle
//! primitive of the default scene with its node transforms applied). Coordinates are scaled
//! from the file's [`LengthUnit`] into metres. A file that cannot be read or parsed is an error
//! naming it, never a panic: parser panics are caught and reported as parse errors.
//!
//! [`write_obj`] and [`write_stl`] (binary) export meshes in metres.

use std::fs;
use std::io::{BufWriter, Cursor, Write};
use std::panic::{AssertUnwindSafe, catch_unwind};
use std::path::{Path, PathBuf};

use nalgebra::{Matrix4, Point3};

use super::{LengthUnit, MeshError, TriMesh};

/// File extensions [`load_mesh`] reads (lower case, without the dot).
pub const SUPPORTED_EXTENSIONS: [&str; 5] = ["obj", "stl", "ply", "glb", "gltf"];

/// The formats behind the extensions.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
enum Format {
    Obj,
    Stl,
    Ply,
    Gltf,
}

impl Format {
    fn name(self) -> &'static str {
        match self {
            Self::Obj => "OBJ",
            Self::Stl => "STL",
            Self::Ply => "PLY",
            Self::Gltf => "glTF",
        }
    }
}

fn extension_of(path: &Path) -> String {
    path.extension()
        .and_then(|e| e.to_str())
        .map(str::to_ascii_lowercase)
        .unwrap_or_default()
}

fn parse_error(path: &Path, format: Format, message: impl std::fmt::Display) -> MeshError {
    MeshError::Parse {
        path: path.to_owned(),
        format: format.name(),
        message: message.to_string(),
    }
}

/// Runs a third-party parser; a panic inside it becomes a parse error naming the file.
fn guarded(
    path: &Path,
    format: Format,
    parse: impl FnOnce() -> Result<TriMesh, MeshError>,
) -> Result<TriMesh, MeshError> {
    catch_unwind(AssertUnwindSafe(parse)).unwrap_or_else(|payload| {
        let what = payload
            .downcast_ref::<&str>()
            .map(|s| s.to_string())
            .or_else(|| payload.downcast_ref::<String>().cloned())
            .unwrap_or_else(|| "unknown reason".into());
        Err(parse_error(path, format, format!("the parser failed ({what})")))
    })
}

/// Loads a triangle mesh from an OBJ, STL, PLY, glTF or GLB file written in `unit`, scaled into
/// metres and validated (non-empty, indices in range, finite vertices).
///
/// ```no_run
/// use p2pt_engine::mesh::{LengthUnit, load_mesh};
/// let mesh = load_mesh("assets/tools/mug.stl", LengthUnit::Millimetre)?;
/// println!("{} triangles, {:.3} m across", mesh.triangles.len(), mesh.diameter());
/// # Ok::<(), p2pt_engine::mesh::MeshError>(())
/// ```
pub fn load_mesh(path: impl AsRef<Path>, unit: LengthUnit) -> Result<TriMesh, MeshError> {
    let path = path.as_ref();
    let extension = extension_of(path);
    let format = match extension.as_str() {
        "obj" => Format::Obj,
        "stl" => Format::Stl,
        "ply" => Format::Ply,
        "glb" | "gltf" => Format::Gltf,
        _ => {
            return Err(MeshError::UnsupportedExtension {
                path: path.to_owned(),
                extension,
            });
        }
    };
    let bytes = fs::read(path).map_err(|source| match source.kind() {
        std::io::ErrorKind::NotFound => MeshError::NotFound { path: path.to_owned() },
        _ => MeshError::Io {
            path: path.to_owned(),
            source,
        },
    })?;
    let mesh = guarded(path, format, || match format {
        Format::Obj => parse_obj(path, &bytes),
        Format::Stl => parse_stl(path, &bytes),
        Format::Ply => parse_ply(path, &bytes),
        Format::Gltf => parse_gltf(path, &bytes),
    })?;
    mesh.validate_as(&path.display().to_string())?;
    let s = unit.metres_per_unit();
    Ok(if s == 1.0 { mesh } else { mesh.scaled([s, s, s]) })
}

/// Converts file indices, reporting the first one that is negative or past the vertices.
fn checked_indices(path: &Path, face: usize, indices: &[i64], vertex_count: usize) -> Result<Vec<u32>, MeshError> {
    indices
        .iter()
        .map(|&i| {
            if i >= 0 && (i as u64) < vertex_count as u64 {
                Ok(i as u32)
            } else {
                Err(MeshError::IndexOutOfRange {
                    origin: path.display().to_string(),
                    triangle: face,
                    index: i,
                    vertex_count,
                })
            }
        })
        .collect()
}

/// Fans a polygon into triangles (`[a, b, c, d]` → `[a, b, c]`, `[a, c, d]`).
fn fan(polygon: &[u32], out: &mut Vec<[u32; 3]>) {
    if let Some((&first, rest)) = polygon.split_first() {
        for w in rest.windows(2) {
            out.push([first, w[0], w[1]]);
        }
    }
}

fn parse_obj(path: &Path, bytes: &[u8]) -> Result<TriMesh, MeshError> {
    let options = tobj::LoadOptions {
        triangulate: true,
        single_index: false,
        ignore_points: true,
        ignore_lines: true,
    };
    let (models, _materials) = tobj::load_obj_buf(&mut Cursor::new(bytes), &options, |_| {
        Err(tobj::LoadError::OpenFileFailed)
    })
    .map_err(|e| parse_error(path, Format::Obj, e))?;
    let mut mesh = TriMesh::default();
    for model in models {
        let m = &model.mesh;
        let part = TriMesh {
            vertices: m
                .positions
                .chunks_exact(3)
                .map(|p| Point3::new(f64::from(p[0]), f64::from(p[1]), f64::from(p[2])))
                .collect(),
            triangles: m.indices.chunks_exact(3).map(|t| [t[0], t[1], t[2]]).collect(),
        };
        part.validate_as(&path.display().to_string()).or_else(|e| match e {
            // A model without faces (points or lines only) contributes nothing.
            MeshError::Empty { .. } => Ok(()),
            other => Err(other),
        })?;
        mesh.append(&part);
    }
    Ok(mesh)
}

fn parse_stl(path: &Path, bytes: &[u8]) -> Result<TriMesh, MeshError> {
    // Some exporters start binary files with "solid" too, which stl_io would take for ASCII:
    // a file whose size matches its binary triangle count is read as binary.
    let binary_size = bytes
        .get(80..84)
        .map(|c| 84 + 50 * u64::from(u32::from_le_bytes([c[0], c[1], c[2], c[3]])));
    let mut data = bytes.to_vec();
    if binary_size == Some(bytes.len() as u64) && data.starts_with(b"solid") {
        data[..5].copy_from_slice(b"SOLID");
    }
    let indexed = stl_io::read_stl(&mut Cursor::new(data)).map_err(|e| parse_error(path, Format::Stl, e))?;
    let vertices: Vec<Point3<f64>> = indexed
        .vertices
        .iter()
        .map(|v| Point3::new(f64::from(v.0[0]), f64::from(v.0[1]), f64::from(v.0[2])))
        .collect();
    let mut triangles = Vec::with_capacity(indexed.faces.len());
    for (face, f) in indexed.faces.iter().enumerate() {
        let idx: Vec<i64> = f.vertices.iter().map(|&i| i as i64).collect();
        let t = checked_indices(path, face, &idx, vertices.len())?;
        triangles.push([t[0], t[1], t[2]]);
    }
    Ok(TriMesh { vertices, triangles })
}

fn ply_scalar(p: &ply_rs_bw::ply::Property) -> Option<f64> {
    use ply_rs_bw::ply::Property as P;
    Some(match *p {
        P::Char(v) => f64::from(v),
        P::UChar(v) => f64::from(v),
        P::Short(v) => f64::from(v),
        P::UShort(v) => f64::from(v),
        P::Int(v) => f64::from(v),
        P::UInt(v) => f64::from(v),
        P::Float(v) => f64::from(v),
        P::Double(v) => v,
        _ => return None,
    })
}

fn ply_index_list(p: &ply_rs_bw::ply::Property) -> Option<Vec<i64>> {
    use ply_rs_bw::ply::Property as P;
    Some(match p {
        P::ListChar(v) => v.iter().map(|&i| i64::from(i)).collect(),
        P::ListUChar(v) => v.iter().map(|&i| i64::from(i)).collect(),
        P::ListShort(v) => v.iter().map(|&i| i64::from(i)).collect(),
        P::ListUShort(v) => v.iter().map(|&i| i64::from(i)).collect(),
        P::ListInt(v) => v.iter().map(|&i| i64::from(i)).collect(),
        P::ListUInt(v) => v.iter().map(|&i| i64::from(i)).collect(),
        _ => return None,
    })
}

fn parse_ply(path: &Path, bytes: &[u8]) -> Result<TriMesh, MeshError> {
    use ply_rs_bw::parser::Parser;
    use ply_rs_bw::ply::DefaultElement;
    let parser = Parser::<DefaultElement>::new();
    let mut reader = Cursor::new(bytes);
    let header = parser
        .read_header(&mut reader)
        .map_err(|e| parse_error(path, Format::Ply, e))?;
    // Every element takes at least one byte: refuse counts that cannot fit before allocating.
    for (name, element) in &header.elements {
        if element.count > bytes.len() {
            return Err(parse_error(
                path,
                Format::Ply,
                format!(
                    "the header declares {} '{name}' elements but the file has {} bytes",
                    element.count,
                    bytes.len()
                ),
            ));
        }
    }
    let payload = parser
        .read_payload(&mut reader, &header)
        .map_err(|e| parse_error(path, Format::Ply, e))?;
    let vertices: Vec<Point3<f64>> = payload
        .get("vertex")
        .map(|vs| {
            vs.iter()
                .enumerate()
                .map(|(i, v)| {
                    let c = |k: &str| v.get(k).and_then(ply_scalar);
                    match (c("x"), c("y"), c("z")) {
                        (Some(x), Some(y), Some(z)) => Ok(Point3::new(x, y, z)),
                        _ => Err(parse_error(
                            path,
                            Format::Ply,
                            format!("vertex {i} has no numeric x, y, z"),
                        )),
                    }
                })
                .collect::<Result<Vec<_>, _>>()
        })
        .transpose()?
        .unwrap_or_default();
    let mut triangles = Vec::new();
    for (face, f) in payload.get("face").into_iter().flatten().enumerate() {
        let list = f
            .get("vertex_indices")
            .or_else(|| f.get("vertex_index"))
            .and_then(ply_index_list)
            .ok_or_else(|| {
                parse_error(
                    path,
                    Format::Ply,
                    format!("face {face} has no integer list 'vertex_indices'"),
                )
            })?;
        let polygon = checked_indices(path, face, &list, vertices.len())?;
        fan(&polygon, &mut triangles);
    }
    Ok(TriMesh { vertices, triangles })
}

fn parse_gltf(path: &Path, bytes: &[u8]) -> Result<TriMesh, MeshError> {
    let err = |e: gltf::Error| parse_error(path, Format::Gltf, e);
    let gltf = gltf::Gltf::from_slice(bytes).map_err(err)?;
    let buffers = gltf::import_buffers(&gltf.document, path.parent(), gltf.blob.clone()).map_err(err)?;
    let mut mesh = TriMesh::default();
    let scene = gltf.document.default_scene().or_else(|| gltf.document.scenes().next());
    match scene {
        Some(scene) => {
            for node in scene.nodes() {
                gltf_node(path, &node, &Matrix4::identity(), &buffers, &mut mesh, 0)?;
            }
        }
        // A file without scenes: its meshes as they are.
        None => {
            for m in gltf.document.meshes() {
                gltf_mesh(path, &m, &Matrix4::identity(), &buffers, &mut mesh)?;
            }
        }
    }
    Ok(mesh)
}

/// Deepest node hierarchy followed (a guard against cyclic files).
const MAX_NODE_DEPTH: usize = 64;

fn gltf_node(
    path: &Path,
    node: &gltf::Node,
    parent: &Matrix4<f64>,
    buffers: &[gltf::buffer::Data],
    out: &mut TriMesh,
    depth: usize,
) -> Result<(), MeshError> {
    if depth > MAX_NODE_DEPTH {
        return Err(parse_error(
            path,
            Format::Gltf,
            format!("node hierarchy deeper than {MAX_NODE_DEPTH} (a cycle?)"),
        ));
    }
    let local = node.transform().matrix();
    let local = Matrix4::from_fn(|r, c| f64::from(local[c][r]));
    let world = parent * local;
    if let Some(m) = node.mesh() {
        gltf_mesh(path, &m, &world, buffers, out)?;
    }
    for child in node.children() {
        gltf_node(path, &child, &world, buffers, out, depth + 1)?;
    }
    Ok(())
}

fn gltf_mesh(
    path: &Path,
    mesh: &gltf::Mesh,
    world: &Matrix4<f64>,
    buffers: &[gltf::buffer::Data],
    out: &mut TriMesh,
) -> Result<(), MeshError> {
    use gltf::mesh::Mode;
    let mirror = world.fixed_view::<3, 3>(0, 0).determinant() < 0.0;
    for primitive in mesh.primitives() {
        let mode = primitive.mode();
        if !matches!(mode, Mode::Triangles | Mode::TriangleStrip | Mode::TriangleFan) {
            continue;
        }
        let reader = primitive.reader(|b| buffers.get(b.index()).map(|d| d.0.as_slice()));
        let Some(positions) = reader.read_positions() else {
            continue;
        };
        let vertices: Vec<Point3<f64>> = positions
            .map(|p| world.transform_point(&Point3::new(f64::from(p[0]), f64::from(p[1]), f64::from(p[2]))))
            .collect();
        let indices: Vec<i64> = match reader.read_indices() {
            Some(i) => i.into_u32().map(i64::from).collect(),
            None => (0..vertices.len() as i64).collect(),
        };
        let indices = checked_indices(path, out.triangles.len(), &indices, vertices.len())?;
        let mut triangles = Vec::new();
        match mode {
            Mode::Triangles => triangles.extend(indices.chunks_exact(3).map(|t| [t[0], t[1], t[2]])),
            Mode::TriangleStrip => {
                for (k, w) in indices.windows(3).enumerate() {
                    triangles.push(if k % 2 == 0 {
                        [w[0], w[1], w[2]]
                    } else {
                        [w[1], w[0], w[2]]
                    });
                }
            }
            _ => fan(&indices, &mut triangles),
        }
        let mut part = TriMesh { vertices, triangles };
        if mirror {
            part.flip_winding();
        }
        out.append(&part);
    }
    Ok(())
}

/// Writes `mesh` as Wavefront OBJ text (metres, 1-based indices) to any writer.
pub fn write_obj_to(mesh: &TriMesh, writer: &mut impl Write) -> std::io::Result<()> {
    let mut w = BufWriter::new(writer);
    writeln!(
        w,
        "# p2pt-engine mesh: {} vertices, {} triangles, metres",
        mesh.vertices.len(),
        mesh.triangles.len()
    )?;
    for v in &mesh.vertices {
        writeln!(w, "v {:e} {:e} {:e}", v.x, v.y, v.z)?;
    }
    for t in &mesh.triangles {
        writeln!(w, "f {} {} {}", t[0] + 1, t[1] + 1, t[2] + 1)?;
    }
    w.flush()
}

/// Writes `mesh` as binary STL (f32 metres, one facet normal per triangle) to any writer.
pub fn write_stl_to(mesh: &TriMesh, writer: &mut impl Write) -> std::io::Result<()> {
    let normals = mesh.face_normals();
    let facets: Vec<stl_io::Triangle> = mesh
        .triangle_corners()
        .zip(normals)
        .map(|(corners, n)| stl_io::Triangle {
            normal: stl_io::Normal::new([n.x as f32, n.y as f32, n.z as f32]),
            vertices: corners.map(|p| stl_io::Vertex::new([p.x as f32, p.y as f32, p.z as f32])),
        })
        .collect();
    stl_io::write_stl(writer, facets.iter())
}

fn write_file(path: &Path, write: impl FnOnce(&mut fs::File) -> std::io::Result<()>) -> Result<(), MeshError> {
    let wrap = |source| MeshError::Write {
        path: PathBuf::from(path),
        source,
    };
    let mut file = fs::File::create(path).map_err(wrap)?;
    write(&mut file).map_err(wrap)
}

/// Writes `mesh` to an OBJ file (metres).
pub fn write_obj(mesh: &TriMesh, path: impl AsRef<Path>) -> Result<(), MeshError> {
    write_file(path.as_ref(), |f| write_obj_to(mesh, f))
}

/// Writes `mesh` to a binary STL file (metres, f32).
pub fn write_stl(mesh: &TriMesh, path: impl AsRef<Path>) -> Result<(), MeshError> {
    write_file(path.as_ref(), |f| write_stl_to(mesh, f))
}

/// Writes `mesh` in the format its extension names (`.obj` or `.stl`).
pub fn write_mesh(mesh: &TriMesh, path: impl AsRef<Path>) -> Result<(), MeshError> {
    let path = path.as_ref();
    match extension_of(path).as_str() {
        "obj" => write_obj(mesh, path),
        "stl" => write_stl(mesh, path),
        other => Err(MeshError::UnsupportedExtension {
            path: path.to_owned(),
            extension: other.to_owned(),
        }),
    }
}

#[cfg(test)]
#[allow(clippy::unwrap_used, clippy::expect_used, clippy::panic)]
mod tests {
    use super::super::primitives;
    use super::*;
    use approx::assert_relative_eq;

    fn sample_mesh() -> TriMesh {
        primitives::capsule(0.01, 0.05, 16, 4).unwrap()
    }

    #[test]
    fn obj_round_trip_is_exact_and_closed() {
        let dir = tempfile::tempdir().unwrap();
        let m = sample_mesh();
        let path = dir.path().join("capsule.obj");
        write_obj(&m, &path).unwrap();
        let back = load_mesh(&path, LengthUnit::Metre).unwrap();
        // tobj renumbers vertices in order of use; the triangles' corners are what must match.
        assert_eq!(back.vertices.len(), m.vertices.len());
        assert_eq!(back.triangles.len(), m.triangles.len());
        for (a, b) in back.triangle_corners().zip(m.triangle_corners()) {
            for k in 0..3 {
                assert!((a[k] - b[k]).norm() < 1e-8, "{:?} vs {:?}", a[k], b[k]); // tobj reads f32
            }
        }
        assert!(back.is_closed_and_oriented());
        let mm = load_mesh(&path, LengthUnit::Millimetre).unwrap();
        assert_relative_eq!(mm.diameter(), m.diameter() * 1e-3, max_relative = 1e-6);
    }

    #[test]
    fn stl_round_trip_welds_corners() {
        let dir = tempfile::tempdir().unwrap();
        let m = sample_mesh();
        let path = dir.path().join("capsule.STL");
        write_mesh(&m, &path).unwrap();
        let back = load_mesh(&path, LengthUnit::Metre).unwrap();
        assert_eq!(back.triangles.len(), m.triangles.len());
        assert_eq!(back.vertices.len(), m.vertices.len());
        assert!(back.is_closed_and_oriented());
        assert_relative_eq!(back.signed_volume(), m.signed_volume(), max_relative = 1e-5);
        // A binary STL whose header starts with "solid" is still read as binary.
        let mut bytes = fs::read(&path).unwrap();
        bytes[..6].copy_from_slice(b"solid ");
        let tricky = dir.path().join("tricky.stl");
        fs::write(&tricky, &bytes).unwrap();
        assert_eq!(
            load_mesh(&tricky, LengthUnit::Metre).unwrap().triangles.len(),
            m.triangles.len()
        );
    }

    #[test]
    fn ascii_stl_in_inches() {
        let dir = tempfile::tempdir().unwrap();
        let path = dir.path().join("tri.stl");
        let text = "solid t\nfacet normal 0 0 1\nouter loop\nvertex 0 0 0\nvertex 1 0 0\nvertex 0 1 0\nendloop\nendfacet\nendsolid t\n";
        fs::write(&path, text).unwrap();
        let m = load_mesh(&path, LengthUnit::Inch).unwrap();
        assert_eq!(m.triangles.len(), 1);
        assert_relative_eq!(m.vertices[1].x, 0.0254, epsilon = 1e-12);
    }

    #[test]
    fn ply_ascii_and_binary() {
        let dir = tempfile::tempdir().unwrap();
        // A unit square pyramid in millimetres: a quad base and four triangles.
        let verts = [
            [0.0, 0.0, 0.0],
            [10.0, 0.0, 0.0],
            [10.0, 10.0, 0.0],
            [0.0, 10.0, 0.0],
            [5.0, 5.0, 10.0],
        ];
        let faces: [&[u32]; 5] = [&[0, 3, 2, 1], &[0, 1, 4], &[1, 2, 4], &[2, 3, 4], &[3, 0, 4]];
        let mut ascii = String::from(
            "ply\nformat ascii 1.0\ncomment pyramid\nelement vertex 5\nproperty float x\nproperty float y\nproperty float z\nelement face 5\nproperty list uchar int vertex_indices\nend_header\n",
        );
        for v in verts {
            ascii += &format!("{} {} {}\n", v[0], v[1], v[2]);
        }
        for f in faces {
            ascii += &format!(
                "{} {}\n",
                f.len(),
                f.iter().map(|i| i.to_string()).collect::<Vec<_>>().join(" ")
            );
        }
        let a = dir.path().join("pyramid.ply");
        fs::write(&a, ascii).unwrap();
        let m = load_mesh(&a, LengthUnit::Millimetre).unwrap();
        assert_eq!(m.triangles.len(), 6);
        assert!(m.is_closed_and_oriented());
        assert_relative_eq!(m.signed_volume(), 0.01 * 0.01 * 0.01 / 3.0, max_relative = 1e-9);

        let mut bin = b"ply\nformat binary_little_endian 1.0\nelement vertex 5\nproperty double x\nproperty double y\nproperty double z\nelement face 5\nproperty list uchar uint vertex_indices\nend_header\n".to_vec();
        for v in verts {
            for c in v {
                bin.extend_from_slice(&(c * 1e-3f64).to_le_bytes());
            }
        }
        for f in faces {
            bin.push(f.len() as u8);
            for i in f {
                bin.extend_from_slice(&i.to_le_bytes());
            }
        }
        let b = dir.path().join("pyramid_bin.ply");
        fs::write(&b, &bin).unwrap();
        let mb = load_mesh(&b, LengthUnit::Metre).unwrap();
        assert_relative_eq!(mb.signed_volume(), m.signed_volume(), max_relative = 1e-9);

        // An index past the vertices is reported with its value.
        let bad = dir.path().join("bad.ply");
        let text = "ply\nformat ascii 1.0\nelement vertex 3\nproperty float x\nproperty float y\nproperty float z\nelement face 1\nproperty list uchar int vertex_indices\nend_header\n0 0 0\n1 0 0\n0 1 0\n3 0 1 7\n";
        fs::write(&bad, text).unwrap();
        match load_mesh(&bad, LengthUnit::Metre) {
            Err(e @ MeshError::IndexOutOfRange { index: 7, .. }) => assert!(e.to_string().contains("bad.ply"), "{e}"),
            other => panic!("unexpected {other:?}"),
        }
    }

    /// A minimal binary glTF: one triangle-list mesh (the unit tetrahedron) under a node that
    /// translates by (1, 2, 3) and a parent node that scales by 2.
    fn tiny_glb() -> Vec<u8> {
        let positions: [[f32; 3]; 4] = [[0.0, 0.0, 0.0], [1.0, 0.0, 0.0], [0.0, 1.0, 0.0], [0.0, 0.0, 1.0]];
        let indices: [u16; 12] = [0, 2, 1, 0, 1, 3, 0, 3, 2, 1, 2, 3];
        let mut bin = Vec::new();
        for p in positions {
            for c in p {
                bin.extend_from_slice(&c.to_le_bytes());
            }
        }
        for i in indices {
            bin.extend_from_slice(&i.to_le_bytes());
        }
        while bin.len() % 4 != 0 {
            bin.push(0);
        }
        let json = format!(
            r#"{{"asset":{{"version":"2.0"}},"scene":0,"scenes":[{{"nodes":[0]}}],
            "nodes":[{{"scale":[2,2,2],"children":[1]}},{{"translation":[1,2,3],"mesh":0}}],
            "meshes":[{{"primitives":[{{"attributes":{{"POSITION":0}},"indices":1,"mode":4}}]}}],
            "buffers":[{{"byteLength":{}}}],
            "bufferViews":[{{"buffer":0,"byteOffset":0,"byteLength":48}},{{"buffer":0,"byteOffset":48,"byteLength":24}}],
            "accessors":[{{"bufferView":0,"componentType":5126,"count":4,"type":"VEC3","min":[0,0,0],"max":[1,1,1]}},
                         {{"bufferView":1,"componentType":5123,"count":12,"type":"SCALAR"}}]}}"#,
            bin.len()
        );
        let mut json = json.into_bytes();
        while json.len() % 4 != 0 {
            json.push(b' ');
        }
        let total = 12 + 8 + json.len() + 8 + bin.len();
        let mut glb = Vec::new();
        glb.extend_from_slice(b"glTF");
        glb.extend_from_slice(&2u32.to_le_bytes());
        glb.extend_from_slice(&(total as u32).to_le_bytes());
        glb.extend_from_slice(&(json.len() as u32).to_le_bytes());
        glb.extend_from_slice(b"JSON");
        glb.extend_from_slice(&json);
        glb.extend_from_slice(&(bin.len() as u32).to_le_bytes());
        glb.extend_from_slice(b"BIN\0");
        glb.extend_from_slice(&bin);
        glb
    }

    #[test]
    fn glb_applies_node_transforms() {
        let dir = tempfile::tempdir().unwrap();
        let path = dir.path().join("tet.glb");
        fs::write(&path, tiny_glb()).unwrap();
        let m = load_mesh(&path, LengthUnit::Centimetre).unwrap();
        assert_eq!(m.triangles.len(), 4);
        assert!(m.is_closed_and_oriented());
        // Scale 2 then cm → m: edge 0.02 m, volume (0.02)³ / 6, origin at 2·(1, 2, 3) cm.
        assert_relative_eq!(m.signed_volume(), 0.02f64.powi(3) / 6.0, max_relative = 1e-6);
        let bb = m.bounds().unwrap();
        assert_relative_eq!(bb.min, Point3::new(0.02, 0.04, 0.06), epsilon = 1e-7);
    }

    #[test]
    fn gltf_with_an_external_buffer() {
        // The same tetrahedron as a .gltf whose buffer lives in a .bin file next to it.
        let glb = tiny_glb();
        let json_len = u32::from_le_bytes([glb[12], glb[13], glb[14], glb[15]]) as usize;
        let json = String::from_utf8(glb[20..20 + json_len].to_vec()).unwrap();
        let bin = &glb[20 + json_len + 8..];
        let json = json.replacen(r#""buffers":[{"#, r#""buffers":[{"uri":"tet.bin","#, 1);
        let dir = tempfile::tempdir().unwrap();
        fs::write(dir.path().join("tet.bin"), bin).unwrap();
        let path = dir.path().join("tet.gltf");
        fs::write(&path, json).unwrap();
        let m = load_mesh(&path, LengthUnit::Metre).unwrap();
        assert_eq!(m.triangles.len(), 4);
        assert_relative_eq!(m.signed_volume(), 8.0 / 6.0, max_relative = 1e-6);
        // Without its buffer the file cannot be read, and the error says which file.
        fs::remove_file(dir.path().join("tet.bin")).unwrap();
        let e = load_mesh(&path, LengthUnit::Metre).unwrap_err();
        assert!(
            matches!(e, MeshError::Parse { .. }) && e.to_string().contains("tet.gltf"),
            "{e}"
        );
    }

    #[test]
    fn errors_name_the_file() {
        let dir = tempfile::tempdir().unwrap();
        let missing = dir.path().join("nope.obj");
        let e = load_mesh(&missing, LengthUnit::Metre).unwrap_err();
        assert!(matches!(e, MeshError::NotFound { .. }));
        assert!(e.to_string().contains("nope.obj"), "{e}");

        let odd = dir.path().join("tool.fbx");
        fs::write(&odd, b"x").unwrap();
        let e = load_mesh(&odd, LengthUnit::Metre).unwrap_err();
        assert!(matches!(e, MeshError::UnsupportedExtension { .. }));
        let text = e.to_string();
        assert!(
            text.contains("tool.fbx") && text.contains("obj") && text.contains("glb") && text.contains("ply"),
            "{text}"
        );

        let garbage: Vec<u8> = (0..997u32).map(|i| (i.wrapping_mul(2654435761) >> 13) as u8).collect();
        for ext in ["stl", "ply", "glb", "gltf", "obj"] {
            let path = dir.path().join(format!("garbage.{ext}"));
            fs::write(&path, &garbage).unwrap();
            let e = load_mesh(&path, LengthUnit::Metre).unwrap_err();
            assert!(
                matches!(e, MeshError::Parse { .. } | MeshError::Empty { .. }),
                "{ext}: unexpected {e:?}"
            );
            assert!(e.to_string().contains(&format!("garbage.{ext}")), "{e}");
        }

        // A GLB cut short, and a PLY whose header promises more than the file holds.
        let glb = tiny_glb();
        let cut = dir.path().join("cut.glb");
        fs::write(&cut, &glb[..glb.len() - 20]).unwrap();
        assert!(matches!(
            load_mesh(&cut, LengthUnit::Metre),
            Err(MeshError::Parse { .. })
        ));
        let liar = dir.path().join("liar.ply");
        fs::write(&liar, "ply\nformat binary_little_endian 1.0\nelement vertex 4000000000\nproperty float x\nproperty float y\nproperty float z\nend_header\n").unwrap();
        assert!(matches!(
            load_mesh(&liar, LengthUnit::Metre),
            Err(MeshError::Parse { .. })
        ));

        // Non-finite vertices are named by index.
        let nan = dir.path().join("nan.obj");
        fs::write(&nan, "v 0 0 0\nv 1 0 0\nv nan 1 0\nf 1 2 3\n").unwrap();
        match load_mesh(&nan, LengthUnit::Metre) {
            Err(e @ MeshError::NonFiniteVertex { index: 2, .. }) => assert!(e.to_string().contains("nan.obj")),
            other => panic!("unexpected {other:?}"),
        }
        let empty = dir.path().join("empty.obj");
        fs::write(&empty, "# nothing\n").unwrap();
        assert!(matches!(
            load_mesh(&empty, LengthUnit::Metre),
            Err(MeshError::Empty { .. })
        ));
        assert!(matches!(
            write_mesh(&sample_mesh(), dir.path().join("x.ply")),
            Err(MeshError::UnsupportedExtension { .. })
        ));
    }
}
