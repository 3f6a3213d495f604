//! Future-pose error of a trained world model on held-out clips, per horizon step, next to two
//! baselines measured on the same samples: the constant pose (`p̂_{t+k} = p_t`) and
//! constant-velocity extrapolation from the last two tracked poses (translation linearly,
//! rotation by repeating the last relative rotation). All three see the tracked poses only; they
//! are scored against the simulator's ground truth where the clip has it (else against the
//! tracked poses, and the report says so).

use std::collections::BTreeMap;
use std::path::{Path, PathBuf};

use nalgebra::Point3;
use serde::Serialize;
use tch::{Device, Kind};

use super::ModelError;
use super::data::{Selection, select};
use super::train::{build_encoders, load, prepare};
use crate::pose::{DecodeTolerance, Pose};
use crate::progress::Progress;
use crate::tool::{ToolCategory, ToolLibrary};

/// Mean errors of one predictor at one horizon step.
#[derive(Debug, Clone, Copy, Default, PartialEq, Serialize)]
pub struct Errors {
    /// Translation error (cm).
    pub translation_cm: f64,
    /// Rotation error (deg).
    pub rotation_deg: f64,
    /// ADD-S over the tool mesh (cm).
    pub add_s_cm: f64,
}

/// One horizon step.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct StepErrors {
    /// Step k (predicting t + k·stride frames ahead).
    pub k: usize,
    /// How far ahead (s).
    pub ahead_s: f64,
    /// The world model.
    pub model: Errors,
    /// Constant pose.
    pub constant_pose: Errors,
    /// Constant velocity.
    pub constant_velocity: Errors,
}

/// The evaluation.
#[derive(Debug, Clone, Serialize)]
pub struct EvalReport {
    /// The run evaluated.
    pub run: PathBuf,
    /// The held-out data.
    pub data: PathBuf,
    /// Clips evaluated.
    pub clips: usize,
    /// Samples (windows) per step.
    pub samples: usize,
    /// What the predictions are scored against: `ground truth` or `tracked poses`.
    pub against: String,
    /// Clips of the evaluation data that the model trained on (should be 0).
    pub overlap_with_training: usize,
    /// Per step.
    pub steps: Vec<StepErrors>,
    /// Whether the model's ADD-S is below both baselines' at every step.
    pub beats_both_baselines: bool,
    /// Predictions whose 16 numbers could not be decoded to a rigid pose (scored as the
    /// constant pose).
    pub decode_failures: usize,
    /// Mean errors over all steps, per category: (model, constant pose, constant velocity) ADD-S (cm).
    pub per_category: BTreeMap<String, [f64; 3]>,
}

/// The tool's surface points and its symmetry transforms (identity first).
struct ToolShape {
    points: Vec<Point3<f64>>,
    symmetries: Vec<Pose>,
}

/// Errors symmetry-aware: the translation and rotation errors are measured against the
/// symmetric equivalent of the truth nearest the prediction in rotation (a screwdriver's spin
/// is no error); ADD-S is symmetry-aware by itself.
fn errors(pred: &Pose, truth: &Pose, tool: &ToolShape) -> Errors {
    let nearest = tool
        .symmetries
        .iter()
        .map(|s| *truth * *s)
        .min_by(|a, b| pred.rotation_distance_deg(a).total_cmp(&pred.rotation_distance_deg(b)))
        .unwrap_or(*truth);
    Errors {
        translation_cm: pred.translation_distance(&nearest) * 100.0,
        rotation_deg: pred.rotation_distance_deg(&nearest),
        add_s_cm: crate::metrics::add_s(pred, truth, &tool.points).unwrap_or(f64::NAN) * 100.0,
    }
}

fn add(sum: &mut Errors, e: Errors) {
    sum.translation_cm += e.translation_cm;
    sum.rotation_deg += e.rotation_deg;
    sum.add_s_cm += e.add_s_cm;
}

fn scale(e: Errors, n: f64) -> Errors {
    Errors {
        translation_cm: e.translation_cm / n,
        rotation_deg: e.rotation_deg / n,
        add_s_cm: e.add_s_cm / n,
    }
}

/// Constant-velocity extrapolation `k` steps (of the same spacing) ahead of `now` from `before`.
pub fn constant_velocity(before: &Pose, now: &Pose, k: f64) -> Pose {
    let v = now.translation() - before.translation();
    let delta = now.rotation() * before.rotation().inverse();
    let spin = delta.powf(k);
    Pose::from_parts(now.translation() + v * k, spin * now.rotation())
}

/// Evaluates the run folder (or checkpoint) `run` on the clips of the folder `data` that
/// `selection` admits.
pub fn evaluate(
    run: &Path,
    data: &Path,
    selection: &Selection,
    device: Device,
    progress: &dyn Progress,
) -> Result<EvalReport, ModelError> {
    // The model first: a wrong --run is named before the data is looked at.
    super::train::check_checkpoint(&super::train::resolve_model(run))?;
    let selected = select(data, selection)?;
    evaluate_files(run, &selected.files, data, device, progress)
}

