//! `p2pt bench render`: throughput of the 3D view on this machine's adapter (software Vulkan on
//! a GPU-less machine), for a full scene against a baseline measured in the same run.
//! `p2pt bench world-model`: the world model's latency and training throughput.

use std::path::PathBuf;
use std::time::Instant;

use anyhow::anyhow;
use clap::{Args, Subcommand};
use p2pt_engine::progress::NoProgress;
use p2pt_engine::sim::collect::{CollectConfig, RecordOptions, collect};
use p2pt_engine::sim::world::default_cameras;
use p2pt_engine::sim::{SimAssets, SimConfig, TaskKind, Thresholds};
use p2pt_viewer::offscreen::Offscreen;
use p2pt_viewer::scene::{Scene, View};
use serde::Serialize;

use super::output::{Failure, bad_input, other, print_json};
use super::render::orbit_camera;
use crate::playback::Playback;
use crate::scene3d::{Layers, SceneBuilder, linear};

/// What to measure.
#[derive(Debug, Subcommand)]
pub enum BenchCommand {
    /// Offscreen rendering of the full work-cell scene vs an empty one (grid only).
    Render(RenderBenchArgs),
    /// World-model inference latency at batch 1 (model alone, tiny encoders, both) and training
    /// throughput; compare with `scripts/bench_world_model_torch.py` (PyTorch eager, same model).
    WorldModel(WorldModelBenchArgs),
    /// A trained policy driving the simulator through the real-time receding-horizon executor:
    /// plan latency (tracker pose → world model → DPM-Solver++ chunk), achieved action rate and
    /// missed deadlines, against the same loop with a planner that returns at once.
    Policy(PolicyBenchArgs),
    /// Teleop on the simulated robot: the watchdog's reaction, key press → joint target latency,
    /// and recording two camera views at 30 Hz in real time against the same loop without them.
    Teleop(super::record::TeleopBenchArgs),
}

/// Arguments of `p2pt bench policy`.
#[derive(Debug, Args)]
pub struct PolicyBenchArgs {
    /// A `p2pt train policy` run folder.
    #[arg(long)]
    pub run: PathBuf,
    /// Control steps.
    #[arg(long, default_value_t = 1000)]
    pub steps: usize,
    /// Task to run in.
    #[arg(long, default_value = "hammer")]
    pub task: String,
    /// Steps between plans.
    #[arg(long, default_value_t = 16)]
    pub replan_every: usize,
    /// Seed of the task instance.
    #[arg(long, default_value_t = 0)]
    pub seed: u64,
    /// Act on the simulator's exact tool pose instead of the online tracker's (oracle).
    #[arg(long)]
    pub oracle_pose: bool,
    /// JSON on stdout.
    #[arg(long)]
    pub json: bool,
}

/// The online tracker in the executor's plans (`p2pt bench policy` without `--oracle-pose`).
#[derive(Debug, Default, Serialize)]
pub struct TrackingBench {
    /// Plans that tracked.
    pub plans: usize,
    /// Tracking time per plan (ms), part of the plan latency.
    pub latency: p2pt_engine::model::executor::Latency,
    /// Plans whose track was lost.
    pub lost: usize,
    /// Plans registered afresh.
    pub registered: usize,
    /// Median distance of the tracked tool position from the simulator's (cm).
    pub median_translation_error_cm: f64,
    /// Median rotation error against the simulator's (degrees, symmetric tools not folded).
    pub median_rotation_error_deg: f64,
}

/// Arguments of `p2pt bench world-model`.
#[derive(Debug, Args)]
pub struct WorldModelBenchArgs {
    /// Model size: tiny, small, base or large.
    #[arg(long, default_value = "tiny")]
    pub config: String,
    /// Repetitions per timing.
    #[arg(long, default_value_t = 200)]
    pub iterations: usize,
    /// Batch of the training-step timing.
    #[arg(long, default_value_t = 64)]
    pub batch: usize,
    /// Frame size of the encoder timing, WIDTHxHEIGHT.
    #[arg(long, default_value = "320x240")]
    pub size: String,
    /// JSON on stdout.
    #[arg(long)]
    pub json: bool,
}

