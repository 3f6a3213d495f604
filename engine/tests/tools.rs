//! The built-in tool library against physical and geometric expectations, and user meshes
//! loaded as tools. Each check names the tool it fails on.

#![allow(clippy::unwrap_used, clippy::expect_used, clippy::panic)]

use std::f64::consts::PI;

use nalgebra::{Point3, Vector2, Vector3};
use p2pt_engine::collision::convert::{
    point_from_parry, point_to_parry, pose_from_parry, trimesh_to_parry, vector_from_parry, vector_to_parry,
};
use p2pt_engine::external::parry3d::query::Ray;
use p2pt_engine::external::parry3d::shape::SharedShape;
use p2pt_engine::mesh::{LengthUnit, MeshError, TriMesh, write_stl};
use p2pt_engine::pose::Pose;
use p2pt_engine::symmetry::{Symmetry, SymmetryKind};
use p2pt_engine::tool::{
    CollisionApproximation, MAX_GRASP_WIDTH_M, MassSpec, MeshToolOptions, PartRole, Tool, ToolCategory, ToolError,
    ToolLibrary,
};

fn library() -> ToolLibrary {
    ToolLibrary::try_builtin().expect("the built-in library builds")
}

/// Per category: plausible extents along the tool frame's x, y, z (m) and mass (kg), as
/// `(min, max)` ranges. The axes are fixed by the frame convention, so a tool built along the
/// wrong axis fails here too.
fn expected(category: ToolCategory) -> ([(f64, f64); 3], (f64, f64)) {
    use ToolCategory::*;
    match category {
        Spoon => ([(0.16, 0.21), (0.03, 0.05), (0.008, 0.02)], (0.03, 0.08)),
        Knife => ([(0.20, 0.26), (0.010, 0.025), (0.015, 0.03)], (0.04, 0.12)),
        Roller => ([(0.35, 0.50), (0.04, 0.07), (0.04, 0.07)], (0.25, 0.8)),
        Spatula => ([(0.25, 0.35), (0.06, 0.10), (0.02, 0.05)], (0.06, 0.25)),
        Hammer => ([(0.28, 0.38), (0.02, 0.04), (0.10, 0.16)], (0.45, 0.8)),
        Brush => ([(0.20, 0.35), (0.04, 0.07), (0.04, 0.08)], (0.12, 0.4)),
        Cup => ([(0.09, 0.13), (0.07, 0.10), (0.08, 0.12)], (0.2, 0.45)),
        Screwdriver => ([(0.17, 0.25), (0.02, 0.04), (0.02, 0.04)], (0.05, 0.2)),
        Plate => ([(0.22, 0.30), (0.22, 0.30), (0.015, 0.04)], (0.35, 0.9)),
        Glue => ([(0.08, 0.13), (0.02, 0.035), (0.02, 0.035)], (0.03, 0.1)),
        Soap => ([(0.07, 0.10), (0.045, 0.07), (0.015, 0.035)], (0.08, 0.2)),
        Fork => ([(0.17, 0.21), (0.02, 0.03), (0.01, 0.03)], (0.03, 0.08)),
        Ladle => ([(0.28, 0.38), (0.07, 0.11), (0.08, 0.14)], (0.12, 0.35)),
        Whisk => ([(0.24, 0.32), (0.05, 0.08), (0.05, 0.08)], (0.05, 0.2)),
        Scissors => ([(0.17, 0.23), (0.008, 0.02), (0.05, 0.08)], (0.05, 0.15)),
        Wrench => ([(0.15, 0.20), (0.02, 0.04), (0.004, 0.008)], (0.05, 0.15)),
        Bottle => ([(0.06, 0.07), (0.06, 0.07), (0.19, 0.23)], (0.45, 0.6)),
    }
}

fn origin_of(pose: &Pose) -> Point3<f64> {
    pose.transform_point(&Point3::origin())
}

fn axis_of(pose: &Pose, axis: Vector3<f64>) -> Vector3<f64> {
    pose.transform_vector(&axis)
}

