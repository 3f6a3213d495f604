//! The scene of a human clip apart from the tool, hand and props: colours (of the tool's
//! parts, the sleeve, the background), the table, and the allocentric and egocentric camera
//! paths.

use std::f64::consts::{FRAC_PI_2, TAU};

use nalgebra::{Point3, Vector3};
use rand::Rng;
use rand_chacha::ChaCha8Rng;

use crate::episode::Intrinsics;
use crate::mesh::{MeshError, primitives};
use crate::pose::Pose;
use crate::render::{Camera, RenderError, Scene};

use super::HumanClipConfig;
use super::motions::{rot, uniform};

// ---------------------------------------------------------------------------------------------
// Appearance.

/// A colour from hue, saturation and value in `[0, 1]`.
pub(super) fn hsv(hue: f64, saturation: f64, value: f64) -> [u8; 3] {
    let h = (hue.rem_euclid(1.0)) * 6.0;
    let c = value * saturation;
    let x = c * (1.0 - ((h % 2.0) - 1.0).abs());
    let (r, g, b) = match h as u32 {
        0 => (c, x, 0.0),
        1 => (x, c, 0.0),
        2 => (0.0, c, x),
        3 => (0.0, x, c),
        4 => (x, 0.0, c),
        _ => (c, 0.0, x),
    };
    let m = value - c;
    [r, g, b].map(|v| ((v + m).clamp(0.0, 1.0) * 255.0).round() as u8)
}

/// `colour` with each channel scaled by `factor`.
pub(super) fn shade(colour: [u8; 3], factor: f64) -> [u8; 3] {
    colour.map(|v| (f64::from(v) * factor).round().clamp(0.0, 255.0) as u8)
}

pub(super) fn mix_colour(a: [u8; 3], b: [u8; 3], s: f64) -> [u8; 3] {
    std::array::from_fn(|k| (f64::from(a[k]) * (1.0 - s) + f64::from(b[k]) * s).round() as u8)
}

/// A plausible colour for a tool part of `material`; `tint` picks the plastic colour, shared by
/// the parts of one tool.
pub(super) fn material_colour(material: &str, tint: f64, rng: &mut ChaCha8Rng) -> [u8; 3] {
    const PLASTICS: [[u8; 3]; 8] = [
        [35, 35, 38],
        [200, 40, 35],
        [40, 75, 170],
        [35, 130, 65],
        [230, 185, 40],
        [235, 235, 230],
        [230, 110, 30],
        [120, 60, 150],
    ];
    let plastic = PLASTICS[((tint * PLASTICS.len() as f64) as usize).min(PLASTICS.len() - 1)];
    let jitter = uniform(rng, 0.9, 1.1);
    let base = match material {
        "wood" => mix_colour([150, 98, 55], [215, 170, 115], rng.random::<f64>()),
        "steel" => mix_colour([140, 145, 152], [205, 208, 212], rng.random::<f64>()),
        "aluminium" => [200, 202, 206],
        "ceramic" => mix_colour([240, 236, 226], plastic, 0.35 * rng.random::<f64>()),
        "nylon bristles (bundle)" => mix_colour([40, 35, 30], [200, 170, 120], rng.random::<f64>()),
        "soap" => hsv(rng.random::<f64>(), 0.25, 0.95),
        "stick glue" => [238, 236, 228],
        "PET bottle full of water" => [170, 200, 228],
        _ => plastic,
    };
    shade(base, jitter)
}

pub(super) enum SceneError {
    Mesh(MeshError),
    Render(RenderError),
}

/// The table: planks of one wood or laminate, each a little lighter or darker, top at z = 0,
/// 1.8 × 1.6 m around `centre`.
pub(super) fn add_table(scene: &mut Scene, centre: &Vector3<f64>, rng: &mut ChaCha8Rng) -> Result<(), SceneError> {
    const TOPS: [[u8; 3]; 6] = [
        [196, 150, 100],
        [150, 100, 62],
        [225, 215, 195],
        [120, 122, 125],
        [90, 120, 95],
        [235, 235, 232],
    ];
    let base = shade(
        TOPS[((rng.random::<f64>() * TOPS.len() as f64) as usize).min(TOPS.len() - 1)],
        uniform(rng, 0.85, 1.1),
    );
    let along_x = rng.random::<f64>() < 0.5;
    let planks = 8;
    let (long, wide) = (1.8, 1.6 / f64::from(planks));
    let size = if along_x {
        [long, wide, 0.03]
    } else {
        [wide, long, 0.03]
    };
    let mesh = primitives::box_mesh(size).map_err(SceneError::Mesh)?;
    let id = scene.add_mesh(&mesh).map_err(SceneError::Render)?;
    for k in 0..planks {
        let offset = (f64::from(k) - (f64::from(planks) - 1.0) / 2.0) * wide;
        let (x, y) = if along_x { (0.0, offset) } else { (offset, 0.0) };
        let colour = shade(base, uniform(rng, 0.9, 1.1));
        scene
            .add_object(
                id,
                Pose::from_translation(centre.x + x, centre.y + 0.1 + y, -0.015),
                0,
                colour,
            )
            .map_err(SceneError::Render)?;
    }
    Ok(())
}

