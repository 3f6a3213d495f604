//! Collision and distance queries with parry3d: robot links against each other (self-collision)
//! and against the environment (table, tools, props).
//!
//! - [`RobotCollider`] turns a [`RobotModel`]'s collision elements into parry shapes once
//!   (primitives as they are, meshes as their convex hulls) and decides which link pairs are
//!   checked: pairs joined by a joint (looking through links without geometry, such as
//!   `tool0`), pairs already touching in the neutral configuration (MoveIt's "default" rule:
//!   the loop-closing parts of a linkage) and pairs the caller allows are excluded.
//! - [`Environment`] holds obstacles at fixed poses in the robot's root frame.
//!
//! parry works in f32: distances are accurate to about a micrometre at arm scale.

pub mod convert;

use std::path::PathBuf;

use parry3d::query;
use parry3d::shape::SharedShape;
use serde::Serialize;

use crate::mesh::{LengthUnit, MeshError, load_mesh};
use crate::pose::Pose;
use crate::robot::{Geometry, LinkId, LinkPoses, RobotError, RobotModel};
use convert::{point_to_parry, pose_to_parry};

/// Errors building collision shapes.
#[derive(Debug, thiserror::Error)]
pub enum CollisionError {
    /// A collision mesh could not be loaded.
    #[error("collision mesh of link '{link}': {source}")]
    Mesh {
        /// The link.
        link: String,
        /// The loader's error (names the file).
        source: MeshError,
    },
    /// A mesh has no usable convex hull (flat or too few points).
    #[error("collision mesh {path} of link '{link}' has no 3-D convex hull")]
    DegenerateMesh {
        /// The link.
        link: String,
        /// The file.
        path: PathBuf,
    },
    /// A link name given as allowed does not exist.
    #[error(transparent)]
    Robot(#[from] RobotError),
}

/// Which link pairs self-collision checks leave out, beyond the automatic rules.
#[derive(Debug, Clone, Default, PartialEq, Serialize, serde::Deserialize)]
pub struct CollisionFilter {
    /// Link pairs never checked.
    pub allowed_pairs: Vec<(String, String)>,
    /// Links whose whole subtree is one mechanism: pairs inside it are never checked (a
    /// gripper's linkage touches by design and its pads meet when it closes on nothing).
    pub mechanisms: Vec<String>,
}

impl CollisionFilter {
    /// The filter for the project's UR10e + Robotiq 2F-140.
    pub fn ur10e_2f140() -> Self {
        Self {
            allowed_pairs: Vec::new(),
            mechanisms: vec!["gripper_base_link".into()],
        }
    }
}

/// One parry shape of a link, in the link frame.
#[derive(Clone)]
struct LinkShape {
    link_from_shape: Pose,
    shape: SharedShape,
}

/// Collision shapes of a robot and the link pairs to check for self-collision.
#[derive(Clone)]
pub struct RobotCollider {
    link_names: Vec<String>,
    shapes: Vec<Vec<LinkShape>>,
    pairs: Vec<(LinkId, LinkId)>,
}

/// Two things in contact.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct Contact {
    /// First body (a link name).
    pub a: String,
    /// Second body (a link or obstacle name).
    pub b: String,
    /// Penetration depth (m, ≥ 0).
    pub depth: f64,
}

/// The closest pair of bodies.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct Clearance {
    /// First body (a link name).
    pub a: String,
    /// Second body (a link or obstacle name).
    pub b: String,
    /// Separation (m); 0 when touching or overlapping.
    pub distance: f64,
}

impl std::fmt::Debug for RobotCollider {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("RobotCollider")
            .field("links", &self.link_names.len())
            .field("pairs", &self.pairs.len())
            .finish()
    }
}

fn shape_of(geometry: &Geometry, link: &str) -> Result<SharedShape, CollisionError> {
    Ok(match geometry {
        Geometry::Box { size } => SharedShape::cuboid(size[0] as f32 / 2.0, size[1] as f32 / 2.0, size[2] as f32 / 2.0),
        // URDF cylinders and capsules run along z; parry's along y: see `axis_fix`.
        Geometry::Cylinder { radius, length } => SharedShape::cylinder(*length as f32 / 2.0, *radius as f32),
        Geometry::Capsule { radius, length } => SharedShape::capsule_y(*length as f32 / 2.0, *radius as f32),
        Geometry::Sphere { radius } => SharedShape::ball(*radius as f32),
        Geometry::Mesh { path, scale, .. } => {
            let mesh = load_mesh(path, LengthUnit::Metre).map_err(|source| CollisionError::Mesh {
                link: link.to_owned(),
                source,
            })?;
            let points: Vec<_> = mesh
                .vertices
                .iter()
                .map(|v| point_to_parry(&nalgebra::Point3::new(v.x * scale[0], v.y * scale[1], v.z * scale[2])))
                .collect();
            SharedShape::convex_hull(&points).ok_or_else(|| CollisionError::DegenerateMesh {
                link: link.to_owned(),
                path: path.clone(),
            })?
        }
    })
}

