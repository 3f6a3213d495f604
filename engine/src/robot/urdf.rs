//! Loading a URDF (through urdf-rs) into a [`RobotModel`], validating its structure and
//! resolving mesh references.
//!
//! Mesh URIs resolve as follows: `file:///abs/path` and absolute paths as they are; relative
//! paths against the URDF's folder; `package://NAME/rest` against the first ancestor folder of
//! the URDF that is named `NAME` or holds a `package.xml` declaring `<name>NAME</name>`, then
//! each folder of `ROS_PACKAGE_PATH`.

use std::collections::HashMap;
use std::path::{Path, PathBuf};

use nalgebra::{Matrix3, Unit, Vector3};

use super::RobotError;
use super::model::{Geometry, Inertial, Joint, JointKind, JointLimits, Link, Mimic, RobotModel, Shape};
use crate::pose::Pose;

impl RobotModel {
    /// Loads a URDF file. Mesh files it references must exist.
    pub fn from_urdf_file(path: impl AsRef<Path>) -> Result<Self, RobotError> {
        let path = path.as_ref();
        let text = std::fs::read_to_string(path).map_err(|source| RobotError::Io {
            path: path.to_owned(),
            source,
        })?;
        let base = path.parent().map(Path::to_owned).unwrap_or_default();
        let mut model = Self::from_urdf_str_in(&text, path, &base)?;
        model.source = Some(path.to_owned());
        Ok(model)
    }

    /// Parses a URDF from a string; relative mesh paths resolve against the current folder.
    pub fn from_urdf_str(text: &str) -> Result<Self, RobotError> {
        Self::from_urdf_str_in(text, Path::new("<string>"), Path::new("."))
    }

    fn from_urdf_str_in(text: &str, path: &Path, base: &Path) -> Result<Self, RobotError> {
        let robot = urdf_rs::read_from_string(text).map_err(|e| RobotError::Parse {
            path: path.to_owned(),
            message: e.to_string(),
        })?;
        build(robot, path, base)
    }
}

fn invalid(path: &Path, message: String) -> RobotError {
    RobotError::Invalid {
        path: path.to_owned(),
        message,
    }
}

fn pose_of(origin: &urdf_rs::Pose) -> Pose {
    Pose::from_xyz_rpy(origin.xyz.0, origin.rpy.0)
}

