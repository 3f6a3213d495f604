//! [`ToolSpec`]: a tool described by its parts and frames, assembled into a [`Tool`].

use nalgebra::{Point3, Vector3};
use parry3d::shape::SharedShape;

use crate::collision::convert;
use crate::mesh::{MassProperties, TriMesh};
use crate::pose::Pose;
use crate::symmetry::Symmetry;

use super::{MAX_GRASP_WIDTH_M, PartRole, Tool, ToolCategory, ToolError, ToolPart, rest};

/// Half the length of the 2F-140's finger pads along the approach direction (m): how far from
/// the grasp centre a section of the tool still meets the pads.
const PAD_HALF_LENGTH_M: f64 = 0.02;

/// Everything a tool is made of, before the derived quantities (mass, collision shape, grasp
/// width, rest pose) are computed by [`ToolSpec::build`].
#[derive(Debug, Clone)]
pub struct ToolSpec {
    /// The category.
    pub category: ToolCategory,
    /// The tool's name.
    pub name: String,
    /// Its parts, in the tool frame. They should touch but not overlap, so that masses add up.
    pub parts: Vec<ToolPart>,
    /// The grasp frame (see the conventions in [`crate::tool`]).
    pub tool_from_grasp: Pose,
    /// The functional frame (see the conventions in [`crate::tool`]).
    pub tool_from_function: Pose,
    /// What the functional frame is, in words.
    pub functional_name: String,
    /// Symmetry transforms, in the tool frame.
    pub symmetry: Symmetry,
    /// The side the tool should rest on, as a tool-frame direction pointing down into the table
    /// (e.g. `−y` for a knife lying on its side). The stable hull face whose outward normal is
    /// closest to it is chosen; `None` picks the stable face with the lowest centre of mass.
    pub rest_down: Option<Vector3<f64>>,
    /// The handle thickness at the grasp; `None` measures it on the handle parts.
    pub grasp_width_m: Option<f64>,
    /// A collision shape to use instead of the compound of the parts' convex pieces.
    pub shape: Option<SharedShape>,
}

impl ToolSpec {
    /// A spec with the given parts and frames, no symmetry, no rest preference, measured grasp
    /// width and the parts' convex pieces as the collision shape.
    pub fn new(
        category: ToolCategory,
        name: impl Into<String>,
        parts: Vec<ToolPart>,
        tool_from_grasp: Pose,
        tool_from_function: Pose,
        functional_name: impl Into<String>,
    ) -> Self {
        Self {
            category,
            name: name.into(),
            parts,
            tool_from_grasp,
            tool_from_function,
            functional_name: functional_name.into(),
            symmetry: Symmetry::none(),
            rest_down: None,
            grasp_width_m: None,
            shape: None,
        }
    }

    /// Sets the symmetry.
    pub fn with_symmetry(mut self, symmetry: Symmetry) -> Self {
        self.symmetry = symmetry;
        self
    }

    /// Sets the preferred resting side (a tool-frame direction pointing into the table).
    pub fn resting_on(mut self, down: Vector3<f64>) -> Self {
        self.rest_down = Some(down);
        self
    }