/// Distance from `p` to the surface of a parry triangle mesh.
fn surface_distance(shape: &SharedShape, p: &Point3<f64>) -> f64 {
    let projection = shape.project_local_point(point_to_parry(p), false);
    (point_from_parry(&projection.point) - p).norm()
}

/// Distance along `dir` from `origin` to the first crossing of a parry triangle mesh.
fn ray_distance(shape: &SharedShape, origin: &Point3<f64>, dir: &Vector3<f64>) -> Option<f64> {
    let ray = Ray::new(point_to_parry(origin), vector_to_parry(dir));
    shape.cast_local_ray(&ray, 10.0, false).map(f64::from)
}

/// Convex hull of 2-D points (monotone chain), counter-clockwise.
fn hull_2d(mut points: Vec<Vector2<f64>>) -> Vec<Vector2<f64>> {
    points.sort_by(|a, b| a.x.total_cmp(&b.x).then(a.y.total_cmp(&b.y)));
    let turn = |o: &Vector2<f64>, a: &Vector2<f64>, b: &Vector2<f64>| (a - o).perp(&(b - o));
    let mut hull: Vec<Vector2<f64>> = Vec::new();
    for pass in 0..2 {
        let start = hull.len();
        let iter: Box<dyn Iterator<Item = &Vector2<f64>>> = if pass == 0 {
            Box::new(points.iter())
        } else {
            Box::new(points.iter().rev())
        };
        for p in iter {
            while hull.len() >= start + 2 && turn(&hull[hull.len() - 2], &hull[hull.len() - 1], p) <= 0.0 {
                hull.pop();
            }
            hull.push(*p);
        }
        hull.pop();
    }
    hull
}

fn polygon_area(polygon: &[Vector2<f64>]) -> f64 {
    (0..polygon.len())
        .map(|i| polygon[i].perp(&polygon[(i + 1) % polygon.len()]))
        .sum::<f64>()
        / 2.0
}

/// Distance from `q` to the boundary of a convex counter-clockwise polygon, positive inside.
fn inside_margin(polygon: &[Vector2<f64>], q: &Vector2<f64>) -> f64 {
    (0..polygon.len())
        .map(|i| {
            let (a, b) = (polygon[i], polygon[(i + 1) % polygon.len()]);
            (b - a).perp(&(q - a)) / (b - a).norm()
        })
        .fold(f64::INFINITY, f64::min)
}

/// Whether `p` lies in one of the convex pieces of a compound, by the pieces' face planes.
fn inside_compound(shape: &SharedShape, p: &Point3<f64>) -> bool {
    let compound = shape.as_compound().expect("built-in shapes are compounds");
    compound.shapes().iter().any(|(pose, piece)| {
        let local = pose_from_parry(pose).inverse().transform_point(p);
        let poly = piece.as_convex_polyhedron().expect("pieces are convex polyhedra");
        poly.faces().iter().all(|f| {
            let corner = poly.points()[poly.vertices_adj_to_face()[f.first_vertex_or_edge as usize] as usize];
            vector_from_parry(&f.normal).dot(&(local - point_from_parry(&corner))) <= 1e-6
        })
    })
}

#[test]
fn library_holds_each_of_the_17_categories_once() {
    let lib = library();
    assert_eq!(lib.len(), 17);
    assert_eq!(
        ToolLibrary::builtin().len(),
        17,
        "the infallible constructor leaves nothing out"
    );
    for category in ToolCategory::ALL {
        let tools: Vec<_> = lib.iter().filter(|t| t.category == category).collect();
        assert_eq!(tools.len(), 1, "{category}");
        assert_eq!(lib.get(category).map(|t| t.name.as_str()), Some(tools[0].name.as_str()));
        assert!(lib.get_by_name(&tools[0].name).is_some());
    }
    let mut names: Vec<_> = lib.iter().map(|t| t.name.clone()).collect();
    names.sort();
    names.dedup();
    assert_eq!(names.len(), 17, "names are unique");
}

