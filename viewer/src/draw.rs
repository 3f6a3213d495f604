//! CPU-built draw data for the line renderer: trajectories as screen-independent ribbons, pose
//! axes, and predicted horizons fading along their length.

use nalgebra::{Point3, Vector3};

use crate::gpu::LineVertex;

/// Triangles (three vertices each) for the line renderer.
#[derive(Debug, Clone, Default, PartialEq)]
pub struct LineBatch {
    /// The vertices, three per triangle.
    pub vertices: Vec<LineVertex>,
}

fn f32x3(p: &Point3<f64>) -> [f32; 3] {
    [p.x as f32, p.y as f32, p.z as f32]
}

impl LineBatch {
    /// An empty batch.
    pub fn new() -> Self {
        Self::default()
    }

    /// A polyline through `points` as a ribbon `width` wide (m), facing `view_dir` (from the eye
    /// into the scene), coloured `rgba`; with `fade`, alpha falls linearly to 15% at the end
    /// (a predicted horizon). Segments shorter than 1 µm are skipped.
    pub fn polyline(
        &mut self,
        points: &[Point3<f64>],
        width: f64,
        view_dir: &Vector3<f64>,
        rgba: [f32; 4],
        fade: bool,
    ) {
        let n = points.len();
        if n < 2 {
            return;
        }
        let alpha = |i: usize| {
            if fade {
                rgba[3] * (1.0 - 0.85 * i as f32 / (n - 1) as f32)
            } else {
                rgba[3]
            }
        };
        for (i, pair) in points.windows(2).enumerate() {
            let (a, b) = (pair[0], pair[1]);
            let along = b - a;
            if along.norm() < 1e-6 {
                continue;
            }
            let side = along
                .cross(view_dir)
                .try_normalize(1e-12)
                .unwrap_or_else(|| along.cross(&Vector3::z()).try_normalize(1e-12).unwrap_or(Vector3::x()))
                * (width / 2.0);
            let colour = |k: usize| [rgba[0], rgba[1], rgba[2], alpha(k)];
            let v = |p: Point3<f64>, k: usize| LineVertex {
                position: f32x3(&p),
                colour: colour(k),
            };
            let (a0, a1, b0, b1) = (a - side, a + side, b - side, b + side);
            self.vertices
                .extend([v(a0, i), v(a1, i), v(b1, i + 1), v(a0, i), v(b1, i + 1), v(b0, i + 1)]);
        }
    }

    /// Red, green and blue axes `length` long at a pose given by its origin and axes.
    pub fn axes(&mut self, origin: &Point3<f64>, axes: [Vector3<f64>; 3], length: f64, view_dir: &Vector3<f64>) {
        let colours = [[0.9, 0.15, 0.15, 1.0], [0.15, 0.8, 0.2, 1.0], [0.2, 0.35, 0.95, 1.0]];
        for (axis, colour) in axes.iter().zip(colours) {
            self.polyline(
                &[*origin, origin + axis * length],
                length * 0.06,
                view_dir,
                colour,
                false,
            );
        }
    }

    /// Number of triangles.
    pub fn triangles(&self) -> usize {
        self.vertices.len() / 3
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_polyline_is_two_triangles_per_segment_of_the_given_width() {
        let mut batch = LineBatch::new();
        let points = [
            Point3::new(0.0, 0.0, 0.0),
            Point3::new(1.0, 0.0, 0.0),
            Point3::new(1.0, 1.0, 0.0),
        ];
        batch.polyline(&points, 0.02, &-Vector3::z(), [1.0, 0.5, 0.0, 1.0], false);
        assert_eq!(batch.triangles(), 4);
        // The first segment's corners are 1 cm either side of the x axis.
        let ys: Vec<f32> = batch.vertices[..6].iter().map(|v| v.position[1]).collect();
        assert!(ys.iter().all(|y| (y.abs() - 0.01).abs() < 1e-6), "{ys:?}");
        // Degenerate input draws nothing.
        let mut empty = LineBatch::new();
        empty.polyline(&points[..1], 0.02, &-Vector3::z(), [1.0; 4], false);
        empty.polyline(&[points[0], points[0]], 0.02, &-Vector3::z(), [1.0; 4], false);
        assert_eq!(empty.triangles(), 0);
    }

    #[test]
    fn a_faded_horizon_loses_alpha_along_its_length() {
        let mut batch = LineBatch::new();
        let points: Vec<Point3<f64>> = (0..5).map(|k| Point3::new(k as f64 * 0.1, 0.0, 0.0)).collect();
        batch.polyline(&points, 0.01, &-Vector3::z(), [0.0, 0.6, 1.0, 1.0], true);
        let first = batch.vertices.first().unwrap().colour[3];
        let last = batch.vertices.last().unwrap().colour[3];
        assert_eq!(first, 1.0);
        assert!((last - 0.15).abs() < 1e-6, "{last}");
        let mut axes = LineBatch::new();
        axes.axes(
            &Point3::origin(),
            [Vector3::x(), Vector3::y(), Vector3::z()],
            0.1,
            &Vector3::new(1.0, 1.0, -1.0),
        );
        assert_eq!(axes.triangles(), 6);
    }
}