/// Arguments of `p2pt bench render`.
#[derive(Debug, Args)]
pub struct RenderBenchArgs {
    /// Episode to draw (default: a hammer expert demonstration collected on the fly).
    #[arg(long)]
    pub episode: Option<PathBuf>,
    /// Image size, WIDTHxHEIGHT.
    #[arg(long, default_value = "1280x720")]
    pub size: String,
    /// Frames per measurement.
    #[arg(long, default_value_t = 200)]
    pub frames: u32,
    /// Samples per pixel (1 or 4).
    #[arg(long, default_value_t = 4)]
    pub samples: u32,
    /// JSON on stdout.
    #[arg(long)]
    pub json: bool,
}

/// The figures.
#[derive(Debug, Serialize)]
pub struct RenderBench {
    /// The adapter.
    pub adapter: String,
    /// Image size.
    pub size: [u32; 2],
    /// Samples per pixel.
    pub samples: u32,
    /// Triangles in the full scene.
    pub triangles: usize,
    /// Baseline (grid only): frames per second, GPU only.
    pub baseline_fps: f64,
    /// Full scene, GPU only (drawn again without upload or read-back).
    pub full_fps: f64,
    /// Full scene per frame end to end: build on the CPU + upload + draw + read-back.
    pub full_with_build_and_readback_fps: f64,
    /// Building the scene on the CPU (ms per frame).
    pub build_ms: f64,
    /// full_fps / baseline_fps.
    pub ratio_to_baseline: f64,
    /// Each layer alone (with the grid): name, fps.
    pub per_layer_fps: Vec<(String, f64)>,
}

/// Runs `p2pt bench`.
pub fn run(cmd: BenchCommand) -> Result<(), Failure> {
    match cmd {
        BenchCommand::Render(args) => render(args),
        BenchCommand::WorldModel(args) => world_model(args),
        BenchCommand::Policy(args) => policy(args),
        BenchCommand::Teleop(args) => super::record::bench(args),
    }
}

