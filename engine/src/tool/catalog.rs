//! The 17 built-in tool designs, one per [`ToolCategory`], built from primitives in realistic
//! proportions (metres) and materials. Each function documents the model; the frames follow the
//! conventions of [`crate::tool`].
//!
//! | category | model | size (x × y × z, mm) | mass | grasp width |
//! |---|---|---|---|---|
//! | spoon | tablespoon, stainless | 183 × 40 × 11 | 54 g | 21 mm |
//! | knife | table knife, ABS handle, steel blade | 230 × 14 × 20 | 59 g | 20 mm |
//! | roller | rolling pin with handles, beech | 400 × 50 × 50 | 0.41 kg | 30 mm |
//! | spatula | turner, ABS handle, steel head | 300 × 80 × 25 | 0.13 kg | 28 mm |
//! | hammer | claw hammer, wooden handle | 323 × 28 × 134 | 0.57 kg | 32 mm |
//! | brush | hand brush, beech block, nylon bristles | 280 × 50 × 60 | 0.26 kg | 24 mm |
//! | cup | stoneware mug, Ø 80 × 95 | 107 × 80 × 95 | 0.29 kg | 10 mm (handle) |
//! | screwdriver | Phillips screwdriver, Ø 30 handle | 200 × 30 × 30 | 90 g | 30 mm |
//! | plate | dinner plate, Ø 250 | 250 × 250 × 20 | 0.55 kg | 4 mm (rim) |
//! | glue | glue stick, cap off, Ø 28 | 107 × 28 × 28 | 63 g | 28 mm |
//! | soap | soap bar | 85 × 55 × 25 | 0.12 kg | 55 mm |
//! | fork | dinner fork, stainless | 189 × 25 × 17 | 55 g | 19 mm |
//! | ladle | soup ladle, stainless | 345 × 90 × 107 | 0.19 kg | 20 mm |
//! | whisk | balloon whisk, 4 loops (8 wires) | 271 × 66 × 66 | 89 g | 26 mm |
//! | scissors | closed scissors | 197 × 11 × 66 | 87 g | 34 mm |
//! | wrench | 13 mm combination spanner | 169 × 29 × 6 | 82 g | 14 mm |
//! | bottle | 0.5 l water bottle, full | 65 × 65 × 210 | 0.54 kg | 65 mm |

use std::f64::consts::{FRAC_PI_2, PI};

use nalgebra::{Matrix3, UnitQuaternion, Vector3};

use crate::mesh::Primitive;
use crate::pose::Pose;
use crate::symmetry::Symmetry;

use super::{Material, PartRole, ToolCategory, ToolError, ToolPart, ToolSpec};

/// Segments around round parts: fine enough for a sub-0.1 mm chord error on a 30 mm handle,
/// and a multiple of 8 so that discrete symmetries of order 2, 4 and 8 map vertices to vertices.
const ROUND: u32 = 48;

/// The spec of the built-in model of `category`.
pub fn spec(category: ToolCategory) -> Result<ToolSpec, ToolError> {
    match category {
        ToolCategory::Spoon => spoon(),
        ToolCategory::Knife => knife(),
        ToolCategory::Roller => roller(),
        ToolCategory::Spatula => spatula(),
        ToolCategory::Hammer => hammer(),
        ToolCategory::Brush => brush(),
        ToolCategory::Cup => cup(),
        ToolCategory::Screwdriver => screwdriver(),
        ToolCategory::Plate => plate(),
        ToolCategory::Glue => glue(),
        ToolCategory::Soap => soap(),
        ToolCategory::Fork => fork(),
        ToolCategory::Ladle => ladle(),
        ToolCategory::Whisk => whisk(),
        ToolCategory::Scissors => scissors(),
        ToolCategory::Wrench => wrench(),
        ToolCategory::Bottle => bottle(),
    }
}

fn part(
    name: &str,
    role: PartRole,
    primitive: Primitive,
    tool_from_part: Pose,
    material: Material,
) -> Result<ToolPart, ToolError> {
    ToolPart::new(name, role, primitive, tool_from_part, material)
}

fn rotation(axis: Vector3<f64>, angle: f64) -> UnitQuaternion<f64> {
    UnitQuaternion::from_axis_angle(&nalgebra::Unit::new_normalize(axis), angle)
}

fn at(x: f64, y: f64, z: f64, rotation: UnitQuaternion<f64>) -> Pose {
    Pose::from_parts(Vector3::new(x, y, z), rotation)
}

/// A part whose own z axis runs along the tool's +x (its x axis to the tool's −z), origin at
/// `x` on the tool axis: how round parts along the handle are placed.
fn along_x(x: f64) -> Pose {
    at(x, 0.0, 0.0, rotation(Vector3::y(), FRAC_PI_2))
}

/// A part whose z axis runs along the tool's −x, origin at `x`: a mirrored handle.
fn against_x(x: f64) -> Pose {
    at(x, 0.0, 0.0, rotation(Vector3::y(), -FRAC_PI_2))
}