#[test]
fn meshes_are_closed_finite_and_outward() {
    for tool in &library() {
        tool.mesh.validate().unwrap_or_else(|e| panic!("{}: {e}", tool.name));
        assert!(
            tool.mesh.is_closed_and_oriented(),
            "{}: {:?}",
            tool.name,
            tool.mesh.topology()
        );
        assert!(tool.mesh.signed_volume() > 0.0, "{}", tool.name);
        for part in &tool.parts {
            assert!(part.mesh.is_closed_and_oriented(), "{} / {}", tool.name, part.name);
            assert!(part.volume_m3() > 0.0, "{} / {}", tool.name, part.name);
        }
        // A few thousand triangles is plenty for rendering and tracking.
        assert!(
            tool.mesh.triangles.len() < 20_000,
            "{}: {} triangles",
            tool.name,
            tool.mesh.triangles.len()
        );
    }
}

#[test]
fn dimensions_and_masses_are_plausible_per_category() {
    for tool in &library() {
        let (extents, mass) = expected(tool.category);
        let size = tool.mesh.bounds().unwrap().extents();
        for (k, (lo, hi)) in extents.iter().enumerate() {
            assert!(
                size[k] >= *lo && size[k] <= *hi,
                "{}: extent along {} is {:.4} m, expected {lo}..{hi}",
                tool.name,
                ["x", "y", "z"][k],
                size[k]
            );
        }
        assert!(
            tool.mass_kg >= mass.0 && tool.mass_kg <= mass.1,
            "{}: {:.3} kg, expected {}..{}",
            tool.name,
            tool.mass_kg,
            mass.0,
            mass.1
        );
        // The mass is the sum of density × volume over the parts.
        let sum: f64 = tool
            .parts
            .iter()
            .map(|p| p.material.density_kg_m3 * p.volume_m3())
            .sum();
        assert!((sum - tool.mass_kg).abs() < 1e-9, "{}", tool.name);
        assert!(
            tool.diameter() >= size.max() && tool.diameter() <= size.norm() + 1e-12,
            "{}",
            tool.name
        );
    }
}

#[test]
fn mass_properties_are_physical() {
    for tool in &library() {
        let bb = tool.mesh.bounds().unwrap();
        let c = tool.center_of_mass_in_tool;
        assert!(
            (0..3).all(|k| c[k] >= bb.min[k] && c[k] <= bb.max[k]),
            "{}: centre of mass {c:?} outside its box",
            tool.name
        );
        let inertia = tool.inertia_kg_m2;
        assert!((inertia - inertia.transpose()).norm() < 1e-12, "{}", tool.name);
        let eig = inertia.symmetric_eigen().eigenvalues;
        assert!(
            eig.iter().all(|&v| v > 0.0),
            "{}: inertia eigenvalues {eig:?}",
            tool.name
        );
        // Triangle inequality of principal moments.
        let mut e = [eig[0], eig[1], eig[2]];
        e.sort_by(f64::total_cmp);
        assert!(e[0] + e[1] >= e[2] * (1.0 - 1e-9), "{}", tool.name);
        // Bounded by a point mass at the far corner of the box.
        assert!(e[2] <= tool.mass_kg * bb.extents().norm_squared(), "{}", tool.name);
    }
}

