//! The scene: meshes prepared once for rasterization, and the objects that place them.

use super::RenderError;
use crate::mesh::TriMesh;
use crate::pose::Pose;

/// Index of a mesh in a [`Scene`].
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash)]
pub struct MeshId(pub usize);

/// Index of an object in a [`Scene`].
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash)]
pub struct ObjectId(pub usize);

/// A mesh converted for the rasterizer: `f32` positions, unit face normals and a bounding
/// sphere, all in the mesh's own frame. Built once by [`Scene::add_mesh`].
#[derive(Debug, Clone, PartialEq)]
pub struct PreparedMesh {
    pub(crate) positions: Vec<[f32; 3]>,
    pub(crate) triangles: Vec<[u32; 3]>,
    pub(crate) face_normals: Vec<[f32; 3]>,
    pub(crate) centre: [f64; 3],
    pub(crate) radius: f64,
}

impl PreparedMesh {
    /// Prepares `mesh`; fails on a non-finite vertex or a triangle index out of range.
    pub fn new(mesh: &TriMesh) -> Result<Self, RenderError> {
        if let Some(i) = mesh
            .vertices
            .iter()
            .position(|p| !p.coords.iter().all(|c| c.is_finite()))
        {
            return Err(RenderError::InvalidMesh {
                reason: format!("vertex {i} is not finite"),
            });
        }
        let n = mesh.vertices.len();
        if let Some(i) = mesh.triangles.iter().position(|t| t.iter().any(|&k| k as usize >= n)) {
            return Err(RenderError::InvalidMesh {
                reason: format!("triangle {i} indexes past the {n} vertices"),
            });
        }
        let (centre, radius) = match mesh.bounds() {
            Some(b) => {
                let c = nalgebra::center(&b.min, &b.max);
                let r = mesh.vertices.iter().map(|p| (p - c).norm()).fold(0.0, f64::max);
                ([c.x, c.y, c.z], r)
            }
            None => ([0.0; 3], 0.0),
        };
        let to_f32 = |v: &nalgebra::Vector3<f64>| [v.x as f32, v.y as f32, v.z as f32];
        Ok(Self {
            positions: mesh.vertices.iter().map(|p| to_f32(&p.coords)).collect(),
            triangles: mesh.triangles.clone(),
            face_normals: mesh.face_normals().iter().map(to_f32).collect(),
            centre,
            radius,
        })
    }

    /// Number of triangles.
    pub fn triangle_count(&self) -> usize {
        self.triangles.len()
    }
}

/// One placed mesh: its pose, instance id and colour.
#[derive(Debug, Clone, PartialEq)]
pub struct SceneObject {
    /// Which mesh of the scene it draws.
    pub mesh: MeshId,
    /// The object frame in the world (child → parent).
    pub world_from_object: Pose,
    /// Written to the mask (0 = background: draws depth and colour but no id).
    pub instance: u16,
    /// Base colour, shaded by the light.
    pub colour: [u8; 3],
    /// Whether it is drawn.
    pub visible: bool,
}

/// Meshes prepared once plus the objects placing them; per frame only poses change.
#[derive(Debug, Clone, Default, PartialEq)]
pub struct Scene {
    meshes: Vec<PreparedMesh>,
    objects: Vec<SceneObject>,
}

impl Scene {
    /// An empty scene.
    pub fn new() -> Self {
        Self::default()
    }

    /// Prepares `mesh` and stores it, so several objects can share it.
    pub fn add_mesh(&mut self, mesh: &TriMesh) -> Result<MeshId, RenderError> {
        self.meshes.push(PreparedMesh::new(mesh)?);
        Ok(MeshId(self.meshes.len() - 1))
    }

    /// Places mesh `mesh` at `world_from_object`, visible.
    pub fn add_object(
        &mut self,
        mesh: MeshId,
        world_from_object: Pose,
        instance: u16,
        colour: [u8; 3],
    ) -> Result<ObjectId, RenderError> {
        if mesh.0 >= self.meshes.len() {
            return Err(RenderError::UnknownMesh {
                id: mesh.0,
                count: self.meshes.len(),
            });
        }
        self.objects.push(SceneObject {
            mesh,
            world_from_object,
            instance,
            colour,
            visible: true,
        });
        Ok(ObjectId(self.objects.len() - 1))
    }

    /// [`Scene::add_mesh`] then [`Scene::add_object`].
    pub fn add(
        &mut self,
        mesh: &TriMesh,
        world_from_object: Pose,
        instance: u16,
        colour: [u8; 3],
    ) -> Result<ObjectId, RenderError> {
        let id = self.add_mesh(mesh)?;
        self.add_object(id, world_from_object, instance, colour)
    }

    /// Moves an object.
    pub fn set_pose(&mut self, object: ObjectId, world_from_object: Pose) -> Result<(), RenderError> {
        self.object_mut(object)?.world_from_object = world_from_object;
        Ok(())
    }

    /// An object, to change its pose, id, colour or visibility.
    pub fn object_mut(&mut self, object: ObjectId) -> Result<&mut SceneObject, RenderError> {
        let count = self.objects.len();
        self.objects
            .get_mut(object.0)
            .ok_or(RenderError::UnknownObject { id: object.0, count })
    }

    /// The objects, in draw order.
    pub fn objects(&self) -> &[SceneObject] {
        &self.objects
    }

    /// A prepared mesh.
    pub fn mesh(&self, mesh: MeshId) -> Option<&PreparedMesh> {
        self.meshes.get(mesh.0)
    }

    /// Total triangles over the visible objects.
    pub fn triangle_count(&self) -> usize {
        self.objects
            .iter()
            .filter(|o| o.visible)
            .filter_map(|o| self.meshes.get(o.mesh.0))
            .map(PreparedMesh::triangle_count)
            .sum()
    }
}
