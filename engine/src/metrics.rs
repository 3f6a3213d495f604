//! Pose error metrics of the BOP toolkit and of the YCB-Video evaluation (PoseCNN, FoundationPose).
//!
//! Every function compares an estimate `pred` with a ground truth `gt`. Both are poses of the same
//! kind, e.g. `camera_from_object`: they map model points (object frame, metres) into a common
//! frame. Definitions follow `bop_toolkit_lib/pose_error.py`:
//!
//! | function | BOP | definition |
//! |---|---|---|
//! | [`translation_error`] | `te` | `‖t_gt − t_pred‖` (m) |
//! | [`rotation_error_deg`] | `re` | `acos(clamp((tr(R_pred R_gtᵀ) − 1) / 2, −1, 1))` (deg) |
//! | [`add`] | `add` | `mean_p ‖pred·p − gt·p‖` (m) |
//! | [`add_s`] | `adi` | `mean_p min_q ‖gt·p − pred·q‖` (m), exact nearest neighbour |
//! | [`mssd`] | `mssd` | `min_S max_p ‖pred·p − (gt·S)·p‖` (m) |
//! | [`mspd`] | `mspd` | `min_S max_p ‖π(K, pred·p) − π(K, (gt·S)·p)‖` (px) |
//!
//! plus the symmetry-aware [`add_sym`] and [`rotation_error_sym_deg`] (minimum over `gt·S`), the
//! area under the accuracy–threshold curve [`auc`] (YCB-Video toolbox `VOCap`) and
//! [`auc_sampled`] (FoundationPose `compute_auc_sklearn`), and [`evaluate_sequence`], which computes
//! them all for a tracked sequence. Symmetry transforms `S` come from
//! [`crate::symmetry::Symmetry::transformations`]; an empty list means "identity only".
//!
//! Inputs are checked (empty or non-finite points, non-finite poses, mismatched lengths) and
//! reported as [`MetricsError`]; nothing here panics.

use nalgebra::{Matrix3, Point3, Vector3};
use serde::{Deserialize, Serialize};

use crate::pose::Pose;

/// The ADD / ADD-S threshold of the YCB-Video AUC: 10 cm.
pub const DEFAULT_AUC_MAX_THRESHOLD_M: f64 = 0.1;

/// Most thresholds [`auc_sampled`] evaluates, so a tiny step cannot allocate without bound.
const MAX_AUC_SAMPLES: f64 = 1e7;

/// Errors from the metrics: bad inputs, named.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum MetricsError {
    /// The model point set was empty.
    #[error("no model points given")]
    NoModelPoints,
    /// A list that needs at least one entry was empty.
    #[error("{what} is empty")]
    Empty {
        /// Which input, e.g. `errors` or `predicted poses`.
        what: &'static str,
    },
    /// Two lists that must correspond had different lengths.
    #[error("{left} has {left_len} entries but {right} has {right_len}")]
    LengthMismatch {
        /// The first list.
        left: &'static str,
        /// Its length.
        left_len: usize,
        /// The second list.
        right: &'static str,
        /// Its length.
        right_len: usize,
    },
    /// A value was NaN or infinite.
    #[error("{what} {index}: value is not finite ({value})")]
    NotFinite {
        /// Which input: `pred pose`, `gt pose` (index: `vec(P)` entry), `model point`,
        /// `symmetry transform`, `pred pose of frame`, `gt pose of frame`, `error` (index: position
        /// in the list) or `camera matrix` (index: row-major entry).
        what: &'static str,
        /// Position of the offending entry (see `what`).
        index: usize,
        /// The value.
        value: f64,
    },
    /// A threshold or step was not a finite positive number (or would need too many samples).
    #[error("{what} must be finite and positive (and not tiny), got {value}")]
    BadThreshold {
        /// Which argument.
        what: &'static str,
        /// The value given.
        value: f64,
    },
    /// A pose error passed to an AUC was negative.
    #[error("error {index} is negative ({value})")]
    NegativeError {
        /// Position in the list.
        index: usize,
        /// The value.
        value: f64,
    },
    /// A model point projects from behind the camera (projective depth ≤ 0), so its pixel is
    /// undefined. Callers evaluating a diverged tracker may count this as a miss.
    #[error("model point {index} has projective depth {depth} under the {pose} pose (behind the camera)")]
    BehindCamera {
        /// `pred` or `gt`.
        pose: &'static str,
        /// The model point.
        index: usize,
        /// Its depth `(K·x)_z`.
        depth: f64,
    },
}

/// BOP `te`: distance between the two translations (m). NaN in, NaN out.
pub fn translation_error(pred: &Pose, gt: &Pose) -> f64 {
    (gt.translation() - pred.translation()).norm()
}

/// BOP `re`: geodesic rotation error (deg), `acos((tr(R_pred · R_gtᵀ) − 1) / 2)` with the
/// argument clamped to `[−1, 1]` against rounding. In `[0, 180]`; NaN in, NaN out.
pub fn rotation_error_deg(pred: &Pose, gt: &Pose) -> f64 {
    let relative = pred.rotation_matrix() * gt.rotation_matrix().transpose();
    let cos = (0.5 * (relative.trace() - 1.0)).clamp(-1.0, 1.0);
    cos.acos().to_degrees()
}