/// A part drawn in the tool's side view: its xy plane is the tool's xz plane (its z along the
/// tool's −y), shifted by `y` across: blades and claws extruded across y.
fn side_view(y: f64) -> Pose {
    at(0.0, y, 0.0, rotation(Vector3::x(), FRAC_PI_2))
}

/// A half turn about x at `p`: z = −z_tool, y = −y_tool. The top-down grasp of a handle, and
/// the functional frame of faces and edges that look down (hammer face, knife edge).
fn facing_down(p: [f64; 3]) -> Pose {
    at(p[0], p[1], p[2], rotation(Vector3::x(), PI))
}

/// A quarter turn about x at `p`: z = −y_tool, y = +z_tool. The grasp of a handle lying on its
/// −y side (knife, hammer, scissors): from above in the rest pose, closing across its height.
fn down_onto_side(p: [f64; 3]) -> Pose {
    at(p[0], p[1], p[2], rotation(Vector3::x(), FRAC_PI_2))
}

/// A quarter turn about y at `p`: z = +x_tool, y = +y_tool, x = −z_tool. The functional frame
/// of tips that point along the tool axis.
fn pointing_along_x(p: [f64; 3]) -> Pose {
    at(p[0], p[1], p[2], rotation(Vector3::y(), FRAC_PI_2))
}

/// A sideways grasp approaching along −x_tool with the handle axis along +z_tool and the
/// fingers closing along y (mug handle, bottle body).
fn sideways_grasp(p: [f64; 3]) -> Pose {
    at(p[0], p[1], p[2], rotation(Vector3::y(), -FRAC_PI_2))
}

/// The solid under a radius profile `[r, z]`, closed along the axis.
fn lathe_solid(profile: &[[f64; 2]], segments: u32) -> Primitive {
    let mut closed = Vec::with_capacity(profile.len() + 2);
    if let (Some(first), Some(last)) = (profile.first(), profile.last()) {
        closed.push([0.0, first[1]]);
        closed.extend_from_slice(profile);
        closed.push([0.0, last[1]]);
    }
    Primitive::Lathe {
        profile: closed,
        segments,
    }
}

/// A spherical-cap shell (spoon and ladle bowls) as a lathe profile: the outer sphere of
/// `radius` centred `centre_z` above the rim plane z = 0, and the inner one `thickness` smaller.
fn bowl_profile(radius: f64, centre_z: f64, thickness: f64, steps: u32) -> Vec<[f64; 2]> {
    let arc = |r: f64| -> Vec<[f64; 2]> {
        let rim = (r * r - centre_z * centre_z).max(0.0).sqrt();
        let top = (rim / r).asin();
        (0..=steps)
            .map(|k| {
                let a = top * f64::from(k) / f64::from(steps);
                [r * a.sin(), centre_z - r * a.cos()]
            })
            .collect()
    };
    let mut profile = arc(radius);
    let mut inner = arc(radius - thickness);
    inner.reverse();
    profile.extend(inner);
    profile
}

fn symmetry_error(e: crate::symmetry::SymmetryError) -> ToolError {
    ToolError::Invalid {
        tool: "built-in".into(),
        reason: format!("symmetry: {e}"),
    }
}

/// A stainless tablespoon, 183 mm: a flat tapered handle 2 mm thick and an elliptical bowl
/// (60 × 40 mm, 10 mm deep, 1.2 mm wall) whose rim is level with the handle.
fn spoon() -> Result<ToolSpec, ToolError> {
    let outline = vec![
        [0.0, -0.006],
        [0.004, -0.010],
        [0.012, -0.012],
        [0.030, -0.0115],
        [0.125, -0.0045],
        [0.125, 0.0045],
        [0.030, 0.0115],
        [0.012, 0.012],
        [0.004, 0.010],
        [0.0, 0.006],
    ];
    let handle = part(
        "handle",
        PartRole::Handle,
        Primitive::Extrusion {
            polygon: outline,
            thickness: 0.002,
        },
        Pose::identity(),
        Material::STEEL,
    )?;
    let (radius, centre_z, wall) = (0.025, 0.015, 0.0012);
    let bowl_x = 0.153;
    let bowl = part(
        "bowl",
        PartRole::Working,
        Primitive::Scaled {
            base: Box::new(Primitive::Lathe {
                profile: bowl_profile(radius, centre_z, wall, 8),
                segments: ROUND,
            }),
            scale: [1.5, 1.0, 1.0],
        },
        Pose::from_translation(bowl_x, 0.0, 0.0),
        Material::STEEL,
    )?;
    Ok(ToolSpec::new(
        ToolCategory::Spoon,
        "tablespoon",
        vec![handle, bowl],
        facing_down([0.045, 0.0, 0.0]),
        Pose::from_translation(bowl_x, 0.0, centre_z - (radius - wall)),
        "spoon bowl",
    )
    .resting_on(-Vector3::z()))
}

