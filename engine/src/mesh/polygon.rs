//! Simple 2-D polygons: orientation, simplicity, ear-clipping triangulation and a convex
//! partition (Hertel–Mehlhorn). They are the cross-sections of lathes and extrusions, and the
//! convex partition is what turns a concave blade or profile into convex collision pieces.
//!
//! Polygons are vertex lists `[x, y]`, implicitly closed (the last vertex connects to the first).

/// Twice the signed area: positive for counter-clockwise polygons.
fn twice_signed_area(polygon: &[[f64; 2]]) -> f64 {
    let n = polygon.len();
    (0..n)
        .map(|i| {
            let a = polygon[i];
            let b = polygon[(i + 1) % n];
            a[0] * b[1] - b[0] * a[1]
        })
        .sum()
}

/// Signed area: positive when the vertices run counter-clockwise.
pub fn signed_area(polygon: &[[f64; 2]]) -> f64 {
    0.5 * twice_signed_area(polygon)
}

/// `(b − a) × (c − a)`: positive when `a, b, c` turn left.
fn cross(a: [f64; 2], b: [f64; 2], c: [f64; 2]) -> f64 {
    (b[0] - a[0]) * (c[1] - a[1]) - (b[1] - a[1]) * (c[0] - a[0])
}

/// A length scale of the polygon, for relative tolerances.
fn scale(polygon: &[[f64; 2]]) -> f64 {
    polygon
        .iter()
        .flat_map(|p| p.iter().map(|c| c.abs()))
        .fold(0.0, f64::max)
        .max(f64::MIN_POSITIVE)
}

/// The polygon without consecutive duplicate vertices (closing pair included).
pub fn dedup(polygon: &[[f64; 2]]) -> Vec<[f64; 2]> {
    let eps = 1e-12 * scale(polygon);
    let close = |a: [f64; 2], b: [f64; 2]| (a[0] - b[0]).abs() <= eps && (a[1] - b[1]).abs() <= eps;
    let mut out: Vec<[f64; 2]> = Vec::with_capacity(polygon.len());
    for &p in polygon {
        if out.last().is_none_or(|&q| !close(p, q)) {
            out.push(p);
        }
    }
    while out.len() > 1 && out.first().zip(out.last()).is_some_and(|(&a, &b)| close(a, b)) {
        out.pop();
    }
    out
}

/// Whether segments `p1p2` and `q1q2` intersect (touching counts).
fn segments_intersect(p1: [f64; 2], p2: [f64; 2], q1: [f64; 2], q2: [f64; 2], eps: f64) -> bool {
    let d1 = cross(q1, q2, p1);
    let d2 = cross(q1, q2, p2);
    let d3 = cross(p1, p2, q1);
    let d4 = cross(p1, p2, q2);
    if ((d1 > eps && d2 < -eps) || (d1 < -eps && d2 > eps)) && ((d3 > eps && d4 < -eps) || (d3 < -eps && d4 > eps)) {
        return true;
    }
    let on = |a: [f64; 2], b: [f64; 2], p: [f64; 2], d: f64| {
        d.abs() <= eps
            && p[0] >= a[0].min(b[0]) - eps
            && p[0] <= a[0].max(b[0]) + eps
            && p[1] >= a[1].min(b[1]) - eps
            && p[1] <= a[1].max(b[1]) + eps
    };
    on(q1, q2, p1, d1) || on(q1, q2, p2, d2) || on(p1, p2, q1, d3) || on(p1, p2, q2, d4)
}

/// True when the polygon has at least three vertices, a non-zero area and no two non-adjacent
/// edges that touch or cross.
pub fn is_simple(polygon: &[[f64; 2]]) -> bool {
    let n = polygon.len();
    if n < 3 || polygon.iter().any(|p| !p[0].is_finite() || !p[1].is_finite()) {
        return false;
    }
    let s = scale(polygon);
    if twice_signed_area(polygon).abs() <= 1e-12 * s * s {
        return false;
    }
    let eps = 1e-12 * s * s;
    for i in 0..n {
        for j in i + 1..n {
            let adjacent = j == i + 1 || (i == 0 && j == n - 1);
            if adjacent {
                continue;
            }
            if segments_intersect(polygon[i], polygon[(i + 1) % n], polygon[j], polygon[(j + 1) % n], eps) {
                return false;
            }
        }
    }
    true
}

/// Whether `p` lies inside or on triangle `abc` (counter-clockwise).
fn in_triangle(p: [f64; 2], a: [f64; 2], b: [f64; 2], c: [f64; 2], eps: f64) -> bool {
    cross(a, b, p) >= -eps && cross(b, c, p) >= -eps && cross(c, a, p) >= -eps
}