/// Symmetry-aware rotation and translation error (deg, m): `re` and `te` against the `gt·S`
/// nearest `pred` in rotation (`gt` itself when `symmetry_transforms` is empty). A tool whose
/// symmetry axis misses its origin (a rolling pin flipped end for end) moves its origin under
/// `S`: its plain `te` counts the flip, this one does not.
pub fn pose_error_sym(pred: &Pose, gt: &Pose, symmetry_transforms: &[Pose]) -> (f64, f64) {
    let (re, nearest) = symmetry_transforms
        .iter()
        .map(|s| {
            let equivalent = gt * s;
            (rotation_error_deg(pred, &equivalent), equivalent)
        })
        .min_by(|a, b| a.0.total_cmp(&b.0))
        .unwrap_or_else(|| (rotation_error_deg(pred, gt), *gt));
    (re, translation_error(pred, &nearest))
}

/// Symmetry-aware rotation error (deg): `min_S re(pred, gt·S)` over `symmetry_transforms`
/// (identity alone when empty). Never larger than [`rotation_error_deg`] when the list contains
/// the identity, as [`crate::symmetry::Symmetry::transformations`] always does.
pub fn rotation_error_sym_deg(pred: &Pose, gt: &Pose, symmetry_transforms: &[Pose]) -> f64 {
    if symmetry_transforms.is_empty() {
        return rotation_error_deg(pred, gt);
    }
    symmetry_transforms
        .iter()
        .map(|s| rotation_error_deg(pred, &(gt * s)))
        .fold(f64::INFINITY, f64::min)
}

/// ADD (Hinterstoisser et al. 2012; BOP `add`): mean distance between corresponding model
/// points under the two poses (m).
///
/// ```
/// use nalgebra::Point3;
/// use p2pt_engine::{metrics, pose::Pose};
/// let points = [Point3::new(0.0, 0.0, 0.0), Point3::new(0.1, 0.0, 0.0)];
/// let e = metrics::add(&Pose::from_translation(0.0, 0.01, 0.0), &Pose::identity(), &points).unwrap();
/// assert!((e - 0.01).abs() < 1e-15);
/// ```
pub fn add(pred: &Pose, gt: &Pose, model_points: &[Point3<f64>]) -> Result<f64, MetricsError> {
    check_pose(pred, "pred pose")?;
    check_pose(gt, "gt pose")?;
    check_points(model_points)?;
    Ok(add_unchecked(pred, gt, model_points))
}

/// ADD-S (BOP `adi`): for each model point under `gt`, the distance to the nearest model point
/// under `pred`, averaged (m). Exact: a k-d tree over the model points answers the nearest
/// neighbour queries, in the object frame of `pred` (distances are unchanged by the rigid map).
pub fn add_s(pred: &Pose, gt: &Pose, model_points: &[Point3<f64>]) -> Result<f64, MetricsError> {
    check_pose(pred, "pred pose")?;
    check_pose(gt, "gt pose")?;
    check_points(model_points)?;
    Ok(add_s_unchecked(&KdTree::new(model_points), pred, gt, model_points))
}

/// Symmetry-aware ADD: `min_S ADD(pred, gt·S)`, the ADD against the closest symmetric
/// equivalent of the ground truth (identity alone when `symmetry_transforms` is empty). Unlike
/// ADD-S it keeps point correspondences, so it does not reward a wrong pose that merely overlaps.
pub fn add_sym(
    pred: &Pose,
    gt: &Pose,
    model_points: &[Point3<f64>],
    symmetry_transforms: &[Pose],
) -> Result<f64, MetricsError> {
    check_pose(pred, "pred pose")?;
    check_pose(gt, "gt pose")?;
    check_points(model_points)?;
    check_transforms(symmetry_transforms)?;
    Ok(min_over_symmetries(gt, symmetry_transforms, |gt_sym| {
        add_unchecked(pred, gt_sym, model_points)
    }))
}

/// MSSD (BOP `mssd`, BOP challenge 2019): `min_S max_p ‖pred·p − (gt·S)·p‖` (m).
pub fn mssd(
    pred: &Pose,
    gt: &Pose,
    model_points: &[Point3<f64>],
    symmetry_transforms: &[Pose],
) -> Result<f64, MetricsError> {
    check_pose(pred, "pred pose")?;
    check_pose(gt, "gt pose")?;
    check_points(model_points)?;
    check_transforms(symmetry_transforms)?;
    Ok(min_over_symmetries(gt, symmetry_transforms, |gt_sym| {
        model_points
            .iter()
            .map(|p| (pred.transform_point(p) - gt_sym.transform_point(p)).norm())
            .fold(0.0, f64::max)
    }))
}