/// A table knife, 230 mm: a 100 mm ABS handle (20 × 14 mm, rounded) and a 2 mm steel blade
/// with a straight edge curving up to the tip; the spine is up (+z).
fn knife() -> Result<ToolSpec, ToolError> {
    let handle = part(
        "handle",
        PartRole::Handle,
        Primitive::RoundedBox {
            size: [0.020, 0.014, 0.100],
            radius: 0.005,
            corner_segments: 4,
        },
        along_x(0.05),
        Material::ABS,
    )?;
    let blade = part(
        "blade",
        PartRole::Working,
        Primitive::Extrusion {
            polygon: vec![
                [0.100, -0.010],
                [0.190, -0.010],
                [0.210, -0.007],
                [0.222, -0.003],
                [0.230, 0.002],
                [0.228, 0.005],
                [0.215, 0.007],
                [0.100, 0.007],
            ],
            thickness: 0.002,
        },
        side_view(0.0),
        Material::STEEL,
    )?;
    Ok(ToolSpec::new(
        ToolCategory::Knife,
        "table_knife",
        vec![handle, blade],
        down_onto_side([0.05, 0.0, 0.0]),
        facing_down([0.15, 0.0, -0.010]),
        "knife edge",
    )
    .resting_on(-Vector3::y()))
}

/// A beech rolling pin, 400 mm: a Ø 50 × 250 mm barrel between two Ø 30 × 75 mm handles.
fn roller() -> Result<ToolSpec, ToolError> {
    let handle_profile = [[0.012, 0.0], [0.015, 0.006], [0.015, 0.069], [0.012, 0.075]];
    let handle = part(
        "handle",
        PartRole::Handle,
        lathe_solid(&handle_profile, ROUND),
        along_x(0.0),
        Material::WOOD,
    )?;
    let barrel = part(
        "barrel",
        PartRole::Working,
        Primitive::Cylinder {
            radius: 0.025,
            length: 0.25,
            segments: ROUND,
        },
        along_x(0.2),
        Material::WOOD,
    )?;
    let other = part(
        "far handle",
        PartRole::Handle,
        lathe_solid(&handle_profile, ROUND),
        against_x(0.4),
        Material::WOOD,
    )?;
    let flip = Symmetry::discrete_about([0.0, 0.0, 1.0], [0.2, 0.0, 0.0], 2).map_err(symmetry_error)?;
    Ok(ToolSpec::new(
        ToolCategory::Roller,
        "rolling_pin",
        vec![handle, barrel, other],
        facing_down([0.0375, 0.0, 0.0]),
        facing_down([0.2, 0.0, -0.025]),
        "roller barrel",
    )
    .with_symmetry(Symmetry::continuous_about([1.0, 0.0, 0.0], [0.0, 0.0, 0.0]).with_discrete(flip.discrete))
    .resting_on(-Vector3::z()))
}

/// A turner, 300 mm: an oval ABS handle (28 × 17 mm, 140 mm), a steel neck sloping down 15°
/// and a 100 × 80 mm steel head 1.5 mm thick, level with the table when in use.
fn spatula() -> Result<ToolSpec, ToolError> {
    let handle = part(
        "handle",
        PartRole::Handle,
        Primitive::Scaled {
            base: Box::new(lathe_solid(
                &[[0.010, 0.0], [0.014, 0.008], [0.014, 0.12], [0.010, 0.14]],
                ROUND,
            )),
            scale: [0.6, 1.0, 1.0],
        },
        along_x(0.0),
        Material::ABS,
    )?;
    let slope = 15f64.to_radians();
    let neck_length = 0.062;
    let neck = part(
        "neck",
        PartRole::Body,
        Primitive::Box {
            size: [neck_length, 0.012, 0.002],
        },
        at(
            0.14 + 0.5 * neck_length * slope.cos(),
            0.0,
            -0.5 * neck_length * slope.sin(),
            rotation(Vector3::y(), slope),
        ),
        Material::STEEL,
    )?;
    let (head_x, head_z, head_t) = (0.14 + neck_length * slope.cos(), -neck_length * slope.sin(), 0.0015);
    let head = part(
        "head",
        PartRole::Working,
        Primitive::Extrusion {
            polygon: vec![
                [0.0, -0.015],
                [0.085, -0.040],
                [0.095, -0.039],
                [0.100, -0.033],
                [0.100, 0.033],
                [0.095, 0.039],
                [0.085, 0.040],
                [0.0, 0.015],
            ],
            thickness: head_t,
        },
        Pose::from_translation(head_x, 0.0, head_z),
        Material::STEEL,
    )?;
    Ok(ToolSpec::new(
        ToolCategory::Spatula,
        "turner",
        vec![handle, neck, head],
        facing_down([0.06, 0.0, 0.0]),
        facing_down([head_x + 0.1, 0.0, head_z - head_t / 2.0]),
        "spatula head",
    )
    .resting_on(-Vector3::z()))
}

