//! Triangle setup and coverage: fixed-point edge functions with the top-left fill rule, and
//! polygon clipping in camera space.

/// Subpixel precision of snapped vertex coordinates (bits).
pub(crate) const SUBPIXEL_BITS: u32 = 8;
const ONE: i64 = 1 << SUBPIXEL_BITS;

/// A vertex in screen space: snapped pixel coordinates (1/256 px units) and `1/z`.
#[derive(Debug, Clone, Copy, Default, PartialEq)]
pub(crate) struct ScreenVertex {
    pub x: i64,
    pub y: i64,
    pub inv_z: f64,
}

impl ScreenVertex {
    /// Snaps pixel coordinates `(u, v)`; the caller keeps them within the guard band.
    pub fn new(u: f64, v: f64, inv_z: f64) -> Self {
        Self {
            x: (u * ONE as f64).round() as i64,
            y: (v * ONE as f64).round() as i64,
            inv_z,
        }
    }
}

/// Twice the signed area of `(a, b, c)` (1/256 px units squared): positive when the triangle
/// is clockwise on screen (y down), i.e. its counter-clockwise side faces away from the camera.
#[inline(always)]
pub(crate) fn signed_area2(a: &ScreenVertex, b: &ScreenVertex, c: &ScreenVertex) -> i64 {
    (b.x - a.x) * (c.y - a.y) - (b.y - a.y) * (c.x - a.x)
}

fn div_floor(a: i64, b: i64) -> i64 {
    a.div_euclid(b)
}

fn div_ceil(a: i64, b: i64) -> i64 {
    -(-a).div_euclid(b)
}

/// Calls `plot(pixel_index, inv_z)` for every pixel sample (integer coordinates) covered by
/// the triangle, clipped to the `width × height` image; `area2` is
/// [`signed_area2`] of `v`. Either orientation is drawn.
#[inline(always)]
pub(crate) fn rasterize<F: FnMut(usize, f32)>(
    mut v: [ScreenVertex; 3],
    mut area2: i64,
    width: usize,
    height: usize,
    mut plot: F,
) {
    if area2 == 0 {
        return;
    }
    if area2 < 0 {
        v.swap(1, 2);
        area2 = -area2;
    }
    let min_x = v[0].x.min(v[1].x).min(v[2].x);
    let max_x = v[0].x.max(v[1].x).max(v[2].x);
    let min_y = v[0].y.min(v[1].y).min(v[2].y);
    let max_y = v[0].y.max(v[1].y).max(v[2].y);
    let x0 = div_ceil(min_x, ONE).max(0);
    let x1 = div_floor(max_x, ONE).min(width as i64 - 1);
    let y0 = div_ceil(min_y, ONE).max(0);
    let y1 = div_floor(max_y, ONE).min(height as i64 - 1);
    if x0 > x1 || y0 > y1 {
        return;
    }
    // Edge i is opposite vertex i; its function is that vertex's barycentric weight · area2.
    let (px, py) = (x0 * ONE, y0 * ONE);
    let mut row = [0i64; 3];
    let mut step_x = [0i64; 3];
    let mut step_y = [0i64; 3];
    let mut exact = [0f64; 3];
    for i in 0..3 {
        let a = v[(i + 1) % 3];
        let b = v[(i + 2) % 3];
        let (dx, dy) = (b.x - a.x, b.y - a.y);
        let e = dx * (py - a.y) - dy * (px - a.x);
        // Top-left rule: a sample exactly on an edge belongs to the triangle only when the
        // edge is a left edge (going up on screen) or a top edge (horizontal, going right).
        let top_left = dy < 0 || (dy == 0 && dx > 0);
        exact[i] = e as f64;
        row[i] = e - i64::from(!top_left);
        step_x[i] = -dy * ONE;
        step_y[i] = dx * ONE;
    }
    // 1/z is affine in screen space: interpolate it with the barycentric weights.
    let inv_area = 1.0 / area2 as f64;
    let iz = [v[0].inv_z, v[1].inv_z, v[2].inv_z];
    let dot = |w: [f64; 3]| (w[0] * iz[0] + w[1] * iz[1] + w[2] * iz[2]) * inv_area;
    let z_origin = dot(exact);
    let z_dx = dot([step_x[0] as f64, step_x[1] as f64, step_x[2] as f64]);
    let z_dy = dot([step_y[0] as f64, step_y[1] as f64, step_y[2] as f64]);
    let z_dx32 = z_dx as f32;
    for y in y0..=y1 {
        let base = (y as usize) * width;
        let z_row = (z_origin + z_dy * (y - y0) as f64) as f32;
        let mut e = row;
        let mut entered = false;
        for x in x0..=x1 {
            if (e[0] | e[1] | e[2]) >= 0 {
                entered = true;
                plot(base + x as usize, z_row + z_dx32 * (x - x0) as f32);
            } else if entered {
                // The triangle is convex: once a row's span is left it does not come back.
                break;
            }
            e[0] += step_x[0];
            e[1] += step_x[1];
            e[2] += step_x[2];
        }
        for i in 0..3 {
            row[i] += step_y[i];
        }
    }
}

/// A clipping half-space in camera coordinates: inside where `n·p + d ≥ 0`.
#[derive(Debug, Clone, Copy, Default, PartialEq)]
pub(crate) struct Plane {
    pub n: [f32; 3],
    pub d: f32,
}