/// MSPD (BOP `mspd`): `min_S max_p ‖π(pred·p) − π((gt·S)·p)‖` in pixels, with the pinhole
/// projection `π(x) = (K·x)_xy / (K·x)_z` of BOP's `misc.project_pts` and intrinsics `k` (3×3).
/// A point behind the camera under either pose is an error ([`MetricsError::BehindCamera`]).
pub fn mspd(
    pred: &Pose,
    gt: &Pose,
    model_points: &[Point3<f64>],
    k: &Matrix3<f64>,
    symmetry_transforms: &[Pose],
) -> Result<f64, MetricsError> {
    check_pose(pred, "pred pose")?;
    check_pose(gt, "gt pose")?;
    check_points(model_points)?;
    check_transforms(symmetry_transforms)?;
    if let Some((index, &value)) = k.transpose().iter().enumerate().find(|(_, v)| !v.is_finite()) {
        return Err(MetricsError::NotFinite {
            what: "camera matrix",
            index,
            value,
        });
    }
    let pred_px = project_all(k, pred, model_points, "pred")?;
    let identity = [Pose::identity()];
    let transforms = if symmetry_transforms.is_empty() {
        &identity[..]
    } else {
        symmetry_transforms
    };
    let mut best = f64::INFINITY;
    for s in transforms {
        let gt_px = project_all(k, &(gt * s), model_points, "gt")?;
        let worst = pred_px
            .iter()
            .zip(&gt_px)
            .map(|(a, b)| (a - b).norm())
            .fold(0.0, f64::max);
        best = best.min(worst);
    }
    Ok(best)
}

/// Area under the accuracy–threshold curve for thresholds `0 ..= max_threshold`, normalised to
/// `[0, 1]`: the `VOCap` AUC of the YCB-Video toolbox (PoseCNN, Xiang et al. 2018;
/// `plot_accuracy_keyframe.m`), which YCB-Video results for ADD and ADD-S (`max_threshold` =
/// 0.1 m, [`DEFAULT_AUC_MAX_THRESHOLD_M`]) are reported with.
///
/// With `n` errors, those above `max_threshold` (or infinite) are misses; the others sorted,
/// `d_1 ≤ … ≤ d_m`, have accuracy `a_k = k / n`, and with `d_0 = 0`
///
/// `AUC = [ Σ_{k=1..m} (d_k − d_{k−1}) · a_k  +  (max_threshold − d_m) · a_m ] / max_threshold`
///
/// (the toolbox's `mrec = [0; d; 0.1]`, `mpre = [0; a; a_m]`, `sum(diff(mrec) .* mpre(2:end)) * 10`:
/// each interval takes the accuracy at its right end). All errors 0 give 1, all misses give 0.
/// NaN or negative errors and an empty list are errors.
pub fn auc(errors: &[f64], max_threshold: f64) -> Result<f64, MetricsError> {
    check_threshold(max_threshold, "max_threshold")?;
    let sorted = sorted_errors(errors)?;
    let n = sorted.len() as f64;
    let mut area = 0.0;
    let mut previous = 0.0;
    let mut hits = 0usize;
    for &d in sorted.iter().take_while(|&&d| d <= max_threshold) {
        hits += 1;
        area += (d - previous) * (hits as f64 / n);
        previous = d;
    }
    area += (max_threshold - previous) * (hits as f64 / n);
    Ok(area / max_threshold)
}

/// The AUC as FoundationPose computes it (`Utils.compute_auc_sklearn(errs, max_val, step)`):
/// accuracy `Y_i = #{e ≤ X_i} / n` sampled at `X_i = i · step` for the
/// `⌈(max_threshold + step) / step⌉` values of `np.arange(0, max_val + step, step)`, integrated by
/// the trapezoidal rule (`sklearn.metrics.auc`) and divided by `max_threshold`. FoundationPose
/// uses `max_val = 0.1`, `step = 0.001` (101 samples). The count gets a relative slack of 1e-12,
/// so that a quotient like `0.15 / 0.05 = 3.0000000000000004` does not add a sample beyond
/// `max_threshold` as `np.arange` would. It differs slightly from [`auc`], which integrates the
/// step function exactly but at the right end of each interval.
pub fn auc_sampled(errors: &[f64], max_threshold: f64, step: f64) -> Result<f64, MetricsError> {
    check_threshold(max_threshold, "max_threshold")?;
    check_threshold(step, "step")?;
    let samples = ((max_threshold + step) / step * (1.0 - 1e-12)).ceil();
    if samples > MAX_AUC_SAMPLES {
        return Err(MetricsError::BadThreshold {
            what: "step",
            value: step,
        });
    }
    let sorted = sorted_errors(errors)?;
    let n = sorted.len() as f64;
    let mut hits = 0usize;
    let mut area = 0.0;
    let mut previous: Option<(f64, f64)> = None;
    // `samples` is an integer in 1..=1e7, so the cast is exact.
    for i in 0..samples as usize {
        let x = i as f64 * step;
        while sorted.get(hits).is_some_and(|&e| e <= x) {
            hits += 1;
        }
        let y = hits as f64 / n;
        if let Some((x0, y0)) = previous {
            area += (x - x0) * (y0 + y) / 2.0;
        }
        previous = Some((x, y));
    }
    Ok(area / max_threshold)
}