/// A claw hammer, 323 mm, ≈ 0.6 kg: an oval wooden handle (32 × 25 mm) into a steel head whose
/// Ø 28 mm face looks down (−z) and whose claw curves up and back (+z).
fn hammer() -> Result<ToolSpec, ToolError> {
    let handle = part(
        "handle",
        PartRole::Handle,
        Primitive::Scaled {
            base: Box::new(lathe_solid(
                &[[0.014, 0.0], [0.016, 0.01], [0.016, 0.26], [0.0145, 0.296]],
                ROUND,
            )),
            scale: [1.0, 0.78125, 1.0],
        },
        along_x(0.0),
        Material::WOOD,
    )?;
    let head_x = 0.309;
    let eye = part(
        "eye",
        PartRole::Body,
        Primitive::Box {
            size: [0.026, 0.022, 0.032],
        },
        Pose::from_translation(head_x, 0.0, 0.0),
        Material::STEEL,
    )?;
    let neck = part(
        "neck",
        PartRole::Body,
        Primitive::Cylinder {
            radius: 0.012,
            length: 0.030,
            segments: ROUND,
        },
        Pose::from_translation(head_x, 0.0, -0.031),
        Material::STEEL,
    )?;
    let face = part(
        "face",
        PartRole::Working,
        Primitive::Cylinder {
            radius: 0.014,
            length: 0.008,
            segments: ROUND,
        },
        Pose::from_translation(head_x, 0.0, -0.050),
        Material::STEEL,
    )?;
    let claw = part(
        "claw",
        PartRole::Body,
        Primitive::Extrusion {
            polygon: vec![
                [0.296, 0.016],
                [0.322, 0.016],
                [0.320, 0.035],
                [0.311, 0.058],
                [0.295, 0.080],
                [0.288, 0.078],
                [0.297, 0.052],
                [0.299, 0.032],
            ],
            thickness: 0.018,
        },
        side_view(0.0),
        Material::STEEL,
    )?;
    Ok(ToolSpec::new(
        ToolCategory::Hammer,
        "claw_hammer",
        vec![handle, eye, neck, face, claw],
        down_onto_side([0.10, 0.0, 0.0]),
        facing_down([head_x, 0.0, -0.054]),
        "hammer face",
    )
    .resting_on(-Vector3::y()))
}

/// A hand brush (dustpan brush), 280 mm: a Ø 24 mm beech handle in line with a 160 × 50 × 25 mm
/// block, nylon bristles 35 mm long pointing down (−z).
fn brush() -> Result<ToolSpec, ToolError> {
    let handle = part(
        "handle",
        PartRole::Handle,
        lathe_solid(&[[0.010, 0.0], [0.012, 0.01], [0.012, 0.12]], ROUND),
        along_x(0.0),
        Material::WOOD,
    )?;
    let block = part(
        "block",
        PartRole::Body,
        Primitive::RoundedBox {
            size: [0.16, 0.05, 0.025],
            radius: 0.01,
            corner_segments: 6,
        },
        Pose::from_translation(0.2, 0.0, 0.0),
        Material::WOOD,
    )?;
    let bristles = part(
        "bristles",
        PartRole::Working,
        Primitive::Box {
            size: [0.15, 0.044, 0.035],
        },
        Pose::from_translation(0.2, 0.0, -0.0125 - 0.0175),
        Material::BRISTLES,
    )?;
    Ok(ToolSpec::new(
        ToolCategory::Brush,
        "hand_brush",
        vec![handle, block, bristles],
        facing_down([0.06, 0.0, 0.0]),
        facing_down([0.2, 0.0, -0.0475]),
        "bristle plane",
    )
    .resting_on(-Vector3::z()))
}

/// A stoneware mug, Ø 80 × 95 mm, 4 mm wall, 6 mm base, with a C-shaped handle (Ø 10 mm
/// section) on +x.
fn cup() -> Result<ToolSpec, ToolError> {
    let body = part(
        "body",
        PartRole::Working,
        Primitive::Lathe {
            profile: vec![
                [0.0, 0.0],
                [0.04, 0.0],
                [0.04, 0.095],
                [0.036, 0.095],
                [0.036, 0.006],
                [0.0, 0.006],
            ],
            segments: ROUND,
        },
        Pose::identity(),
        Material::CERAMIC,
    )?;
    let mut path = vec![[0.037, 0.0, 0.078]];
    path.extend((0..=16).map(|k| {
        let a = PI * f64::from(k) / 16.0;
        [0.040 + 0.022 * a.sin(), 0.0, 0.050 + 0.028 * a.cos()]
    }));
    path.push([0.037, 0.0, 0.022]);
    let handle = part(
        "handle",
        PartRole::Handle,
        Primitive::Tube {
            path,
            radius: 0.005,
            sides: 12,
            closed: false,
        },
        Pose::identity(),
        Material::CERAMIC,
    )?;
    Ok(ToolSpec::new(
        ToolCategory::Cup,
        "mug",
        vec![body, handle],
        sideways_grasp([0.062, 0.0, 0.050]),
        at(-0.038, 0.0, 0.095, rotation(Vector3::z(), PI)),
        "cup mouth",
    )
    .resting_on(-Vector3::z()))
}

