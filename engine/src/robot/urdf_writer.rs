//! Small builders for writing URDF descriptions through urdf-rs's types (used by the
//! generators in [`super::ur10e`] and [`super::gripper`]).

use urdf_rs as u;

/// A URDF origin from `xyz` and `rpy`.
pub(crate) fn origin(xyz: [f64; 3], rpy: [f64; 3]) -> u::Pose {
    u::Pose {
        xyz: u::Vec3(xyz),
        rpy: u::Vec3(rpy),
    }
}

/// A primitive placed in a link: geometry and origin.
#[derive(Debug, Clone)]
pub(crate) struct Part {
    pub origin: u::Pose,
    pub geometry: u::Geometry,
}

/// A cylinder of `radius` along z from `z0` to `z1`, centred at `(x, y)` of a frame rotated by `rpy`.
pub(crate) fn cylinder(radius: f64, length: f64, center: [f64; 3], rpy: [f64; 3]) -> Part {
    Part {
        origin: origin(center, rpy),
        geometry: u::Geometry::Cylinder { radius, length },
    }
}

/// A box with full side lengths `size` centred at `center`.
pub(crate) fn cuboid(size: [f64; 3], center: [f64; 3]) -> Part {
    Part {
        origin: origin(center, [0.0; 3]),
        geometry: u::Geometry::Box { size: u::Vec3(size) },
    }
}

/// A link whose visual and collision geometry are the same parts, with mass at `com` and the
/// inertia of a solid box of the parts' rough extent `inertia_box` (m).
pub(crate) fn link(
    name: &str,
    mass: f64,
    com: [f64; 3],
    inertia_box: [f64; 3],
    parts: &[Part],
    material: &str,
) -> u::Link {
    let [x, y, z] = inertia_box;
    let k = mass / 12.0;
    u::Link {
        name: name.to_owned(),
        inertial: u::Inertial {
            origin: origin(com, [0.0; 3]),
            mass: u::Mass { value: mass },
            inertia: u::Inertia {
                ixx: k * (y * y + z * z),
                iyy: k * (x * x + z * z),
                izz: k * (x * x + y * y),
                ixy: 0.0,
                ixz: 0.0,
                iyz: 0.0,
            },
        },
        visual: parts
            .iter()
            .map(|p| u::Visual {
                name: None,
                origin: p.origin.clone(),
                geometry: p.geometry.clone(),
                material: Some(u::Material {
                    name: material.to_owned(),
                    color: None,
                    texture: None,
                }),
            })
            .collect(),
        collision: parts
            .iter()
            .map(|p| u::Collision {
                name: None,
                origin: p.origin.clone(),
                geometry: p.geometry.clone(),
            })
            .collect(),
    }
}

/// A massless frame link (no geometry).
pub(crate) fn frame(name: &str) -> u::Link {
    u::Link {
        name: name.to_owned(),
        inertial: u::Inertial::default(),
        visual: Vec::new(),
        collision: Vec::new(),
    }
}

/// Limits of a joint.
pub(crate) fn limit(lower: f64, upper: f64, velocity: f64, effort: f64) -> u::JointLimit {
    u::JointLimit {
        lower,
        upper,
        velocity,
        effort,
        ..u::JointLimit::default()
    }
}

/// A joint; `mimic` is `(master, multiplier, offset)`.
#[allow(clippy::too_many_arguments)]
pub(crate) fn joint(
    name: &str,
    kind: u::JointType,
    parent: &str,
    child: &str,
    at: u::Pose,
    axis: [f64; 3],
    limit: u::JointLimit,
    mimic: Option<(&str, f64, f64)>,
) -> u::Joint {
    u::Joint {
        name: name.to_owned(),
        joint_type: kind,
        origin: at,
        parent: u::LinkName {
            link: parent.to_owned(),
        },
        child: u::LinkName { link: child.to_owned() },
        axis: u::Axis { xyz: u::Vec3(axis) },
        limit,
        calibration: None,
        dynamics: None,
        mimic: mimic.map(|(joint, multiplier, offset)| u::Mimic {
            joint: joint.to_owned(),
            multiplier: Some(multiplier),
            offset: Some(offset),
        }),
        safety_controller: None,
    }
}

/// A named colour.
pub(crate) fn material(name: &str, rgba: [f64; 4]) -> u::Material {
    u::Material {
        name: name.to_owned(),
        color: Some(u::Color { rgba: u::Vec4(rgba) }),
        texture: None,
    }
}
