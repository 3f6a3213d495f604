//! `p2pt train world-model` and `p2pt eval world-model`: Stage 1 on tracked clips.

use std::path::PathBuf;

use clap::{Args, Subcommand};

use p2pt_engine::model::data::Selection;
use p2pt_engine::model::encoder::EncoderSpec;
use p2pt_engine::model::eval::{EvalReport, evaluate};
use p2pt_engine::model::train::{RunRequest, Scalars, TrainConfig, TrainObserver, TrainReport, checkpoint_path, train};
use p2pt_engine::model::world::{PoseLoss, WorldModelConfig};
use p2pt_engine::model::{ModelError, parse_device};
use p2pt_engine::outputs;

use super::output::{Failure, bad_input, other, print_json};
use super::progress::TerminalProgress;

/// `p2pt train …`.
#[derive(Debug, Subcommand)]
pub enum TrainCommand {
    /// Stage 1: the object-centric world model on tracked human clips (`/tool/pose` from
    /// `p2pt pipeline run`; the simulator's ground truth is never read for training).
    WorldModel(WorldModelArgs),
    /// Stage 2: the pose-aware diffusion policy on robot demonstrations, conditioned on the
    /// frozen world model's pose latents (or a baseline variant).
    Policy(super::train_policy::PolicyArgs),
}

/// Arguments of `train world-model`.
#[derive(Debug, Args)]
pub struct WorldModelArgs {
    /// A folder of tracked episodes (the output of `p2pt pipeline run`).
    #[arg(long)]
    pub data: PathBuf,
    /// Model size: tiny (CPU), small, base or large.
    #[arg(long, default_value = "tiny")]
    pub config: String,
    /// Run folder (default: a new folder recordings/train/world_model_<UTC date-time>).
    #[arg(short, long)]
    pub out: Option<PathBuf>,
    /// Continue the run in --out from its checkpoint (same config; the steps count from where it stopped).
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
    /// Keep an exponential moving average of the weights with this decay (e.g. 0.999) and
    /// evaluate with it.
    #[arg(long)]
    pub ema: Option<f64>,
    /// Seed.
    #[arg(long, default_value_t = 0)]
    pub seed: u64,
    /// Horizon H (predicts H − 1 future steps).
    #[arg(long)]
    pub horizon: Option<i64>,
    /// Frames between horizon steps.
    #[arg(long)]
    pub stride: Option<i64>,
    /// Poses the model sees: 1 = the current pose only (the paper); 2 (default) adds the
    /// difference from the previous one (the velocity).
    #[arg(long)]
    pub history: Option<i64>,
    /// What the pose loss measures: `entries` (MSE over the 16 normalized numbers, the paper's)
    /// or `points` (mean squared distance of the tool's surface points, cm², what ADD scores).
    #[arg(long, default_value = "entries")]
    pub pose_loss: PoseLoss,
    /// Start from the constant pose and train on every window, instead of first fitting the
    /// motion gains robustly to the training windows (a linear extrapolation of the pose history;
    /// needs `--history` ≥ 2) and leaving out the windows that fit marks as tracker jumps.
    #[arg(long)]
    pub no_motion_prior: bool,
    /// Keep the trained model's prediction at every step as trained, instead of blending it per
    /// step with the motion prior's (the weight fitted on the validation windows after training).
    #[arg(long)]
    pub no_blend: bool,
    /// Mixed precision on CUDA (float16 autocast with dynamic loss scaling); no effect on the
    /// CPU. Not yet run on a GPU by the project.
    #[arg(long)]
    pub autocast: bool,
    /// Dropout in the transformer (default: the config's).
    #[arg(long)]
    pub dropout: Option<f64>,
    /// AdamW decoupled weight decay.
    #[arg(long)]
    pub weight_decay: Option<f64>,
    /// Image encoders, comma-separated: tiny, dinov2:<dir>, siglip:<dir> (the paper: both).
    #[arg(long, default_value = "tiny")]
    pub image_encoders: String,
    /// Text encoder: tiny or t5:<dir>.
    #[arg(long, default_value = "tiny")]
    pub text_encoder: String,
    /// Patch tokens of each image encoder are averaged onto a grid of this side.
    #[arg(long, default_value_t = 4)]
    pub grid: i64,
    /// Also train on clips nobody has reviewed (rejected ones never).
    #[arg(long)]
    pub include_unreviewed: bool,
    /// cpu, cuda or cuda:N.
    #[arg(long, default_value = "cpu")]
    pub device: String,
    /// Print JSON.
    #[arg(long)]
    pub json: bool,
}