/// A Phillips screwdriver, 200 mm: a Ø 30 × 100 mm ABS handle, a Ø 6 mm steel shaft and a
/// conical tip (the cross of a Phillips tip is below mesh resolution, so the model is
/// rotationally symmetric about its axis, like the near-symmetric tool the paper's tracker
/// struggled with).
fn screwdriver() -> Result<ToolSpec, ToolError> {
    let handle = part(
        "handle",
        PartRole::Handle,
        lathe_solid(
            &[
                [0.011, 0.0],
                [0.014, 0.004],
                [0.015, 0.02],
                [0.015, 0.085],
                [0.012, 0.097],
                [0.008, 0.10],
            ],
            ROUND,
        ),
        along_x(0.0),
        Material::ABS,
    )?;
    let shaft = part(
        "shaft",
        PartRole::Body,
        Primitive::Cylinder {
            radius: 0.003,
            length: 0.092,
            segments: 24,
        },
        along_x(0.146),
        Material::STEEL,
    )?;
    let tip = part(
        "tip",
        PartRole::Working,
        Primitive::Frustum {
            bottom_radius: 0.003,
            top_radius: 0.0008,
            length: 0.008,
            segments: 24,
        },
        along_x(0.196),
        Material::STEEL,
    )?;
    Ok(ToolSpec::new(
        ToolCategory::Screwdriver,
        "phillips_screwdriver",
        vec![handle, shaft, tip],
        facing_down([0.05, 0.0, 0.0]),
        pointing_along_x([0.2, 0.0, 0.0]),
        "screwdriver tip",
    )
    .with_symmetry(Symmetry::continuous_about([1.0, 0.0, 0.0], [0.0, 0.0, 0.0]))
    .resting_on(-Vector3::z()))
}

/// A stoneware dinner plate, Ø 250 × 20 mm, on a foot ring; held by its rim, the fingers
/// closing across its 4 mm thickness.
fn plate() -> Result<ToolSpec, ToolError> {
    let plate = part(
        "plate",
        PartRole::Handle,
        Primitive::Lathe {
            profile: vec![
                [0.0, 0.003],
                [0.055, 0.003],
                [0.056, 0.0],
                [0.062, 0.0],
                [0.064, 0.004],
                [0.090, 0.009],
                [0.125, 0.016],
                [0.125, 0.020],
                [0.090, 0.0135],
                [0.060, 0.008],
                [0.0, 0.008],
            ],
            segments: 64,
        },
        Pose::identity(),
        Material::CERAMIC,
    )?;
    // Grasp at r = 112 mm, halfway through the rim: approach radially inward (−x), handle axis
    // tangent (+y), fingers closing vertically.
    let grasp_rotation = Matrix3::from_columns(&[Vector3::y(), -Vector3::z(), -Vector3::x()]);
    let rim_r = 0.112;
    let lower = 0.009 + (rim_r - 0.090) / 0.035 * 0.007;
    let upper = 0.0135 + (rim_r - 0.090) / 0.035 * 0.0065;
    Ok(ToolSpec::new(
        ToolCategory::Plate,
        "dinner_plate",
        vec![plate],
        Pose::from_rotation_matrix(Vector3::new(rim_r, 0.0, 0.5 * (lower + upper)), &grasp_rotation),
        Pose::from_translation(0.0, 0.0, 0.008),
        "plate surface",
    )
    .with_symmetry(Symmetry::continuous_about([0.0, 0.0, 1.0], [0.0, 0.0, 0.0]))
    .resting_on(-Vector3::z()))
}

/// A glue stick with its cap off, Ø 28 × 107 mm: a twist base, the tube with the glue in it, and
/// the exposed glue tip; stands on its base.
fn glue() -> Result<ToolSpec, ToolError> {
    let base = part(
        "twist base",
        PartRole::Body,
        Primitive::Cylinder {
            radius: 0.0142,
            length: 0.010,
            segments: ROUND,
        },
        along_x(0.005),
        Material::POLYPROPYLENE,
    )?;
    let body = part(
        "tube",
        PartRole::Handle,
        Primitive::Cylinder {
            radius: 0.014,
            length: 0.085,
            segments: ROUND,
        },
        along_x(0.0525),
        Material::GLUE_STICK_BODY,
    )?;
    let tip = part(
        "glue",
        PartRole::Working,
        lathe_solid(&[[0.012, 0.0], [0.012, 0.006], [0.009, 0.010], [0.0, 0.012]], ROUND),
        along_x(0.095),
        Material::GLUE,
    )?;
    Ok(ToolSpec::new(
        ToolCategory::Glue,
        "glue_stick",
        vec![base, body, tip],
        facing_down([0.05, 0.0, 0.0]),
        pointing_along_x([0.107, 0.0, 0.0]),
        "glue tip",
    )
    .with_symmetry(Symmetry::continuous_about([1.0, 0.0, 0.0], [0.0, 0.0, 0.0]))
    .resting_on(-Vector3::x()))
}

