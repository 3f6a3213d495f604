//! A stereo depth camera's errors on rendered depth, so that the pipeline is benchmarked on
//! depth like a RealSense D435's instead of the renderer's exact depth.
//!
//! An active stereo camera measures disparity `d = f·B/z` (focal length `f` in pixels, baseline
//! `B`) and its error is roughly constant in disparity, so depth error grows with the square of
//! the distance: `σ_z ≈ z²·σ_d/(f·B)` — Intel's figure for the D435 (B = 50 mm, σ_d ≈ 0.08 px at
//! 848 × 480, where f ≈ 447 px) gives about 0.9 mm at half a metre and 3.6 mm at a metre; the
//! error in depth does not depend on the resolution the image is resampled to. Three effects are modelled:
//!
//! - **Disparity noise**, Gaussian, part of it per pixel and part of it smooth over a few pixels
//!   (block matching correlates neighbours): each pixel's disparity is perturbed and turned back
//!   into depth.
//! - **The stereo shadow**: background just left of a nearer object is hidden from the second
//!   imager (to the right of the reference one) and has no depth — a band `f·B·(1/z_near − 1/z_far)`
//!   pixels wide.
//! - **Quantisation** to the depth unit, 1 mm (the episode format's depth is in millimetres).
//!
//! Not modelled: structures thinner than the matching window lost or smeared, specular and dark
//! surfaces without texture, the projector pattern, temporal noise correlation.

use rand::Rng;
use rand_distr::{Distribution, StandardNormal};
use serde::{Deserialize, Serialize};

/// Settings of [`StereoDepthNoise::apply`]; the defaults are a RealSense D435's.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct StereoDepthNoise {
    /// Distance between the two imagers (m).
    pub baseline_m: f64,
    /// The imagers' focal length (px) at `reference_width`, the resolution disparity is
    /// matched at. Depth aligned to a colour camera keeps the depth imagers' error in metres.
    pub focal_px: f64,
    /// RMS disparity error (px) at `reference_width`.
    pub disparity_rms_px: f64,
    /// Image width (px) disparity is matched at.
    pub reference_width: u32,
    /// Share of the disparity variance that is smooth over `correlation_px`, in `[0, 1]`; the
    /// rest is independent per pixel.
    pub correlated_share: f64,
    /// Spacing (px at `reference_width`, scaled to the depth image, at least one of its pixels)
    /// of the smooth part's random grid: about the matching window.
    pub correlation_px: f64,
    /// Drop the pixels the second imager cannot see (the stereo shadow).
    pub stereo_shadow: bool,
}

impl Default for StereoDepthNoise {
    /// A RealSense D435: 50 mm baseline, 87° horizontal field of view at 848 wide (f ≈ 447 px),
    /// 0.08 px RMS disparity error, half of it smooth over 8 px, the stereo shadow.
    fn default() -> Self {
        Self {
            baseline_m: 0.05,
            focal_px: 447.0,
            disparity_rms_px: 0.08,
            reference_width: 848,
            correlated_share: 0.5,
            correlation_px: 8.0,
            stereo_shadow: true,
        }
    }
}

/// A setting of [`StereoDepthNoise`] out of range: the field, its value and why.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
#[error("{field} = {value}: {reason}")]
pub struct DepthNoiseError {
    /// The field (`"depth_noise.baseline_m"`, …).
    pub field: &'static str,
    /// Its value.
    pub value: String,
    /// What it must be.
    pub reason: &'static str,
}

impl StereoDepthNoise {
    /// Checks every field; the error names the first one out of range.
    pub fn validate(&self) -> Result<(), DepthNoiseError> {
        let bad = |field, value: String, reason| Err(DepthNoiseError { field, value, reason });
        if !(self.baseline_m > 0.0 && self.baseline_m <= 1.0) {
            return bad(
                "depth_noise.baseline_m",
                self.baseline_m.to_string(),
                "must be in (0, 1] m",
            );
        }
        if !(self.focal_px >= 1.0 && self.focal_px <= 1e5) {
            return bad(
                "depth_noise.focal_px",
                self.focal_px.to_string(),
                "must be in [1, 1e5] px",
            );
        }
        if !(self.disparity_rms_px >= 0.0 && self.disparity_rms_px <= 10.0) {
            return bad(
                "depth_noise.disparity_rms_px",
                self.disparity_rms_px.to_string(),
                "must be in [0, 10] px",
            );
        }
        if !(16..=8192).contains(&self.reference_width) {
            return bad(
                "depth_noise.reference_width",
                self.reference_width.to_string(),
                "must be in 16..=8192 px",
            );
        }
        if !(0.0..=1.0).contains(&self.correlated_share) {
            return bad(
                "depth_noise.correlated_share",
                self.correlated_share.to_string(),
                "must be in [0, 1]",
            );
        }
        if !(self.correlation_px >= 1.0 && self.correlation_px <= 256.0) {
            return bad(
                "depth_noise.correlation_px",
                self.correlation_px.to_string(),
                "must be in [1, 256] px",
            );
        }
        Ok(())
    }