fn policy(args: PolicyBenchArgs) -> Result<(), Failure> {
    use p2pt_engine::model::executor::{ExecutorConfig, ExecutorReport, HoldPlanner, SimTarget, run_executor};
    use p2pt_engine::model::policy::load_policy;
    use p2pt_engine::model::run_policy::{DiffusionPolicy, PoseInput};
    use p2pt_engine::sim::policy::Policy;
    use p2pt_engine::sim::task::TaskInstance;
    use p2pt_engine::sim::world::World;
    let task: TaskKind = args.task.parse().map_err(bad_input)?;
    if args.steps == 0 {
        return Err(bad_input(anyhow!("--steps must be at least 1")));
    }
    let trained = load_policy(&args.run, tch_cpu()).map_err(bad_input)?;
    let name = format!(
        "{} ({}, {} parameters)",
        args.run.display(),
        trained.info.config.conditioning.name(),
        trained.info.parameters
    );
    let chunk = trained.info.config.chunk as usize;
    let assets = SimAssets::load().map_err(other)?;
    let pose = if args.oracle_pose {
        PoseInput::Oracle
    } else {
        PoseInput::Tracked(assets.clone())
    };
    let mut policy = DiffusionPolicy::new(trained, args.replan_every.min(chunk), pose).map_err(bad_input)?;
    let name = format!("{name}, {}", Policy::name(&policy));
    let thresholds = Thresholds::shipped().map_err(other)?;
    let sim = SimConfig {
        cameras: default_cameras(320, 240),
        ..SimConfig::default()
    };
    let config = ExecutorConfig {
        control_hz: sim.control_hz,
        replan_every: args.replan_every,
        ..ExecutorConfig::default()
    };
    let world = |assets: &std::sync::Arc<SimAssets>| -> Result<World, Failure> {
        let tool = assets.tool(task.tool()).map_err(other)?;
        let instance = TaskInstance::generate(task, args.seed, tool, &thresholds).map_err(other)?;
        World::new(assets.clone(), sim.clone(), instance, p2pt_engine::sim::expert::HOME).map_err(other)
    };
    // The baseline first: the same loop, world and rendering with a planner that holds the
    // joints (what the executor and the simulator cost without a network).
    let mut w = world(&assets)?;
    let baseline: ExecutorReport = run_executor(
        HoldPlanner { chunk },
        &mut SimTarget { world: &mut w },
        &config,
        args.steps,
        &mut |_| {},
    )
    .map_err(other)?;
    let mut w = world(&assets)?;
    Policy::reset(&mut policy, w.instance()).map_err(other)?;
    let mut tracked = Vec::new();
    let report: ExecutorReport = run_executor(
        policy,
        &mut SimTarget { world: &mut w },
        &config,
        args.steps,
        &mut |trace| {
            if let Some(t) = trace.tracking {
                tracked.push((
                    t,
                    trace.pose.translation_distance(&trace.truth),
                    trace.pose.rotation_distance_deg(&trace.truth),
                ));
            }
        },
    )
    .map_err(other)?;
    let tracking = (!tracked.is_empty()).then(|| {
        let median = |mut v: Vec<f64>| {
            v.sort_by(f64::total_cmp);
            v[v.len() / 2]
        };
        TrackingBench {
            plans: tracked.len(),
            latency: p2pt_engine::model::executor::Latency::of(
                &tracked.iter().map(|(t, _, _)| t.latency_s).collect::<Vec<_>>(),
            ),
            lost: tracked.iter().filter(|(t, _, _)| t.lost).count(),
            registered: tracked.iter().filter(|(t, _, _)| t.registered).count(),
            median_translation_error_cm: median(tracked.iter().map(|(_, e, _)| e * 100.0).collect()),
            median_rotation_error_deg: median(tracked.iter().map(|(_, _, r)| *r).collect()),
        }
    });
    if args.json {
        #[derive(Serialize)]
        struct Out<'a> {
            policy: &'a ExecutorReport,
            tracking: Option<&'a TrackingBench>,
            baseline_hold: &'a ExecutorReport,
        }
        return print_json(&Out {
            policy: &report,
            tracking: tracking.as_ref(),
            baseline_hold: &baseline,
        });
    }
    println!(
        "policy {name}: {} steps at {:.0} Hz, a plan every {} steps (chunk {chunk}), {} libtorch threads",
        report.steps,
        config.control_hz,
        config.replan_every,
        tch_threads()
    );
    println!(
        "  plan latency        p50 {:7.1} ms   p99 {:7.1} ms   max {:7.1} ms   ({} plans, arrived at most {} steps after their observation)",
        report.plan_latency.p50_ms,
        report.plan_latency.p99_ms,
        report.plan_latency.max_ms,
        report.plans,
        report.plan_delay_steps_max
    );
    match &tracking {
        Some(t) => println!(
            "  online tracker      p50 {:7.1} ms   p99 {:7.1} ms   (in the plan; {} plans, {} lost, {} registered; against the simulator's pose: median {:.2} cm, {:.1}°)",
            t.latency.p50_ms,
            t.latency.p99_ms,
            t.plans,
            t.lost,
            t.registered,
            t.median_translation_error_cm,
            t.median_rotation_error_deg
        ),
        None => println!("  tool pose           the simulator's (oracle), or the variant reads none"),
    }
    println!(
        "  control tick work   p50 {:7.1} ms   p99 {:7.1} ms   (physics step, and rendering the views on replanning ticks)",
        report.tick_work.p50_ms, report.tick_work.p99_ms
    );
    println!(
        "  achieved rate {:.2} Hz over {:.1} s; missed deadlines {} ({} late ticks, {} starved ticks)",
        report.achieved_hz, report.wall_s, report.missed_deadlines, report.late_ticks, report.starved_ticks
    );
    println!(
        "  baseline (hold planner, same loop): plan p50 {:.2} ms, tick work p50 {:.1} ms / p99 {:.1} ms, {:.2} Hz, missed deadlines {}",
        baseline.plan_latency.p50_ms,
        baseline.tick_work.p50_ms,
        baseline.tick_work.p99_ms,
        baseline.achieved_hz,
        baseline.missed_deadlines
    );
    println!(
        "  the policy's plans take {:.0}x the control period at p99 ({:.1} ms of {:.1} ms); its chunk covers {} steps",
        report.plan_latency.p99_ms / (1e3 / config.control_hz),
        report.plan_latency.p99_ms,
        1e3 / config.control_hz,
        chunk
    );
    Ok(())
}

