//! Stage 2: the action expert's shapes and token order, that it fits a small batch, and the
//! policy's training run (checkpoint round trip with normalization, resume, clear errors) on
//! small generated robot episodes with a frozen world model trained on them.

#![allow(clippy::unwrap_used, clippy::expect_used, clippy::panic, missing_docs)]

use std::path::Path;

use p2pt_engine::episode::{EpisodeMeta, EpisodeWriter, ImageFormat, Intrinsics, Record, Source, WriterOptions};
use p2pt_engine::model::ModelError;
use p2pt_engine::model::diffusion::{BetaSchedule, NoiseSchedule};
use p2pt_engine::model::encoder::EncoderSpec;
use p2pt_engine::model::expert::{ActionExpert, ExpertConfig, ExpertInput, ExpertShape, PoseConditioning};
use p2pt_engine::model::policy::{
    DiffusionConfig, PolicyObserver, PolicyRequest, PolicyScalars, load_policy, model_path, train_policy,
};
use p2pt_engine::model::policy_data::{PolicyNormalization, PoseSource, RobotEpisode};
use p2pt_engine::model::train::{RunRequest, Scalars, TrainConfig, TrainObserver, train};
use p2pt_engine::model::world::WorldModelConfig;
use p2pt_engine::pose::Pose;
use p2pt_engine::progress::NoProgress;
use p2pt_engine::tool::ToolCategory;
use tch::{Device, Kind, Tensor, nn, nn::OptimizerConfig};

const SHAPE: ExpertShape = ExpertShape {
    image_width: 8,
    text_width: 6,
    pose_tokens: 5,
    latent_width: 12,
};

fn config(conditioning: PoseConditioning) -> ExpertConfig {
    ExpertConfig {
        name: "test".into(),
        width: 32,
        layers: 2,
        heads: 4,
        mlp_ratio: 2.0,
        chunk: 8,
        action_dim: 7,
        state_dim: 7,
        conditioning,
    }
}

fn input(b: i64, conditioning: PoseConditioning) -> ExpertInput {
    let f = (Kind::Float, Device::Cpu);
    ExpertInput {
        noisy_actions: Tensor::randn([b, 8, 7], f),
        timesteps: Tensor::randint(1000, [b], (Kind::Int64, Device::Cpu)),
        frequency: Tensor::full([b], 30.0, f),
        state: Tensor::randn([b, 7], f),
        pose: match conditioning {
            PoseConditioning::LatentTokens | PoseConditioning::PooledLatents => Some(Tensor::randn([b, 5, 12], f)),
            PoseConditioning::CurrentPose => Some(Tensor::randn([b, 16], f)),
            PoseConditioning::None => None,
        },
        image: Tensor::randn([b, 10, 8], f),
        text: Tensor::randn([b, 4, 6], f),
        text_mask: Tensor::from_slice(&[1i64, 1, 1, 0]).unsqueeze(0).repeat([b, 1]),
    }
}

const ALL: [PoseConditioning; 4] = [
    PoseConditioning::LatentTokens,
    PoseConditioning::PooledLatents,
    PoseConditioning::CurrentPose,
    PoseConditioning::None,
];

#[test]
fn every_variant_outputs_a_chunk_and_has_its_token_count() {
    for v in ALL {
        tch::manual_seed(0);
        let vs = nn::VarStore::new(Device::Cpu);
        let expert = ActionExpert::new(&vs.root(), config(v), SHAPE).unwrap();
        let out = expert.forward(&input(3, v)).unwrap();
        assert_eq!(out.size(), [3, 8, 7], "{v:?}");
        let tokens = expert.tokens(&input(3, v)).unwrap();
        let pose_tokens = match v {
            PoseConditioning::LatentTokens => 5,
            PoseConditioning::CurrentPose => 1,
            _ => 0,
        };
        assert_eq!(tokens.size(), [3, 3 + pose_tokens + 8, 32], "{v:?}");
        assert_eq!(expert.state_index(), 2 + pose_tokens, "{v:?}");
    }
    // A variant that needs a pose refuses an input without one.
    let vs = nn::VarStore::new(Device::Cpu);
    let expert = ActionExpert::new(&vs.root(), config(PoseConditioning::LatentTokens), SHAPE).unwrap();
    let mut missing = input(2, PoseConditioning::LatentTokens);
    missing.pose = None;
    let err = expert.forward(&missing).unwrap_err().to_string();
    assert!(err.contains("needs a pose input"), "{err}");
    // And the world-model variants refuse a shape without latents.
    let none = ExpertShape {
        pose_tokens: 0,
        latent_width: 0,
        ..SHAPE
    };
    let vs = nn::VarStore::new(Device::Cpu);
    assert!(ActionExpert::new(&vs.root(), config(PoseConditioning::PooledLatents), none).is_err());
}