    /// The depth error's standard deviation (m) at distance `z_m` (shadow and quantisation
    /// aside): `z²·σ_d/(f·B)`.
    pub fn depth_sigma_m(&self, z_m: f64) -> f64 {
        z_m * z_m * self.disparity_rms_px / (self.focal_px * self.baseline_m)
    }

    /// Applies the camera's errors to `depth_mm` (row-major, `width` × `height`, 0 = no depth)
    /// of an image with horizontal focal length `fx` px (the stereo shadow's width in its
    /// pixels), drawing from `rng`.
    pub fn apply<R: Rng + ?Sized>(&self, depth_mm: &mut [u16], width: usize, height: usize, fx: f64, rng: &mut R) {
        if width == 0 || height == 0 || depth_mm.len() != width * height {
            return;
        }
        let scale = width as f64 / f64::from(self.reference_width);
        let smooth = smooth_field(width, height, (self.correlation_px * scale).max(1.0), rng);
        let (share_smooth, share_white) = (self.correlated_share.sqrt(), (1.0 - self.correlated_share).sqrt());
        // The shadow in the image's own geometry.
        let shadowed = if self.stereo_shadow {
            let fb = fx * self.baseline_m;
            let disparity: Vec<f64> = depth_mm
                .iter()
                .map(|&mm| if mm == 0 { 0.0 } else { fb / (f64::from(mm) * 1e-3) })
                .collect();
            stereo_shadow(&disparity, width, height)
        } else {
            vec![false; depth_mm.len()]
        };
        // The noise in the imagers' geometry, where it is matched.
        let fb = self.focal_px * self.baseline_m;
        for (i, out) in depth_mm.iter_mut().enumerate() {
            if *out == 0 {
                continue;
            }
            if shadowed[i] {
                *out = 0;
                continue;
            }
            let white: f64 = StandardNormal.sample(rng);
            let d = fb / (f64::from(*out) * 1e-3)
                + self.disparity_rms_px * (share_smooth * smooth[i] + share_white * white);
            *out = if d > 0.0 {
                (fb / d * 1000.0).round().clamp(1.0, 65535.0) as u16
            } else {
                0
            };
        }
    }
}

/// Unit-variance noise that varies smoothly: standard normal draws on a grid `step` px
/// apart, bilinearly interpolated and rescaled per pixel to variance 1.
fn smooth_field<R: Rng + ?Sized>(width: usize, height: usize, step: f64, rng: &mut R) -> Vec<f64> {
    let (gw, gh) = (
        (width as f64 / step).ceil() as usize + 2,
        (height as f64 / step).ceil() as usize + 2,
    );
    let grid: Vec<f64> = (0..gw * gh).map(|_| StandardNormal.sample(rng)).collect();
    let mut field = Vec::with_capacity(width * height);
    for v in 0..height {
        let y = v as f64 / step;
        let (y0, b) = (y.floor() as usize, y.fract());
        for u in 0..width {
            let x = u as f64 / step;
            let (x0, a) = (x.floor() as usize, x.fract());
            let w = [(1.0 - a) * (1.0 - b), a * (1.0 - b), (1.0 - a) * b, a * b];
            let g = [
                grid[y0 * gw + x0],
                grid[y0 * gw + x0 + 1],
                grid[(y0 + 1) * gw + x0],
                grid[(y0 + 1) * gw + x0 + 1],
            ];
            let value: f64 = w.iter().zip(&g).map(|(w, g)| w * g).sum();
            let norm = w.iter().map(|w| w * w).sum::<f64>().sqrt();
            field.push(value / norm);
        }
    }
    field
}

/// Pixels the second imager, to the right of the reference one, cannot see: scanning each row
/// from the right, a pixel whose position in the second image (`u − disparity`) is not left of
/// every nearer-right pixel's is covered there by something nearer. `disparity` is 0 where
/// there is no depth (such pixels neither cast nor receive a shadow).
fn stereo_shadow(disparity: &[f64], width: usize, height: usize) -> Vec<bool> {
    let mut shadowed = vec![false; disparity.len()];
    for v in 0..height {
        let mut leftmost = f64::INFINITY;
        for u in (0..width).rev() {
            let i = v * width + u;
            let d = disparity[i];
            if d <= 0.0 {
                continue;
            }
            let x = u as f64 - d;
            // Half a pixel of slack: neighbours on one slanted surface are not each other's
            // occluders.
            if x > leftmost + 0.5 {
                shadowed[i] = true;
            } else {
                leftmost = leftmost.min(x);
            }
        }
    }
    shadowed
}

