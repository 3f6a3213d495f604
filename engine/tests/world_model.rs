//! The Stage-1 world model: shapes, learning, checkpoints, resume, evaluation and bad input.

#![allow(clippy::unwrap_used, clippy::expect_used, clippy::panic, missing_docs)]

use std::path::Path;

use p2pt_engine::episode::writer::{EpisodeWriter, WriterOptions};
use p2pt_engine::episode::{EpisodeMeta, ImageFormat, Intrinsics, Record, Source};
use p2pt_engine::model::data::Selection;
use p2pt_engine::model::encoder::EncoderSpec;
use p2pt_engine::model::eval::evaluate;
use p2pt_engine::model::store::read_metadata;
use p2pt_engine::model::train::{RunRequest, Scalars, TrainConfig, TrainObserver, load, model_path, train};
use p2pt_engine::model::world::{
    InputShape, PoseLoss, PoseMetric, WorldInput, WorldModel, WorldModelConfig, surface_moments,
};
use p2pt_engine::pose::Pose;
use p2pt_engine::progress::NoProgress;
use p2pt_engine::tool::ToolCategory;
use tch::nn::OptimizerConfig;
use tch::{Device, Kind, Tensor, nn};

fn small_config() -> WorldModelConfig {
    WorldModelConfig {
        name: "test".into(),
        width: 32,
        layers: 1,
        heads: 2,
        mlp_ratio: 2.0,
        fusion_tokens: 2,
        horizon: 4,
        stride: 2,
        history: 2,
        frame_weight: 0.01,
        dropout: 0.0,
    }
}

fn input(b: i64) -> WorldInput {
    WorldInput {
        image: Tensor::randn([b, 5, 8], (Kind::Float, Device::Cpu)),
        text: Tensor::randn([b, 3, 6], (Kind::Float, Device::Cpu)),
        text_mask: Tensor::from_slice(&[1i64, 1, 0]).view([1, 3]).repeat([b, 1]),
        pose: Tensor::randn([b, 32], (Kind::Float, Device::Cpu)),
    }
}

const SHAPE: InputShape = InputShape {
    image_tokens: 5,
    image_width: 8,
    text_width: 6,
};

#[test]
fn shapes_and_the_untrained_prediction_is_the_current_pose() {
    tch::manual_seed(0);
    let vs = nn::VarStore::new(Device::Cpu);
    let model = WorldModel::new(&vs.root(), small_config(), SHAPE).unwrap();
    let x = input(3);
    let out = model.forward(&x, false);
    assert_eq!(out.pose_latents.size(), [3, 3, 32]);
    assert_eq!(out.poses.size(), [3, 3, 16]);
    assert_eq!(out.frames.size(), [3, 3, 8]);
    let current = x.pose.narrow(1, 0, 16).unsqueeze(1).expand([3, 3, 16], false);
    assert!(out.poses.allclose(&current, 0.0, 1e-6, false));
    // The padded text token does not change anything.
    let mut y = input(3);
    y.image = x.image.shallow_clone();
    y.pose = x.pose.shallow_clone();
    y.text_mask = x.text_mask.shallow_clone();
    y.text = x.text.shallow_clone();
    let _ = y.text.narrow(1, 2, 1).fill_(100.0);
    let out_y = model.forward(&y, false);
    assert!(out.frames.allclose(&out_y.frames, 1e-5, 1e-5, false));
}