fn tch_cpu() -> p2pt_engine::external::tch::Device {
    p2pt_engine::external::tch::Device::Cpu
}

fn tch_threads() -> i32 {
    p2pt_engine::external::tch::get_num_threads()
}

fn world_model(args: WorldModelBenchArgs) -> Result<(), Failure> {
    use p2pt_engine::model::{bench, world::WorldModelConfig};
    let config = WorldModelConfig::preset(&args.config).map_err(bad_input)?;
    let [w, h] = super::render::parse_size(&args.size).map_err(|e| bad_input(anyhow!(e)))?;
    let r = bench::bench(&config, args.iterations, args.batch, [w as usize, h as usize]).map_err(other)?;
    if args.json {
        return print_json(&r);
    }
    println!(
        "world model '{}' ({} parameters), CPU, {} libtorch threads, {} runs each",
        r.config.name, r.parameters, r.threads, r.iterations
    );
    let row = |name: &str, t: &p2pt_engine::model::bench::Timing| {
        println!("  {name:<34} p50 {:8.2} ms   p99 {:8.2} ms", t.p50_ms, t.p99_ms);
    };
    row("world model, batch 1 (features)", &r.world_model);
    row(&format!("tiny encoders, one {w}x{h} frame"), &r.encoders);
    row("encoders + world model, batch 1", &r.end_to_end);
    row(&format!("training step, batch {}", r.train_batch), &r.train_step);
    println!(
        "  training throughput                {:.0} samples/s",
        r.train_samples_per_s
    );
    Ok(())
}