#[cfg(test)]
mod tests {
    use super::*;
    use rand::SeedableRng;
    use rand_chacha::ChaCha8Rng;

    /// Sample standard deviation of `values`.
    fn std_dev(values: &[f64]) -> f64 {
        let n = values.len() as f64;
        let mean = values.iter().sum::<f64>() / n;
        (values.iter().map(|v| (v - mean).powi(2)).sum::<f64>() / (n - 1.0)).sqrt()
    }

    #[test]
    fn depth_error_grows_with_the_square_of_the_distance_as_the_d435_figure_says() {
        let noise = StereoDepthNoise {
            stereo_shadow: false,
            ..StereoDepthNoise::default()
        };
        let (w, h) = (320usize, 240usize);
        let fx = crate::episode::Intrinsics::d435(w as u32, h as u32).fx;
        let mut rng = ChaCha8Rng::seed_from_u64(3);
        let mut sigmas = Vec::new();
        for z_mm in [500u16, 1000, 2000] {
            let mut depth = vec![z_mm; w * h];
            noise.apply(&mut depth, w, h, fx, &mut rng);
            let errors: Vec<f64> = depth.iter().map(|&d| (f64::from(d) - f64::from(z_mm)) * 1e-3).collect();
            let measured = std_dev(&errors);
            let expected = noise.depth_sigma_m(f64::from(z_mm) * 1e-3);
            // Quantisation to 1 mm adds 1/12 mm² of variance.
            let expected = (expected * expected + 1e-6 / 12.0).sqrt();
            assert!(
                (measured / expected - 1.0).abs() < 0.1,
                "z {z_mm} mm: σ {:.2} mm measured, {:.2} mm expected",
                measured * 1e3,
                expected * 1e3
            );
            sigmas.push(measured);
        }
        // About a millimetre at half a metre: the D435's own figure.
        assert!(
            (0.6e-3..1.5e-3).contains(&sigmas[0]),
            "σ at 0.5 m {:.2} mm",
            sigmas[0] * 1e3
        );
        assert!(sigmas[2] / sigmas[1] > 3.5 && sigmas[1] / sigmas[0] > 3.0, "{sigmas:?}");
    }

    #[test]
    fn background_left_of_a_near_object_is_in_the_stereo_shadow_and_nothing_else_is() {
        // A 1 m wall with a 0.5 m block at columns 100..140; f·B = 10 px·m, so the block's
        // disparity is 20 px, the wall's 10 px: f·B·(1/0.5 − 1/1) = 10 px of wall left of the
        // block are hidden from the second imager; the last, at column 90, lands exactly on the
        // block's edge there and is kept.
        let (w, h) = (200usize, 4usize);
        let fx = 200.0;
        let mut depth = vec![1000u16; w * h];
        for v in 0..h {
            for u in 100..140 {
                depth[v * w + u] = 500;
            }
        }
        let noise = StereoDepthNoise {
            disparity_rms_px: 0.0,
            ..StereoDepthNoise::default()
        };
        let mut rng = ChaCha8Rng::seed_from_u64(0);
        noise.apply(&mut depth, w, h, fx, &mut rng);
        let row: Vec<u16> = depth[w..2 * w].to_vec();
        let dropped: Vec<usize> = (0..w).filter(|&u| row[u] == 0).collect();
        assert_eq!(dropped, (91..100).collect::<Vec<_>>(), "the shadow");
        assert!(row[..91].iter().all(|&d| d == 1000) && row[140..].iter().all(|&d| d == 1000));
        assert!(
            row[100..140].iter().all(|&d| d == 500),
            "the block itself keeps its depth"
        );
    }

    #[test]
    fn pixels_without_depth_stay_without_and_a_bad_setting_is_named() {
        let (w, h) = (32usize, 8usize);
        let mut depth: Vec<u16> = (0..w * h).map(|i| if i % 3 == 0 { 0 } else { 700 }).collect();
        let before = depth.clone();
        let mut rng = ChaCha8Rng::seed_from_u64(1);
        StereoDepthNoise::default().apply(&mut depth, w, h, 30.0, &mut rng);
        for (a, b) in before.iter().zip(&depth) {
            if *a == 0 {
                assert_eq!(*b, 0);
            }
        }
        let bad = StereoDepthNoise {
            correlated_share: 1.5,
            ..StereoDepthNoise::default()
        };
        let message = bad.validate().unwrap_err().to_string();
        assert!(message.contains("depth_noise.correlated_share"), "{message}");
        assert!(StereoDepthNoise::default().validate().is_ok());
    }
}
