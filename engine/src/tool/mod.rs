//! The tool library: the 17 tool categories of the P2P-T pre-training corpus as built-in models,
//! and user meshes loaded into the same [`Tool`] type.
//!
//! A [`Tool`] carries everything later stages need: its surface ([`TriMesh`], for the renderer
//! and the metrics), its parts with materials (mass, centre of mass, inertia), a parry compound
//! of convex pieces (contacts in the simulator), the grasp frame a parallel gripper holds it by,
//! the functional frame whose motion the task is about, its symmetries (symmetry-aware metrics)
//! and a stable resting pose on a table.
//!
//! - [`ToolLibrary::builtin`] builds the 17 designs of [`catalog`] (a few milliseconds each in
//!   an optimised build).
//! - [`Tool::from_mesh_file`] turns an OBJ / STL / PLY / GLB into a tool, with the frames,
//!   symmetry and mass the user gives ([`MeshToolOptions`]).
//! - [`ToolSpec`] assembles any tool from [`ToolPart`]s; the catalog is a list of specs.
//!
//! # Frame conventions (the one place that defines them)
//!
//! All frames are right-handed, in metres. Poses are named for what they map, as everywhere in
//! this crate: `tool_from_grasp` takes grasp-frame coordinates to tool-frame coordinates.
//!
//! **Tool frame.** For hand tools with a handle (spoon, knife, rolling pin, spatula, hammer,
//! brush, screwdriver, glue stick, fork, ladle, whisk, scissors, wrench): the origin is at the
//! centre of the butt end of the handle (the end away from the working end), **+x runs along the
//! long axis from the handle towards the working end**, and **+z is the tool's "up" in normal
//! use** (perpendicular to x: the spoon bowl's open side, the knife's spine, the hammer's claw,
//! the brush's back; for round tools any perpendicular direction, fixed by the model); y = z × x.
//! Tools without a handle axis:
//! - **cup** (mug), **bottle**, **plate**: origin at the centre of the base (the lowest point of
//!   the axis when standing), **+z up the vessel's axis** out of the mouth / eating surface, **+x
//!   towards the mug's handle** (any fixed radial direction for the axisymmetric bottle and
//!   plate);
//! - **soap** (bar): origin at the bar's centre, x along its longest side, z along its shortest
//!   (thickness), so that its three half-turn symmetries are rotations about the frame axes.
//!
//! **Grasp frame** (`tool_from_grasp`), for the Robotiq 2F-140 parallel gripper: the origin is
//! the grasp centre on the handle, midway between the finger pads (on the handle's axis);
//! **z is the approach direction** (the gripper's z axis when aligned: from the palm towards the
//! handle), **y is the finger closing direction**, **x lies along the handle axis** (towards the
//! working end). The approach is the one that works on the tool as it lies in its rest pose
//! (below), so that a pick from the table needs no regrasp:
//! - tools resting on their back or bottom are grasped from above: z = −z_tool, y = −y_tool,
//!   x = +x_tool (a half turn about x);
//! - tools lying on their side (knife, hammer, scissors, resting on −y) are grasped from above
//!   that side: z = −y_tool, y = +z_tool, x = +x_tool (a quarter turn about x), the fingers
//!   closing across the handle's height;
//! - tools standing upright are grasped sideways: the mug by its handle and the bottle by its
//!   body approaching along −x_tool with x = +z_tool, y = +y_tool; the standing glue stick keeps
//!   the handle grasp (z = −z_tool, horizontal when it stands); the plate by its rim, approaching
//!   radially inward (z = −x_tool, x = +y_tool) with the fingers closing across its thickness.
//!
//! [`Tool::grasp_width_m`] is the handle's thickness along y at the grasp centre, what the
//! fingers close on; it is below the 2F-140 stroke of 140 mm ([`MAX_GRASP_WIDTH_M`]).
//!
//! **Functional frame** (`tool_from_function`): the part of the tool that does the work, with
//! its origin on (or within a few millimetres of) the surface:
//!
//! | tool | name | origin | axes |
//! |---|---|---|---|
//! | spoon | spoon bowl | lowest point of the bowl's inner surface | z = bowl opening normal (+z_tool), x = +x_tool |
//! | knife | knife edge | middle of the straight edge | x along the edge towards the tip, z from spine towards edge (−z_tool) |
//! | roller | roller barrel | middle of the barrel's contact line, below the axis | x along the roller axis, z = outward contact normal (−z_tool) |
//! | spatula | spatula head | middle of the head's front edge, bottom face | x = push direction (+x_tool), z = outward normal of the bottom face (−z_tool) |
//! | hammer | hammer face | centre of the striking face | z = outward face normal (−z_tool), x = +x_tool |
//! | brush | bristle plane | centre of the bristle tips | z = direction the bristles point (−z_tool), x = +x_tool |
//! | cup | cup mouth | pour lip: rim top opposite the handle | z = mouth normal (+z_tool), x = outward over the lip (−x_tool) |
//! | screwdriver | screwdriver tip | the tip | z = direction the tip points (+x_tool), y = +y_tool |
//! | plate | plate surface | centre of the eating surface | z = surface normal (+z_tool), x = +x_tool |
//! | glue | glue tip | top of the exposed glue | z = direction the tip points (+x_tool), y = +y_tool |
//! | soap | soap face | centre of the bottom face | z = outward normal (−z_tool), x = +x_tool |
//! | fork | fork tines | middle of the tine tips | z = direction the tines point, y = +y_tool |
//! | ladle | ladle bowl | lowest point of the bowl's inner surface | z = bowl opening normal (+z_tool), x = +x_tool |
//! | whisk | whisk tip | where the wires cross at the far end | z = direction it points (+x_tool), y = +y_tool |
//! | scissors | blade tip | tip of the closed blades | z = direction the blades point (+x_tool), y = pivot axis (+y_tool) |
//! | wrench | wrench jaw | middle of the jaw's throat | z = out of the jaw opening (+x_tool turned 15° about z), y = across the jaws |
//! | bottle | bottle mouth | centre of the cap top | z = mouth normal (+z_tool), x = +x_tool |
//!
//! **Rest pose** (`table_from_tool_rest`): the tool lying stably on a table whose surface is the
//! plane z = 0 of the table frame: its lowest point exactly at z = 0, a face of its convex hull
//! on the table with the centre of mass above it, the centre of mass over the table origin, and
//! the tool's x axis turned towards the table's +x. See [`ToolSpec::rest_down`].