/// The robust motion prior recovers the gains of a linear extrapolation that generated the
/// targets (a different one per entry, damped over the steps, with a little noise and a few
/// tracker jumps), and the model's prediction is then that extrapolation.
#[test]
fn the_motion_prior_recovers_a_linear_extrapolation() {
    tch::manual_seed(1);
    let config = WorldModelConfig {
        history: 3,
        ..small_config()
    };
    let vs = nn::VarStore::new(Device::Cpu);
    let model = WorldModel::new(&vs.root(), config, SHAPE).unwrap();
    let n = 400;
    let mut x = input(n);
    x.pose = Tensor::randn([n, 48], (Kind::Float, Device::Cpu));
    // Entry 15 never moves (the pose's last row).
    let _ = x.pose.narrow(1, 31, 1).fill_(0.0);
    let _ = x.pose.narrow(1, 47, 1).fill_(0.0);
    let entry = Tensor::arange(16, (Kind::Float, Device::Cpu)) / 16.0;
    let (m1, m2) = (x.pose.narrow(1, 16, 16), x.pose.narrow(1, 32, 16));
    let current = x.pose.narrow(1, 0, 16);
    let targets: Vec<Tensor> = (1..=3)
        .map(|k| {
            let k = k as f64;
            // Gains g1 = 0.9 − 0.1 k + 0.2·entry, g2 = −0.3 + 0.1·entry: a damped, smoothed velocity.
            let g1 = (&entry * 0.2) + (0.9 - 0.1 * k);
            let g2 = (&entry * 0.1) - 0.3;
            &current + (&m1 * &g1 + &m2 * &g2) * k
        })
        .collect();
    let targets = Tensor::stack(&targets, 1);
    let noisy = &targets + Tensor::randn([n, 3, 16], (Kind::Float, Device::Cpu)) * 1e-3;
    // One window in 25 has a tracker's jump at the current frame: every motion entry shows it,
    // the future does not carry it on. Least squares would shrink the gains towards zero.
    let jumped = Tensor::arange_start_step(0, n, 25, (Kind::Int64, Device::Cpu));
    let clean = Tensor::ones([n], (Kind::Bool, Device::Cpu)).index_fill(0, &jumped, 0);
    let _ = x
        .pose
        .narrow(1, 16, 32)
        .index_add_(0, &jumped, &Tensor::full([16, 32], 30.0, (Kind::Float, Device::Cpu)));
    let _ = x.pose.narrow(1, 31, 1).fill_(0.0);
    let _ = x.pose.narrow(1, 47, 1).fill_(0.0);
    let fit = model.fit_motion_prior(&x.pose, &noisy).unwrap().unwrap();
    assert!(fit.mse.is_finite());
    // The jumps, and only they, are marked.
    let jumps = fit.jumps(&x.pose, &noisy);
    let marked: Vec<i64> = (0..n).filter(|&s| jumps[s as usize]).collect();
    assert_eq!(marked, (0..n).step_by(25).collect::<Vec<_>>());
    model.set_motion_prior(&fit).unwrap();
    let out = tch::no_grad(|| model.forward(&x, false));
    let err = (&out.poses - &targets)
        .abs()
        .index_select(0, &clean.nonzero().squeeze_dim(1));
    let err = err.max().double_value(&[]);
    assert!(
        err < 5e-3,
        "largest error of the fitted prediction on the ordinary windows {err}"
    );
    // Mis-shaped inputs are refused, naming what is wrong.
    let e = model.fit_motion_prior(&x.pose.narrow(1, 0, 32), &noisy).unwrap_err();
    assert!(e.to_string().contains("pose inputs"), "{e}");
    // Without a history there is nothing to fit.
    let vs1 = nn::VarStore::new(Device::Cpu);
    let plain = WorldModel::new(
        &vs1.root(),
        WorldModelConfig {
            history: 1,
            ..small_config()
        },
        SHAPE,
    )
    .unwrap();
    assert!(
        plain
            .fit_motion_prior(&x.pose.narrow(1, 0, 16), &noisy)
            .unwrap()
            .is_none()
    );
}
/// The per-step blend weighs the trained model's change against the motion prior as fitted:
/// at 0 a step predicts what the prior alone does however far training moved the gains and the
/// head, at 1 what the trained model does, in between the straight line between them.
#[test]
fn the_blend_falls_back_on_the_fitted_prior_step_by_step() {
    tch::manual_seed(5);
    let config = WorldModelConfig {
        history: 3,
        ..small_config()
    };
    let n = 64;
    let mut x = input(n);
    x.pose = Tensor::randn([n, 48], (Kind::Float, Device::Cpu));
    let targets = x.pose.narrow(1, 0, 16).unsqueeze(1).repeat([1, 3, 1]) + x.pose.narrow(1, 16, 16).unsqueeze(1) * 0.5;
    // The prior alone (a fresh model: its head's correction starts at zero).
    let vs0 = nn::VarStore::new(Device::Cpu);
    let prior_only = WorldModel::new(&vs0.root(), config.clone(), SHAPE).unwrap();
    let fit = prior_only.fit_motion_prior(&x.pose, &targets).unwrap().unwrap();
    prior_only.set_motion_prior(&fit).unwrap();
    let expected_prior = tch::no_grad(|| prior_only.forward(&x, false)).poses;
    // A "trained" model: the same prior, then every trainable weight moved.
    let vs = nn::VarStore::new(Device::Cpu);
    let model = WorldModel::new(&vs.root(), config, SHAPE).unwrap();
    model.set_motion_prior(&fit).unwrap();
    tch::no_grad(|| {
        for v in vs.trainable_variables() {
            let _ = v.shallow_clone().g_add_(&(v.randn_like() * 0.05));
        }
    });
    assert_eq!(model.blend(), vec![1.0; 3]);
    let trained = tch::no_grad(|| model.forward(&x, false));
    let gap = (&trained.poses - &expected_prior).abs().max().double_value(&[]);
    assert!(gap > 1e-2, "moving the weights must change the prediction ({gap})");
    let prior_gap = (&trained.prior - &expected_prior).abs().max().double_value(&[]);
    assert!(prior_gap < 1e-5, "the prior part moved with training ({prior_gap})");
    model.set_blend(&[0.0, 0.5, 1.0]).unwrap();
    let blended = tch::no_grad(|| model.forward(&x, false)).poses;
    let want = Tensor::stack(
        &[
            expected_prior.select(1, 0),
            (expected_prior.select(1, 1) + trained.poses.select(1, 1)) * 0.5,
            trained.poses.select(1, 2),
        ],
        1,
    );
    let err = (&blended - &want).abs().max().double_value(&[]);
    assert!(err < 1e-5, "blended prediction off by {err}");
    assert_eq!(model.blend(), vec![0.0, 0.5, 1.0]);
    // One finite value per step, or a clear error.
    let e = model.set_blend(&[0.0, 1.0]).unwrap_err();
    assert!(e.to_string().contains("blend") && e.to_string().contains('3'), "{e}");
    assert!(model.set_blend(&[0.0, f64::NAN, 1.0]).is_err());
}