fn render(args: RenderBenchArgs) -> Result<(), Failure> {
    let [w, h] = super::render::parse_size(&args.size).map_err(|e| bad_input(anyhow!(e)))?;
    let assets = SimAssets::load().map_err(other)?;
    let mut tmp = None;
    let episode = match &args.episode {
        Some(path) => path.clone(),
        None => {
            let dir = tempfile_dir()?;
            tmp = Some(dir.clone());
            let config = CollectConfig {
                task: TaskKind::Hammer,
                episodes: 1,
                seed: 0,
                sim: SimConfig {
                    cameras: default_cameras(320, 240),
                    ..SimConfig::default()
                },
                thresholds: Thresholds::shipped().map_err(other)?,
                record: RecordOptions::default(),
                keep_failures: true,
            };
            let report = collect(&assets, &config, &dir, &NoProgress).map_err(other)?;
            report
                .files
                .first()
                .cloned()
                .ok_or_else(|| other(anyhow!("collecting the benchmark episode failed")))?
        }
    };
    let playback = Playback::open(&episode).map_err(bad_input)?;
    if let Some(dir) = tmp {
        let _ = std::fs::remove_dir_all(dir);
    }
    let mut builder = SceneBuilder::new(assets, &playback);
    let mut renderer = Offscreen::new(args.samples).map_err(other)?;
    let view = View::orbit(&orbit_camera(None, None), w, h);
    let t = playback.duration * 0.6;
    let frames = args.frames.max(1);
    // Baseline: the grid alone.
    let mut baseline = Scene::new();
    baseline.lines.grid(
        &nalgebra::Point3::new(-0.4, 0.0, 0.0),
        1.5,
        0.25,
        0.004,
        linear([90, 95, 105], 1.0),
    );
    let timed = |renderer: &mut Offscreen, scene: &Scene| -> Result<f64, Failure> {
        renderer.render_frames(scene, &view, w, h, 3).map_err(other)?;
        let started = Instant::now();
        renderer.render_frames(scene, &view, w, h, frames).map_err(other)?;
        Ok(frames as f64 / started.elapsed().as_secs_f64())
    };
    let baseline_fps = timed(&mut renderer, &baseline)?;
    let layers = Layers::default();
    let full = builder.scene(&playback, t, &layers, &view);
    let full_fps = timed(&mut renderer, &full)?;
    let none = Layers {
        grid: true,
        ..Layers::none()
    };
    let mut per_layer_fps = Vec::new();
    for (name, layer) in [
        ("robot", Layers { robot: true, ..none }),
        ("tool", Layers { tool: true, ..none }),
        (
            "trajectories",
            Layers {
                trajectory: true,
                ..none
            },
        ),
        ("action chunk + ghosts", Layers { chunk: true, ..none }),
        ("cameras + pictures", Layers { cameras: true, ..none }),
        ("table + props", Layers { props: true, ..none }),
    ] {
        let scene = builder.scene(&playback, t, &layer, &view);
        per_layer_fps.push((name.to_owned(), timed(&mut renderer, &scene)?));
    }
    // End to end: a new scene (the playhead moving) every frame, read back every frame.
    let n = (frames / 4).max(10);
    let started = Instant::now();
    let mut build = 0.0;
    for k in 0..n {
        let tk = playback.duration * k as f64 / n as f64;
        let b = Instant::now();
        let scene = builder.scene(&playback, tk, &layers, &view);
        build += b.elapsed().as_secs_f64();
        renderer.render(&scene, &view, w, h).map_err(other)?;
    }
    let end_to_end = n as f64 / started.elapsed().as_secs_f64();
    let report = RenderBench {
        adapter: renderer.describe(),
        size: [w, h],
        samples: args.samples,
        triangles: full.triangles(),
        baseline_fps,
        full_fps,
        full_with_build_and_readback_fps: end_to_end,
        build_ms: 1e3 * build / n as f64,
        ratio_to_baseline: full_fps / baseline_fps,
        per_layer_fps,
    };
    if args.json {
        return print_json(&report);
    }
    println!("adapter: {}", report.adapter);
    println!(
        "{w}x{h}, {} samples per pixel, {} triangles in the full scene",
        report.samples, report.triangles
    );
    println!("baseline (grid only)           {:8.1} fps", report.baseline_fps);
    println!(
        "full scene (GPU)               {:8.1} fps  ({:.2}x the baseline's frame rate)",
        report.full_fps, report.ratio_to_baseline
    );
    println!(
        "full scene, built + read back  {:8.1} fps  (scene build {:.2} ms/frame)",
        report.full_with_build_and_readback_fps, report.build_ms
    );
    for (name, fps) in &report.per_layer_fps {
        println!("  {name:<28} {fps:8.1} fps alone (with the grid)");
    }
    Ok(())
}

/// A fresh temporary folder for the benchmark's episode.
fn tempfile_dir() -> Result<PathBuf, Failure> {
    let dir = std::env::temp_dir().join(format!("p2pt-bench-{}", std::process::id()));
    std::fs::create_dir_all(&dir).map_err(|e| other(anyhow!("creating {}: {e}", dir.display())))?;
    Ok(dir)
}