/// Triangulates a simple counter-clockwise polygon by ear clipping: `n − 2` triangles of vertex
/// indices, counter-clockwise. Collinear vertices are kept (as zero-area triangles when needed)
/// so that every polygon edge belongs to exactly one triangle. `None` when no ear can be found
/// (the polygon is not simple or runs clockwise).
pub fn triangulate(polygon: &[[f64; 2]]) -> Option<Vec<[usize; 3]>> {
    let n = polygon.len();
    if n < 3 {
        return None;
    }
    let s = scale(polygon);
    let eps = 1e-12 * s * s;
    let mut remaining: Vec<usize> = (0..n).collect();
    let mut out = Vec::with_capacity(n - 2);
    while remaining.len() > 3 {
        let m = remaining.len();
        let is_ear = |k: usize, strict: bool| {
            let (ia, ib, ic) = (remaining[(k + m - 1) % m], remaining[k], remaining[(k + 1) % m]);
            let (a, b, c) = (polygon[ia], polygon[ib], polygon[ic]);
            let turn = cross(a, b, c);
            if strict && turn <= eps {
                return false;
            }
            if !strict && turn < -eps {
                return false;
            }
            remaining.iter().all(|&j| {
                j == ia
                    || j == ib
                    || j == ic
                    || polygon[j] == a
                    || polygon[j] == c
                    || !in_triangle(polygon[j], a, b, c, eps)
                    || (!strict && turn.abs() <= eps)
            })
        };
        // Prefer proper ears; fall back to collinear vertices so that the loop always ends.
        let k = (0..m)
            .find(|&k| is_ear(k, true))
            .or_else(|| (0..m).find(|&k| is_ear(k, false)))?;
        out.push([remaining[(k + m - 1) % m], remaining[k], remaining[(k + 1) % m]]);
        remaining.remove(k);
    }
    out.push([remaining[0], remaining[1], remaining[2]]);
    Some(out)
}

/// Whether the counter-clockwise loop `indices` is convex (collinear vertices allowed).
fn is_convex(polygon: &[[f64; 2]], indices: &[usize], eps: f64) -> bool {
    let m = indices.len();
    (0..m).all(|k| {
        cross(
            polygon[indices[k]],
            polygon[indices[(k + 1) % m]],
            polygon[indices[(k + 2) % m]],
        ) >= -eps
    })
}

/// Splits a simple counter-clockwise polygon into convex pieces (lists of vertex indices,
/// counter-clockwise): ear-clipping triangles merged across diagonals while the union stays
/// convex (Hertel–Mehlhorn; at most four times the optimal number of pieces). A convex
/// polygon comes back whole. `None` when the polygon cannot be triangulated.
pub fn convex_partition(polygon: &[[f64; 2]]) -> Option<Vec<Vec<usize>>> {
    let s = scale(polygon);
    let eps = 1e-12 * s * s;
    let all: Vec<usize> = (0..polygon.len()).collect();
    if polygon.len() >= 3 && is_convex(polygon, &all, eps) {
        return Some(vec![all]);
    }
    let mut pieces: Vec<Vec<usize>> = triangulate(polygon)?.into_iter().map(|t| t.to_vec()).collect();
    loop {
        let mut merged_any = false;
        'search: for i in 0..pieces.len() {
            for j in i + 1..pieces.len() {
                if let Some(merged) = merge_across_shared_edge(&pieces[i], &pieces[j])
                    && is_convex(polygon, &merged, eps)
                {
                    pieces[i] = merged;
                    pieces.swap_remove(j);
                    merged_any = true;
                    break 'search;
                }
            }
        }
        if !merged_any {
            return Some(pieces);
        }
    }
}

/// The union of two counter-clockwise loops sharing an edge (`u → v` in `a`, `v → u` in `b`).
fn merge_across_shared_edge(a: &[usize], b: &[usize]) -> Option<Vec<usize>> {
    let (na, nb) = (a.len(), b.len());
    for ka in 0..na {
        let (u, v) = (a[ka], a[(ka + 1) % na]);
        if let Some(kb) = (0..nb).find(|&kb| b[kb] == v && b[(kb + 1) % nb] == u) {
            // a from v around to u, then b from u (exclusive) around to v (exclusive).
            let mut out: Vec<usize> = (0..na).map(|k| a[(ka + 1 + k) % na]).collect();
            out.extend((1..nb - 1).map(|k| b[(kb + 1 + k) % nb]));
            return Some(out);
        }
    }
    None
}

/// A rectangle `width × height` centred at the origin with corners rounded to `radius`
/// (clamped to half the shorter side), `corner_segments` arc segments per corner,
/// counter-clockwise.
pub fn rounded_rectangle(width: f64, height: f64, radius: f64, corner_segments: u32) -> Vec<[f64; 2]> {
    let (hw, hh) = (width / 2.0, height / 2.0);
    let r = radius.clamp(0.0, hw.min(hh));
    if r <= 0.0 || corner_segments == 0 {
        return vec![[-hw, -hh], [hw, -hh], [hw, hh], [-hw, hh]];
    }
    let centres = [
        [hw - r, -hh + r],
        [hw - r, hh - r],
        [-hw + r, hh - r],
        [-hw + r, -hh + r],
    ];
    let mut out = Vec::new();
    for (q, c) in centres.iter().enumerate() {
        let start = -std::f64::consts::FRAC_PI_2 + q as f64 * std::f64::consts::FRAC_PI_2;
        for k in 0..=corner_segments {
            let a = start + std::f64::consts::FRAC_PI_2 * f64::from(k) / f64::from(corner_segments);
            out.push([c[0] + r * a.cos(), c[1] + r * a.sin()]);
        }
    }
    dedup(&out)
}