pub mod catalog;
mod parts;
mod rest;
mod spec;
mod user;

use std::fmt;
use std::path::PathBuf;
use std::str::FromStr;

use nalgebra::{Matrix3, Point3};
use parry3d::shape::SharedShape;
use serde::{Deserialize, Serialize};

use crate::mesh::{MeshError, TriMesh};
use crate::pose::Pose;
use crate::symmetry::Symmetry;

pub use parts::{Material, PartRole, ToolPart};
pub use spec::ToolSpec;
pub use user::{CollisionApproximation, MassSpec, MeshToolOptions};

/// The widest handle the Robotiq 2F-140 can close on: its stroke (m).
pub const MAX_GRASP_WIDTH_M: f64 = 0.140;

/// Errors building a tool. Errors about a user's mesh file name the file.
#[derive(Debug, thiserror::Error)]
pub enum ToolError {
    /// A mesh could not be loaded or is invalid (the error names the file or the mesh).
    #[error(transparent)]
    Mesh(#[from] MeshError),
    /// A part's geometry could not be generated.
    #[error("part '{part}': {source}")]
    Part {
        /// The part.
        part: String,
        /// What was wrong with its geometry.
        source: MeshError,
    },
    /// The tool as specified is not usable (no parts, a grasp off the tool, a handle wider than
    /// the gripper, no stable resting face, ...).
    #[error("tool '{tool}': {reason}")]
    Invalid {
        /// The tool's name.
        tool: String,
        /// What is wrong.
        reason: String,
    },
    /// A tool made from a user's mesh file is not usable.
    #[error("tool from {}: {reason}", path.display())]
    MeshFile {
        /// The mesh file.
        path: PathBuf,
        /// What is wrong.
        reason: String,
    },
}

/// The 17 tool categories of the P2P-T pre-training corpus.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, PartialOrd, Ord, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum ToolCategory {
    /// A tablespoon.
    Spoon,
    /// A table knife.
    Knife,
    /// A rolling pin with handles.
    Roller,
    /// A turner (flat spatula).
    Spatula,
    /// A claw hammer.
    Hammer,
    /// A hand brush (dustpan brush).
    Brush,
    /// A mug with a handle.
    Cup,
    /// A Phillips screwdriver (tip modelled as a cone).
    Screwdriver,
    /// A dinner plate.
    Plate,
    /// A glue stick, cap off.
    Glue,
    /// A bar of soap.
    Soap,
    /// A dinner fork.
    Fork,
    /// A soup ladle.
    Ladle,
    /// A balloon whisk.
    Whisk,
    /// A pair of scissors, closed.
    Scissors,
    /// A combination spanner (ring and open end).
    Wrench,
    /// A 0.5 l water bottle, full.
    Bottle,
}

