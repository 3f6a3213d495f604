//! Speed of the world model on this machine: inference latency at batch 1 (the model alone from
//! cached features, the tiny encoders on a frame, and both together, as the policy will call
//! them online) and training throughput, each as p50 / p99 over repeated runs.

use std::time::Instant;

use serde::Serialize;
use tch::{Device, Kind, Tensor, nn};

use super::ModelError;
use super::encoder::{EncoderSpec, RgbFrame};
use super::train::build_encoders;
use super::world::{InputShape, WorldInput, WorldModel, WorldModelConfig, parameter_count};

/// Percentiles of a timing (ms).
#[derive(Debug, Clone, Copy, Serialize)]
pub struct Timing {
    /// Median.
    pub p50_ms: f64,
    /// 99th percentile.
    pub p99_ms: f64,
    /// Mean.
    pub mean_ms: f64,
}

fn timing(mut samples: Vec<f64>) -> Timing {
    samples.sort_by(f64::total_cmp);
    let at = |q: f64| samples[((samples.len() - 1) as f64 * q).round() as usize];
    Timing {
        p50_ms: at(0.5),
        p99_ms: at(0.99),
        mean_ms: samples.iter().sum::<f64>() / samples.len() as f64,
    }
}

/// The figures.
#[derive(Debug, Clone, Serialize)]
pub struct WorldModelBench {
    /// Model config.
    pub config: WorldModelConfig,
    /// World-model parameters.
    pub parameters: i64,
    /// libtorch intra-op threads.
    pub threads: i32,
    /// Repetitions per timing.
    pub iterations: usize,
    /// Image size of the encoder timing.
    pub image_size: [usize; 2],
    /// The world model alone from features, batch 1.
    pub world_model: Timing,
    /// The tiny image and text encoders on one frame and instruction.
    pub encoders: Timing,
    /// Encoders then world model, batch 1.
    pub end_to_end: Timing,
    /// Training: one optimizer step at `train_batch`.
    pub train_step: Timing,
    /// Training batch.
    pub train_batch: usize,
    /// Training samples per second at the median step.
    pub train_samples_per_s: f64,
}

/// Measures the `config` world model with the tiny encoders.
pub fn bench(
    config: &WorldModelConfig,
    iterations: usize,
    train_batch: usize,
    image_size: [usize; 2],
) -> Result<WorldModelBench, ModelError> {
    let iterations = iterations.max(5);
    let encoders = build_encoders(&[EncoderSpec::Tiny], &EncoderSpec::Tiny, 4, Device::Cpu)?;
    let pixels: Vec<[u8; 3]> = (0..image_size[0] * image_size[1])
        .map(|i| [(i % 251) as u8, (i % 241) as u8, (i % 239) as u8])
        .collect();
    let frame = RgbFrame {
        width: image_size[0],
        height: image_size[1],
        pixels: &pixels,
    };
    let instruction = "stir the soup with the spoon";
    let image = encoders.encode_images(&[frame])?;
    let (text, text_mask) = encoders.text.encode(&[instruction])?;
    let shape = InputShape {
        image_tokens: image.size()[1],
        image_width: image.size()[2],
        text_width: text.size()[2],
    };
    tch::manual_seed(0);
    let vs = nn::VarStore::new(Device::Cpu);
    let model = WorldModel::new(&vs.root(), config.clone(), shape)?;
    let pose = Tensor::randn([1, 16 * config.history], (Kind::Float, Device::Cpu));
    let input = |image: Tensor, text: Tensor, mask: Tensor| WorldInput {
        image,
        text,
        text_mask: mask,
        pose: pose.shallow_clone(),
    };
    let time = |f: &mut dyn FnMut()| -> Vec<f64> {
        for _ in 0..3 {
            f();
        }
        (0..iterations)
            .map(|_| {
                let t = Instant::now();
                f();
                t.elapsed().as_secs_f64() * 1e3
            })
            .collect()
    };
    let wm = time(&mut || {
        tch::no_grad(|| {
            let _ = model
                .forward(
                    &input(image.shallow_clone(), text.shallow_clone(), text_mask.shallow_clone()),
                    false,
                )
                .pose_latents;
        });
    });
    let mut failed = None;
    let enc = time(&mut || {
        if let Err(e) = encoders
            .encode_images(&[frame])
            .and_then(|_| encoders.text.encode(&[instruction]))
        {
            failed = Some(e);
        }
    });
    let e2e = time(&mut || {
        let result = encoders.encode_images(&[frame]).and_then(|image| {
            let (text, mask) = encoders.text.encode(&[instruction])?;
            tch::no_grad(|| {
                let _ = model.forward(&input(image, text, mask), false).poses;
            });
            Ok(())
        });
        if let Err(e) = result {
            failed = Some(e);
        }
    });
    if let Some(e) = failed {
        return Err(e);
    }
    let b = train_batch.max(1) as i64;
    let steps = config.steps();
    let batch = WorldInput {
        image: image.repeat([b, 1, 1]),
        text: text.repeat([b, 1, 1]),
        text_mask: text_mask.repeat([b, 1]),
        pose: Tensor::randn([b, 16 * config.history], (Kind::Float, Device::Cpu)),
    };
    let targets = Tensor::randn([b, steps, 16], (Kind::Float, Device::Cpu));
    let frames = Tensor::randn([b, steps, shape.image_width], (Kind::Float, Device::Cpu));
    let mut opt = {
        use tch::nn::OptimizerConfig;
        nn::AdamW::default().build(&vs, 1e-4)?
    };
    let train = time(&mut || {
        let out = model.forward(&batch, true);
        let (loss, _, _) = model.loss(&out, &targets, &frames, &super::world::PoseMetric::Entries);
        opt.backward_step(&loss);
    });
    let train_step = timing(train);
    Ok(WorldModelBench {
        config: config.clone(),
        parameters: parameter_count(&vs),
        threads: tch::get_num_threads(),
        iterations,
        image_size,
        world_model: timing(wm),
        encoders: timing(enc),
        end_to_end: timing(e2e),
        train_samples_per_s: train_batch as f64 / (train_step.p50_ms / 1e3),
        train_step,
        train_batch,
    })
}