#[test]
fn grasp_frames_are_centred_on_a_handle_and_fit_the_gripper() {
    for tool in &library() {
        let handles: Vec<TriMesh> = tool.handle_parts().map(|p| p.mesh_in_tool()).collect();
        assert!(!handles.is_empty(), "{} has no handle part", tool.name);
        let handle = trimesh_to_parry(&TriMesh::merged(handles.iter())).unwrap();
        let g = &tool.tool_from_grasp;
        let o = origin_of(g);
        let dist = |axis: Vector3<f64>| {
            let d = axis_of(g, axis);
            // Start 0.1 mm off the exact axis, so that rays do not run through mesh vertices and
            // edges (a lathe's pole, a vertex column), where f32 ray casts may slip through.
            let skew = axis_of(
                g,
                Vector3::new(axis.z + axis.y, axis.x + 0.7 * axis.z, 0.7 * axis.x + 0.7 * axis.y),
            ) * 1e-4;
            let start = o + skew;
            let plus = ray_distance(&handle, &start, &d)
                .unwrap_or_else(|| panic!("{}: no handle along +{axis:?} of the grasp", tool.name));
            let minus = ray_distance(&handle, &start, &-d)
                .unwrap_or_else(|| panic!("{}: no handle along -{axis:?} of the grasp", tool.name));
            (plus, minus)
        };
        // Closing direction: the fingers meet the handle symmetrically, at the declared width.
        let (y_plus, y_minus) = dist(Vector3::y());
        assert!(
            (y_plus - y_minus).abs() < 0.003,
            "{}: off-centre across the fingers by {:.4} m",
            tool.name,
            y_plus - y_minus
        );
        assert!(
            (y_plus + y_minus - tool.grasp_width_m).abs() < 0.001,
            "{}: width {:.4} vs {:.4}",
            tool.name,
            y_plus + y_minus,
            tool.grasp_width_m
        );
        assert!(
            tool.grasp_width_m > 0.002 && tool.grasp_width_m < MAX_GRASP_WIDTH_M,
            "{}: {}",
            tool.name,
            tool.grasp_width_m
        );
        // Approach direction: the centre is on the handle's axis, not on its skin.
        let (z_plus, z_minus) = dist(Vector3::z());
        assert!(
            (z_plus - z_minus).abs() < 0.003,
            "{}: off the handle axis by {:.4} m along the approach",
            tool.name,
            z_plus - z_minus
        );
        // Handle axis: the handle runs on both sides of the grasp, room for the finger pads.
        let (x_plus, x_minus) = dist(Vector3::x());
        assert!(
            x_plus > 0.008 && x_minus > 0.008,
            "{}: handle ends {x_plus:.4} / {x_minus:.4} m from the grasp",
            tool.name
        );
        assert!(
            tool.mesh.contains_point(&o),
            "{}: grasp centre outside the tool",
            tool.name
        );
    }
}

#[test]
fn grasps_approach_the_tool_as_it_rests() {
    for tool in &library() {
        let approach = axis_of(&tool.tool_from_grasp, Vector3::z());
        let handle_axis = axis_of(&tool.tool_from_grasp, Vector3::x());
        assert!(approach.dot(&handle_axis).abs() < 1e-12);
        // The frame's axes in the tool frame, per the documented convention.
        let (z, x) = match tool.category {
            ToolCategory::Knife | ToolCategory::Hammer | ToolCategory::Scissors => (-Vector3::y(), Vector3::x()),
            ToolCategory::Cup | ToolCategory::Bottle => (-Vector3::x(), Vector3::z()),
            ToolCategory::Plate => (-Vector3::x(), Vector3::y()),
            _ => (-Vector3::z(), Vector3::x()),
        };
        assert!(
            (approach - z).norm() < 1e-9 && (handle_axis - x).norm() < 1e-9,
            "{}",
            tool.name
        );
        // In the rest pose: from above, or sideways for what stands upright.
        let down = tool.table_from_tool_rest.transform_vector(&approach).z;
        match tool.category {
            ToolCategory::Cup | ToolCategory::Bottle | ToolCategory::Glue | ToolCategory::Plate => {
                assert!(down.abs() < 1e-6, "{}: approach {down:.3} off horizontal", tool.name)
            }
            _ => assert!(
                down < -(30f64).to_radians().cos(),
                "{}: approach not from above ({down:.3})",
                tool.name
            ),
        }
    }
}