/// The pose tokens sit in time order right before the state token: changing latent j changes
/// token 2 + j only; the timestep, frequency, state and action tokens do not move.
#[test]
fn pose_tokens_are_inserted_in_time_order_before_the_state_token() {
    tch::manual_seed(0);
    let vs = nn::VarStore::new(Device::Cpu);
    let expert = ActionExpert::new(&vs.root(), config(PoseConditioning::LatentTokens), SHAPE).unwrap();
    let a = input(1, PoseConditioning::LatentTokens);
    let base = expert.tokens(&a).unwrap();
    for j in 0..5 {
        let mut b = input(1, PoseConditioning::LatentTokens);
        b.noisy_actions = a.noisy_actions.shallow_clone();
        b.timesteps = a.timesteps.shallow_clone();
        b.state = a.state.shallow_clone();
        let z = a.pose.as_ref().unwrap().copy();
        let _ = z.get(0).get(j).fill_(3.0);
        b.pose = Some(z);
        let moved = expert.tokens(&b).unwrap();
        let changed: Vec<i64> = (0..base.size()[1])
            .filter(|&i| (base.get(0).get(i) - moved.get(0).get(i)).abs().max().double_value(&[]) > 1e-6)
            .collect();
        assert_eq!(changed, vec![2 + j], "latent {j}");
    }
    // The state token is at state_index: changing the state changes that token only.
    let mut c = input(1, PoseConditioning::LatentTokens);
    c.noisy_actions = a.noisy_actions.shallow_clone();
    c.timesteps = a.timesteps.shallow_clone();
    c.pose = a.pose.as_ref().map(Tensor::shallow_clone);
    let moved = expert.tokens(&c).unwrap();
    let changed: Vec<i64> = (0..base.size()[1])
        .filter(|&i| (base.get(0).get(i) - moved.get(0).get(i)).abs().max().double_value(&[]) > 1e-6)
        .collect();
    assert_eq!(changed, vec![expert.state_index()]);
}

#[test]
fn the_expert_overfits_a_small_batch() {
    tch::manual_seed(2);
    let v = PoseConditioning::LatentTokens;
    let vs = nn::VarStore::new(Device::Cpu);
    let expert = ActionExpert::new(&vs.root(), config(v), SHAPE).unwrap();
    let schedule = NoiseSchedule::new(1000, BetaSchedule::SquaredcosCapV2).unwrap();
    let fixed = input(8, v);
    let clean = Tensor::randn([8, 8, 7], (Kind::Float, Device::Cpu));
    let mut opt = nn::Adam::default().build(&vs, 2e-3).unwrap();
    let loss_at = |expert: &ActionExpert, t: &Tensor, noise: &Tensor| {
        let mut x = input(8, v);
        x.image = fixed.image.shallow_clone();
        x.text = fixed.text.shallow_clone();
        x.state = fixed.state.shallow_clone();
        x.pose = fixed.pose.as_ref().map(Tensor::shallow_clone);
        x.noisy_actions = schedule.add_noise(&clean, noise, t);
        x.timesteps = t.shallow_clone();
        expert.forward(&x).unwrap().mse_loss(&clean, tch::Reduction::Mean)
    };
    let probe_t = Tensor::from_slice(&[100i64, 300, 500, 700, 900, 200, 400, 600]);
    let probe_noise = Tensor::randn([8, 8, 7], (Kind::Float, Device::Cpu));
    let before = tch::no_grad(|| loss_at(&expert, &probe_t, &probe_noise)).double_value(&[]);
    for _ in 0..400 {
        let t = Tensor::randint(1000, [8], (Kind::Int64, Device::Cpu));
        let noise = clean.randn_like();
        let loss = loss_at(&expert, &t, &noise);
        opt.backward_step(&loss);
    }
    let after = tch::no_grad(|| loss_at(&expert, &probe_t, &probe_noise)).double_value(&[]);
    assert!(after < before / 10.0, "denoising loss {before} → {after}");
}