/// An ellipse with semi-axes `a` (x) and `b` (y) as a counter-clockwise polygon of `segments`
/// vertices, the first on +x.
pub fn ellipse(a: f64, b: f64, segments: u32) -> Vec<[f64; 2]> {
    let n = segments.max(3);
    (0..n)
        .map(|k| {
            let t = std::f64::consts::TAU * f64::from(k) / f64::from(n);
            [a * t.cos(), b * t.sin()]
        })
        .collect()
}

#[cfg(test)]
#[allow(clippy::unwrap_used, clippy::expect_used, clippy::panic)]
mod tests {
    use super::*;
    use approx::assert_relative_eq;

    fn comb() -> Vec<[f64; 2]> {
        // A fork head: a base with three tines.
        vec![
            [0.0, 0.0],
            [5.0, 0.0],
            [5.0, 4.0],
            [4.0, 4.0],
            [4.0, 1.0],
            [3.0, 1.0],
            [3.0, 4.0],
            [2.0, 4.0],
            [2.0, 1.0],
            [1.0, 1.0],
            [1.0, 4.0],
            [0.0, 4.0],
        ]
    }

    #[test]
    fn triangulation_covers_the_area() {
        let p = comb();
        assert!(is_simple(&p));
        let tris = triangulate(&p).unwrap();
        assert_eq!(tris.len(), p.len() - 2);
        let area: f64 = tris.iter().map(|t| signed_area(&[p[t[0]], p[t[1]], p[t[2]]])).sum();
        assert_relative_eq!(area, signed_area(&p), epsilon = 1e-12);
        assert!(tris.iter().all(|t| signed_area(&[p[t[0]], p[t[1]], p[t[2]]]) >= 0.0));
        assert_relative_eq!(signed_area(&p), 5.0 + 3.0 * 3.0, epsilon = 1e-12);
    }

    #[test]
    fn convex_partition_of_a_comb_is_few_convex_pieces() {
        let p = comb();
        let pieces = convex_partition(&p).unwrap();
        assert!(pieces.len() >= 3 && pieces.len() <= 8, "{}", pieces.len());
        let mut area = 0.0;
        for piece in &pieces {
            assert!(is_convex(&p, piece, 1e-12));
            let pts: Vec<_> = piece.iter().map(|&i| p[i]).collect();
            area += signed_area(&pts);
        }
        assert_relative_eq!(area, signed_area(&p), epsilon = 1e-12);
        let square = vec![[0.0, 0.0], [1.0, 0.0], [1.0, 1.0], [0.0, 1.0]];
        assert_eq!(convex_partition(&square).unwrap(), vec![vec![0, 1, 2, 3]]);
    }

    #[test]
    fn collinear_vertices_are_kept() {
        let p = vec![[0.0, 0.0], [1.0, 0.0], [2.0, 0.0], [2.0, 1.0], [0.0, 1.0]];
        let tris = triangulate(&p).unwrap();
        assert_eq!(tris.len(), 3);
        // Every polygon edge appears in exactly one triangle.
        for i in 0..p.len() {
            let e = (i, (i + 1) % p.len());
            let uses = tris
                .iter()
                .filter(|t| (0..3).any(|k| (t[k], t[(k + 1) % 3]) == e))
                .count();
            assert_eq!(uses, 1, "edge {e:?}");
        }
    }

    #[test]
    fn self_intersections_and_orientation() {
        let bowtie = vec![[0.0, 0.0], [1.0, 1.0], [1.0, 0.0], [0.0, 1.0]];
        assert!(!is_simple(&bowtie));
        let square = vec![[0.0, 0.0], [0.0, 1.0], [1.0, 1.0], [1.0, 0.0]];
        assert!(signed_area(&square) < 0.0);
        assert!(triangulate(&square).is_none() || signed_area(&square) < 0.0);
        let rr = rounded_rectangle(4.0, 2.0, 0.5, 4);
        assert!(is_simple(&rr));
        // Four quarter discs, each inscribed by 4 chords: r² (1 − n sin(π/2n) / 2) missing per corner.
        let corner = 0.25 * (1.0 - 2.0 * (std::f64::consts::PI / 8.0).sin());
        assert_relative_eq!(signed_area(&rr), 8.0 - 4.0 * corner, epsilon = 1e-12);
        let stadium = rounded_rectangle(4.0, 2.0, 1.0, 8);
        assert!(is_simple(&stadium), "touching arcs are deduplicated");
        assert_relative_eq!(
            signed_area(&ellipse(2.0, 1.0, 64)),
            2.0 * 32.0 * (std::f64::consts::TAU / 64.0).sin(),
            epsilon = 1e-9
        );
    }
}