/// The point loss in closed form equals the mean squared distance of the tool's points moved
/// by the two poses, measured point by point.
#[test]
fn the_point_loss_is_the_mean_squared_point_distance() {
    tch::manual_seed(3);
    let (b, s) = (3, 2);
    // A long thin tool off its origin: the rotation error moves its far end most.
    let points: Vec<nalgebra::Point3<f64>> = (0..50)
        .map(|i| nalgebra::Point3::new(0.02 + 0.3 * i as f64 / 49.0, 0.01 * (i % 3) as f64, -0.005))
        .collect();
    let moments = surface_moments(&points);
    let moments_t = Tensor::from_slice(&moments)
        .to_kind(Kind::Float)
        .view([1, 12])
        .repeat([b, 1]);
    let std = Tensor::rand([16], (Kind::Float, Device::Cpu)) * 0.2 + 0.05;
    let pred = Tensor::randn([b, s, 16], (Kind::Float, Device::Cpu));
    let target = Tensor::randn([b, s, 16], (Kind::Float, Device::Cpu));
    let metric = PoseMetric::Points {
        std: std.shallow_clone(),
        moments: moments_t,
    };
    let closed = metric.loss(&pred, &target).double_value(&[]);
    let delta: Vec<f64> = Vec::try_from(((&pred - &target) * &std).to_kind(Kind::Double).view([-1])).unwrap();
    let mut sum = 0.0;
    for d in delta.chunks(16) {
        for p in &points {
            let x = [p.x, p.y, p.z];
            for r in 0..3 {
                let e = d[4 * r] * x[0] + d[4 * r + 1] * x[1] + d[4 * r + 2] * x[2] + d[4 * r + 3];
                sum += e * e;
            }
        }
    }
    let brute = sum / (b * s) as f64 / points.len() as f64 * 1e4;
    assert!(
        (closed - brute).abs() < 1e-4 * brute,
        "closed form {closed} against point by point {brute}"
    );
}