/// A soap bar, 85 × 55 × 25 mm with rounded corners: symmetric under half turns about each of
/// its axes.
fn soap() -> Result<ToolSpec, ToolError> {
    let bar = part(
        "bar",
        PartRole::Handle,
        Primitive::RoundedBox {
            size: [0.085, 0.055, 0.025],
            radius: 0.012,
            corner_segments: 8,
        },
        Pose::identity(),
        Material::SOAP,
    )?;
    let mut symmetry = Symmetry::none();
    for axis in [[1.0, 0.0, 0.0], [0.0, 1.0, 0.0], [0.0, 0.0, 1.0]] {
        symmetry = symmetry.with_discrete(
            Symmetry::discrete_about(axis, [0.0; 3], 2)
                .map_err(symmetry_error)?
                .discrete,
        );
    }
    Ok(ToolSpec::new(
        ToolCategory::Soap,
        "soap_bar",
        vec![bar],
        facing_down([0.0, 0.0, 0.0]),
        facing_down([0.0, 0.0, -0.0125]),
        "soap face",
    )
    .with_symmetry(symmetry)
    .resting_on(-Vector3::z()))
}

/// A stainless dinner fork, 189 mm: a flat tapered handle and a four-tine head bent up 12°.
fn fork() -> Result<ToolSpec, ToolError> {
    let handle = part(
        "handle",
        PartRole::Handle,
        Primitive::Extrusion {
            polygon: vec![
                [0.0, -0.006],
                [0.004, -0.0095],
                [0.012, -0.011],
                [0.030, -0.0105],
                [0.120, -0.005],
                [0.120, 0.005],
                [0.030, 0.0105],
                [0.012, 0.011],
                [0.004, 0.0095],
                [0.0, 0.006],
            ],
            thickness: 0.0022,
        },
        Pose::identity(),
        Material::STEEL,
    )?;
    // Four 4 mm tines with 3 mm gaps, 40 mm long, on a base widening from 10 to 25 mm.
    let mut comb = vec![[0.0, -0.005], [0.025, -0.0125]];
    let edges = [-0.0125, -0.0085, -0.0055, -0.0015, 0.0015, 0.0055, 0.0085, 0.0125];
    for (k, pair) in edges.chunks(2).enumerate() {
        if k > 0 {
            comb.push([0.030, pair[0]]);
        }
        comb.push([0.070, pair[0]]);
        comb.push([0.070, pair[1]]);
        if k < 3 {
            comb.push([0.030, pair[1]]);
        }
    }
    comb.extend([[0.025, 0.0125], [0.0, 0.005]]);
    let tool_from_head = at(0.120, 0.0, 0.0, rotation(Vector3::y(), -12f64.to_radians()));
    let head = part(
        "head",
        PartRole::Working,
        Primitive::Extrusion {
            polygon: comb,
            thickness: 0.0022,
        },
        tool_from_head,
        Material::STEEL,
    )?;
    Ok(ToolSpec::new(
        ToolCategory::Fork,
        "dinner_fork",
        vec![handle, head],
        facing_down([0.045, 0.0, 0.0]),
        tool_from_head * pointing_along_x([0.070, 0.0, 0.0]),
        "fork tines",
    )
    .resting_on(-Vector3::z()))
}

/// A stainless soup ladle, 345 mm: a flat handle 2.5 mm thick, a neck dropping at 60° and a
/// hemispherical Ø 90 mm bowl (1 mm wall) whose rim is level.
fn ladle() -> Result<ToolSpec, ToolError> {
    let handle = part(
        "handle",
        PartRole::Handle,
        Primitive::Extrusion {
            polygon: vec![
                [0.0, -0.008],
                [0.006, -0.011],
                [0.020, -0.011],
                [0.220, -0.007],
                [0.220, 0.007],
                [0.020, 0.011],
                [0.006, 0.011],
                [0.0, 0.008],
            ],
            thickness: 0.0025,
        },
        Pose::identity(),
        Material::STEEL,
    )?;
    let drop = 60f64.to_radians();
    let neck_length = 0.07;
    let neck = part(
        "neck",
        PartRole::Body,
        Primitive::Box {
            size: [neck_length, 0.012, 0.0025],
        },
        at(
            0.22 + 0.5 * neck_length * drop.cos(),
            0.0,
            -0.5 * neck_length * drop.sin(),
            rotation(Vector3::y(), drop),
        ),
        Material::STEEL,
    )?;
    let (radius, wall) = (0.045, 0.001);
    let rim_x = 0.22 + neck_length * drop.cos();
    let rim_z = -neck_length * drop.sin();
    let bowl = part(
        "bowl",
        PartRole::Working,
        Primitive::Lathe {
            profile: bowl_profile(radius, 0.0, wall, 12),
            segments: ROUND,
        },
        Pose::from_translation(rim_x + radius, 0.0, rim_z),
        Material::STEEL,
    )?;
    Ok(ToolSpec::new(
        ToolCategory::Ladle,
        "soup_ladle",
        vec![handle, neck, bowl],
        facing_down([0.08, 0.0, 0.0]),
        Pose::from_translation(rim_x + radius, 0.0, rim_z - (radius - wall)),
        "ladle bowl",
    )
    .resting_on(-Vector3::z()))
}