/// Every `⌈len / max_n⌉`-th-or-so element, evenly by index (`i · len / max_n` for
/// `i = 0 .. max_n`), or all of them when there are at most `max_n`: a deterministic subset of
/// model vertices to evaluate on.
pub fn subsample<T: Clone>(points: &[T], max_n: usize) -> Vec<T> {
    let n = points.len();
    if n <= max_n {
        return points.to_vec();
    }
    // u128 so that i · n cannot overflow.
    (0..max_n)
        .filter_map(|i| points.get((i as u128 * n as u128 / max_n as u128) as usize))
        .cloned()
        .collect()
}

/// Per-frame errors of a tracked sequence and their AUCs; serializable for JSON reports.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct PoseErrors {
    /// ADD per frame (m).
    pub add_m: Vec<f64>,
    /// ADD-S per frame (m).
    pub add_s_m: Vec<f64>,
    /// BOP `re` per frame (deg).
    pub rotation_error_deg: Vec<f64>,
    /// Symmetry-aware rotation error per frame (deg); equals `rotation_error_deg` without
    /// symmetries.
    pub rotation_error_sym_deg: Vec<f64>,
    /// BOP `te` per frame (m).
    pub translation_error_m: Vec<f64>,
    /// Symmetry-aware `te` per frame (m): against the symmetric equivalent of the ground truth
    /// nearest in rotation ([`pose_error_sym`]). Empty in reports written before it existed.
    #[serde(default)]
    pub translation_error_sym_m: Vec<f64>,
    /// [`auc`] of the ADD errors.
    pub auc_add: f64,
    /// [`auc`] of the ADD-S errors.
    pub auc_add_s: f64,
    /// The AUC's largest threshold (m).
    pub auc_max_threshold_m: f64,
}

/// All the per-frame errors of a sequence (`preds[i]` against `gts[i]`) and the ADD / ADD-S AUC
/// up to `auc_max_threshold_m` ([`DEFAULT_AUC_MAX_THRESHOLD_M`] for YCB-Video numbers). Inputs are
/// checked once; the nearest-neighbour index is built once for the whole sequence.
pub fn evaluate_sequence(
    preds: &[Pose],
    gts: &[Pose],
    model_points: &[Point3<f64>],
    symmetry_transforms: &[Pose],
    auc_max_threshold_m: f64,
) -> Result<PoseErrors, MetricsError> {
    if preds.len() != gts.len() {
        return Err(MetricsError::LengthMismatch {
            left: "predicted poses",
            left_len: preds.len(),
            right: "ground-truth poses",
            right_len: gts.len(),
        });
    }
    if preds.is_empty() {
        return Err(MetricsError::Empty {
            what: "predicted poses",
        });
    }
    check_threshold(auc_max_threshold_m, "auc_max_threshold_m")?;
    check_points(model_points)?;
    check_transforms(symmetry_transforms)?;
    for (frames, what) in [(preds, "pred pose of frame"), (gts, "gt pose of frame")] {
        if let Some((index, pose)) = frames.iter().enumerate().find(|(_, p)| !p.is_finite()) {
            let value = pose.to_vec16().into_iter().find(|v| !v.is_finite()).unwrap_or(f64::NAN);
            return Err(MetricsError::NotFinite { what, index, value });
        }
    }
    let tree = KdTree::new(model_points);
    let pairs = || preds.iter().zip(gts);
    let add_m: Vec<f64> = pairs().map(|(p, g)| add_unchecked(p, g, model_points)).collect();
    // One search over the symmetric equivalents per frame gives both symmetry-aware errors.
    let (rotation_error_sym_deg, translation_error_sym_m): (Vec<f64>, Vec<f64>) =
        pairs().map(|(p, g)| pose_error_sym(p, g, symmetry_transforms)).unzip();
    let add_s_m: Vec<f64> = pairs()
        .map(|(p, g)| add_s_unchecked(&tree, p, g, model_points))
        .collect();
    Ok(PoseErrors {
        auc_add: auc(&add_m, auc_max_threshold_m)?,
        auc_add_s: auc(&add_s_m, auc_max_threshold_m)?,
        add_m,
        add_s_m,
        rotation_error_deg: pairs().map(|(p, g)| rotation_error_deg(p, g)).collect(),
        rotation_error_sym_deg,
        translation_error_m: pairs().map(|(p, g)| translation_error(p, g)).collect(),
        translation_error_sym_m,
        auc_max_threshold_m,
    })
}

fn add_unchecked(pred: &Pose, gt: &Pose, model_points: &[Point3<f64>]) -> f64 {
    let sum: f64 = model_points
        .iter()
        .map(|p| (pred.transform_point(p) - gt.transform_point(p)).norm())
        .sum();
    sum / model_points.len() as f64
}

/// ADD-S with the tree built over the model points in the object frame: the nearest `pred·q` to
/// `gt·p` is the nearest `q` to `pred⁻¹·gt·p`.
fn add_s_unchecked(tree: &KdTree, pred: &Pose, gt: &Pose, model_points: &[Point3<f64>]) -> f64 {
    let pred_from_gt = pred.inverse() * *gt;
    let sum: f64 = model_points
        .iter()
        .map(|p| {
            let q = pred_from_gt.transform_point(p);
            tree.nearest_distance(&[q.x, q.y, q.z])
        })
        .sum();
    sum / model_points.len() as f64
}