#[test]
fn functional_frames_lie_on_the_surface_and_face_out() {
    for tool in &library() {
        let surface = trimesh_to_parry(&tool.mesh).unwrap();
        let f = &tool.tool_from_function;
        let o = origin_of(f);
        let d = surface_distance(&surface, &o);
        assert!(
            d <= 0.005,
            "{}: functional origin {:.4} m from the surface",
            tool.name,
            d
        );
        let out = o + 0.01 * axis_of(f, Vector3::z());
        assert!(
            !tool.mesh.contains_point(&out),
            "{}: the functional z axis points into the tool",
            tool.name
        );
        assert!(!tool.functional_name.is_empty());
        // The functional frame is on the working end: further along x than the grasp, or on a
        // working part (vessels, plate, soap).
        let on_working_part = tool
            .parts
            .iter()
            .filter(|p| p.role == PartRole::Working)
            .any(|p| surface_distance(&trimesh_to_parry(&p.mesh_in_tool()).unwrap(), &o) <= 0.005);
        assert!(
            on_working_part || matches!(tool.category, ToolCategory::Plate | ToolCategory::Soap),
            "{}",
            tool.name
        );
    }
}

#[test]
fn rest_poses_touch_the_table_and_are_stable() {
    for tool in &library() {
        let rest = &tool.table_from_tool_rest;
        let placed = tool.mesh.transformed(rest);
        let min_z = placed.vertices.iter().map(|v| v.z).fold(f64::INFINITY, f64::min);
        assert!(min_z.abs() <= 1e-9, "{}: lowest point at z = {min_z:e}", tool.name);
        let com = rest.transform_point(&tool.center_of_mass_in_tool);
        assert!(com.z > 0.0, "{}", tool.name);
        assert!(
            com.x.abs() < 1e-9 && com.y.abs() < 1e-9,
            "{}: centre of mass not over the origin",
            tool.name
        );
        let contacts: Vec<Vector2<f64>> = placed
            .vertices
            .iter()
            .filter(|v| v.z < 1e-6)
            .map(|v| v.xy().coords)
            .collect();
        let support = hull_2d(contacts);
        assert!(
            support.len() >= 3 && polygon_area(&support) > 1e-8,
            "{}: no support polygon",
            tool.name
        );
        let margin = inside_margin(&support, &com.xy().coords);
        assert!(
            margin > 0.0,
            "{}: centre of mass {margin:.4} m outside the support polygon",
            tool.name
        );
    }
}

#[test]
fn rest_poses_lie_on_the_preferred_side() {
    let lib = library();
    // The world direction the tool's own axis should point to when resting.
    let up = |c: ToolCategory| -> (Vector3<f64>, Vector3<f64>) {
        use ToolCategory::*;
        match c {
            Knife | Hammer | Scissors => (Vector3::y(), Vector3::z()),
            Glue => (Vector3::x(), Vector3::z()),
            _ => (Vector3::z(), Vector3::z()),
        }
    };
    for tool in &lib {
        let (local, world) = up(tool.category);
        let r = tool.table_from_tool_rest.transform_vector(&local);
        assert!(
            r.dot(&world) > (30f64).to_radians().cos(),
            "{}: tilted {:.1}° from the expected side",
            tool.name,
            r.dot(&world).acos().to_degrees()
        );
    }
    for c in [
        ToolCategory::Cup,
        ToolCategory::Bottle,
        ToolCategory::Plate,
        ToolCategory::Soap,
        ToolCategory::Brush,
    ] {
        let tool = lib.get(c).unwrap();
        let z = tool.table_from_tool_rest.transform_vector(&Vector3::z());
        assert!(z.z > 1.0 - 1e-9, "{} should stand upright", tool.name);
    }
}

#[test]
fn meshes_are_invariant_under_their_symmetries() {
    for tool in &library() {
        let surface = trimesh_to_parry(&tool.mesh).unwrap();
        let samples = tool.mesh.sample_surface(300, 17);
        let transforms = tool.symmetry.transformations(PI / 6.0).unwrap();
        for (k, t) in transforms.iter().enumerate() {
            let worst = samples
                .iter()
                .map(|p| surface_distance(&surface, &t.transform_point(p)))
                .fold(0.0, f64::max);
            assert!(
                worst < 3e-4,
                "{}: symmetry transform {k} moves the surface by {worst:.5} m",
                tool.name
            );
        }
    }
}