/// A balloon whisk, 271 mm: a Ø 26 mm ABS handle and four steel wire loops (8 wires, Ø 2 mm)
/// 45° apart, 64 mm across, crossing at the tip.
fn whisk() -> Result<ToolSpec, ToolError> {
    let handle = part(
        "handle",
        PartRole::Handle,
        lathe_solid(&[[0.010, 0.0], [0.013, 0.008], [0.013, 0.09], [0.010, 0.11]], 32),
        along_x(0.0),
        Material::ABS,
    )?;
    // One loop in the xy plane: out from the handle, round the tip on the axis, and back.
    let branch: Vec<[f64; 2]> = (0..=8)
        .map(|k| {
            let s = f64::from(k) / 8.0;
            [0.11 + 0.10 * s, 0.006 + 0.026 * (FRAC_PI_2 * s).sin()]
        })
        .collect();
    let cap: Vec<[f64; 2]> = (1..=8)
        .map(|k| {
            let a = FRAC_PI_2 * f64::from(k) / 8.0;
            [0.21 + 0.06 * a.sin(), 0.032 * a.cos()]
        })
        .collect();
    let mut path: Vec<[f64; 3]> = branch.iter().chain(&cap).map(|p| [p[0], p[1], 0.0]).collect();
    let mirrored: Vec<[f64; 3]> = branch
        .iter()
        .chain(&cap[..cap.len() - 1])
        .rev()
        .map(|p| [p[0], -p[1], 0.0])
        .collect();
    path.extend(mirrored);
    let mut parts = vec![handle];
    for k in 0..4 {
        parts.push(part(
            &format!("wire loop {k}"),
            PartRole::Working,
            Primitive::Tube {
                path: path.clone(),
                radius: 0.001,
                sides: 8,
                closed: false,
            },
            Pose::from_rotation(rotation(Vector3::x(), f64::from(k) * PI / 4.0)),
            Material::STEEL,
        )?);
    }
    Ok(ToolSpec::new(
        ToolCategory::Whisk,
        "balloon_whisk",
        parts,
        facing_down([0.05, 0.0, 0.0]),
        pointing_along_x([0.27, 0.0, 0.0]),
        "whisk tip",
    )
    .with_symmetry(Symmetry::discrete_about([1.0, 0.0, 0.0], [0.0; 3], 8).map_err(symmetry_error)?)
    .resting_on(-Vector3::z()))
}

/// Closed scissors, 200 mm, in the xz plane (pivot axis along y): a small thumb loop above and
/// a larger finger loop below (ABS), a steel shank the gripper holds, and two 2 mm blades side
/// by side.
fn scissors() -> Result<ToolSpec, ToolError> {
    let ellipse = |cx: f64, y: f64, cz: f64, a: f64, b: f64| -> Vec<[f64; 3]> {
        (0..24)
            .map(|k| {
                let t = std::f64::consts::TAU * f64::from(k) / 24.0;
                [cx + a * t.cos(), y, cz + b * t.sin()]
            })
            .collect()
    };
    let thumb = part(
        "thumb loop",
        PartRole::Body,
        Primitive::Tube {
            path: ellipse(0.036, 0.002, 0.0165, 0.018, 0.011),
            radius: 0.0035,
            sides: 10,
            closed: true,
        },
        Pose::identity(),
        Material::ABS,
    )?;
    let finger = part(
        "finger loop",
        PartRole::Body,
        Primitive::Tube {
            path: ellipse(0.030, -0.002, -0.0185, 0.024, 0.013),
            radius: 0.0035,
            sides: 10,
            closed: true,
        },
        Pose::identity(),
        Material::ABS,
    )?;
    let shank = part(
        "shank",
        PartRole::Handle,
        Primitive::Box {
            size: [0.04, 0.005, 0.034],
        },
        Pose::from_translation(0.07, 0.0, 0.0),
        Material::STEEL,
    )?;
    let upper = part(
        "upper blade",
        PartRole::Working,
        Primitive::Extrusion {
            polygon: vec![[0.09, -0.001], [0.196, -0.001], [0.2, 0.001], [0.09, 0.012]],
            thickness: 0.002,
        },
        side_view(0.001),
        Material::STEEL,
    )?;
    let lower = part(
        "lower blade",
        PartRole::Working,
        Primitive::Extrusion {
            polygon: vec![[0.09, 0.001], [0.09, -0.012], [0.2, -0.001], [0.196, 0.001]],
            thickness: 0.002,
        },
        side_view(-0.001),
        Material::STEEL,
    )?;
    Ok(ToolSpec::new(
        ToolCategory::Scissors,
        "scissors",
        vec![thumb, finger, shank, upper, lower],
        down_onto_side([0.07, 0.0, 0.0]),
        pointing_along_x([0.2, 0.0, 0.0]),
        "blade tip",
    )
    .resting_on(-Vector3::y()))
}