fn min_over_symmetries(gt: &Pose, symmetry_transforms: &[Pose], error: impl Fn(&Pose) -> f64) -> f64 {
    if symmetry_transforms.is_empty() {
        return error(gt);
    }
    symmetry_transforms
        .iter()
        .map(|s| error(&(gt * s)))
        .fold(f64::INFINITY, f64::min)
}

fn project_all(
    k: &Matrix3<f64>,
    pose: &Pose,
    model_points: &[Point3<f64>],
    which: &'static str,
) -> Result<Vec<nalgebra::Vector2<f64>>, MetricsError> {
    model_points
        .iter()
        .enumerate()
        .map(|(index, p)| {
            let h: Vector3<f64> = k * pose.transform_point(p).coords;
            if h.z > 0.0 {
                Ok(h.xy() / h.z)
            } else {
                Err(MetricsError::BehindCamera {
                    pose: which,
                    index,
                    depth: h.z,
                })
            }
        })
        .collect()
}

fn check_pose(pose: &Pose, what: &'static str) -> Result<(), MetricsError> {
    match pose.to_vec16().into_iter().enumerate().find(|(_, v)| !v.is_finite()) {
        Some((index, value)) => Err(MetricsError::NotFinite { what, index, value }),
        None => Ok(()),
    }
}

fn check_points(points: &[Point3<f64>]) -> Result<(), MetricsError> {
    if points.is_empty() {
        return Err(MetricsError::NoModelPoints);
    }
    for (index, p) in points.iter().enumerate() {
        if let Some(&value) = p.coords.iter().find(|v| !v.is_finite()) {
            return Err(MetricsError::NotFinite {
                what: "model point",
                index,
                value,
            });
        }
    }
    Ok(())
}

fn check_transforms(transforms: &[Pose]) -> Result<(), MetricsError> {
    for (index, s) in transforms.iter().enumerate() {
        if let Some(value) = s.to_vec16().into_iter().find(|v| !v.is_finite()) {
            return Err(MetricsError::NotFinite {
                what: "symmetry transform",
                index,
                value,
            });
        }
    }
    Ok(())
}

fn check_threshold(value: f64, what: &'static str) -> Result<(), MetricsError> {
    if value.is_finite() && value > 0.0 {
        Ok(())
    } else {
        Err(MetricsError::BadThreshold { what, value })
    }
}

/// The errors sorted ascending; `+∞` (a miss) is allowed, NaN and negatives are not.
fn sorted_errors(errors: &[f64]) -> Result<Vec<f64>, MetricsError> {
    if errors.is_empty() {
        return Err(MetricsError::Empty { what: "errors" });
    }
    for (index, &value) in errors.iter().enumerate() {
        if value.is_nan() {
            return Err(MetricsError::NotFinite {
                what: "error",
                index,
                value,
            });
        }
        if value < 0.0 {
            return Err(MetricsError::NegativeError { index, value });
        }
    }
    let mut sorted = errors.to_vec();
    sorted.sort_by(f64::total_cmp);
    Ok(sorted)
}

/// Exact nearest-neighbour distances to a fixed point set: a balanced k-d tree stored in place.
/// Each range's median (along the axis of largest spread) is its node, the lower half its left
/// subtree and the upper half its right one; a query descends to the nearer side first and
/// visits the other only if the splitting plane is closer than the best distance so far.
struct KdTree {
    points: Vec<[f64; 3]>,
    axes: Vec<usize>,
}

impl KdTree {
    fn new(points: &[Point3<f64>]) -> Self {
        let mut points: Vec<[f64; 3]> = points.iter().map(|p| [p.x, p.y, p.z]).collect();
        let mut axes = vec![0; points.len()];
        build(&mut points, &mut axes);
        Self { points, axes }
    }

    /// Distance from `query` to the nearest point; infinite for an empty set.
    fn nearest_distance(&self, query: &[f64; 3]) -> f64 {
        let mut best = f64::INFINITY;
        search(&self.points, &self.axes, query, &mut best);
        best.sqrt()
    }
}

fn squared_distance(a: &[f64; 3], b: &[f64; 3]) -> f64 {
    let (dx, dy, dz) = (a[0] - b[0], a[1] - b[1], a[2] - b[2]);
    dx * dx + dy * dy + dz * dz
}

fn build(points: &mut [[f64; 3]], axes: &mut [usize]) {
    if points.len() <= 1 {
        return;
    }
    let axis = (0..3)
        .map(|a| {
            let (lo, hi) = points.iter().fold((f64::INFINITY, f64::NEG_INFINITY), |(lo, hi), p| {
                (lo.min(p[a]), hi.max(p[a]))
            });
            (a, hi - lo)
        })
        .fold((0, f64::NEG_INFINITY), |best, c| if c.1 > best.1 { c } else { best })
        .0;
    let mid = points.len() / 2;
    points.select_nth_unstable_by(mid, |a, b| a[axis].total_cmp(&b[axis]));
    let (left, right) = points.split_at_mut(mid);
    let (axes_left, axes_right) = axes.split_at_mut(mid);
    if let (Some((_, right)), Some((node_axis, axes_right))) = (right.split_first_mut(), axes_right.split_first_mut()) {
        *node_axis = axis;
        build(left, axes_left);
        build(right, axes_right);
    }
}