impl ToolCategory {
    /// Every category, in the order of the corpus list.
    pub const ALL: [ToolCategory; 17] = [
        Self::Spoon,
        Self::Knife,
        Self::Roller,
        Self::Spatula,
        Self::Hammer,
        Self::Brush,
        Self::Cup,
        Self::Screwdriver,
        Self::Plate,
        Self::Glue,
        Self::Soap,
        Self::Fork,
        Self::Ladle,
        Self::Whisk,
        Self::Scissors,
        Self::Wrench,
        Self::Bottle,
    ];

    /// The snake_case name used in files and on the command line (`"screwdriver"`).
    pub fn name(self) -> &'static str {
        match self {
            Self::Spoon => "spoon",
            Self::Knife => "knife",
            Self::Roller => "roller",
            Self::Spatula => "spatula",
            Self::Hammer => "hammer",
            Self::Brush => "brush",
            Self::Cup => "cup",
            Self::Screwdriver => "screwdriver",
            Self::Plate => "plate",
            Self::Glue => "glue",
            Self::Soap => "soap",
            Self::Fork => "fork",
            Self::Ladle => "ladle",
            Self::Whisk => "whisk",
            Self::Scissors => "scissors",
            Self::Wrench => "wrench",
            Self::Bottle => "bottle",
        }
    }

    /// What the built-in model of the category is, in words (`"rolling pin"`).
    pub fn description(self) -> &'static str {
        match self {
            Self::Spoon => "tablespoon",
            Self::Knife => "table knife",
            Self::Roller => "rolling pin",
            Self::Spatula => "turner (flat spatula)",
            Self::Hammer => "claw hammer",
            Self::Brush => "hand brush",
            Self::Cup => "mug",
            Self::Screwdriver => "Phillips screwdriver",
            Self::Plate => "dinner plate",
            Self::Glue => "glue stick",
            Self::Soap => "soap bar",
            Self::Fork => "dinner fork",
            Self::Ladle => "soup ladle",
            Self::Whisk => "balloon whisk",
            Self::Scissors => "scissors",
            Self::Wrench => "combination spanner",
            Self::Bottle => "water bottle",
        }
    }
}

impl fmt::Display for ToolCategory {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        f.write_str(self.name())
    }
}

/// A category name that is none of the 17.
#[derive(Debug, Clone, PartialEq, Eq, thiserror::Error)]
#[error("unknown tool category {given:?}; valid categories: {}", ToolCategory::ALL.map(|c| c.name()).join(", "))]
pub struct ParseToolCategoryError {
    /// The text given.
    pub given: String,
}

impl FromStr for ToolCategory {
    type Err = ParseToolCategoryError;

    /// Parses a category name (case-insensitive; `-` and spaces read as `_`), or the built-in
    /// model's description (`"rolling pin"`, `"glue stick"`, `"mug"`).
    fn from_str(s: &str) -> Result<Self, Self::Err> {
        let key = s.trim().to_ascii_lowercase().replace(['-', ' '], "_");
        ToolCategory::ALL
            .into_iter()
            .find(|c| c.name() == key || c.description().replace(' ', "_") == key)
            .ok_or_else(|| ParseToolCategoryError { given: s.to_owned() })
    }
}

/// A tool: geometry, parts, frames, symmetry, mass and collision shape (see the module docs for
/// the frame conventions). Everything is expressed in the tool frame.
#[derive(Debug, Clone)]
pub struct Tool {
    /// The category.
    pub category: ToolCategory,
    /// A name, unique within a library (`"claw_hammer"`, or the user's).
    pub name: String,
    /// The surface in the tool frame: the union of the parts' closed meshes.
    pub mesh: TriMesh,
    /// The parts the tool is built from (a single part for a user mesh).
    pub parts: Vec<ToolPart>,
    /// Where a parallel gripper holds the tool (see the module docs).
    pub tool_from_grasp: Pose,
    /// The working part's frame (see the table in the module docs).
    pub tool_from_function: Pose,
    /// What the functional frame is, in words (`"hammer face"`).
    pub functional_name: String,
    /// Rigid transforms of the tool frame that leave the tool looking the same.
    pub symmetry: Symmetry,
    /// Total mass (kg): Σ density · volume over the parts.
    pub mass_kg: f64,
    /// Centre of mass, in the tool frame.
    pub center_of_mass_in_tool: Point3<f64>,
    /// Inertia tensor about the centre of mass, tool axes (kg·m²).
    pub inertia_kg_m2: Matrix3<f64>,
    /// Thickness of the handle along the grasp frame's y (finger closing) axis at the grasp
    /// centre (m); below [`MAX_GRASP_WIDTH_M`].
    pub grasp_width_m: f64,
    /// Collision shape in the tool frame: a parry compound of convex pieces.
    pub shape: SharedShape,
    /// A stable resting pose on a table whose surface is z = 0 (lowest point exactly at 0).
    pub table_from_tool_rest: Pose,
}

