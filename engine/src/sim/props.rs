//! Task props: the nail block, the bowl, the debris, the screw block, the food block and the
//! container of material. Each is a render mesh, an optional parry shape and a behaviour that
//! says how tools interact with it.

use nalgebra::Point3;
use parry3d::shape::SharedShape;
use serde::Serialize;

use crate::collision::convert;
use crate::mesh::{Primitive, TriMesh};
use crate::pose::Pose;

use super::SimError;

/// How a tool interacts with a prop.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize)]
#[serde(rename_all = "snake_case")]
pub enum PropBehaviour {
    /// Solid: the robot and a held tool are stopped at contact (the nail, the bowl, boards).
    Rigid,
    /// A knife passes through it; the cut depth is measured (the food block).
    Cuttable,
    /// Loose material a spoon passes through (the surface of the rice in the container).
    Material,
    /// Drawn only (the line the debris must be pushed past).
    Marker,
}

/// One prop in the scene.
#[derive(Clone)]
pub struct Prop {
    /// Name, unique in the task ("nail", "bowl", …).
    pub name: String,
    /// Interaction.
    pub behaviour: PropBehaviour,
    /// Surface in the prop frame (rendering).
    pub mesh: TriMesh,
    /// Collision shape in the prop frame (none for markers).
    pub shape: Option<SharedShape>,
    /// `world_from_prop`.
    pub world_from_prop: Pose,
    /// Render colour.
    pub colour: [u8; 3],
}

impl std::fmt::Debug for Prop {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("Prop")
            .field("name", &self.name)
            .field("behaviour", &self.behaviour)
            .field("world_from_prop", &self.world_from_prop)
            .finish()
    }
}

impl Prop {
    /// A prop made of primitives placed in its frame; the collision shape is the compound of
    /// their convex pieces (none for markers).
    pub fn from_primitives(
        name: &str,
        behaviour: PropBehaviour,
        parts: &[(Primitive, Pose)],
        world_from_prop: Pose,
        colour: [u8; 3],
    ) -> Result<Self, SimError> {
        let bad = |message: String| SimError::Prop {
            name: name.to_owned(),
            message,
        };
        let mut mesh = TriMesh::default();
        let mut pieces = Vec::new();
        for (primitive, prop_from_part) in parts {
            mesh.append(
                &primitive
                    .mesh()
                    .map_err(|e| bad(e.to_string()))?
                    .transformed(prop_from_part),
            );
            if behaviour != PropBehaviour::Marker {
                for (k, piece) in primitive
                    .convex_pieces()
                    .map_err(|e| bad(e.to_string()))?
                    .iter()
                    .enumerate()
                {
                    let hull = convert::convex_hull_shape(piece)
                        .ok_or_else(|| bad(format!("convex piece {k} spans no volume")))?;
                    pieces.push((*prop_from_part, hull));
                }
            }
        }
        let shape = if pieces.is_empty() {
            None
        } else {
            Some(convert::compound(pieces).ok_or_else(|| bad("no convex pieces".into()))?)
        };
        Ok(Self {
            name: name.to_owned(),
            behaviour,
            mesh,
            shape,
            world_from_prop,
            colour,
        })
    }

    /// A point given in the prop frame, in the world.
    pub fn point_in_world(&self, point_in_prop: [f64; 3]) -> Point3<f64> {
        self.world_from_prop
            .transform_point(&Point3::new(point_in_prop[0], point_in_prop[1], point_in_prop[2]))
    }
}

/// Colours of the props (sRGB).
pub mod colours {
    /// Pine wood.
    pub const WOOD: [u8; 3] = [196, 160, 110];
    /// Darker wood (cutting board).
    pub const BOARD: [u8; 3] = [150, 110, 70];
    /// Steel (nail, screw).
    pub const STEEL: [u8; 3] = [170, 172, 178];
    /// Glazed ceramic (bowls).
    pub const CERAMIC: [u8; 3] = [232, 232, 224];
    /// Food block (cheese).
    pub const FOOD: [u8; 3] = [240, 200, 90];
    /// Rice.
    pub const RICE: [u8; 3] = [245, 240, 225];
    /// Debris (dark crumbs).
    pub const DEBRIS: [u8; 3] = [90, 60, 40];
    /// Tape line on the table.
    pub const LINE: [u8; 3] = [220, 40, 40];
    /// The table top.
    pub const TABLE: [u8; 3] = [120, 124, 130];
}

/// An open bowl: a lathe wall of `wall` thickness with outer radius `radius`, height `height`,
/// base thickness `base`, standing on its base at the prop origin.
pub fn bowl_primitive(radius: f64, height: f64, wall: f64, base: f64) -> Primitive {
    Primitive::Lathe {
        profile: vec![
            [0.0, 0.0],
            [radius * 0.8, 0.0],
            [radius, height],
            [radius - wall, height],
            [radius * 0.8 - wall, base],
            [0.0, base],
        ],
        segments: 48,
    }
}