fn build(robot: urdf_rs::Robot, path: &Path, base: &Path) -> Result<RobotModel, RobotError> {
    let materials: HashMap<String, [f64; 4]> = robot
        .materials
        .iter()
        .filter_map(|m| m.color.as_ref().map(|c| (m.name.clone(), c.rgba.0)))
        .collect();

    let mut link_by_name = HashMap::new();
    let mut links = Vec::with_capacity(robot.links.len());
    for l in &robot.links {
        if link_by_name.insert(l.name.clone(), links.len()).is_some() {
            return Err(invalid(path, format!("link '{}' is defined twice", l.name)));
        }
        let mut visuals = Vec::new();
        for v in &l.visual {
            let rgba = v.material.as_ref().and_then(|m| {
                m.color
                    .as_ref()
                    .map(|c| c.rgba.0)
                    .or_else(|| materials.get(&m.name).copied())
            });
            visuals.push(Shape {
                link_from_shape: pose_of(&v.origin),
                geometry: geometry(&v.geometry, &l.name, path, base)?,
                rgba,
            });
        }
        let mut collisions = Vec::new();
        for c in &l.collision {
            collisions.push(Shape {
                link_from_shape: pose_of(&c.origin),
                geometry: geometry(&c.geometry, &l.name, path, base)?,
                rgba: None,
            });
        }
        let i = &l.inertial;
        let inertial = (i.mass.value > 0.0).then(|| Inertial {
            mass: i.mass.value,
            link_from_com: pose_of(&i.origin),
            inertia: Matrix3::new(
                i.inertia.ixx,
                i.inertia.ixy,
                i.inertia.ixz,
                i.inertia.ixy,
                i.inertia.iyy,
                i.inertia.iyz,
                i.inertia.ixz,
                i.inertia.iyz,
                i.inertia.izz,
            ),
        });
        links.push(Link {
            name: l.name.clone(),
            visuals,
            collisions,
            inertial,
            parent_joint: None,
            child_joints: Vec::new(),
        });
    }
    if links.is_empty() {
        return Err(invalid(path, "the robot has no links".into()));
    }

    let mut joint_by_name = HashMap::new();
    let mut joints = Vec::with_capacity(robot.joints.len());
    for j in &robot.joints {
        if joint_by_name.insert(j.name.clone(), joints.len()).is_some() {
            return Err(invalid(path, format!("joint '{}' is defined twice", j.name)));
        }
        let find = |role: &str, name: &str| {
            link_by_name.get(name).copied().ok_or_else(|| {
                invalid(
                    path,
                    format!("joint '{}' names {role} link '{name}', which is not defined", j.name),
                )
            })
        };
        let parent = find("parent", &j.parent.link)?;
        let child = find("child", &j.child.link)?;
        if parent == child {
            return Err(invalid(
                path,
                format!("joint '{}' connects link '{}' to itself", j.name, j.parent.link),
            ));
        }
        let kind = match &j.joint_type {
            urdf_rs::JointType::Fixed => JointKind::Fixed,
            urdf_rs::JointType::Revolute => JointKind::Revolute,
            urdf_rs::JointType::Continuous => JointKind::Continuous,
            urdf_rs::JointType::Prismatic => JointKind::Prismatic,
            other => {
                return Err(invalid(
                    path,
                    format!(
                        "joint '{}' has type {other:?}, which is not supported (fixed, revolute, continuous, prismatic)",
                        j.name
                    ),
                ));
            }
        };
        let axis = Vector3::from(j.axis.xyz.0);
        if kind.is_movable() && (!axis.iter().all(|v| v.is_finite()) || axis.norm() < 1e-12) {
            return Err(invalid(
                path,
                format!("joint '{}' has a zero or non-finite axis {:?}", j.name, j.axis.xyz.0),
            ));
        }
        let axis = Unit::try_new(axis, 1e-12).unwrap_or(Vector3::z_axis());
        let finite_or_inf = |v: f64| if v > 0.0 && v.is_finite() { v } else { f64::INFINITY };
        let limits = match kind {
            JointKind::Continuous | JointKind::Fixed => JointLimits {
                lower: f64::NEG_INFINITY,
                upper: f64::INFINITY,
                velocity: finite_or_inf(j.limit.velocity),
                effort: finite_or_inf(j.limit.effort),
            },
            _ => {
                if j.limit.lower.is_nan() || j.limit.upper.is_nan() || j.limit.lower > j.limit.upper {
                    return Err(invalid(
                        path,
                        format!("joint '{}' has limits [{}, {}]", j.name, j.limit.lower, j.limit.upper),
                    ));
                }
                JointLimits {
                    lower: j.limit.lower,
                    upper: j.limit.upper,
                    velocity: finite_or_inf(j.limit.velocity),
                    effort: finite_or_inf(j.limit.effort),
                }
            }
        };
        let origin = pose_of(&j.origin);
        if !origin.is_finite() {
            return Err(invalid(path, format!("joint '{}' has a non-finite origin", j.name)));
        }
        joints.push(Joint {
            name: j.name.clone(),
            kind,
            parent,
            child,
            parent_from_joint: origin,
            axis,
            limits,
            mimic: None,
        });
    }
    // Mimic relations, once every joint has an id.
    for (id, j) in robot.joints.iter().enumerate() {
        if let Some(m) = &j.mimic {
            let master = *joint_by_name.get(&m.joint).ok_or_else(|| {
                invalid(
                    path,
                    format!("joint '{}' mimics joint '{}', which is not defined", j.name, m.joint),
                )
            })?;
            if !joints[id].kind.is_movable() {
                return Err(invalid(
                    path,
                    format!("fixed joint '{}' cannot mimic '{}'", j.name, m.joint),
                ));
            }
            joints[id].mimic = Some(Mimic {
                joint: master,
                multiplier: m.multiplier.unwrap_or(1.0),
                offset: m.offset.unwrap_or(0.0),
            });
        }
    }

    // Tree structure: every link has at most one parent, exactly one root, no cycles.
    for (id, joint) in joints.iter().enumerate() {
        let child = &mut links[joint.child];
        if let Some(other) = child.parent_joint {
            return Err(invalid(
                path,
                format!(
                    "link '{}' has two parent joints ('{}' and '{}')",
                    child.name, joints[other].name, joint.name
                ),
            ));
        }
        child.parent_joint = Some(id);
        links[joint.parent].child_joints.push(id);
    }
    let roots: Vec<usize> = (0..links.len()).filter(|&l| links[l].parent_joint.is_none()).collect();
    let root = match roots.as_slice() {
        [root] => *root,
        [] => {
            return Err(invalid(
                path,
                "the joints form a cycle: no link is without a parent".into(),
            ));
        }
        many => {
            let names: Vec<&str> = many.iter().map(|&l| links[l].name.as_str()).collect();
            return Err(invalid(
                path,
                format!(
                    "the robot has several root links ({}); a URDF is one tree",
                    names.join(", ")
                ),
            ));
        }
    };
    let mut topo_order = Vec::with_capacity(joints.len());
    let mut stack = vec![root];
    while let Some(link) = stack.pop() {
        for &j in links[link].child_joints.iter().rev() {
            topo_order.push(j);
            stack.push(joints[j].child);
        }
    }
    if topo_order.len() != joints.len() {
        return Err(invalid(
            path,
            "some links are not connected to the root (a cycle)".into(),
        ));
    }

    // Degrees of freedom and how each joint derives from them (mimic chains resolved).
    let dofs: Vec<usize> = (0..joints.len())
        .filter(|&j| joints[j].kind.is_movable() && joints[j].mimic.is_none())
        .collect();
    let mut joint_source = vec![None; joints.len()];
    for (id, joint) in joints.iter().enumerate() {
        if !joint.kind.is_movable() {
            continue;
        }
        let (mut multiplier, mut offset, mut current) = (1.0, 0.0, id);
        let mut steps = 0;
        while let Some(m) = joints[current].mimic {
            // q_current = m.multiplier * q_master + m.offset
            offset += multiplier * m.offset;
            multiplier *= m.multiplier;
            current = m.joint;
            steps += 1;
            if steps > joints.len() {
                return Err(invalid(
                    path,
                    format!("mimic joints form a cycle through '{}'", joint.name),
                ));
            }
        }
        if !joints[current].kind.is_movable() {
            return Err(invalid(
                path,
                format!("joint '{}' mimics fixed joint '{}'", joint.name, joints[current].name),
            ));
        }
        let dof = dofs.iter().position(|&d| d == current).ok_or_else(|| {
            invalid(
                path,
                format!(
                    "joint '{}' mimics '{}', which is not actuated",
                    joint.name, joints[current].name
                ),
            )
        })?;
        joint_source[id] = Some((dof, multiplier, offset));
    }

    Ok(RobotModel {
        name: robot.name,
        source: None,
        links,
        joints,
        root,
        dofs,
        topo_order,
        joint_source,
        link_by_name,
        joint_by_name,
    })
}