fn search(points: &[[f64; 3]], axes: &[usize], query: &[f64; 3], best: &mut f64) {
    let mid = points.len() / 2;
    let (left, right) = points.split_at(mid);
    let (axes_left, axes_right) = axes.split_at(mid);
    let (Some((node, right)), Some((&axis, axes_right))) = (right.split_first(), axes_right.split_first()) else {
        return;
    };
    let d2 = squared_distance(node, query);
    if d2 < *best {
        *best = d2;
    }
    let diff = query[axis] - node[axis];
    let (near, near_axes, far, far_axes) = if diff < 0.0 {
        (left, axes_left, right, axes_right)
    } else {
        (right, axes_right, left, axes_left)
    };
    search(near, near_axes, query, best);
    if diff * diff < *best {
        search(far, far_axes, query, best);
    }
}

#[cfg(test)]
#[allow(clippy::unwrap_used, clippy::expect_used, clippy::panic)]
mod tests {
    use super::*;
    use nalgebra::{UnitQuaternion, Vector3};
    use rand::{Rng, SeedableRng};

    /// The corners of a 10 cm square centred on the z axis: symmetric under quarter turns about z.
    fn square() -> Vec<Point3<f64>> {
        vec![
            Point3::new(0.05, 0.05, 0.0),
            Point3::new(-0.05, 0.05, 0.0),
            Point3::new(-0.05, -0.05, 0.0),
            Point3::new(0.05, -0.05, 0.0),
        ]
    }

    fn rot_z_deg(deg: f64) -> Pose {
        Pose::from_rotation(UnitQuaternion::from_axis_angle(&Vector3::z_axis(), deg.to_radians()))
    }

    #[test]
    fn add_of_a_one_centimetre_shift_is_one_centimetre() {
        let points = square();
        let pred = Pose::from_translation(0.01, 0.0, 0.0);
        let e = add(&pred, &Pose::identity(), &points).unwrap();
        assert!((e - 0.01).abs() < 1e-15, "{e}");
        assert!((translation_error(&pred, &Pose::identity()) - 0.01).abs() < 1e-15);
        assert_eq!(rotation_error_deg(&pred, &Pose::identity()), 0.0);
    }

    #[test]
    fn quarter_turn_of_a_square() {
        let points = square();
        let pred = rot_z_deg(90.0);
        let gt = Pose::identity();
        // Each corner moves onto its neighbour: one side length (0.1 m) away.
        assert!((add(&pred, &gt, &points).unwrap() - 0.1).abs() < 1e-15);
        // The point set maps onto itself.
        assert!(add_s(&pred, &gt, &points).unwrap() < 1e-15);
        // A half turn moves each corner a diagonal away.
        let half = add(&rot_z_deg(180.0), &gt, &points).unwrap();
        assert!((half - 0.1 * 2f64.sqrt()).abs() < 1e-15);
        assert!((rotation_error_deg(&pred, &gt) - 90.0).abs() < 1e-12);
        // Declaring the 4-fold symmetry makes the quarter turn free.
        let sym = crate::symmetry::Symmetry::discrete_about([0.0, 0.0, 1.0], [0.0; 3], 4)
            .unwrap()
            .transformations(0.1)
            .unwrap();
        assert!(add_sym(&pred, &gt, &points, &sym).unwrap() < 1e-15);
        assert!(mssd(&pred, &gt, &points, &sym).unwrap() < 1e-15);
        assert!(rotation_error_sym_deg(&pred, &gt, &sym) < 1e-6);
        // Without it, MSSD is the largest corner displacement (all equal: one side).
        assert!((mssd(&pred, &gt, &points, &[]).unwrap() - 0.1).abs() < 1e-15);
    }

    #[test]
    fn rotation_error_is_geodesic_and_clamped() {
        let a = Pose::from_axis_angle(&Vector3::new(1.0, 2.0, -0.5), 0.7);
        let b = a * Pose::from_axis_angle(&Vector3::new(-0.3, 0.1, 1.0), 0.25);
        assert!((rotation_error_deg(&a, &b) - 0.25f64.to_degrees()).abs() < 1e-9);
        // Exactly opposite: 180°, with the trace hitting −1 (clamped, not NaN).
        assert!((rotation_error_deg(&rot_z_deg(180.0), &Pose::identity()) - 180.0).abs() < 1e-6);
        assert_eq!(rotation_error_deg(&a, &a), 0.0);
    }