#[test]
fn a_small_batch_overfits() {
    tch::manual_seed(1);
    let vs = nn::VarStore::new(Device::Cpu);
    let model = WorldModel::new(&vs.root(), small_config(), SHAPE).unwrap();
    let mut opt = nn::Adam::default().build(&vs, 3e-3).unwrap();
    let x = input(8);
    let poses = Tensor::randn([8, 3, 16], (Kind::Float, Device::Cpu));
    let frames = Tensor::randn([8, 3, 8], (Kind::Float, Device::Cpu));
    let first = model
        .loss(&model.forward(&x, true), &poses, &frames, &PoseMetric::Entries)
        .1
        .double_value(&[]);
    let mut last = first;
    for _ in 0..300 {
        let (loss, pose, _) = model.loss(&model.forward(&x, true), &poses, &frames, &PoseMetric::Entries);
        opt.backward_step(&loss);
        last = pose.double_value(&[]);
    }
    assert!(last < first / 10.0, "pose loss {first:.4} -> {last:.4}");
}

/// A clip whose tool circles at a constant rate: where it goes next follows from where it is.
/// The tracked pose carries jitter (as a tracker's does); the ground truth does not.
fn write_clip(path: &Path, phase: f64, frames: usize, tracked: bool) {
    let mut meta = EpisodeMeta::new("stir", ToolCategory::Spoon, "stir with the spoon", Source::Human, 30.0);
    meta.seed = Some(7);
    let writer = EpisodeWriter::create(path, &meta, WriterOptions::default()).unwrap();
    let intrinsics = Intrinsics::d435(32, 24);
    writer
        .write(Record::Calibration {
            t: 0.0,
            camera: "main".into(),
            intrinsics,
        })
        .unwrap();
    for k in 0..frames {
        let t = k as f64 / 30.0;
        let a = phase + 2.5 * t;
        let truth = Pose::from_xyz_rpy([0.5 + 0.15 * a.cos(), 0.15 * a.sin(), 0.1], [0.0, 0.0, a]);
        let jitter = 0.002 * ((k * 7919) % 13) as f64 / 13.0;
        let seen = Pose::from_xyz_rpy(
            [truth.translation().x + jitter, truth.translation().y, 0.1],
            [0.0, 0.0, a],
        );
        let level = ((a.sin() * 0.5 + 0.5) * 255.0) as u8;
        let img = image::RgbImage::from_pixel(32, 24, image::Rgb([level, 80, 255 - level]));
        let mut png = Vec::new();
        img.write_to(&mut std::io::Cursor::new(&mut png), image::ImageFormat::Png)
            .unwrap();
        writer
            .write(Record::Image {
                t,
                camera: "main".into(),
                format: ImageFormat::Png,
                data: png,
            })
            .unwrap();
        if tracked {
            writer
                .write(Record::ToolPose {
                    t,
                    frame: "world".into(),
                    frame_from_tool: seen,
                    ground_truth: false,
                })
                .unwrap();
        }
        writer
            .write(Record::ToolPose {
                t,
                frame: "world".into(),
                frame_from_tool: truth,
                ground_truth: true,
            })
            .unwrap();
    }
    writer.finish().unwrap();
}

struct Count(std::sync::atomic::AtomicUsize);
impl TrainObserver for Count {
    fn scalars(&self, _: &Scalars) {
        self.0.fetch_add(1, std::sync::atomic::Ordering::Relaxed);
    }
}

fn accept_all(dir: &Path) {
    for entry in std::fs::read_dir(dir).unwrap() {
        let name = entry.unwrap().file_name().to_string_lossy().into_owned();
        if name.ends_with(".mcap") {
            p2pt_engine::episode::dataset::set_verification(
                dir,
                &name,
                p2pt_engine::episode::Verification::Accepted,
                "",
            )
            .unwrap();
        }
    }
}

