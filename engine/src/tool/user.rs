//! Tools from users' mesh files (OBJ, STL, PLY, GLB): the same [`Tool`] type as the built-ins.

use std::path::Path;

use nalgebra::{Point3, Vector3};
use serde::{Deserialize, Serialize};

use crate::collision::convert;
use crate::mesh::{LengthUnit, load_mesh};
use crate::pose::Pose;
use crate::symmetry::Symmetry;

use super::{Material, PartRole, Tool, ToolCategory, ToolError, ToolPart, ToolSpec};

/// How the mass of a user's tool is given.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum MassSpec {
    /// Uniform density (kg/m³).
    Density(f64),
    /// Total mass (kg), spread uniformly over the volume.
    Total(f64),
}

/// How a user's mesh becomes a collision shape.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum CollisionApproximation {
    /// One convex hull (fast; fills cavities such as a mug's inside).
    #[default]
    ConvexHull,
    /// parry's V-HACD convex decomposition (keeps cavities; seconds for large meshes).
    ConvexDecomposition,
}

/// What a user says about a tool mesh besides its geometry. Everything is in the mesh's own
/// frame, which should follow the tool-frame convention of [`crate::tool`] for the defaults to
/// make sense.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(default)]
pub struct MeshToolOptions {
    /// The grasp frame; default: at the centre of volume, approaching along −z with the fingers
    /// closing along y (a half turn about x, as for the built-in handles).
    pub tool_from_grasp: Option<Pose>,
    /// The functional frame; default: at the vertex furthest along +x (the working end under
    /// the convention), axes parallel to the tool frame's.
    pub tool_from_function: Option<Pose>,
    /// What the functional frame is.
    pub functional_name: String,
    /// The tool's symmetries (default none).
    pub symmetry: Symmetry,
    /// Mass or density (default: 1050 kg/m³, moulded plastic).
    pub mass: MassSpec,
    /// Name of the material, for display.
    pub material_name: String,
    /// The handle thickness at the grasp; default: measured.
    pub grasp_width_m: Option<f64>,
    /// How the collision shape is made.
    pub collision: CollisionApproximation,
    /// The side to rest on (a tool-frame direction into the table); default: the most stable.
    pub rest_down: Option<[f64; 3]>,
}

impl Default for MeshToolOptions {
    fn default() -> Self {
        Self {
            tool_from_grasp: None,
            tool_from_function: None,
            functional_name: "working end".into(),
            symmetry: Symmetry::none(),
            mass: MassSpec::Density(Material::ABS.density_kg_m3),
            material_name: "user material".into(),
            grasp_width_m: None,
            collision: CollisionApproximation::ConvexHull,
            rest_down: None,
        }
    }
}

impl Tool {
    /// Loads a mesh file written in `unit` as a one-part tool of `category`, with the frames,
    /// symmetry and mass in `options`. The mesh's winding is made outward; a mesh with holes
    /// gets its mass from its convex hull. Errors name the file.
    ///
    /// ```no_run
    /// use p2pt_engine::mesh::LengthUnit;
    /// use p2pt_engine::tool::{MassSpec, MeshToolOptions, Tool, ToolCategory};
    /// let options = MeshToolOptions { mass: MassSpec::Total(0.35), ..Default::default() };
    /// let mug = Tool::from_mesh_file("scans/mug.glb", LengthUnit::Metre, ToolCategory::Cup, "my_mug", &options)?;
    /// println!("{} kg, grasp {:.1} mm", mug.mass_kg, mug.grasp_width_m * 1e3);
    /// # Ok::<(), p2pt_engine::tool::ToolError>(())
    /// ```
    pub fn from_mesh_file(
        path: impl AsRef<Path>,
        unit: LengthUnit,
        category: ToolCategory,
        name: impl Into<String>,
        options: &MeshToolOptions,
    ) -> Result<Tool, ToolError> {
        let path = path.as_ref();
        let file_error = |reason: String| ToolError::MeshFile {
            path: path.to_owned(),
            reason,
        };
        let loaded = load_mesh(path, unit)?;
        let scale = loaded.bounds().map(|b| b.extents().norm()).unwrap_or(0.0);
        let mut mesh = loaded.welded(1e-9 * scale.max(1e-3));
        if mesh.is_empty() {
            return Err(file_error("every triangle is degenerate".into()));
        }
        // A closed mesh wound inward is turned outward; an open one is measured by its hull.
        let closed = mesh.encloses_volume() && mesh.signed_volume().abs() > 0.0;
        if closed && mesh.signed_volume() < 0.0 {
            mesh.flip_winding();
        }
        let volume_mesh = if closed {
            None
        } else {
            let hull = convert::convex_hull(&mesh.vertices)
                .ok_or_else(|| file_error("the mesh is flat: it has no 3-D convex hull".into()))?;
            tracing::warn!(path = %path.display(), "mesh is not closed; its mass is computed from its convex hull");
            Some(hull)
        };
        let solid = volume_mesh.as_ref().unwrap_or(&mesh);
        let volume = solid.signed_volume();
        if volume.is_nan() || volume <= 0.0 {
            return Err(file_error(format!("the mesh encloses no volume ({volume:e} m³)")));
        }
        let density = match options.mass {
            MassSpec::Density(d) => d,
            MassSpec::Total(kg) => kg / volume,
        };
        if !(density.is_finite() && density > 0.0) {
            return Err(file_error(format!(
                "mass {:?} gives density {density} kg/m³",
                options.mass
            )));
        }
        let centre = solid
            .centroid()
            .unwrap_or_else(|| solid.bounds().map(|b| b.center()).unwrap_or_else(Point3::origin));
        let tool_from_grasp = options.tool_from_grasp.unwrap_or_else(|| {
            Pose::from_translation(centre.x, centre.y, centre.z)
                * Pose::from_axis_angle(&Vector3::x(), std::f64::consts::PI)
        });
        let tool_from_function = options.tool_from_function.unwrap_or_else(|| {
            let tip = mesh
                .vertices
                .iter()
                .copied()
                .max_by(|a, b| a.x.total_cmp(&b.x))
                .unwrap_or(centre);
            Pose::from_translation(tip.x, tip.y, tip.z)
        });
        let collision_shape = match options.collision {
            CollisionApproximation::ConvexHull => None,
            CollisionApproximation::ConvexDecomposition => Some(
                convert::convex_decomposition(&mesh)
                    .ok_or_else(|| file_error("the mesh cannot be decomposed".into()))?,
            ),
        };
        let material = Material::new(options.material_name.clone(), density);
        let mut part = ToolPart::from_mesh(
            "mesh",
            PartRole::Handle,
            mesh.clone(),
            vec![mesh.vertices.clone()],
            Pose::identity(),
            material,
        );
        part.volume_mesh = volume_mesh;
        let spec = ToolSpec {
            category,
            name: name.into(),
            parts: vec![part],
            tool_from_grasp,
            tool_from_function,
            functional_name: options.functional_name.clone(),
            symmetry: options.symmetry.clone(),
            rest_down: options.rest_down.map(Vector3::from),
            grasp_width_m: options.grasp_width_m,
            shape: collision_shape,
        };
        spec.build().map_err(|e| match e {
            ToolError::Invalid { reason, .. } => file_error(reason),
            ToolError::Part { part, source } => file_error(format!("part '{part}': {source}")),
            other => other,
        })
    }
}
