//! `p2pt train policy`: Stage 2, the pose-aware action expert on robot demonstrations.

use std::path::PathBuf;

use clap::Args;

use p2pt_engine::model::data::Selection;
use p2pt_engine::model::encoder::EncoderSpec;
use p2pt_engine::model::expert::{ExpertConfig, PoseConditioning};
use p2pt_engine::model::policy::{
    DiffusionConfig, PolicyObserver, PolicyRequest, PolicyScalars, PolicyTrainReport, checkpoint_path, train_policy,
};
use p2pt_engine::model::policy_data::PoseSource;
use p2pt_engine::model::train::TrainConfig;
use p2pt_engine::model::{ModelError, parse_device};
use p2pt_engine::outputs;

use super::output::{Failure, bad_input, other, print_json};
use super::progress::TerminalProgress;

/// Arguments of `train policy`.
#[derive(Debug, Args)]
pub struct PolicyArgs {
    /// A folder of robot demonstrations (`p2pt sim collect`).
    #[arg(long)]
    pub data: PathBuf,
    /// The frozen world model: a `p2pt train world-model` run folder (needed by the p2pt and
    /// dp variants; the others use its encoders when given).
    #[arg(long)]
    pub world_model: Option<PathBuf>,
    /// Variant: p2pt (pose-latent tokens before the state token), dp (the latents pooled into a
    /// global condition), current-pose (the current tool pose as one token, no world model) or
    /// none (vision-language only).
    #[arg(long, default_value = "p2pt")]
    pub variant: String,
    /// Model size: tiny (CPU), small, base or large.
    #[arg(long, default_value = "tiny")]
    pub config: String,
    /// Where the tool pose comes from: tracked (`/tool/pose` of `p2pt pipeline run`) or oracle
    /// (the simulator's exact pose; the run is labelled oracle).
    #[arg(long, default_value = "tracked")]
    pub pose_source: String,
    /// Actions per chunk.
    #[arg(long, default_value_t = 64)]
    pub chunk: i64,
    /// DPM-Solver++ steps at inference.
    #[arg(long, default_value_t = 5)]
    pub inference_steps: usize,
    /// Run folder (default: a new folder recordings/train/policy_<UTC date-time>).
    #[arg(short, long)]
    pub out: Option<PathBuf>,
    /// Continue the run in --out from its checkpoint.
    #[arg(long, requires = "out")]
    pub resume: bool,
    /// Optimizer steps.
    #[arg(long)]
    pub steps: Option<usize>,
    /// Samples per step.
    #[arg(long)]
    pub batch_size: Option<usize>,
    /// Peak learning rate.
    #[arg(long)]
    pub lr: Option<f64>,
    /// Steps between validations (sampled chunks against the demonstrations).
    #[arg(long)]
    pub val_every: Option<usize>,
    /// EMA decay of the weights kept for inference.
    #[arg(long)]
    pub ema: Option<f64>,
    /// Seed.
    #[arg(long, default_value_t = 0)]
    pub seed: u64,
    /// Image encoders without a world model (with one, its encoders are used).
    #[arg(long, default_value = "tiny")]
    pub image_encoders: String,
    /// Text encoder without a world model.
    #[arg(long, default_value = "tiny")]
    pub text_encoder: String,
    /// Also train on episodes nobody has reviewed (rejected ones never).
    #[arg(long)]
    pub include_unreviewed: bool,
    /// cpu, cuda or cuda:N.
    #[arg(long, default_value = "cpu")]
    pub device: String,
    /// Print JSON.
    #[arg(long)]
    pub json: bool,
}

fn model_failure(e: ModelError) -> Failure {
    if e.is_bad_input() { bad_input(e) } else { other(e) }
}

struct Observer {
    rec: Option<rerun::RecordingStream>,
    every: usize,
    quiet: bool,
}

impl PolicyObserver for Observer {
    fn scalars(&self, s: &PolicyScalars) {
        if let Some(rec) = &self.rec {
            rec.set_time_sequence("step", s.step as i64);
            let _ = rec.log("train/loss", &rerun::Scalars::single(s.loss));
            let _ = rec.log("train/lr", &rerun::Scalars::single(s.lr));
            let _ = rec.log("train/grad_norm", &rerun::Scalars::single(s.grad_norm));
            let _ = rec.log("train/samples_per_s", &rerun::Scalars::single(s.samples_per_s));
            if let Some(v) = s.val_loss {
                let _ = rec.log("val/chunk_mse", &rerun::Scalars::single(v));
            }
        }
        if !self.quiet && (s.step.is_multiple_of(self.every) || s.val_loss.is_some()) {
            let val = s.val_loss.map(|v| format!("  val chunk {v:.4e}")).unwrap_or_default();
            eprintln!(
                "step {:>6}  loss {:.4e}  lr {:.2e}  |g| {:.3}  {:.0} samples/s{val}",
                s.step, s.loss, s.lr, s.grad_norm, s.samples_per_s
            );
        }
    }
}