// ---------------------------------------------------------------------------------------------
// Cameras.

/// A static camera looking at the middle of the tool's path from a random direction (never
/// from straight behind the person), far enough for the whole path to stay in view.
pub(super) fn allocentric_camera(
    tool_centres: &[Vector3<f64>],
    tool_diameter: f64,
    intrinsics: &Intrinsics,
    config: &HumanClipConfig,
    rng: &mut ChaCha8Rng,
) -> Result<Pose, RenderError> {
    let (centre, radius) = bounding_sphere(tool_centres);
    let radius = radius + 0.5 * tool_diameter;
    let half_fov = (intrinsics.cy / intrinsics.fy)
        .atan()
        .min((intrinsics.cx / intrinsics.fx).atan());
    let fit = radius / (0.85 * half_fov).sin();
    let [c0, c1] = config.camera_distance_m;
    let distance = uniform(rng, c0, c1).max(fit);
    let azimuth = -FRAC_PI_2 + uniform(rng, 0.6, TAU - 0.6);
    let elevation = uniform(rng, 25f64.to_radians(), 65f64.to_radians());
    let eye = centre
        + distance
            * Vector3::new(
                elevation.cos() * azimuth.cos(),
                elevation.cos() * azimuth.sin(),
                elevation.sin(),
            );
    let roll = uniform(rng, -0.07, 0.07);
    let camera = Camera::look_at(
        intrinsics.clone(),
        Point3::from(eye),
        Point3::from(centre),
        Vector3::z(),
    )?;
    Ok(camera.world_from_camera * Pose::from_rotation(rot(&Vector3::z(), roll)))
}

/// A head-mounted camera: above and behind the hand, looking at the tool through a first-order
/// lag (the gaze follows the hand late), the head drifting a little after it and bobbing.
pub(super) fn egocentric_cameras(
    tool_centres: &[Vector3<f64>],
    times: &[f64],
    rng: &mut ChaCha8Rng,
) -> Result<Vec<Pose>, RenderError> {
    let (centre, _) = bounding_sphere(tool_centres);
    let head = centre
        + Vector3::new(
            uniform(rng, -0.10, 0.02),
            uniform(rng, -0.45, -0.35),
            uniform(rng, 0.38, 0.50),
        );
    let lag_s = uniform(rng, 0.12, 0.25);
    let follow = uniform(rng, 0.2, 0.4);
    let bob_hz = uniform(rng, 1.4, 2.2);
    let bob_phase = uniform(rng, 0.0, TAU);
    let bob = Vector3::new(
        uniform(rng, 0.002, 0.006),
        uniform(rng, 0.002, 0.005),
        uniform(rng, 0.004, 0.010),
    );
    let sway_hz = uniform(rng, 0.2, 0.5);
    let roll_amplitude = uniform(rng, 0.01, 0.04);
    let intrinsics = Intrinsics::d435(64, 48);
    let mut gaze = tool_centres.first().copied().unwrap_or(centre);
    let mut previous_t = times.first().copied().unwrap_or(0.0);
    let mut out = Vec::with_capacity(times.len());
    for (&t, tool_centre) in times.iter().zip(tool_centres) {
        let alpha = 1.0 - (-(t - previous_t).max(0.0) / lag_s).exp();
        previous_t = t;
        gaze += alpha * (tool_centre - gaze);
        let target = gaze + 0.4 * (tool_centre - gaze);
        let phase = TAU * bob_hz * t + bob_phase;
        let wobble = Vector3::new(
            bob.x * (0.5 * phase).sin() + 0.02 * (TAU * sway_hz * t).sin(),
            bob.y * (0.5 * phase).cos(),
            bob.z * phase.sin(),
        );
        let eye = head + follow * (gaze - centre) + wobble;
        let camera = Camera::look_at(
            intrinsics.clone(),
            Point3::from(eye),
            Point3::from(target),
            Vector3::z(),
        )?;
        let roll = roll_amplitude * (TAU * sway_hz * t + 1.0).sin();
        out.push(camera.world_from_camera * Pose::from_rotation(rot(&Vector3::z(), roll)));
    }
    Ok(out)
}

/// Centre of the points' bounding box and the largest distance from it.
fn bounding_sphere(points: &[Vector3<f64>]) -> (Vector3<f64>, f64) {
    let Some(first) = points.first() else {
        return (Vector3::zeros(), 0.0);
    };
    let (lo, hi) = points
        .iter()
        .fold((*first, *first), |(lo, hi), p| (lo.inf(p), hi.sup(p)));
    let centre = (lo + hi) / 2.0;
    let radius = points.iter().map(|p| (p - centre).norm()).fold(0.0, f64::max);
    (centre, radius)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn hsv_primaries() {
        assert_eq!(hsv(0.0, 1.0, 1.0), [255, 0, 0]);
        assert_eq!(hsv(1.0 / 3.0, 1.0, 1.0), [0, 255, 0]);
        assert_eq!(hsv(0.5, 0.0, 0.5), [128, 128, 128]);
    }
}