/// A run of the small config with the tiny encoders.
fn request(data: &Path, out: &Path, train: TrainConfig) -> RunRequest {
    RunRequest {
        data: data.to_owned(),
        out: out.to_owned(),
        config: small_config(),
        train,
        image_encoders: vec![EncoderSpec::Tiny],
        text_encoder: EncoderSpec::Tiny,
        grid: 2,
        device: Device::Cpu,
        resume: false,
    }
}

#[test]
fn trains_resumes_round_trips_and_beats_the_constant_pose_on_held_out_clips() {
    let tmp = tempfile::tempdir().unwrap();
    let (data, held_out, run) = (
        tmp.path().join("data"),
        tmp.path().join("held_out"),
        tmp.path().join("run"),
    );
    std::fs::create_dir_all(&data).unwrap();
    std::fs::create_dir_all(&held_out).unwrap();
    for i in 0..6 {
        write_clip(&data.join(format!("c{i}.mcap")), i as f64, 60, true);
    }
    for i in 0..2 {
        write_clip(&held_out.join(format!("h{i}.mcap")), 0.5 + 2.0 * i as f64, 60, true);
    }
    accept_all(&data);
    accept_all(&held_out);
    let mut request = request(
        &data,
        &run,
        TrainConfig {
            steps: 120,
            batch_size: 32,
            lr: 2e-3,
            warmup_steps: 10,
            val_every: 40,
            checkpoint_every: 60,
            val_fraction: 0.0,
            // The point loss here (the CLI's default is the entries'), so both reach training.
            pose_loss: PoseLoss::Points,
            ..TrainConfig::default()
        },
    );
    let count = Count(Default::default());
    let report = train(&request, &NoProgress, &count).unwrap();
    assert_eq!(report.info.step, 120);
    // The motion prior was fitted first (there is no validation split to score it on).
    assert!(report.info.prior_fit_loss.is_some_and(f64::is_finite));
    assert!(report.info.prior_val_pose_loss.is_none());
    let (_, prior) = load(&run.join("prior.safetensors"), Device::Cpu).unwrap();
    assert_eq!(prior.step, 0);
    assert_eq!(count.0.load(std::sync::atomic::Ordering::Relaxed), 120);
    let csv = std::fs::read_to_string(run.join("scalars.csv")).unwrap();
    assert_eq!(csv.lines().count(), 121);
    // The feature cache exists and is reused.
    assert!(data.join(".features").is_dir());

    // Resume: continues from step 120 to 160, appending to the scalars.
    request.train.steps = 160;
    request.resume = true;
    let resumed = train(&request, &NoProgress, &count).unwrap();
    assert_eq!(resumed.resumed_from, 120);
    assert_eq!(resumed.info.step, 160);
    assert_eq!(
        std::fs::read_to_string(run.join("scalars.csv"))
            .unwrap()
            .lines()
            .count(),
        161
    );

    // Round trip: the checkpoint carries config and normalization.
    let (trained, info) = load(&run, Device::Cpu).unwrap();
    assert_eq!(info.config, small_config());
    let meta = read_metadata(&model_path(&run)).unwrap();
    let saved: p2pt_engine::model::world::Normalization = serde_json::from_str(&meta["normalization"]).unwrap();
    assert_eq!(saved, trained.normalization);
    assert_eq!(saved.pose_mean.len(), 16);

    let eval = evaluate(&run, &held_out, &Selection::default(), Device::Cpu, &NoProgress).unwrap();
    assert_eq!(eval.overlap_with_training, 0);
    assert_eq!(eval.against, "ground truth");
    assert_eq!(eval.steps.len(), 3);
    let last = eval.steps.last().unwrap();
    assert!(
        last.model.add_s_cm < last.constant_pose.add_s_cm,
        "model {:.2} cm vs constant pose {:.2} cm",
        last.model.add_s_cm,
        last.constant_pose.add_s_cm
    );

    // With a validation split and an EMA: the prior checkpoint holds the fitted gains (the EMA
    // restarts at them), and the best weights are saved blended per step with that prior, no
    // farther from the validation targets than unblended (blend 1 is one of the candidates).
    let run_val = tmp.path().join("run_val");
    let with_val = TrainConfig {
        steps: 40,
        val_every: 20,
        val_fraction: 0.5,
        ema: Some(0.9),
        ..request.train.clone()
    };
    let report = train(
        &RunRequest {
            out: run_val.clone(),
            resume: false,
            train: with_val,
            ..request.clone()
        },
        &NoProgress,
        &count,
    )
    .unwrap();
    let info = &report.info;
    assert!(!info.val_clips.is_empty() && !info.train_clips.is_empty());
    let (prior_model, _) = load(&run_val.join("prior.safetensors"), Device::Cpu).unwrap();
    let vars = prior_model.vs.variables();
    let gain = &vars["velocity_gain"];
    assert!(
        gain.abs().max().double_value(&[]) > 1e-3,
        "the prior checkpoint lost its gains"
    );
    let drift = (gain - &vars["prior_gain"]).abs().max().double_value(&[]);
    assert!(
        drift < 1e-6,
        "prior gains differ from the gains in the prior checkpoint ({drift})"
    );
    let blend = info.blend.clone().expect("blend fitted");
    assert_eq!(blend.len(), 3);
    assert!(blend.iter().all(|b| (0.0..=1.0).contains(b)), "{blend:?}");
    let (plain, blended) = info.val_distance_cm.unwrap();
    assert!(plain.is_finite() && plain > 0.0, "{plain}");
    assert!(
        blended <= plain * (1.0 + 1e-6),
        "blended {blended} cm vs unblended {plain} cm"
    );
    assert!(info.blended_val_pose_loss.is_some_and(f64::is_finite));
    let (saved, saved_info) = load(&run_val, Device::Cpu).unwrap();
    let saved_blend = saved.model.blend();
    assert!(
        saved_blend.iter().zip(&blend).all(|(a, b)| (a - b).abs() < 1e-6),
        "{saved_blend:?} vs {blend:?}"
    );
    // The model file's record is that of its own weights' step, with the blend.
    assert_eq!(saved_info.step, info.best_step);
    assert_eq!(saved_info.blend.as_ref(), Some(&blend));
    // Resumed (already finished) with the blend off: the weights are kept as trained.
    let kept = train(
        &RunRequest {
            out: run_val.clone(),
            resume: true,
            train: TrainConfig {
                blend: false,
                ..report.info.train.clone()
            },
            ..request.clone()
        },
        &NoProgress,
        &count,
    )
    .unwrap();
    assert_eq!(kept.resumed_from, 40);
    assert!(kept.info.blend.is_none() && kept.info.val_distance_cm.is_none());
    let (unblended, _) = load(&run_val, Device::Cpu).unwrap();
    assert_eq!(unblended.model.blend(), vec![1.0; 3]);

    // A corrupt checkpoint is refused naming the file.
    let bytes = std::fs::read(model_path(&run)).unwrap();
    std::fs::write(model_path(&run), &bytes[..bytes.len() / 3]).unwrap();
    let err = load(&run, Device::Cpu).unwrap_err().to_string();
    assert!(err.contains("model.safetensors"), "{err}");
}

#[test]
fn untracked_clips_and_empty_folders_are_refused_with_the_reason() {
    let tmp = tempfile::tempdir().unwrap();
    write_clip(&tmp.path().join("raw.mcap"), 0.0, 10, false);
    accept_all(tmp.path());
    let request = request(
        tmp.path(),
        &tmp.path().join("run"),
        TrainConfig {
            steps: 1,
            ..TrainConfig::default()
        },
    );
    let err = train(&request, &NoProgress, &Count(Default::default()))
        .unwrap_err()
        .to_string();
    assert!(err.contains("raw.mcap") && err.contains("p2pt pipeline run"), "{err}");

    let empty = tempfile::tempdir().unwrap();
    let request = RunRequest {
        data: empty.path().to_owned(),
        ..request
    };
    let err = train(&request, &NoProgress, &Count(Default::default()))
        .unwrap_err()
        .to_string();
    assert!(err.contains("no usable clips"), "{err}");
}
