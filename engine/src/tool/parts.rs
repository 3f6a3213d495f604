//! Tool parts: a piece of geometry in one material, placed in the tool frame.

use std::borrow::Cow;

use serde::{Deserialize, Serialize};

use crate::mesh::{ConvexPiece, MassProperties, Primitive, TriMesh};
use crate::pose::Pose;

use super::ToolError;

/// A material and its density. Bristle bundles and filled containers use an effective density
/// (mass of the bundle or the filled vessel divided by its envelope volume).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Material {
    /// What it is (`"steel"`).
    pub name: Cow<'static, str>,
    /// Density (kg/m³).
    pub density_kg_m3: f64,
}

impl Material {
    /// A material of the given density.
    pub fn new(name: impl Into<Cow<'static, str>>, density_kg_m3: f64) -> Self {
        Self {
            name: name.into(),
            density_kg_m3,
        }
    }

    /// Hardwood (beech, ash): handles, rolling pins, brush blocks.
    pub const WOOD: Material = Material::named("wood", 700.0);
    /// Stainless or tool steel.
    pub const STEEL: Material = Material::named("steel", 7850.0);
    /// Aluminium.
    pub const ALUMINIUM: Material = Material::named("aluminium", 2700.0);
    /// ABS plastic: moulded handles.
    pub const ABS: Material = Material::named("ABS plastic", 1050.0);
    /// Polypropylene: caps, glue stick bases.
    pub const POLYPROPYLENE: Material = Material::named("polypropylene", 905.0);
    /// Glazed ceramic (stoneware, porcelain).
    pub const CERAMIC: Material = Material::named("ceramic", 2400.0);
    /// Silicone rubber.
    pub const SILICONE: Material = Material::named("silicone", 1100.0);
    /// A nylon bristle bundle: nylon (1150 kg/m³) at about 30 % packing.
    pub const BRISTLES: Material = Material::named("nylon bristles (bundle)", 350.0);
    /// Soap.
    pub const SOAP: Material = Material::named("soap", 1050.0);
    /// Stick glue (PVP in a soap gel).
    pub const GLUE: Material = Material::named("stick glue", 1100.0);
    /// A glue stick's tube with the glue in it.
    pub const GLUE_STICK_BODY: Material = Material::named("glue stick (tube and glue)", 1000.0);
    /// A full PET water bottle: water with a little headspace, over its envelope.
    pub const FILLED_BOTTLE: Material = Material::named("PET bottle full of water", 950.0);

    const fn named(name: &'static str, density_kg_m3: f64) -> Material {
        Material {
            name: Cow::Borrowed(name),
            density_kg_m3,
        }
    }
}

/// What a part is for.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum PartRole {
    /// Where the gripper holds the tool: the grasp frame lies on a handle part.
    Handle,
    /// The part that does the work (head, blade, bowl, bristles); the functional frame lies on it.
    Working,
    /// Everything else (necks, ferrules, feet).
    Body,
}

/// One part of a tool: a closed mesh in its own frame, its convex pieces, where it sits in the
/// tool frame and what it is made of.
#[derive(Debug, Clone, PartialEq)]
pub struct ToolPart {
    /// Name, unique within the tool (`"handle"`).
    pub name: String,
    /// What the part is for.
    pub role: PartRole,
    /// The generator it was made from; `None` for a part loaded from a mesh file.
    pub primitive: Option<Primitive>,
    /// The closed surface, in the part frame.
    pub mesh: TriMesh,
    /// Point sets whose convex hulls together make the part's collision shape, part frame.
    pub convex_pieces: Vec<ConvexPiece>,
    /// A closed surface standing in for `mesh` in volume and mass computations when `mesh` is
    /// not closed (a scanned mesh with holes: its convex hull); `None` uses `mesh`.
    pub volume_mesh: Option<TriMesh>,
    /// Where the part sits: part frame → tool frame.
    pub tool_from_part: Pose,
    /// What it is made of.
    pub material: Material,
}

impl ToolPart {
    /// A part generated from a primitive (mesh and convex pieces both from it).
    pub fn new(
        name: impl Into<String>,
        role: PartRole,
        primitive: Primitive,
        tool_from_part: Pose,
        material: Material,
    ) -> Result<Self, ToolError> {
        let name = name.into();
        let wrap = |source| ToolError::Part {
            part: name.clone(),
            source,
        };
        let mesh = primitive.mesh().map_err(wrap)?;
        let convex_pieces = primitive.convex_pieces().map_err(wrap)?;
        Ok(Self {
            name,
            role,
            primitive: Some(primitive),
            mesh,
            convex_pieces,
            volume_mesh: None,
            tool_from_part,
            material,
        })
    }

    /// A part from an arbitrary mesh and its convex pieces (e.g. the mesh's convex hull).
    pub fn from_mesh(
        name: impl Into<String>,
        role: PartRole,
        mesh: TriMesh,
        convex_pieces: Vec<ConvexPiece>,
        tool_from_part: Pose,
        material: Material,
    ) -> Self {
        Self {
            name: name.into(),
            role,
            primitive: None,
            mesh,
            convex_pieces,
            volume_mesh: None,
            tool_from_part,
            material,
        }
    }

    /// The closed surface volumes and masses are computed from.
    pub fn solid(&self) -> &TriMesh {
        self.volume_mesh.as_ref().unwrap_or(&self.mesh)
    }

    /// Enclosed volume (m³).
    pub fn volume_m3(&self) -> f64 {
        self.solid().signed_volume()
    }

    /// Mass (kg): density · volume.
    pub fn mass_kg(&self) -> f64 {
        self.material.density_kg_m3 * self.volume_m3()
    }

    /// Mass, centre of mass and inertia in the *tool* frame; `None` when the mesh encloses no
    /// positive volume.
    pub fn mass_properties_in_tool(&self) -> Option<MassProperties> {
        Some(
            self.solid()
                .mass_properties(self.material.density_kg_m3)?
                .transformed(&self.tool_from_part),
        )
    }

    /// The part's surface in the tool frame.
    pub fn mesh_in_tool(&self) -> TriMesh {
        self.mesh.transformed(&self.tool_from_part)
    }
}