    #[test]
    fn mspd_of_a_shift_in_pixels() {
        // fx = fy = 500 px, object 1 m in front of the camera, shifted 1 cm sideways: 5 px.
        let k = Matrix3::new(500.0, 0.0, 320.0, 0.0, 500.0, 240.0, 0.0, 0.0, 1.0);
        let gt = Pose::from_translation(0.0, 0.0, 1.0);
        let pred = Pose::from_translation(0.01, 0.0, 1.0);
        let points = [Point3::new(0.0, 0.0, 0.0)];
        assert!((mspd(&pred, &gt, &points, &k, &[]).unwrap() - 5.0).abs() < 1e-9);
        let behind = Pose::from_translation(0.0, 0.0, -1.0);
        assert!(matches!(
            mspd(&behind, &gt, &points, &k, &[]),
            Err(MetricsError::BehindCamera {
                pose: "pred",
                index: 0,
                ..
            })
        ));
    }

    #[test]
    fn add_s_matches_brute_force() {
        let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(7);
        let points: Vec<Point3<f64>> = (0..300)
            .map(|_| {
                Point3::new(
                    rng.random_range(-0.1..0.1),
                    rng.random_range(-0.05..0.05),
                    rng.random_range(0.0..0.2),
                )
            })
            .collect();
        for _ in 0..8 {
            let pred = Pose::from_translation_axis_angle(
                Vector3::new(rng.random_range(-0.05..0.05), 0.0, rng.random_range(-0.05..0.05)),
                Vector3::new(
                    rng.random_range(-1.0..1.0),
                    rng.random_range(-1.0..1.0),
                    rng.random_range(-1.0..1.0),
                ),
            );
            let gt = Pose::from_translation(0.0, 0.01, 0.0);
            let brute: f64 = points
                .iter()
                .map(|p| {
                    let g = gt.transform_point(p);
                    points
                        .iter()
                        .map(|q| (pred.transform_point(q) - g).norm())
                        .fold(f64::INFINITY, f64::min)
                })
                .sum::<f64>()
                / points.len() as f64;
            let fast = add_s(&pred, &gt, &points).unwrap();
            assert!((fast - brute).abs() < 1e-12, "{fast} vs {brute}");
        }
        // Duplicated and coplanar points (ties on the split axis) are fine too.
        let flat: Vec<Point3<f64>> = (0..64)
            .map(|i| Point3::new(f64::from(i % 4) * 0.01, 0.0, 0.0))
            .collect();
        let e = add_s(&Pose::from_translation(0.0, 0.003, 0.0), &Pose::identity(), &flat).unwrap();
        assert!((e - 0.003).abs() < 1e-15);
    }

    #[test]
    fn auc_reference_values() {
        // All perfect: the whole unit square.
        assert_eq!(auc(&[0.0; 10], 0.1).unwrap(), 1.0);
        // All misses (and an infinite error counts as one).
        assert_eq!(auc(&[0.11, 0.5, f64::INFINITY], 0.1).unwrap(), 0.0);
        // Errors k mm for k = 1..100: Σ 0.001 · k/100 / 0.1 = 101/200, not 1/2, because each
        // interval takes the accuracy at its right end.
        let uniform: Vec<f64> = (1..=100).map(|k| f64::from(k) * 0.001).collect();
        assert!((auc(&uniform, 0.1).unwrap() - 0.505).abs() < 1e-12);
        // Hand-worked: [2 cm, 5 cm, 20 cm] → accuracies 1/3, 2/3 (20 cm is a miss):
        // (0.02·1/3 + 0.03·2/3 + 0.05·2/3) / 0.1 = 0.6.
        assert!((auc(&[0.05, 0.2, 0.02], 0.1).unwrap() - 0.6).abs() < 1e-12);
        // An error exactly at the threshold is a hit.
        assert!((auc(&[0.1], 0.1).unwrap() - 1.0).abs() < 1e-12);
    }

    #[test]
    fn auc_sampled_reference_values() {
        assert!((auc_sampled(&[0.0; 5], 0.1, 0.001).unwrap() - 1.0).abs() < 1e-12);
        assert_eq!(auc_sampled(&[0.2; 5], 0.1, 0.001).unwrap(), 0.0);
        // Errors k mm, k = 1..100, sampled every mm: Y_i = i/100, trapezoids give exactly 1/2.
        let uniform: Vec<f64> = (1..=100).map(|k| f64::from(k) * 0.001).collect();
        assert!((auc_sampled(&uniform, 0.1, 0.001).unwrap() - 0.5).abs() < 1e-12);
        // Hand-worked on a coarse grid X = 0, .05, .1: Y = 0, 2/3, 2/3 for [2 cm, 5 cm, 20 cm]:
        // (0.05 · (0 + 2/3)/2 + 0.05 · 2/3) / 0.1 = 1/2.
        assert!((auc_sampled(&[0.05, 0.2, 0.02], 0.1, 0.05).unwrap() - 0.5).abs() < 1e-12);
    }