#[test]
fn tools_without_declared_symmetry_are_not_symmetric() {
    // A half turn about the long axis (through the box centre) must visibly change every tool
    // declared asymmetric, so that a forgotten symmetry (which would bias ADD-S) is caught.
    for tool in library().iter().filter(|t| t.symmetry.is_none()) {
        let surface = trimesh_to_parry(&tool.mesh).unwrap();
        let c = tool.mesh.bounds().unwrap().center();
        let flip = Pose::from_translation(0.0, c.y, c.z)
            * Pose::from_axis_angle(&Vector3::x(), PI)
            * Pose::from_translation(0.0, -c.y, -c.z);
        let worst = tool
            .mesh
            .sample_surface(300, 5)
            .iter()
            .map(|p| surface_distance(&surface, &flip.transform_point(p)))
            .fold(0.0, f64::max);
        assert!(
            worst > 0.002,
            "{} looks the same after a half turn ({worst:.5} m): declare its symmetry",
            tool.name
        );
    }
}

#[test]
fn symmetric_categories_declare_their_symmetry() {
    let lib = library();
    let kind = |c| lib.get(c).unwrap().symmetry.kind();
    for c in [
        ToolCategory::Screwdriver,
        ToolCategory::Roller,
        ToolCategory::Plate,
        ToolCategory::Bottle,
        ToolCategory::Glue,
    ] {
        assert_eq!(kind(c), SymmetryKind::Continuous, "{c}");
    }
    for c in [ToolCategory::Soap, ToolCategory::Whisk] {
        assert_eq!(kind(c), SymmetryKind::Discrete, "{c}");
    }
    assert_eq!(
        lib.get(ToolCategory::Whisk).unwrap().symmetry.discrete.len(),
        7,
        "8 wires: order 8"
    );
    assert_eq!(
        lib.get(ToolCategory::Soap).unwrap().symmetry.discrete.len(),
        3,
        "half turns about x, y, z"
    );
    assert_eq!(
        lib.get(ToolCategory::Roller).unwrap().symmetry.discrete.len(),
        1,
        "end-over-end flip"
    );
    assert_eq!(
        kind(ToolCategory::Cup),
        SymmetryKind::None,
        "the handle breaks the mug's symmetry"
    );
    let screwdriver = &lib.get(ToolCategory::Screwdriver).unwrap().symmetry.continuous[0];
    assert_eq!(
        (screwdriver.axis, screwdriver.offset),
        ([1.0, 0.0, 0.0], [0.0; 3]),
        "spin about the shaft"
    );
}

#[test]
fn collision_shapes_match_the_meshes() {
    for tool in &library() {
        let aabb = tool.shape.compute_local_aabb();
        let bb = tool.mesh.bounds().unwrap();
        let (lo, hi) = (point_from_parry(&aabb.mins), point_from_parry(&aabb.maxs));
        assert!(
            (lo - bb.min).norm() < 0.002 && (hi - bb.max).norm() < 0.002,
            "{}: shape box {lo:?}..{hi:?} vs mesh {:?}..{:?}",
            tool.name,
            bb.min,
            bb.max
        );
        // The compound covers the solid: points 0.1 mm under the surface are inside one of its
        // convex pieces, tested exactly against the pieces' face planes. (parry's own point
        // queries run GJK in f32, whose relative tolerance of ~1e-3 misplaces points near the
        // surface of thin pieces, such as a 2 mm blade, by up to a millimetre.)
        for s in tool.mesh.sample_surface_with_normals(300, 3) {
            let p = s.point - 1e-4 * s.normal;
            assert!(
                inside_compound(&tool.shape, &p),
                "{}: point {p:?} under the surface is outside the shape",
                tool.name
            );
        }
        // ...and keeps the cavities the parts have.
        if tool.category == ToolCategory::Cup {
            assert!(
                !tool
                    .shape
                    .contains_local_point(point_to_parry(&Point3::new(0.0, 0.0, 0.05))),
                "the mug's inside is free"
            );
        }
    }
}