/// A robot episode whose tool circles and whose joints follow it, with tracked (jittered) and
/// ground-truth tool poses and two small camera views.
fn write_robot_episode(path: &Path, phase: f64, steps: usize) {
    let mut meta = EpisodeMeta::new(
        "hammer",
        ToolCategory::Hammer,
        "pick up the hammer and strike the nail",
        Source::Robot,
        30.0,
    );
    meta.seed = Some(1);
    meta.verification = p2pt_engine::episode::Verification::Accepted;
    let writer = EpisodeWriter::create(path, &meta, WriterOptions::default()).unwrap();
    for camera in ["front", "side"] {
        writer
            .write(Record::Calibration {
                t: 0.0,
                camera: camera.into(),
                intrinsics: Intrinsics::d435(32, 24),
            })
            .unwrap();
    }
    for k in 0..steps {
        let t = k as f64 / 30.0;
        let a = phase + 2.0 * t;
        let truth = Pose::from_xyz_rpy([0.5 + 0.1 * a.cos(), 0.1 * a.sin(), 0.1], [0.0, 0.0, a]);
        let seen = Pose::from_xyz_rpy(
            [
                truth.translation().x + 0.001 * ((k * 31) % 7) as f64 / 7.0,
                truth.translation().y,
                0.1,
            ],
            [0.0, 0.0, a],
        );
        for (camera, tint) in [("front", 40u8), ("side", 200u8)] {
            let level = ((a.sin() * 0.5 + 0.5) * 255.0) as u8;
            let img = image::RgbImage::from_pixel(32, 24, image::Rgb([level, tint, 255 - level]));
            let mut png = Vec::new();
            img.write_to(&mut std::io::Cursor::new(&mut png), image::ImageFormat::Png)
                .unwrap();
            writer
                .write(Record::Image {
                    t,
                    camera: camera.into(),
                    format: ImageFormat::Png,
                    data: png,
                })
                .unwrap();
        }
        let q: Vec<f64> = (0..6).map(|j| 0.3 * (a + j as f64).sin()).collect();
        let next: Vec<f64> = (0..6).map(|j| 0.3 * (a + 2.0 / 30.0 + j as f64).sin()).collect();
        let mut positions = q.clone();
        positions.push(0.2);
        writer
            .write(Record::JointState {
                t,
                positions,
                velocities: vec![0.0; 7],
            })
            .unwrap();
        writer
            .write(Record::Gripper {
                t,
                width: 0.05 + 0.02 * a.cos(),
                angle: 0.2,
            })
            .unwrap();
        writer
            .write(Record::Action {
                t,
                joint_targets: next,
                gripper: if a.cos() > 0.0 { 0.14 } else { 0.0 },
            })
            .unwrap();
        writer
            .write(Record::ToolPose {
                t,
                frame: "world".into(),
                frame_from_tool: seen,
                ground_truth: false,
            })
            .unwrap();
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

struct Quiet;
impl TrainObserver for Quiet {
    fn scalars(&self, _: &Scalars) {}
}
impl PolicyObserver for Quiet {
    fn scalars(&self, _: &PolicyScalars) {}
}

fn small_world_model() -> WorldModelConfig {
    WorldModelConfig {
        name: "test".into(),
        width: 32,
        layers: 1,
        heads: 2,
        mlp_ratio: 2.0,
        fusion_tokens: 2,
        horizon: 4,
        stride: 1,
        history: 2,
        frame_weight: 0.01,
        dropout: 0.0,
    }
}

fn policy_request(data: &Path, out: &Path, wm: Option<&Path>, v: PoseConditioning, steps: usize) -> PolicyRequest {
    PolicyRequest {
        data: data.to_owned(),
        out: out.to_owned(),
        config: ExpertConfig { chunk: 8, ..config(v) },
        train: TrainConfig {
            steps,
            batch_size: 8,
            warmup_steps: 2,
            val_fraction: 0.3,
            val_every: 10,
            checkpoint_every: 10,
            pose_noise: 0.0,
            ..TrainConfig::default()
        },
        diffusion: DiffusionConfig::default(),
        world_model: wm.map(Path::to_owned),
        image_encoders: vec![EncoderSpec::Tiny],
        text_encoder: EncoderSpec::Tiny,
        grid: 2,
        pose_source: PoseSource::Tracked,
        device: Device::Cpu,
        resume: false,
    }
}

#[test]
fn policy_trains_resumes_round_trips_and_refuses_what_it_cannot_use() {
    let tmp = tempfile::tempdir().unwrap();
    let (data, wm_run, run) = (
        tmp.path().join("robot"),
        tmp.path().join("wm"),
        tmp.path().join("policy"),
    );
    std::fs::create_dir_all(&data).unwrap();
    for i in 0..4 {
        write_robot_episode(&data.join(format!("hammer_{i:06}.mcap")), i as f64 * 0.7, 30);
    }
    // The frozen world model, trained briefly on the tracked poses of the same episodes.
    let wm = RunRequest {
        data: data.clone(),
        out: wm_run.clone(),
        config: small_world_model(),
        train: TrainConfig {
            steps: 5,
            batch_size: 8,
            warmup_steps: 1,
            val_fraction: 0.0,
            ..TrainConfig::default()
        },
        image_encoders: vec![EncoderSpec::Tiny],
        text_encoder: EncoderSpec::Tiny,
        grid: 2,
        device: Device::Cpu,
        resume: false,
    };
    train(&wm, &NoProgress, &Quiet).unwrap();

    // The P2P-T variant without a world model is refused, naming the flag.
    let err = train_policy(
        &policy_request(&data, &run, None, PoseConditioning::LatentTokens, 5),
        &NoProgress,
        &Quiet,
    )
    .unwrap_err();
    assert!(matches!(err, ModelError::Config { .. }), "{err}");
    assert!(err.to_string().contains("--world-model"), "{err}");
    assert!(!model_path(&run).exists());

    // Train 10 steps, resume to 20.
    let first = train_policy(
        &policy_request(&data, &run, Some(&wm_run), PoseConditioning::LatentTokens, 10),
        &NoProgress,
        &Quiet,
    )
    .unwrap();
    assert_eq!(first.info.step, 10);
    assert_eq!(first.info.shape.pose_tokens, 3, "H − 1 = 3 pose latents");
    assert_eq!(first.info.cameras, ["front", "side"]);
    let mut again = policy_request(&data, &run, Some(&wm_run), PoseConditioning::LatentTokens, 20);
    again.resume = true;
    let second = train_policy(&again, &NoProgress, &Quiet).unwrap();
    assert_eq!((second.resumed_from, second.info.step), (10, 20));
    let csv = std::fs::read_to_string(run.join("scalars.csv")).unwrap();
    assert_eq!(csv.lines().count(), 21, "header + 20 steps, across the resume");

    // Resuming with another variant is refused.
    let mut other = policy_request(&data, &run, Some(&wm_run), PoseConditioning::PooledLatents, 30);
    other.resume = true;
    let err = train_policy(&other, &NoProgress, &Quiet).unwrap_err().to_string();
    assert!(err.contains("another config or variant"), "{err}");

    // Round trip: the normalization is the training episodes' (not the validation ones') and
    // the weights load strictly; two loads give the same clean-chunk estimate for one input.
    let loaded = load_policy(&run, Device::Cpu).unwrap();
    let train_files: Vec<_> = loaded
        .info
        .train_episodes
        .iter()
        .map(|f| RobotEpisode::read(&data.join(f), PoseSource::Tracked).unwrap())
        .collect();
    assert!(
        train_files.len() < 4,
        "the split holds episodes out: {:?}",
        loaded.info.val_episodes
    );
    assert_eq!(loaded.normalization, PolicyNormalization::of(&train_files));
    assert_eq!(loaded.info.pose_source, PoseSource::Tracked);
    let twice = load_policy(&run, Device::Cpu).unwrap();
    for (name, t) in loaded.vs.variables() {
        let u = &twice.vs.variables()[&name];
        assert!(t.equal(u), "{name} differs between two loads");
    }
    let shape = loaded.info.shape;
    let f = (Kind::Float, Device::Cpu);
    let probe = || ExpertInput {
        noisy_actions: Tensor::ones([1, 8, 7], f),
        timesteps: Tensor::from_slice(&[500i64]),
        frequency: Tensor::from_slice(&[30.0f32]),
        state: Tensor::zeros([1, 7], f),
        pose: Some(Tensor::ones([1, shape.pose_tokens, shape.latent_width], f)),
        image: Tensor::ones([1, 4, shape.image_width], f),
        text: Tensor::ones([1, 3, shape.text_width], f),
        text_mask: Tensor::ones([1, 3], (Kind::Int64, Device::Cpu)),
    };
    let a = loaded.expert.forward(&probe()).unwrap();
    let b = twice.expert.forward(&probe()).unwrap();
    assert!(a.equal(&b) && a.abs().sum(Kind::Float).double_value(&[]) > 0.0);

    // A world-model checkpoint is not a policy.
    let err = load_policy(&wm_run, Device::Cpu).unwrap_err().to_string();
    assert!(err.contains("not a policy checkpoint"), "{err}");
    // A corrupt policy file names itself.
    let bad = tmp.path().join("bad.safetensors");
    std::fs::write(&bad, b"not a safetensors file").unwrap();
    let err = load_policy(&bad, Device::Cpu).unwrap_err().to_string();
    assert!(err.contains("bad.safetensors"), "{err}");
    // The world model it was trained with, moved away: a clear error naming it.
    std::fs::rename(&wm_run, tmp.path().join("wm_moved")).unwrap();
    let err = load_policy(&run, Device::Cpu).unwrap_err().to_string();
    assert!(err.contains("wm"), "{err}");
    assert!(err.contains("no world model here"), "{err}");

    // A missing episode names itself.
    let err = RobotEpisode::read(Path::new("/nonexistent.mcap"), PoseSource::Tracked).unwrap_err();
    assert!(err.to_string().contains("nonexistent"), "{err}");
}