/// URDF's z-aligned cylinders/capsules become parry's y-aligned ones by a rotation about x.
fn axis_fix(geometry: &Geometry) -> Pose {
    match geometry {
        Geometry::Cylinder { .. } | Geometry::Capsule { .. } => {
            Pose::from_axis_angle(&nalgebra::Vector3::x(), std::f64::consts::FRAC_PI_2)
        }
        _ => Pose::identity(),
    }
}

impl RobotCollider {
    /// Builds the shapes of `model` and its self-collision pairs; `filter` names pairs and
    /// mechanisms never to check.
    pub fn new(model: &RobotModel, filter: &CollisionFilter) -> Result<Self, CollisionError> {
        let mut shapes = Vec::with_capacity(model.links.len());
        for link in &model.links {
            let mut list = Vec::new();
            for c in &link.collisions {
                list.push(LinkShape {
                    link_from_shape: c.link_from_shape * axis_fix(&c.geometry),
                    shape: shape_of(&c.geometry, &link.name)?,
                });
            }
            shapes.push(list);
        }
        let mut excluded = std::collections::HashSet::new();
        for (a, b) in &filter.allowed_pairs {
            let (a, b) = (model.link_id(a)?, model.link_id(b)?);
            excluded.insert((a.min(b), a.max(b)));
        }
        for root in &filter.mechanisms {
            let root = model.link_id(root)?;
            let inside: Vec<LinkId> = (0..model.links.len())
                .filter(|&l| model.path_to_root(l).contains(&root))
                .collect();
            for &a in &inside {
                for &b in &inside {
                    if a < b {
                        excluded.insert((a, b));
                    }
                }
            }
        }
        // Adjacent links, looking through links without geometry.
        let geometric_parent = |mut link: LinkId| -> Option<LinkId> {
            while let Some(j) = model.links[link].parent_joint {
                link = model.joints[j].parent;
                if !shapes[link].is_empty() {
                    return Some(link);
                }
            }
            None
        };
        for link in 0..model.links.len() {
            if let Some(parent) = geometric_parent(link) {
                excluded.insert((link.min(parent), link.max(parent)));
            }
        }
        let mut collider = Self {
            link_names: model.links.iter().map(|l| l.name.clone()).collect(),
            shapes,
            pairs: Vec::new(),
        };
        let candidates: Vec<(LinkId, LinkId)> = (0..model.links.len())
            .flat_map(|a| (a + 1..model.links.len()).map(move |b| (a, b)))
            .filter(|&(a, b)| {
                !collider.shapes[a].is_empty() && !collider.shapes[b].is_empty() && !excluded.contains(&(a, b))
            })
            .collect();
        let neutral = model.forward_kinematics(&model.neutral_positions())?;
        collider.pairs = candidates
            .into_iter()
            .filter(|&(a, b)| collider.pair_depth(&neutral, a, b).is_none())
            .collect();
        Ok(collider)
    }

    /// The link pairs checked for self-collision, by name.
    pub fn checked_pairs(&self) -> Vec<(&str, &str)> {
        self.pairs
            .iter()
            .map(|&(a, b)| (self.link_names[a].as_str(), self.link_names[b].as_str()))
            .collect()
    }

    /// True when the link has collision geometry.
    pub fn has_geometry(&self, link: LinkId) -> bool {
        self.shapes.get(link).is_some_and(|s| !s.is_empty())
    }

    fn pair_depth(&self, poses: &LinkPoses, a: LinkId, b: LinkId) -> Option<f64> {
        let mut deepest: Option<f64> = None;
        for sa in &self.shapes[a] {
            let pa = pose_to_parry(&(poses.0[a] * sa.link_from_shape));
            for sb in &self.shapes[b] {
                let pb = pose_to_parry(&(poses.0[b] * sb.link_from_shape));
                if let Some(depth) = depth_between(&pa, &sa.shape, &pb, &sb.shape) {
                    deepest = Some(deepest.map_or(depth, |d: f64| d.max(depth)));
                }
            }
        }
        deepest
    }

    /// Self-collisions at the given link poses (from [`RobotModel::forward_kinematics`]).
    pub fn self_collisions(&self, poses: &LinkPoses) -> Vec<Contact> {
        self.pairs
            .iter()
            .filter_map(|&(a, b)| {
                self.pair_depth(poses, a, b).map(|depth| Contact {
                    a: self.link_names[a].clone(),
                    b: self.link_names[b].clone(),
                    depth,
                })
            })
            .collect()
    }

    /// True when any checked pair is in collision (stops at the first one).
    pub fn in_self_collision(&self, poses: &LinkPoses) -> bool {
        self.pairs.iter().any(|&(a, b)| self.pair_depth(poses, a, b).is_some())
    }