/// Points of an arc of `radius` about `(cx, cy)` from angle `from` to `to` (rad), `steps` steps.
fn arc(cx: f64, cy: f64, radius: f64, from: f64, to: f64, steps: u32) -> Vec<[f64; 2]> {
    (0..=steps)
        .map(|k| {
            let a = from + (to - from) * f64::from(k) / f64::from(steps);
            [cx + radius * a.cos(), cy + radius * a.sin()]
        })
        .collect()
}

/// A 13 mm combination spanner, 170 mm, flat in the xy plane: a ring end at the butt (two
/// half rings, 6 mm thick), a 4 mm shaft and an open-ended jaw head at +x, angled 15°.
fn wrench() -> Result<ToolSpec, ToolError> {
    let (ring_x, outer, inner) = (0.012, 0.012, 0.0075);
    let half_ring = |from: f64| -> Vec<[f64; 2]> {
        let mut p = arc(ring_x, 0.0, outer, from, from + PI, 12);
        p.extend(arc(ring_x, 0.0, inner, from + PI, from, 12));
        p
    };
    let ring_front = part(
        "ring (front half)",
        PartRole::Body,
        Primitive::Extrusion {
            polygon: half_ring(-FRAC_PI_2),
            thickness: 0.006,
        },
        Pose::identity(),
        Material::STEEL,
    )?;
    let ring_back = part(
        "ring (back half)",
        PartRole::Body,
        Primitive::Extrusion {
            polygon: half_ring(FRAC_PI_2),
            thickness: 0.006,
        },
        Pose::identity(),
        Material::STEEL,
    )?;
    let shaft = part(
        "shaft",
        PartRole::Handle,
        Primitive::Extrusion {
            polygon: vec![[0.0205, -0.008], [0.142, -0.006], [0.142, 0.006], [0.0205, 0.008]],
            thickness: 0.004,
        },
        Pose::identity(),
        Material::STEEL,
    )?;
    // The open end: a Ø 29 mm disc about the nut centre with a 13 mm slot, its throat 5 mm
    // behind the centre, opening at 15° to the shaft as on real spanners (which also keeps the
    // flat model from being symmetric under a half turn about its axis).
    let (head_x, head_r, half_slot, throat): (f64, f64, f64, f64) = (0.155, 0.0145, 0.0065, -0.005);
    let jaw_angle = 15f64.to_radians();
    let tip_angle = (half_slot / head_r).asin();
    let mut jaw = arc(0.0, 0.0, head_r, tip_angle, std::f64::consts::TAU - tip_angle, 24);
    jaw.extend([[throat, -half_slot], [throat, half_slot]]);
    let (c, s) = (jaw_angle.cos(), jaw_angle.sin());
    let jaw: Vec<[f64; 2]> = jaw
        .into_iter()
        .map(|p| [c * p[0] - s * p[1], s * p[0] + c * p[1]])
        .collect();
    let tool_from_jaw = at(head_x, 0.0, 0.0, rotation(Vector3::z(), jaw_angle));
    let head = part(
        "open end",
        PartRole::Working,
        Primitive::Extrusion {
            polygon: jaw,
            thickness: 0.005,
        },
        Pose::from_translation(head_x, 0.0, 0.0),
        Material::STEEL,
    )?;
    Ok(ToolSpec::new(
        ToolCategory::Wrench,
        "combination_spanner",
        vec![ring_front, ring_back, shaft, head],
        facing_down([0.08, 0.0, 0.0]),
        tool_from_jaw * pointing_along_x([throat, 0.0, 0.0]),
        "wrench jaw",
    )
    .resting_on(-Vector3::z()))
}

/// A 0.5 l PET water bottle, full, Ø 65 × 210 mm: body with shoulder and neck (water and PET
/// as one effective density) and a Ø 30 mm cap; held round its body.
fn bottle() -> Result<ToolSpec, ToolError> {
    let body = part(
        "body",
        PartRole::Handle,
        lathe_solid(
            &[
                [0.030, 0.0],
                [0.0325, 0.003],
                [0.0325, 0.14],
                [0.028, 0.16],
                [0.016, 0.18],
                [0.0135, 0.19],
            ],
            ROUND,
        ),
        Pose::identity(),
        Material::FILLED_BOTTLE,
    )?;
    let cap = part(
        "cap",
        PartRole::Working,
        Primitive::Cylinder {
            radius: 0.015,
            length: 0.02,
            segments: ROUND,
        },
        Pose::from_translation(0.0, 0.0, 0.2),
        Material::POLYPROPYLENE,
    )?;
    Ok(ToolSpec::new(
        ToolCategory::Bottle,
        "water_bottle",
        vec![body, cap],
        sideways_grasp([0.0, 0.0, 0.09]),
        Pose::from_translation(0.0, 0.0, 0.21),
        "bottle mouth",
    )
    .with_symmetry(Symmetry::continuous_about([0.0, 0.0, 1.0], [0.0, 0.0, 0.0]))
    .resting_on(-Vector3::z()))
}