#[test]
fn a_user_mesh_becomes_a_tool() {
    let dir = tempfile::tempdir().unwrap();
    let builtin = Tool::builtin(ToolCategory::Screwdriver).unwrap();
    // Exported in millimetres, as CAD tools do.
    let path = dir.path().join("screwdriver_mm.stl");
    write_stl(&builtin.mesh.scaled([1000.0; 3]), &path).unwrap();
    let options = MeshToolOptions {
        tool_from_grasp: Some(builtin.tool_from_grasp),
        tool_from_function: Some(builtin.tool_from_function),
        functional_name: "screwdriver tip".into(),
        symmetry: Symmetry::continuous_about([1.0, 0.0, 0.0], [0.0; 3]),
        mass: MassSpec::Density(1050.0),
        ..Default::default()
    };
    let tool = Tool::from_mesh_file(
        &path,
        LengthUnit::Millimetre,
        ToolCategory::Screwdriver,
        "my_screwdriver",
        &options,
    )
    .unwrap();
    assert_eq!(tool.parts.len(), 1);
    // Welding the STL joins the parts where they touch: no longer 2-manifold, still a solid.
    assert!(tool.mesh.encloses_volume());
    assert!(
        tool.parts[0].volume_mesh.is_none(),
        "measured on the mesh itself, not its hull"
    );
    assert!((tool.mass_kg - 1050.0 * builtin.mesh.signed_volume()).abs() < 1e-4 * tool.mass_kg);
    assert!(
        (tool.grasp_width_m - builtin.grasp_width_m).abs() < 1e-5,
        "{} vs {}",
        tool.grasp_width_m,
        builtin.grasp_width_m
    );
    assert!((tool.diameter() - builtin.diameter()).abs() < 1e-5);
    let placed = tool.mesh.transformed(&tool.table_from_tool_rest);
    assert!(placed.vertices.iter().map(|v| v.z).fold(f64::INFINITY, f64::min).abs() < 1e-9);
    let aabb = tool.shape.compute_local_aabb();
    assert!((point_from_parry(&aabb.maxs) - tool.mesh.bounds().unwrap().max).norm() < 1e-4);

    // Defaults: uniform plastic, grasp at the centre of volume, a total mass spread evenly.
    let defaults = Tool::from_mesh_file(
        &path,
        LengthUnit::Millimetre,
        ToolCategory::Screwdriver,
        "plain",
        &MeshToolOptions::default(),
    )
    .unwrap();
    let centre = origin_of(&defaults.tool_from_grasp);
    assert!((centre - defaults.center_of_mass_in_tool).norm() < 1e-9);
    assert!(defaults.grasp_width_m > 0.02 && defaults.grasp_width_m < 0.031);
    let heavy = MeshToolOptions {
        mass: MassSpec::Total(0.25),
        ..Default::default()
    };
    let heavy = Tool::from_mesh_file(
        &path,
        LengthUnit::Millimetre,
        ToolCategory::Screwdriver,
        "heavy",
        &heavy,
    )
    .unwrap();
    assert!((heavy.mass_kg - 0.25).abs() < 1e-9);
}