    /// Collisions of the robot's links with the environment's obstacles.
    pub fn environment_collisions(&self, poses: &LinkPoses, env: &Environment) -> Vec<Contact> {
        let mut out = Vec::new();
        for obstacle in &env.obstacles {
            let po = pose_to_parry(&obstacle.root_from_obstacle);
            for (link, list) in self.shapes.iter().enumerate() {
                if obstacle.ignored_links.contains(&self.link_names[link]) {
                    continue;
                }
                let mut deepest: Option<f64> = None;
                for s in list {
                    let pl = pose_to_parry(&(poses.0[link] * s.link_from_shape));
                    if let Some(depth) = depth_between(&pl, &s.shape, &po, &obstacle.shape) {
                        deepest = Some(deepest.map_or(depth, |d: f64| d.max(depth)));
                    }
                }
                if let Some(depth) = deepest {
                    out.push(Contact {
                        a: self.link_names[link].clone(),
                        b: obstacle.name.clone(),
                        depth,
                    });
                }
            }
        }
        out
    }

    /// The smallest distance between a checked link pair, or between a link and an obstacle.
    pub fn min_distance(&self, poses: &LinkPoses, env: &Environment) -> Option<Clearance> {
        let mut best: Option<Clearance> = None;
        let mut consider = |a: &str, b: &str, d: f64| {
            if best.as_ref().is_none_or(|c| d < c.distance) {
                best = Some(Clearance {
                    a: a.to_owned(),
                    b: b.to_owned(),
                    distance: d,
                });
            }
        };
        for &(a, b) in &self.pairs {
            for sa in &self.shapes[a] {
                let pa = pose_to_parry(&(poses.0[a] * sa.link_from_shape));
                for sb in &self.shapes[b] {
                    let pb = pose_to_parry(&(poses.0[b] * sb.link_from_shape));
                    if let Ok(d) = query::distance(&pa, sa.shape.as_ref(), &pb, sb.shape.as_ref()) {
                        consider(&self.link_names[a], &self.link_names[b], d.distance as f64);
                    }
                }
            }
        }
        for obstacle in &env.obstacles {
            let po = pose_to_parry(&obstacle.root_from_obstacle);
            for (link, list) in self.shapes.iter().enumerate() {
                if obstacle.ignored_links.contains(&self.link_names[link]) {
                    continue;
                }
                for s in list {
                    let pl = pose_to_parry(&(poses.0[link] * s.link_from_shape));
                    if let Ok(d) = query::distance(&pl, s.shape.as_ref(), &po, obstacle.shape.as_ref()) {
                        consider(&self.link_names[link], &obstacle.name, d.distance as f64);
                    }
                }
            }
        }
        best
    }
}

/// Penetration depth when the shapes overlap (touching counts, with depth 0).
fn depth_between(pa: &parry3d::math::Pose, a: &SharedShape, pb: &parry3d::math::Pose, b: &SharedShape) -> Option<f64> {
    match query::contact(pa, a.as_ref(), pb, b.as_ref(), 0.0) {
        Ok(Some(c)) if c.dist <= 0.0 => Some(-(c.dist as f64)),
        Ok(_) => None,
        // Pairs parry cannot compute contacts for fall back to the boolean test.
        Err(_) => match query::intersection_test(pa, a.as_ref(), pb, b.as_ref()) {
            Ok(r) if r.intersecting => Some(0.0),
            _ => None,
        },
    }
}

/// A fixed obstacle.
#[derive(Clone)]
pub struct Obstacle {
    /// Name used in reports.
    pub name: String,
    /// Pose in the robot's root frame.
    pub root_from_obstacle: Pose,
    /// Shape in the obstacle frame.
    pub shape: SharedShape,
    /// Links never checked against it (e.g. the base bolted to the table).
    pub ignored_links: Vec<String>,
}

impl std::fmt::Debug for Obstacle {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("Obstacle")
            .field("name", &self.name)
            .field("pose", &self.root_from_obstacle)
            .finish()
    }
}

/// Obstacles around the robot.
#[derive(Debug, Clone, Default)]
pub struct Environment {
    /// The obstacles.
    pub obstacles: Vec<Obstacle>,
}

impl Environment {
    /// A table top: a box whose upper face is the plane `z = height` of the root frame,
    /// `size_x × size_y` centred at `(center_x, center_y)`, 5 cm thick. The robot's root
    /// link stands on it and is not checked against it.
    pub fn with_table(mut self, height: f64, center: [f64; 2], size: [f64; 2], root_link: &str) -> Self {
        let thickness = 0.05;
        self.obstacles.push(Obstacle {
            name: "table".into(),
            root_from_obstacle: Pose::from_translation(center[0], center[1], height - thickness / 2.0),
            shape: SharedShape::cuboid(size[0] as f32 / 2.0, size[1] as f32 / 2.0, thickness as f32 / 2.0),
            ignored_links: vec![root_link.to_owned()],
        });
        self
    }

    /// Adds an obstacle.
    pub fn with(mut self, obstacle: Obstacle) -> Self {
        self.obstacles.push(obstacle);
        self
    }
}