    #[test]
    fn bad_inputs_are_errors() {
        let points = square();
        let id = Pose::identity();
        assert_eq!(add(&id, &id, &[]), Err(MetricsError::NoModelPoints));
        assert!(matches!(
            add_s(&id, &id, &[Point3::new(0.0, f64::NAN, 0.0)]),
            Err(MetricsError::NotFinite {
                what: "model point",
                index: 0,
                ..
            })
        ));
        let mut bad = id;
        bad.0.translation.vector.y = f64::INFINITY;
        assert!(matches!(
            add(&bad, &id, &points),
            Err(MetricsError::NotFinite {
                what: "pred pose",
                index: 7,
                ..
            })
        ));
        assert!(matches!(auc(&[], 0.1), Err(MetricsError::Empty { .. })));
        assert!(matches!(
            auc(&[f64::NAN], 0.1),
            Err(MetricsError::NotFinite { what: "error", .. })
        ));
        assert!(matches!(
            auc(&[-0.1], 0.1),
            Err(MetricsError::NegativeError { index: 0, .. })
        ));
        assert!(matches!(auc(&[0.0], 0.0), Err(MetricsError::BadThreshold { .. })));
        assert!(matches!(
            auc_sampled(&[0.0], 0.1, 1e-12),
            Err(MetricsError::BadThreshold { what: "step", .. })
        ));
        assert!(matches!(
            evaluate_sequence(&[id], &[id, id], &points, &[], 0.1),
            Err(MetricsError::LengthMismatch {
                left_len: 1,
                right_len: 2,
                ..
            })
        ));
        assert!(matches!(
            evaluate_sequence(&[], &[], &points, &[], 0.1),
            Err(MetricsError::Empty { .. })
        ));
        assert!(matches!(
            evaluate_sequence(&[id, bad], &[id, id], &points, &[], 0.1),
            Err(MetricsError::NotFinite {
                what: "pred pose of frame",
                index: 1,
                ..
            })
        ));
    }

    #[test]
    fn sequence_errors_and_json() {
        let points = square();
        let gts = [Pose::identity(), Pose::identity()];
        let preds = [Pose::from_translation(0.01, 0.0, 0.0), rot_z_deg(90.0)];
        let sym = crate::symmetry::Symmetry::discrete_about([0.0, 0.0, 1.0], [0.0; 3], 4)
            .unwrap()
            .transformations(0.1)
            .unwrap();
        let e = evaluate_sequence(&preds, &gts, &points, &sym, DEFAULT_AUC_MAX_THRESHOLD_M).unwrap();
        assert!((e.add_m[0] - 0.01).abs() < 1e-15 && (e.add_m[1] - 0.1).abs() < 1e-15);
        assert!((e.add_s_m[0] - 0.01).abs() < 1e-15 && e.add_s_m[1] < 1e-15);
        assert!((e.rotation_error_deg[1] - 90.0).abs() < 1e-9 && e.rotation_error_sym_deg[1] < 1e-6);
        assert!((e.translation_error_m[0] - 0.01).abs() < 1e-15);
        // ADD: [0.01, 0.1] → (0.01·½ + 0.09·1) / 0.1 = 0.95; ADD-S: [0.01, 0] → (0 + 0.01·1 + 0.09·1) / 0.1 = 1.
        assert!((e.auc_add - 0.95).abs() < 1e-12, "{}", e.auc_add);
        assert!((e.auc_add_s - 1.0).abs() < 1e-12, "{}", e.auc_add_s);
        let json = serde_json::to_value(&e).unwrap();
        assert_eq!(json["add_m"].as_array().unwrap().len(), 2);
        assert!(json["auc_add_s"].is_number());
    }

    #[test]
    fn symmetric_translation_error_ignores_a_flip_about_an_offset_axis() {
        // A two-fold symmetry about the z axis through (0.1, 0, 0): flipping moves the origin
        // 0.2 m, yet the tool looks the same.
        let sym = crate::symmetry::Symmetry::discrete_about([0.0, 0.0, 1.0], [0.1, 0.0, 0.0], 2)
            .unwrap()
            .transformations(0.1)
            .unwrap();
        let gt = Pose::identity();
        let flipped = gt * sym[1];
        assert!((translation_error(&flipped, &gt) - 0.2).abs() < 1e-12);
        let (re, te) = pose_error_sym(&flipped, &gt, &sym);
        assert!(re < 1e-6 && te < 1e-12, "{re} {te}");
        // A real offset still counts, and no symmetry means the plain errors.
        let moved = Pose::from_translation(0.0, 0.03, 0.0) * flipped;
        assert!((pose_error_sym(&moved, &gt, &sym).1 - 0.03).abs() < 1e-12);
        assert!((pose_error_sym(&flipped, &gt, &[]).1 - 0.2).abs() < 1e-12);
        let e = evaluate_sequence(&[flipped], &[gt], &square(), &sym, 0.1).unwrap();
        assert!(e.translation_error_sym_m[0] < 1e-12 && (e.translation_error_m[0] - 0.2).abs() < 1e-12);
    }

    #[test]
    fn subsample_is_even_and_deterministic() {
        let v: Vec<usize> = (0..10).collect();
        assert_eq!(subsample(&v, 4), vec![0, 2, 5, 7]);
        assert_eq!(subsample(&v, 20), v);
        assert_eq!(subsample(&v, 0), Vec::<usize>::new());
        assert_eq!(subsample(&v, 10), v);
    }
}