/// Arguments of `eval world-model`.
#[derive(Debug, Args)]
pub struct EvalWorldModelArgs {
    /// A run folder of `p2pt train world-model` (or its model.safetensors).
    #[arg(long)]
    pub run: PathBuf,
    /// Held-out tracked episodes.
    #[arg(long)]
    pub data: PathBuf,
    /// Also evaluate on clips nobody has reviewed.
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

/// Runs `p2pt train …`.
pub fn run(cmd: TrainCommand, quiet: bool) -> Result<(), Failure> {
    match cmd {
        TrainCommand::WorldModel(args) => run_world_model(args, quiet),
        TrainCommand::Policy(args) => super::train_policy::run(args, quiet),
    }
}

fn parse_specs(list: &str) -> Result<Vec<EncoderSpec>, Failure> {
    list.split(',')
        .filter(|s| !s.trim().is_empty())
        .map(|s| EncoderSpec::parse(s.trim()).map_err(model_failure))
        .collect()
}

/// Terminal and Rerun observer of a run's scalars.
struct Observer {
    rec: Option<rerun::RecordingStream>,
    every: usize,
    quiet: bool,
}

impl TrainObserver for Observer {
    fn scalars(&self, s: &Scalars) {
        if let Some(rec) = &self.rec {
            rec.set_time_sequence("step", s.step as i64);
            let _ = rec.log("train/loss", &rerun::Scalars::single(s.loss));
            let _ = rec.log("train/pose_loss", &rerun::Scalars::single(s.pose_loss));
            let _ = rec.log("train/frame_loss", &rerun::Scalars::single(s.frame_loss));
            let _ = rec.log("train/lr", &rerun::Scalars::single(s.lr));
            let _ = rec.log("train/grad_norm", &rerun::Scalars::single(s.grad_norm));
            let _ = rec.log("train/samples_per_s", &rerun::Scalars::single(s.samples_per_s));
            if let Some(v) = s.val_pose_loss {
                let _ = rec.log("val/pose_loss", &rerun::Scalars::single(v));
            }
        }
        if !self.quiet && (s.step.is_multiple_of(self.every) || s.val_pose_loss.is_some()) {
            let val = s
                .val_pose_loss
                .map(|v| format!("  val pose {v:.4e}"))
                .unwrap_or_default();
            eprintln!(
                "step {:>6}  loss {:.4e}  pose {:.4e}  frame {:.4e}  lr {:.2e}  |g| {:.3}  {:.0} samples/s{val}",
                s.step, s.loss, s.pose_loss, s.frame_loss, s.lr, s.grad_norm, s.samples_per_s
            );
        }
    }
}

fn run_world_model(args: WorldModelArgs, quiet: bool) -> Result<(), Failure> {
    if !args.data.is_dir() {
        return Err(bad_input(anyhow::anyhow!(
            "{}: not a folder of episodes",
            args.data.display()
        )));
    }
    let mut config = WorldModelConfig::preset(&args.config).map_err(model_failure)?;
    if let Some(h) = args.horizon {
        config.horizon = h;
    }
    if let Some(s) = args.stride {
        config.stride = s;
    }
    if let Some(h) = args.history {
        config.history = h;
    }
    if let Some(d) = args.dropout {
        config.dropout = d;
    }
    let mut tc = TrainConfig {
        seed: args.seed,
        ema: args.ema,
        pose_loss: args.pose_loss,
        motion_prior: !args.no_motion_prior,
        blend: !args.no_blend,
        autocast: args.autocast,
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
    if let Some(wd) = args.weight_decay {
        tc.weight_decay = wd;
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
        None => outputs::new_stamped_folder(std::path::Path::new("recordings/train"), "world_model_")
            .map_err(super::output::output_failure)?,
    };
    let request = RunRequest {
        data: args.data.clone(),
        out: out.clone(),
        config,
        train: tc,
        image_encoders: parse_specs(&args.image_encoders)?,
        text_encoder: EncoderSpec::parse(&args.text_encoder).map_err(model_failure)?,
        grid: args.grid,
        device: parse_device(&args.device).map_err(model_failure)?,
        resume: args.resume,
    };
    std::fs::create_dir_all(&out).map_err(|e| other(anyhow::anyhow!("{}: {e}", out.display())))?;
    let rec = rerun::RecordingStreamBuilder::new("p2pt")
        .recording_name("world-model training")
        .enabled(true)
        .save(out.join("train.rrd"))
        .map_err(|e| other(anyhow::anyhow!("{}: {e}", out.join("train.rrd").display())))?;
    let observer = Observer {
        rec: Some(rec),
        every: 50,
        quiet: quiet || args.json,
    };
    let progress = TerminalProgress::new(quiet || args.json);
    let report = match train(&request, &progress, &observer) {
        Ok(r) => r,
        Err(e) => {
            // A run that never got to a checkpoint leaves nothing behind in a folder it made.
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
        print_json(&report)?;
    } else {
        print_train(&report);
    }
    Ok(())
}

fn print_train(r: &TrainReport) {
    let info = &r.info;
    println!(
        "world model '{}' ({} parameters, width {}, {} layers, horizon {}), {} steps in {:.0} s",
        info.config.name,
        info.parameters,
        info.config.width,
        info.config.layers,
        info.config.horizon,
        info.step,
        info.wall_s
    );
    println!(
        "  data {}: {} training clips ({} windows), {} validation clips ({} windows); left out {} rejected, {} unreviewed",
        info.data.display(),
        info.train_clips.len(),
        r.windows.0,
        info.val_clips.len(),
        r.windows.1,
        r.left_out.0,
        r.left_out.1
    );
    if let Some(s) = &r.last {
        println!(
            "  last step: loss {:.4e} (pose {:.4e}, frame {:.4e}){}",
            s.loss,
            s.pose_loss,
            s.frame_loss,
            s.val_pose_loss
                .map(|v| format!(", validation pose loss {v:.4e}"))
                .unwrap_or_default()
        );
    }
    if let Some(fit) = info.prior_fit_loss {
        println!(
            "  motion prior (robust fit to the training windows, prior.safetensors): pose loss {fit:.4e}{}; left out as tracker jumps {} training, {} validation windows",
            info.prior_val_pose_loss
                .map(|v| format!(", validation pose loss {v:.4e}"))
                .unwrap_or_default(),
            info.jump_windows.0,
            info.jump_windows.1
        );
    }
    if let Some(v) = info.best_val_pose_loss {
        println!(
            "  best validation pose loss {v:.4e} at step {} (model.safetensors; the constant pose: {:.4e})",
            info.best_step, r.val_constant_pose_loss
        );
    }
    if let (Some(blend), Some(v), Some((plain, blended))) =
        (&info.blend, info.blended_val_pose_loss, info.val_distance_cm)
    {
        let shown: Vec<String> = blend.iter().map(|b| format!("{b:.2}")).collect();
        println!(
            "  blended per step with the motion prior (the trained model's share, fitted on the validation windows): [{}]; validation surface-point distance {plain:.4} cm unblended, {blended:.4} cm blended; pose loss {v:.4e}",
            shown.join(" ")
        );
    }
    println!(
        "  run folder {} (model.safetensors, checkpoint.safetensors, scalars.csv, train.rrd)",
        r.run.display()
    );
}

/// Runs `p2pt eval world-model`.
pub fn run_eval(args: EvalWorldModelArgs, quiet: bool) -> Result<(), Failure> {
    let device = parse_device(&args.device).map_err(model_failure)?;
    let progress = TerminalProgress::new(quiet || args.json);
    let selection = Selection {
        include_unreviewed: args.include_unreviewed,
    };
    let report = evaluate(&args.run, &args.data, &selection, device, &progress).map_err(model_failure)?;
    if args.json {
        print_json(&report)
    } else {
        print_eval(&report);
        Ok(())
    }
}

/// The per-step table.
pub fn print_eval(r: &EvalReport) {
    println!(
        "world model {} on {}: {} held-out clips, {} samples per step, scored against {}{}",
        r.run.display(),
        r.data.display(),
        r.clips,
        r.samples,
        r.against,
        if r.overlap_with_training > 0 {
            format!(
                " — WARNING: {} of these clips were in its training set",
                r.overlap_with_training
            )
        } else {
            String::new()
        }
    );
    println!("  ADD-S (cm) / translation (cm) / rotation (deg) per step");
    println!(
        "  {:>3} {:>6}  {:>22}  {:>22}  {:>22}",
        "k", "ahead", "world model", "constant pose", "constant velocity"
    );
    let cell = |e: &p2pt_engine::model::eval::Errors| {
        format!("{:6.2} / {:5.2} / {:5.1}", e.add_s_cm, e.translation_cm, e.rotation_deg)
    };
    for s in &r.steps {
        println!(
            "  {:>3} {:>5.2}s  {:>22}  {:>22}  {:>22}",
            s.k,
            s.ahead_s,
            cell(&s.model),
            cell(&s.constant_pose),
            cell(&s.constant_velocity)
        );
    }
    println!(
        "  the world model {} both baselines at every step (ADD-S){}",
        if r.beats_both_baselines {
            "beats"
        } else {
            "does NOT beat"
        },
        if r.decode_failures > 0 {
            format!("; {} predictions could not be decoded to a pose", r.decode_failures)
        } else {
            String::new()
        }
    );
}