impl Plane {
    #[inline(always)]
    pub fn eval(&self, p: &[f32; 3]) -> f32 {
        self.n[0] * p[0] + self.n[1] * p[1] + self.n[2] * p[2] + self.d
    }
}

/// Most vertices a triangle can have after clipping by `CLIP_PLANES` planes.
pub(crate) const MAX_CLIPPED: usize = 3 + CLIP_PLANES;
/// Planes a triangle is clipped by: near, left, right, top, bottom.
pub(crate) const CLIP_PLANES: usize = 5;

/// Clips the triangle `tri` by `planes` (Sutherland–Hodgman, order preserved); writes the
/// convex polygon to `out` and returns its vertex count (0 when nothing is left).
pub(crate) fn clip_triangle(
    tri: [[f32; 3]; 3],
    planes: &[Plane; CLIP_PLANES],
    out: &mut [[f32; 3]; MAX_CLIPPED],
) -> usize {
    let mut a = [[0f32; 3]; MAX_CLIPPED];
    let mut b = [[0f32; 3]; MAX_CLIPPED];
    a[..3].copy_from_slice(&tri);
    let mut n = 3;
    for plane in planes {
        let mut m = 0;
        for i in 0..n {
            let p = a[i];
            let q = a[(i + 1) % n];
            let (dp, dq) = (plane.eval(&p), plane.eval(&q));
            if dp >= 0.0 && m < MAX_CLIPPED {
                b[m] = p;
                m += 1;
            }
            if (dp >= 0.0) != (dq >= 0.0) && m < MAX_CLIPPED {
                let t = dp / (dp - dq);
                b[m] = [
                    p[0] + t * (q[0] - p[0]),
                    p[1] + t * (q[1] - p[1]),
                    p[2] + t * (q[2] - p[2]),
                ];
                m += 1;
            }
        }
        n = m;
        a = b;
        if n < 3 {
            return 0;
        }
    }
    *out = a;
    n
}

#[cfg(test)]
mod tests {
    use super::*;

    fn sv(u: f64, v: f64) -> ScreenVertex {
        ScreenVertex::new(u, v, 1.0)
    }

    fn coverage(tris: &[[ScreenVertex; 3]], w: usize, h: usize) -> Vec<u32> {
        let mut hits = vec![0u32; w * h];
        for t in tris {
            let area = signed_area2(&t[0], &t[1], &t[2]);
            rasterize(*t, area, w, h, |i, _| hits[i] += 1);
        }
        hits
    }

    #[test]
    fn shared_edges_cover_each_pixel_once() {
        // A fan of 16 triangles around (20, 20), with vertices on pixel centres and between.
        let c = sv(20.0, 20.0);
        let ring: Vec<ScreenVertex> = (0..16)
            .map(|k| {
                let a = std::f64::consts::TAU * f64::from(k) / 16.0;
                sv(20.0 + 15.0 * a.cos(), 20.0 + 15.0 * a.sin())
            })
            .collect();
        let tris: Vec<_> = (0..16).map(|k| [c, ring[k], ring[(k + 1) % 16]]).collect();
        let hits = coverage(&tris, 40, 40);
        assert!(hits.iter().all(|&n| n <= 1), "a pixel was drawn twice");
        // No gaps: every sample well inside the 16-gon (inradius 14.7 px) is covered.
        for y in 0..40usize {
            for x in 0..40usize {
                let r = ((x as f64 - 20.0).powi(2) + (y as f64 - 20.0).powi(2)).sqrt();
                if r < 14.0 {
                    assert_eq!(hits[y * 40 + x], 1, "gap at ({x}, {y})");
                }
            }
        }
    }

    #[test]
    fn axis_aligned_square_covers_top_left_samples_only() {
        // [10, 20) × [10, 20) with corners exactly on samples: 10 × 10 pixels.
        let (a, b, c, d) = (sv(10.0, 10.0), sv(20.0, 10.0), sv(20.0, 20.0), sv(10.0, 20.0));
        for tris in [[[a, b, c], [a, c, d]], [[a, c, b], [a, d, c]]] {
            let hits = coverage(&tris, 32, 32);
            assert_eq!(hits.iter().sum::<u32>(), 100);
            assert!(hits.iter().all(|&n| n <= 1));
            assert_eq!(hits[10 * 32 + 10], 1);
            assert_eq!(hits[20 * 32 + 20], 0);
        }
    }

    #[test]
    fn clipping_by_near_plane_keeps_the_front_part() {
        let near = Plane {
            n: [0.0, 0.0, 1.0],
            d: -1.0,
        };
        let all = Plane { n: [0.0; 3], d: 1.0 };
        let planes = [near, all, all, all, all];
        let mut out = [[0f32; 3]; MAX_CLIPPED];
        let n = clip_triangle([[0.0, 0.0, -1.0], [1.0, 0.0, 3.0], [0.0, 1.0, 3.0]], &planes, &mut out);
        assert_eq!(n, 4);
        assert!(out[..n].iter().all(|p| p[2] >= 1.0 - 1e-6));
        let n = clip_triangle([[0.0, 0.0, -1.0], [1.0, 0.0, -3.0], [0.0, 1.0, 0.5]], &planes, &mut out);
        assert_eq!(n, 0);
    }
}