impl Tool {
    /// The built-in model of `category` (one of [`ToolLibrary::builtin`]'s tools).
    pub fn builtin(category: ToolCategory) -> Result<Tool, ToolError> {
        catalog::spec(category)?.build()
    }

    /// The mesh placed in a parent frame (e.g. `world_from_tool`).
    pub fn mesh_at(&self, parent_from_tool: &Pose) -> TriMesh {
        self.mesh.transformed(parent_from_tool)
    }

    /// Largest distance between two vertices (m), BOP's object diameter.
    pub fn diameter(&self) -> f64 {
        self.mesh.diameter()
    }

    /// The parts that the gripper holds ([`PartRole::Handle`]).
    pub fn handle_parts(&self) -> impl Iterator<Item = &ToolPart> {
        self.parts.iter().filter(|p| p.role == PartRole::Handle)
    }
}

/// A set of tools, one or more per category: the 17 built-in designs, plus any added.
#[derive(Debug, Clone, Default)]
pub struct ToolLibrary {
    tools: Vec<Tool>,
}

impl ToolLibrary {
    /// The 17 built-in tools, one per category, in [`ToolCategory::ALL`] order.
    ///
    /// The designs are fixed and tested, so this does not fail; should a design ever fail to
    /// build (a bug), it is reported with `tracing::error!` and left out, and
    /// [`ToolLibrary::get`] answers `None` for its category. Use [`ToolLibrary::try_builtin`]
    /// to get the error instead.
    pub fn builtin() -> Self {
        let tools = ToolCategory::ALL
            .into_iter()
            .filter_map(|category| match Tool::builtin(category) {
                Ok(tool) => Some(tool),
                Err(error) => {
                    tracing::error!(%category, %error, "built-in tool design failed to build");
                    None
                }
            })
            .collect();
        Self { tools }
    }

    /// [`ToolLibrary::builtin`], failing on the first design that does not build.
    pub fn try_builtin() -> Result<Self, ToolError> {
        let tools = ToolCategory::ALL
            .into_iter()
            .map(Tool::builtin)
            .collect::<Result<Vec<_>, _>>()?;
        Ok(Self { tools })
    }

    /// The first tool of `category`.
    pub fn get(&self, category: ToolCategory) -> Option<&Tool> {
        self.tools.iter().find(|t| t.category == category)
    }

    /// The tool called `name`.
    pub fn get_by_name(&self, name: &str) -> Option<&Tool> {
        self.tools.iter().find(|t| t.name == name)
    }

    /// All tools, in insertion order.
    pub fn iter(&self) -> std::slice::Iter<'_, Tool> {
        self.tools.iter()
    }

    /// Number of tools.
    pub fn len(&self) -> usize {
        self.tools.len()
    }

    /// True when there are no tools.
    pub fn is_empty(&self) -> bool {
        self.tools.is_empty()
    }

    /// Adds a tool (a user mesh); a tool of the same name is replaced.
    pub fn insert(&mut self, tool: Tool) {
        match self.tools.iter_mut().find(|t| t.name == tool.name) {
            Some(slot) => *slot = tool,
            None => self.tools.push(tool),
        }
    }
}

impl<'a> IntoIterator for &'a ToolLibrary {
    type Item = &'a Tool;
    type IntoIter = std::slice::Iter<'a, Tool>;
    fn into_iter(self) -> Self::IntoIter {
        self.tools.iter()
    }
}

#[cfg(test)]
#[allow(clippy::unwrap_used, clippy::expect_used, clippy::panic)]
mod tests {
    use super::*;

    #[test]
    fn category_names_round_trip() {
        for c in ToolCategory::ALL {
            assert_eq!(c.name().parse::<ToolCategory>().unwrap(), c);
            assert_eq!(c.to_string(), c.name());
            assert_eq!(serde_json::to_string(&c).unwrap(), format!("\"{}\"", c.name()));
            assert_eq!(serde_json::from_str::<ToolCategory>(&format!("\"{c}\"")).unwrap(), c);
        }
        assert_eq!("Rolling Pin".parse::<ToolCategory>().unwrap(), ToolCategory::Roller);
        assert_eq!("glue-stick".parse::<ToolCategory>().unwrap(), ToolCategory::Glue);
        assert_eq!("mug".parse::<ToolCategory>().unwrap(), ToolCategory::Cup);
        let err = "chainsaw".parse::<ToolCategory>().unwrap_err().to_string();
        assert!(
            err.contains("chainsaw") && err.contains("screwdriver") && err.contains("bottle"),
            "{err}"
        );
        let mut names: Vec<_> = ToolCategory::ALL.iter().map(|c| c.name()).collect();
        names.sort_unstable();
        names.dedup();
        assert_eq!(names.len(), 17);
    }
}