/// Runs `p2pt train policy`.
pub fn run(args: PolicyArgs, quiet: bool) -> Result<(), Failure> {
    if !args.data.is_dir() {
        return Err(bad_input(anyhow::anyhow!(
            "{}: not a folder of episodes",
            args.data.display()
        )));
    }
    let variant = PoseConditioning::parse(&args.variant).map_err(model_failure)?;
    let mut config = ExpertConfig::preset(&args.config, variant).map_err(model_failure)?;
    config.chunk = args.chunk;
    let pose_source = PoseSource::parse(&args.pose_source).map_err(model_failure)?;
    let mut tc = TrainConfig {
        seed: args.seed,
        ema: args.ema,
        lr: 3e-4,
        // The pose input's noise is the tracker's business here, not an augmentation.
        pose_noise: 0.0,
        selection: Selection {
            include_unreviewed: args.include_unreviewed,
        },
        ..TrainConfig::default()
    };
    if let Some(s) = args.steps {
        tc.steps = s;
    }
    if let Some(b) = args.batch_size {
        tc.batch_size = b;
    }
    if let Some(lr) = args.lr {
        tc.lr = lr;
    }
    if let Some(v) = args.val_every {
        tc.val_every = v;
    }
    let fresh = args.out.as_ref().is_none_or(|d| !d.exists());
    let out = match &args.out {
        Some(dir) => {
            if !args.resume && checkpoint_path(dir).exists() {
                return Err(bad_input(anyhow::anyhow!(
                    "{}: holds a run already (checkpoint.safetensors): pass --resume to continue it, or another --out",
                    dir.display()
                )));
            }
            dir.clone()
        }
        None => outputs::new_stamped_folder(std::path::Path::new("recordings/train"), "policy_")
            .map_err(super::output::output_failure)?,
    };
    let image_encoders = args
        .image_encoders
        .split(',')
        .filter(|s| !s.trim().is_empty())
        .map(|s| EncoderSpec::parse(s.trim()).map_err(model_failure))
        .collect::<Result<Vec<_>, _>>()?;
    let request = PolicyRequest {
        data: args.data.clone(),
        out: out.clone(),
        config,
        train: tc,
        diffusion: DiffusionConfig {
            inference_steps: args.inference_steps,
            ..DiffusionConfig::default()
        },
        world_model: args.world_model.clone(),
        image_encoders,
        text_encoder: EncoderSpec::parse(&args.text_encoder).map_err(model_failure)?,
        grid: 4,
        pose_source,
        device: parse_device(&args.device).map_err(model_failure)?,
        resume: args.resume,
    };
    std::fs::create_dir_all(&out).map_err(|e| other(anyhow::anyhow!("{}: {e}", out.display())))?;
    let rec = rerun::RecordingStreamBuilder::new("p2pt")
        .recording_name("policy training")
        .enabled(true)
        .save(out.join("train.rrd"))
        .map_err(|e| other(anyhow::anyhow!("{}: {e}", out.join("train.rrd").display())))?;
    let observer = Observer {
        rec: Some(rec),
        every: 50,
        quiet: quiet || args.json,
    };
    let progress = TerminalProgress::new(quiet || args.json);
    let report = match train_policy(&request, &progress, &observer) {
        Ok(r) => r,
        Err(e) => {
            drop(observer);
            if fresh && !checkpoint_path(&out).exists() {
                let _ = std::fs::remove_dir_all(&out);
            }
            return Err(model_failure(e));
        }
    };
    if let Some(rec) = &observer.rec {
        let _ = rec.flush_blocking();
    }
    if args.json {
        print_json(&report)
    } else {
        print_report(&report);
        Ok(())
    }
}

fn print_report(r: &PolicyTrainReport) {
    let info = &r.info;
    println!(
        "policy '{}' variant {} ({} trainable parameters, width {}, {} layers, chunk {}), pose source {}{}, {} steps in {:.0} s",
        info.config.name,
        info.config.conditioning.name(),
        info.parameters,
        info.config.width,
        info.config.layers,
        info.config.chunk,
        info.pose_source.name(),
        if info.pose_source == PoseSource::Oracle {
            " (ORACLE: the simulator's exact tool pose)"
        } else {
            ""
        },
        info.step,
        info.wall_s
    );
    println!(
        "  data {}: {} training episodes ({} steps), {} validation episodes ({} steps); left out {} rejected, {} unreviewed",
        info.data.display(),
        info.train_episodes.len(),
        r.samples.0,
        info.val_episodes.len(),
        r.samples.1,
        r.left_out.0,
        r.left_out.1
    );
    if let Some(s) = &r.last {
        // Without validation episodes there is nothing to score the chunks on.
        let validation = match s.val_loss.filter(|v| v.is_finite()) {
            Some(v) if r.val_hold_loss.is_finite() => format!(
                ", validation chunk error {v:.4e} (normalized MSE, sampled); holding the current joints scores {:.4e}",
                r.val_hold_loss
            ),
            _ if r.samples.1 == 0 => "; no validation episodes to score chunks on".to_owned(),
            _ => String::new(),
        };
        println!("  last step: denoising loss {:.4e}{validation}", s.loss);
    }
    println!(
        "  run folder {} (model.safetensors, checkpoint.safetensors, scalars.csv, train.rrd)",
        r.run.display()
    );
}