fn geometry(g: &urdf_rs::Geometry, link: &str, urdf: &Path, base: &Path) -> Result<Geometry, RobotError> {
    let positive = |what: &str, v: f64| {
        if v.is_finite() && v > 0.0 {
            Ok(v)
        } else {
            Err(invalid(
                urdf,
                format!("link '{link}': {what} must be positive and finite, got {v}"),
            ))
        }
    };
    Ok(match g {
        urdf_rs::Geometry::Box { size } => Geometry::Box {
            size: [
                positive("box size", size[0])?,
                positive("box size", size[1])?,
                positive("box size", size[2])?,
            ],
        },
        urdf_rs::Geometry::Cylinder { radius, length } => Geometry::Cylinder {
            radius: positive("cylinder radius", *radius)?,
            length: positive("cylinder length", *length)?,
        },
        urdf_rs::Geometry::Capsule { radius, length } => Geometry::Capsule {
            radius: positive("capsule radius", *radius)?,
            length: positive("capsule length", *length)?,
        },
        urdf_rs::Geometry::Sphere { radius } => Geometry::Sphere {
            radius: positive("sphere radius", *radius)?,
        },
        urdf_rs::Geometry::Mesh { filename, scale } => {
            let resolved = resolve_uri(filename, base);
            if !resolved.is_file() {
                return Err(RobotError::MissingMesh {
                    urdf: urdf.to_owned(),
                    link: link.to_owned(),
                    uri: filename.clone(),
                    resolved,
                });
            }
            Geometry::Mesh {
                uri: filename.clone(),
                path: resolved,
                scale: scale.map(|s| s.0).unwrap_or([1.0; 3]),
            }
        }
    })
}

/// Resolves a URDF mesh URI to a path (see the module docs for the rules).
pub fn resolve_uri(uri: &str, base: &Path) -> PathBuf {
    if let Some(rest) = uri.strip_prefix("file://") {
        return PathBuf::from(rest);
    }
    if let Some(rest) = uri.strip_prefix("package://") {
        let (package, inner) = rest.split_once('/').unwrap_or((rest, ""));
        if let Some(root) = find_package(package, base) {
            return root.join(inner);
        }
        return base.join(package).join(inner);
    }
    let p = Path::new(uri);
    if p.is_absolute() { p.to_owned() } else { base.join(p) }
}

fn find_package(package: &str, base: &Path) -> Option<PathBuf> {
    let declares = |dir: &Path| {
        std::fs::read_to_string(dir.join("package.xml"))
            .map(|xml| xml.contains(&format!("<name>{package}</name>")))
            .unwrap_or(false)
    };
    let base = std::fs::canonicalize(base).unwrap_or_else(|_| base.to_owned());
    for dir in base.ancestors() {
        if dir.file_name().is_some_and(|n| n == package) || declares(dir) {
            return Some(dir.to_owned());
        }
    }
    let ros_path = std::env::var_os("ROS_PACKAGE_PATH")?;
    std::env::split_paths(&ros_path).find_map(|root| {
        let candidate = root.join(package);
        (candidate.is_dir()).then_some(candidate)
    })
}