    /// Assembles the tool: merges the part meshes, sums mass properties, builds the parry
    /// compound, measures the grasp width and finds the rest pose. Errors name the tool and say
    /// what is wrong (a part that encloses no volume, a grasp frame off the handle, a handle
    /// wider than the gripper's stroke, ...).
    pub fn build(self) -> Result<Tool, ToolError> {
        let invalid = |reason: String| ToolError::Invalid {
            tool: self.name.clone(),
            reason,
        };
        if self.parts.is_empty() {
            return Err(invalid("it has no parts".into()));
        }
        let mut mass = MassProperties::zero();
        for part in &self.parts {
            part.mesh
                .validate_as(&format!("part '{}'", part.name))
                .map_err(|source| ToolError::Part {
                    part: part.name.clone(),
                    source,
                })?;
            let density = part.material.density_kg_m3;
            if !(density.is_finite() && density > 0.0) {
                return Err(invalid(format!("part '{}' has density {density} kg/m³", part.name)));
            }
            if !part.tool_from_part.is_finite() {
                return Err(invalid(format!("part '{}' has a non-finite pose", part.name)));
            }
            let props = part.mass_properties_in_tool().ok_or_else(|| {
                invalid(format!(
                    "part '{}' encloses no positive volume (open or inside out)",
                    part.name
                ))
            })?;
            mass = mass.combine(&props);
        }
        for (what, pose) in [
            ("grasp", &self.tool_from_grasp),
            ("functional", &self.tool_from_function),
        ] {
            if !pose.is_finite() {
                return Err(invalid(format!("the {what} frame is not finite")));
            }
        }
        self.symmetry
            .validate()
            .map_err(|e| invalid(format!("symmetry: {e}")))?;
        let mesh = TriMesh::merged(self.parts.iter().map(ToolPart::mesh_in_tool).collect::<Vec<_>>().iter());
        let shape = match self.shape.clone() {
            Some(shape) => shape,
            None => compound_of_parts(&self.parts).map_err(invalid)?,
        };
        let grasp_width_m = match self.grasp_width_m {
            Some(w) => w,
            None => {
                let handles: Vec<TriMesh> = self
                    .parts
                    .iter()
                    .filter(|p| p.role == PartRole::Handle)
                    .map(ToolPart::mesh_in_tool)
                    .collect();
                let held = if handles.is_empty() {
                    mesh.clone()
                } else {
                    TriMesh::merged(handles.iter())
                };
                measure_grasp_width(&held, &self.tool_from_grasp).ok_or_else(|| {
                    let o = self.tool_from_grasp.translation();
                    invalid(format!(
                        "the grasp centre ({:.4}, {:.4}, {:.4}) m is neither inside nor across a handle part",
                        o.x, o.y, o.z
                    ))
                })?
            }
        };
        if !(grasp_width_m.is_finite() && grasp_width_m > 0.0 && grasp_width_m < MAX_GRASP_WIDTH_M) {
            return Err(invalid(format!(
                "the handle is {grasp_width_m:.4} m wide at the grasp; the 2F-140 closes on (0, {MAX_GRASP_WIDTH_M}) m"
            )));
        }
        let table_from_tool_rest =
            rest::rest_pose(&mesh, &mass.center_of_mass, self.rest_down.as_ref()).map_err(|e| invalid(e.to_owned()))?;
        Ok(Tool {
            category: self.category,
            name: self.name,
            mesh,
            parts: self.parts,
            tool_from_grasp: self.tool_from_grasp,
            tool_from_function: self.tool_from_function,
            functional_name: self.functional_name,
            symmetry: self.symmetry,
            mass_kg: mass.mass_kg,
            center_of_mass_in_tool: mass.center_of_mass,
            inertia_kg_m2: mass.inertia_kg_m2,
            grasp_width_m,
            shape,
            table_from_tool_rest,
        })
    }
}

/// The parry compound of every part's convex pieces, in the tool frame.
fn compound_of_parts(parts: &[ToolPart]) -> Result<SharedShape, String> {
    let mut shapes = Vec::new();
    for part in parts {
        for (k, piece) in part.convex_pieces.iter().enumerate() {
            let hull = convert::convex_hull_shape(piece)
                .ok_or_else(|| format!("part '{}': convex piece {k} spans no volume", part.name))?;
            shapes.push((part.tool_from_part, hull));
        }
    }
    convert::compound(shapes).ok_or_else(|| "no part has convex pieces".to_owned())
}

/// The handle thickness along the grasp frame's y axis at the grasp centre (m): the distance
/// between the surfaces hit by rays along ±y when the centre is inside `handle`, otherwise the
/// extent along y of the handle's cross-section through the centre (plane normal to the grasp
/// x axis) within the finger pads' reach along z. `None` when the section is empty.
pub(crate) fn measure_grasp_width(handle: &TriMesh, tool_from_grasp: &Pose) -> Option<f64> {
    let o = tool_from_grasp.transform_point(&Point3::origin());
    let [x, y, z] = [Vector3::x(), Vector3::y(), Vector3::z()].map(|a| tool_from_grasp.transform_vector(&a));
    if handle.contains_point(&o) {
        // Both sides hit unless the surface has a hole there; then fall back to the section.
        if let (Some(a), Some(b)) = (handle.cast_ray(&o, &y), handle.cast_ray(&o, &-y)) {
            return Some(a + b);
        }
    }
    let along_y: Vec<f64> = handle
        .plane_section_points(&o, &x)
        .into_iter()
        .filter(|p| (p - o).dot(&z).abs() <= PAD_HALF_LENGTH_M && (p - o).dot(&y).abs() <= MAX_GRASP_WIDTH_M)
        .map(|p| (p - o).dot(&y))
        .collect();
    if along_y.len() < 2 {
        return None;
    }
    let (lo, hi) = along_y
        .iter()
        .fold((f64::INFINITY, f64::NEG_INFINITY), |(a, b), &v| (a.min(v), b.max(v)));
    Some(hi - lo)
}