/// Evaluates `run` on the tracked episodes `files` (`data` names them in the report).
pub fn evaluate_files(
    run: &Path,
    files: &[PathBuf],
    data: &Path,
    device: Device,
    progress: &dyn Progress,
) -> Result<EvalReport, ModelError> {
    let (trained, info) = load(run, device)?;
    if files.is_empty() {
        return Err(ModelError::Data {
            path: data.to_owned(),
            message: "no clips to evaluate on".into(),
        });
    }
    let encoders = build_encoders(&info.image_encoders, &info.text_encoder, info.grid, Device::Cpu)?;
    let cfg = &trained.model.config;
    let (prepared, _) = prepare(files, &encoders, cfg, Some(&trained.normalization), progress)?;
    let overlap = prepared
        .clips
        .iter()
        .filter(|c| info.train_clips.contains(&c.file))
        .count();
    let library = ToolLibrary::builtin();
    let mut points: BTreeMap<ToolCategory, ToolShape> = BTreeMap::new();
    for clip in &prepared.clips {
        if let Some(tool) = library.get(clip.category) {
            points.entry(clip.category).or_insert_with(|| ToolShape {
                points: tool.mesh.sample_surface(500, 0),
                symmetries: tool
                    .symmetry
                    .transformations(5f64.to_radians())
                    .unwrap_or_else(|_| vec![Pose::identity()]),
            });
        }
    }
    // Windows with a previous frame (so the velocity baseline has one), all three scored on them.
    let windows: Vec<usize> = (0..prepared.windows.len())
        .filter(|&i| prepared.windows[i].1 >= cfg.stride as usize)
        .collect();
    if windows.is_empty() {
        return Err(ModelError::Data {
            path: data.to_owned(),
            message: "no clip has a fully tracked window of the model's horizon".into(),
        });
    }
    let steps = cfg.steps() as usize;
    let stride = cfg.stride as usize;
    let against_truth = prepared.clips.iter().all(|c| !c.truth.is_empty());
    let mut sums = vec![[Errors::default(); 3]; steps];
    let mut counts = vec![0usize; steps];
    let mut per_category: BTreeMap<String, ([f64; 3], usize)> = BTreeMap::new();
    let mut failures = 0;
    let (mean, std) = trained.normalization.pose();
    progress.begin("evaluate", windows.len() as u64);
    for chunk in windows.chunks(64) {
        let predicted = tch::no_grad(|| {
            let batch = prepared.batch(chunk, cfg, None, device);
            let out = trained.model.forward(&batch.input, false);
            (out.poses.to_device(Device::Cpu) * &std + &mean).to_kind(Kind::Double)
        });
        let predicted: Vec<f64> = Vec::<f64>::try_from(predicted.reshape([-1])).unwrap_or_default();
        for (row, &w) in chunk.iter().enumerate() {
            let (c, t) = prepared.windows[w];
            let clip = &prepared.clips[c];
            let Some(pts) = points.get(&clip.category) else {
                continue;
            };
            let now = clip.poses[t];
            let before = clip.poses[t - stride];
            let entry = per_category.entry(clip.category.to_string()).or_insert(([0.0; 3], 0));
            for k in 0..steps {
                let target_index = t + (k + 1) * stride;
                let truth = if against_truth {
                    match clip.truth.get(target_index).copied().flatten() {
                        Some(p) => p,
                        None => continue,
                    }
                } else {
                    clip.poses[target_index]
                };
                let offset = (row * steps + k) * 16;
                let values = predicted.get(offset..offset + 16).unwrap_or(&[]);
                let model_pose = match Pose::from_vec16_projected(values, DecodeTolerance::PREDICTION) {
                    Ok(d) => d.pose,
                    Err(_) => {
                        failures += 1;
                        now
                    }
                };
                let e = [
                    errors(&model_pose, &truth, pts),
                    errors(&now, &truth, pts),
                    errors(&constant_velocity(&before, &now, (k + 1) as f64), &truth, pts),
                ];
                for (s, e) in sums[k].iter_mut().zip(e) {
                    add(s, e);
                }
                for (acc, e) in entry.0.iter_mut().zip(e) {
                    *acc += e.add_s_cm;
                }
                entry.1 += 1;
                counts[k] += 1;
            }
        }
        progress.advance(chunk.len() as u64);
    }
    progress.end();
    let fps = prepared
        .clips
        .first()
        .and_then(|c| {
            (c.times.len() > 1).then(|| (c.times.len() - 1) as f64 / (c.times[c.times.len() - 1] - c.times[0]))
        })
        .unwrap_or(30.0);
    let steps_out: Vec<StepErrors> = (0..steps)
        .map(|k| {
            let n = counts[k].max(1) as f64;
            StepErrors {
                k: k + 1,
                ahead_s: ((k + 1) * stride) as f64 / fps,
                model: scale(sums[k][0], n),
                constant_pose: scale(sums[k][1], n),
                constant_velocity: scale(sums[k][2], n),
            }
        })
        .collect();
    let beats = steps_out
        .iter()
        .all(|s| s.model.add_s_cm < s.constant_pose.add_s_cm && s.model.add_s_cm < s.constant_velocity.add_s_cm);
    Ok(EvalReport {
        run: run.to_owned(),
        data: data.to_owned(),
        clips: prepared.clips.len(),
        samples: counts.first().copied().unwrap_or(0),
        against: if against_truth { "ground truth" } else { "tracked poses" }.into(),
        overlap_with_training: overlap,
        steps: steps_out,
        beats_both_baselines: beats,
        decode_failures: failures,
        per_category: per_category
            .into_iter()
            .map(|(k, (s, n))| (k, s.map(|v| v / n.max(1) as f64)))
            .collect(),
    })
}
