//! Mesh: the tool's surface in its tool frame, and its symmetries, for the tracker.
//!
//! [`MeshSource`] says where it comes from: the tool library's template of the clip's category
//! (built in, with the category's symmetry descriptors), or a user's mesh file (OBJ, STL, PLY,
//! GLB/glTF) in a stated unit — BOP models are PLY in millimetres.

use std::path::PathBuf;

use serde::Serialize;

use crate::mesh::{LengthUnit, TriMesh};
use crate::symmetry::Symmetry;
use crate::tool::{ToolCategory, ToolLibrary};

use super::PerceptionError;

/// Where the tool mesh comes from.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub enum MeshSource {
    /// The library template of this category, or of the clip's own category when `None`.
    Template(Option<ToolCategory>),
    /// A mesh file and the unit its coordinates are in; no symmetry unless given.
    File {
        /// The file.
        path: PathBuf,
        /// Its length unit.
        unit: LengthUnit,
        /// Its symmetries (in metres, tool frame).
        symmetry: Symmetry,
    },
}

/// The tool the tracker follows: its surface, symmetries and what it is called in reports.
#[derive(Debug, Clone)]
pub struct ToolModel {
    /// Where it came from (a category name or a file).
    pub origin: String,
    /// The category, when it is a library template.
    pub category: Option<ToolCategory>,
    /// The closed surface in the tool frame (m).
    pub mesh: TriMesh,
    /// Transforms of the tool frame that leave the tool looking the same.
    pub symmetry: Symmetry,
}

impl MeshSource {
    /// The model for a clip of `clip_category`.
    pub fn load(&self, library: &ToolLibrary, clip_category: ToolCategory) -> Result<ToolModel, PerceptionError> {
        match self {
            MeshSource::Template(category) => {
                let category = category.unwrap_or(clip_category);
                let tool = library.get(category).ok_or_else(|| PerceptionError::Mesh {
                    origin: category.to_string(),
                    message: "no template of this category in the tool library".into(),
                })?;
                checked(ToolModel {
                    origin: format!("template:{}", tool.name),
                    category: Some(category),
                    mesh: tool.mesh.clone(),
                    symmetry: tool.symmetry.clone(),
                })
            }
            MeshSource::File { path, unit, symmetry } => {
                let mesh = crate::mesh::io::load_mesh(path, *unit)?;
                checked(ToolModel {
                    origin: path.display().to_string(),
                    category: None,
                    mesh,
                    symmetry: symmetry.clone(),
                })
            }
        }
    }
}

/// Refuses meshes the tracker cannot follow: no faces, non-finite vertices, or a size that is
/// not a hand tool's (a unit mistake, e.g. millimetres read as metres).
pub(crate) fn checked(model: ToolModel) -> Result<ToolModel, PerceptionError> {
    let bad = |message: String| PerceptionError::Mesh {
        origin: model.origin.clone(),
        message,
    };
    if model.mesh.triangles.is_empty() {
        return Err(bad("the mesh has no faces".into()));
    }
    if model
        .mesh
        .vertices
        .iter()
        .any(|p| !p.coords.iter().all(|x| x.is_finite()))
    {
        return Err(bad("the mesh has a vertex that is not a finite number".into()));
    }
    let diameter = model.mesh.diameter();
    if !(0.005..=3.0).contains(&diameter) {
        return Err(bad(format!(
            "the mesh is {diameter:.4} m across: not a hand tool's size (is its unit right? BOP models are in mm)"
        )));
    }
    model.symmetry.validate().map_err(|e| bad(format!("symmetry: {e}")))?;
    Ok(model)
}