#[test]
fn an_open_or_inside_out_mesh_still_gets_a_mass() {
    let dir = tempfile::tempdir().unwrap();
    let soap = Tool::builtin(ToolCategory::Soap).unwrap();
    let mut open = soap.mesh.clone();
    open.triangles.truncate(open.triangles.len() - 4);
    let path = dir.path().join("open_soap.stl");
    write_stl(&open, &path).unwrap();
    let tool = Tool::from_mesh_file(
        &path,
        LengthUnit::Metre,
        ToolCategory::Soap,
        "open",
        &MeshToolOptions::default(),
    )
    .unwrap();
    // The convex hull of a convex bar is the bar.
    assert!(
        (tool.mass_kg - 1050.0 * soap.mesh.signed_volume()).abs() < 1e-3 * tool.mass_kg,
        "{}",
        tool.mass_kg
    );
    let mut inverted = soap.mesh.clone();
    inverted.flip_winding();
    let path = dir.path().join("inverted.stl");
    write_stl(&inverted, &path).unwrap();
    let tool = Tool::from_mesh_file(
        &path,
        LengthUnit::Metre,
        ToolCategory::Soap,
        "inverted",
        &MeshToolOptions::default(),
    )
    .unwrap();
    assert!(tool.mesh.signed_volume() > 0.0);
}

#[test]
fn convex_decomposition_keeps_a_mug_hollow() {
    let dir = tempfile::tempdir().unwrap();
    let mug = Tool::builtin(ToolCategory::Cup).unwrap();
    let path = dir.path().join("mug.stl");
    write_stl(&mug.mesh, &path).unwrap();
    let inside = point_to_parry(&Point3::new(0.0, 0.0, 0.06));
    let hull = Tool::from_mesh_file(
        &path,
        LengthUnit::Metre,
        ToolCategory::Cup,
        "hull",
        &MeshToolOptions::default(),
    )
    .unwrap();
    assert!(hull.shape.contains_local_point(inside), "a single hull fills the mug");
    let options = MeshToolOptions {
        tool_from_grasp: Some(mug.tool_from_grasp),
        collision: CollisionApproximation::ConvexDecomposition,
        ..Default::default()
    };
    let decomposed = Tool::from_mesh_file(&path, LengthUnit::Metre, ToolCategory::Cup, "decomposed", &options).unwrap();
    assert!(
        !decomposed.shape.contains_local_point(inside),
        "the decomposition keeps the inside free"
    );
    assert!((decomposed.grasp_width_m - mug.grasp_width_m).abs() < 1e-4);
}

#[test]
fn user_mesh_errors_name_the_file() {
    let dir = tempfile::tempdir().unwrap();
    let missing = dir.path().join("missing_tool.glb");
    let err = Tool::from_mesh_file(
        &missing,
        LengthUnit::Metre,
        ToolCategory::Cup,
        "x",
        &MeshToolOptions::default(),
    )
    .unwrap_err();
    assert!(matches!(err, ToolError::Mesh(MeshError::NotFound { .. })), "{err:?}");
    assert!(err.to_string().contains("missing_tool.glb"), "{err}");

    // A 30 cm cube is wider than the gripper opens.
    let crate_path = dir.path().join("crate.stl");
    write_stl(
        &p2pt_engine::mesh::primitives::box_mesh([0.3, 0.3, 0.3]).unwrap(),
        &crate_path,
    )
    .unwrap();
    let err = Tool::from_mesh_file(
        &crate_path,
        LengthUnit::Metre,
        ToolCategory::Soap,
        "crate",
        &MeshToolOptions::default(),
    )
    .unwrap_err();
    assert!(matches!(err, ToolError::MeshFile { .. }), "{err:?}");
    let text = err.to_string();
    assert!(text.contains("crate.stl") && text.contains("0.14"), "{text}");

    // A grasp frame in the air.
    let soap_path = dir.path().join("soap.stl");
    write_stl(&Tool::builtin(ToolCategory::Soap).unwrap().mesh, &soap_path).unwrap();
    let options = MeshToolOptions {
        tool_from_grasp: Some(Pose::from_translation(1.0, 0.0, 0.0)),
        ..Default::default()
    };
    let err = Tool::from_mesh_file(&soap_path, LengthUnit::Metre, ToolCategory::Soap, "soap", &options).unwrap_err();
    assert!(
        err.to_string().contains("soap.stl") && err.to_string().contains("grasp"),
        "{err}"
    );
}
