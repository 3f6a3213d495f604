//! `p2pt pipeline run|bench`: pixels to poses over episodes (segment, mesh, track, QC), and its
//! accuracy on clips with ground truth.

use std::path::{Path, PathBuf};

use anyhow::anyhow;
use clap::{Args, Subcommand};
use serde::Serialize;

use p2pt_engine::mesh::LengthUnit;
use p2pt_engine::outputs;
use p2pt_engine::perception::PerceptionError;
use p2pt_engine::perception::import::Pinhole;
use p2pt_engine::perception::mesh::MeshSource;
use p2pt_engine::perception::pipeline::{
    self, CategoryRow, ImportOptions, PipelineConfig, PipelineReport, RunOptions, TrackModels,
};
use p2pt_engine::tool::{ToolCategory, ToolLibrary};

use super::output::{Failure, bad_input, other, output_failure, print_json};
use super::progress::TerminalProgress;

/// `p2pt pipeline …`.
#[derive(Debug, Subcommand)]
pub enum PipelineCommand {
    /// Track the tool through every frame of episodes: masks, /tool/pose, /quality, BOP
    /// scene_gt JSON, and an automatic accept / review / reject in verification.json.
    Run(RunArgs),
    /// Accuracy on clips with ground truth (ADD-S / ADD AUC 0–10 cm, errors, discard rate per
    /// category) and the speed of each stage.
    Bench(BenchArgs),
    /// Frame-to-frame tracking from each clip's first ground-truth pose, no re-registration:
    /// accuracy and time per frame, and (--export) the exchange files
    /// `scripts/bench_track_open3d.py` runs Open3D's ICP on, side by side.
    BenchTrack(BenchTrackArgs),
    /// Decide the clips of a `pipeline run` or `bench` output folder again under the config's
    /// [qc] thresholds, without tracking them again (a person's review is kept).
    Decide(DecideArgs),
}

/// Arguments of `pipeline decide`.
#[derive(Debug, Args)]
pub struct DecideArgs {
    /// The output folder of `p2pt pipeline run` or `bench`.
    pub dir: PathBuf,
    /// Settings (default: assets/configs/pipeline.toml); only [qc] is used.
    #[arg(long)]
    pub config: Option<PathBuf>,
    /// Print JSON.
    #[arg(long)]
    pub json: bool,
}

/// Arguments of `pipeline run`.
#[derive(Debug, Args)]
pub struct RunArgs {
    /// Episodes (.mcap), folders of episodes, BOP scenes (scene_camera.json, rgb/, depth/;
    /// or a BOP split folder of scenes), folders of PNG/JPEG images or video files (MP4, MOV,
    /// M4V, MKV, AVI, WebM; decoded by the system ffmpeg).
    #[arg(required = true)]
    pub inputs: Vec<PathBuf>,
    /// Tool category of the mesh template (default: each clip's own category); BOP scenes,
    /// image folders and videos need it (or --prompt) for their episode's metadata.
    #[arg(long)]
    pub tool: Option<ToolCategory>,
    /// The tool in words ("the hammer"): mapped to a tool category like --tool.
    #[arg(long, conflicts_with = "tool")]
    pub prompt: Option<String>,
    /// A mesh file (OBJ, STL, PLY, GLB/glTF) to track instead of the category template.
    #[arg(long)]
    pub mesh: Option<PathBuf>,
    /// Unit of the --mesh file's coordinates: m, cm, mm or in (BOP models are mm).
    #[arg(long, default_value = "m", value_parser = parse_unit)]
    pub mesh_unit: LengthUnit,
    /// Masks made elsewhere instead of the built-in segmenter, nonzero = tool: <dir>/<frame:06>.png
    /// for episodes, the colour image's file name for BOP scenes and image folders.
    #[arg(long)]
    pub mask_from: Option<PathBuf>,
    /// Intrinsics of an image folder or video: fx,fy,cx,cy in pixels, or a JSON file (fx, fy,
    /// cx, cy or BOP's cam_K).
    #[arg(long, value_parser = parse_intrinsics)]
    pub intrinsics: Option<Pinhole>,
    /// The tool's object id in a BOP scene's scene_gt.json, scored as ground truth (default: the
    /// scene's only object).
    #[arg(long)]
    pub object_id: Option<u32>,
    /// Frame rate of BOP scenes and image folders (Hz).
    #[arg(long, default_value_t = 30.0)]
    pub fps: f64,
    /// Camera to track in (default: the first with images).
    #[arg(long)]
    pub camera: Option<String>,
    /// Ignore depth where the clips have it and track with the RGB-only tracker (clips without
    /// depth always are).
    #[arg(long)]
    pub rgb_only: bool,
    /// An exported segmenter (TorchScript .pt: forward(rgb [1,3,H,W] in 0..1, depth [1,1,H,W] in
    /// m) -> mask logits [1,1,H,W]; docs/pipeline.md) instead of the built-in one.
    #[arg(long, conflicts_with = "mask_from")]
    pub segment_model: Option<PathBuf>,
    /// An exported mesh stage (TorchScript .pt, a SAM 3D-like model: forward(rgb, mask, depth,
    /// intrinsics [fx,fy,cx,cy]) -> triangle corners [F,3,3] in the frame's camera frame, m;
    /// docs/pipeline.md) instead of the category template: each clip's tool is reconstructed
    /// from its frame with the most tool pixels.
    #[arg(long, conflicts_with_all = ["mesh", "fit_scale"])]
    pub mesh_model: Option<PathBuf>,
    /// An exported refiner of the registration's hypotheses (TorchScript .pt, FoundationPose-like:
    /// forward(observed [N,7,S,S], rendered [N,4,S,S]) -> [N,6] rotation vector + translation;
    /// docs/pipeline.md). Clips with depth.
    #[arg(long)]
    pub refiner_model: Option<PathBuf>,
    /// An exported scorer of the registration's hypotheses (TorchScript .pt: forward(observed,
    /// rendered) -> [N] scores, higher better) in place of the render-and-compare rank.
    #[arg(long)]
    pub scorer_model: Option<PathBuf>,
    /// Fit the template's scale to the depth under the tracked tool and track again with it
    /// (`[mesh] fit_scale` in the settings; clips with depth, templates only).
    #[arg(long)]
    pub fit_scale: bool,
    /// Output folder (default: a new folder recordings/pipeline/run_<UTC date-time>); a rerun
    /// into the same folder skips the clips it finished.
    #[arg(short, long)]
    pub out: Option<PathBuf>,
    /// Settings (default: assets/configs/pipeline.toml).
    #[arg(long)]
    pub config: Option<PathBuf>,
    /// Print JSON.
    #[arg(long)]
    pub json: bool,
}

impl RunArgs {
    /// `pipeline run INPUT -o OUT --json` with every other setting at its default (the built-in
    /// stages, each clip's own category): how the demo and the ablation track their clips.
    pub fn defaults(input: PathBuf, out: PathBuf) -> Self {
        Self {
            inputs: vec![input],
            tool: None,
            prompt: None,
            mesh: None,
            mesh_unit: p2pt_engine::mesh::LengthUnit::Metre,
            mask_from: None,
            intrinsics: None,
            object_id: None,
            fps: 30.0,
            camera: None,
            rgb_only: false,
            segment_model: None,
            mesh_model: None,
            refiner_model: None,
            scorer_model: None,
            fit_scale: false,
            out: Some(out),
            config: None,
            json: true,
        }
    }
}

/// Arguments of `pipeline bench`.
#[derive(Debug, Args)]
pub struct BenchArgs {
    /// A folder of clips with ground truth (e.g. from `p2pt sim human`).
    #[arg(long)]
    pub clips: PathBuf,
    /// Where the tracked clips go (default: a new folder recordings/pipeline/bench_<UTC date-time>).
    #[arg(short, long)]
    pub out: Option<PathBuf>,
    /// Settings (default: assets/configs/pipeline.toml).
    #[arg(long)]
    pub config: Option<PathBuf>,
    /// Ignore the clips' depth: score the RGB-only tracker.
    #[arg(long)]
    pub rgb_only: bool,
    /// Fit the template's scale to each clip and track again with it (as `pipeline run`).
    #[arg(long)]
    pub fit_scale: bool,
    /// An exported mesh stage (as `pipeline run --mesh-model`); its meshes are scored against
    /// the ground truth after one rigid alignment per clip.
    #[arg(long, conflicts_with = "fit_scale")]
    pub mesh_model: Option<PathBuf>,
    /// An exported refiner of the registration's hypotheses (as `pipeline run --refiner-model`).
    #[arg(long)]
    pub refiner_model: Option<PathBuf>,
    /// An exported scorer of the registration's hypotheses (as `pipeline run --scorer-model`).
    #[arg(long)]
    pub scorer_model: Option<PathBuf>,
    /// Print JSON.
    #[arg(long)]
    pub json: bool,
}

/// Arguments of `pipeline bench-track`.
#[derive(Debug, Args)]
pub struct BenchTrackArgs {
    /// A folder of RGB-D clips with ground truth (e.g. from `p2pt sim human`).
    #[arg(long)]
    pub clips: PathBuf,
    /// Write one exchange file per clip here (`<clip stem>.track.safetensors`): observed points,
    /// model points and normals, ground truth and this tracker's poses and step times.
    #[arg(long)]
    pub export: Option<PathBuf>,
    /// Settings (default: assets/configs/pipeline.toml).
    #[arg(long)]
    pub config: Option<PathBuf>,
    /// Print JSON.
    #[arg(long)]
    pub json: bool,
}

/// One clip of `pipeline bench-track`.
#[derive(Debug, Serialize)]
pub struct TrackClipRow {
    /// The episode.
    pub clip: PathBuf,
    /// Its tool.
    pub category: ToolCategory,
    /// Frames tracked.
    pub frames: usize,
    /// ADD-S AUC (0–10 cm).
    pub add_s_auc: f64,
    /// Mean ADD-S (mm).
    pub mean_add_s_mm: f64,
    /// Mean time of a tracking step (ms).
    pub mean_step_ms: f64,
    /// The exchange file, when exported.
    pub export: Option<PathBuf>,
}

/// What `pipeline bench-track` reports.
#[derive(Debug, Serialize)]
pub struct TrackBenchReport {
    /// Per clip.
    pub clips: Vec<TrackClipRow>,
    /// Frames over all clips.
    pub frames: usize,
    /// ADD-S AUC over all frames.
    pub add_s_auc: f64,
    /// Tracking steps per second on one core (all frames / their summed step time).
    pub fps: f64,
}

fn parse_unit(text: &str) -> Result<LengthUnit, String> {
    LengthUnit::ALL
        .into_iter()
        .find(|u| u.symbol() == text)
        .ok_or_else(|| format!("'{text}' is not a unit: m, cm, mm or in"))
}

fn parse_intrinsics(text: &str) -> Result<Pinhole, String> {
    Pinhole::parse(text).map_err(|e| e.to_string())
}

/// The folder default outputs go into.
pub const DEFAULT_FOLDER: &str = "recordings/pipeline";

/// Runs a `pipeline` subcommand.
pub fn run(command: PipelineCommand, quiet: bool) -> Result<(), Failure> {
    match command {
        PipelineCommand::Run(args) => run_pipeline(args, quiet),
        PipelineCommand::Bench(args) => run_bench(args, quiet),
        PipelineCommand::BenchTrack(args) => run_bench_track(args, quiet),
        PipelineCommand::Decide(args) => run_decide(args),
    }
}

fn run_decide(args: DecideArgs) -> Result<(), Failure> {
    let config = load_config(args.config.as_deref())?;
    let report = pipeline::redecide(&args.dir, &config).map_err(perception_error)?;
    print_report(&report, &args.dir, args.json)
}

fn run_bench_track(args: BenchTrackArgs, quiet: bool) -> Result<(), Failure> {
    use p2pt_engine::perception::compare::track_from_truth;
    use p2pt_engine::perception::pipeline::Input;
    use p2pt_engine::progress::Progress;
    let config = load_config(args.config.as_deref())?;
    let library = ToolLibrary::builtin();
    let clips: Vec<PathBuf> = pipeline::expand_inputs(std::slice::from_ref(&args.clips))
        .map_err(perception_error)?
        .into_iter()
        .filter_map(|i| match i {
            Input::Episode(p) => Some(p),
            Input::Import { .. } => None,
        })
        .collect();
    if clips.is_empty() {
        return Err(bad_input(anyhow!(
            "{}: no episodes (*.mcap) in this folder",
            args.clips.display()
        )));
    }
    if let Some(dir) = &args.export {
        std::fs::create_dir_all(dir).map_err(|e| bad_input(anyhow!("{}: {e}", dir.display())))?;
    }
    // One clip after another on one thread: the step times are one core's.
    let progress = TerminalProgress::new(quiet || args.json);
    progress.begin("tracking from the ground truth", clips.len() as u64);
    let mut rows = Vec::new();
    let mut all_errors = Vec::new();
    let mut all_steps = 0.0;
    for path in &clips {
        let run = track_from_truth(path, &library, &config).map_err(perception_error)?;
        let export = match &args.export {
            Some(dir) => {
                let stem = path
                    .file_stem()
                    .map(|s| s.to_string_lossy().into_owned())
                    .unwrap_or_default();
                let file = dir.join(format!("{stem}.track.safetensors"));
                run.write_exchange(&file).map_err(perception_error)?;
                Some(file)
            }
            None => None,
        };
        all_errors.extend_from_slice(&run.add_s_m);
        all_steps += run.step_s.iter().sum::<f64>();
        rows.push(TrackClipRow {
            clip: path.clone(),
            category: run.category,
            frames: run.tracked.len(),
            add_s_auc: run.add_s_auc().map_err(other)?,
            mean_add_s_mm: 1e3 * run.add_s_m.iter().sum::<f64>() / run.add_s_m.len().max(1) as f64,
            mean_step_ms: 1e3 * run.mean_step_s(),
            export,
        });
        progress.advance(1);
    }
    progress.end();
    let report = TrackBenchReport {
        frames: all_errors.len(),
        add_s_auc: p2pt_engine::metrics::auc(&all_errors, 0.1).map_err(other)?,
        fps: if all_steps > 0.0 {
            all_errors.len() as f64 / all_steps
        } else {
            0.0
        },
        clips: rows,
    };
    if args.json {
        return print_json(&report);
    }
    println!(
        "{:<40} {:<12} {:>6} {:>9} {:>10} {:>8}",
        "clip", "tool", "frames", "ADD-S AUC", "ADD-S mm", "ms/step"
    );
    for r in &report.clips {
        let name = r.clip.file_name().map(|s| s.to_string_lossy()).unwrap_or_default();
        println!(
            "{:<40} {:<12} {:>6} {:>9.3} {:>10.1} {:>8.2}",
            name,
            r.category.to_string(),
            r.frames,
            r.add_s_auc,
            r.mean_add_s_mm,
            r.mean_step_ms
        );
    }
    println!(
        "\n{} clips, {} frames from the first frame's ground truth: ADD-S AUC {:.3}, {:.1} steps/s on one core",
        report.clips.len(),
        report.frames,
        report.add_s_auc,
        report.fps
    );
    Ok(())
}

fn perception_error(e: PerceptionError) -> Failure {
    if e.is_bad_input() { bad_input(e) } else { other(e) }
}

/// The category a prompt names ("the claw hammer" → hammer).
pub fn category_of_prompt(prompt: &str) -> Result<ToolCategory, Failure> {
    let lower = prompt.to_lowercase();
    let words: Vec<&str> = lower
        .split(|c: char| !c.is_alphanumeric())
        .filter(|w| !w.is_empty())
        .collect();
    for word in &words {
        let singular = word.strip_suffix('s').unwrap_or(word);
        for candidate in [*word, singular] {
            if let Ok(category) = candidate.parse::<ToolCategory>() {
                return Ok(category);
            }
        }
    }
    let names: Vec<&str> = ToolCategory::ALL.iter().map(|c| c.name()).collect();
    Err(bad_input(anyhow!(
        "--prompt '{prompt}' names no tool category; the categories are {}",
        names.join(", ")
    )))
}

fn load_config(path: Option<&Path>) -> Result<PipelineConfig, Failure> {
    match path {
        Some(p) => PipelineConfig::from_file(p).map_err(bad_input),
        None => PipelineConfig::shipped().map_err(other),
    }
}

fn out_folder(out: Option<&PathBuf>, prefix: &str) -> Result<PathBuf, Failure> {
    match out {
        Some(dir) => Ok(dir.clone()),
        None => outputs::new_stamped_folder(Path::new(DEFAULT_FOLDER), prefix).map_err(output_failure),
    }
}

/// Runs the pipeline as `pipeline run` does and returns its report and output folder.
pub fn pipeline_report(args: &RunArgs, quiet: bool) -> Result<(PipelineReport, PathBuf), Failure> {
    let mut config = load_config(args.config.as_deref())?;
    config.mesh.fit_scale |= args.fit_scale;
    let category = match (&args.tool, &args.prompt) {
        (Some(c), _) => Some(*c),
        (None, Some(p)) => Some(category_of_prompt(p)?),
        (None, None) => None,
    };
    let mesh = match &args.mesh {
        Some(path) => MeshSource::File {
            path: path.clone(),
            unit: args.mesh_unit,
            symmetry: Default::default(),
        },
        None => MeshSource::Template(category),
    };
    let options = RunOptions {
        mesh,
        camera: args.camera.clone(),
        mask_from: args.mask_from.clone(),
        rgb_only: args.rgb_only,
        segment_model: args.segment_model.clone(),
        mesh_model: args.mesh_model.clone(),
        track_models: TrackModels {
            refiner: args.refiner_model.clone(),
            scorer: args.scorer_model.clone(),
        },
        import: ImportOptions {
            tool: category,
            fps: Some(args.fps),
            object_id: args.object_id,
            intrinsics: args.intrinsics,
        },
    };
    // Everything the user named is checked before any work: inputs, mesh, masks.
    let files = pipeline::expand_inputs(&args.inputs).map_err(perception_error)?;
    if category.is_none()
        && let Some(folder) = files.iter().find(|f| matches!(f, pipeline::Input::Import { .. }))
    {
        return Err(bad_input(anyhow!(
            "{}: a BOP scene, image folder or video names no tool category: give --tool or --prompt",
            folder.source().display()
        )));
    }
    let library = ToolLibrary::try_builtin().map_err(other)?;
    if let MeshSource::File { .. } = &options.mesh {
        options
            .mesh
            .load(&library, ToolCategory::Hammer)
            .map_err(perception_error)?;
    }
    if let Some(dir) = &options.mask_from
        && !dir.is_dir()
    {
        return Err(bad_input(anyhow!("--mask-from {}: not a folder", dir.display())));
    }
    let out = out_folder(args.out.as_ref(), "run")?;
    let progress = TerminalProgress::new(quiet || args.json);
    let report = pipeline::run(&args.inputs, &options, &config, &library, &out, &progress).map_err(perception_error)?;
    Ok((report, out))
}

fn run_pipeline(args: RunArgs, quiet: bool) -> Result<(), Failure> {
    let (report, out) = pipeline_report(&args, quiet)?;
    print_report(&report, &out, args.json)
}

/// The clip and category tables (or JSON) of a run's report, then its failures.
fn print_report(report: &PipelineReport, out: &Path, json: bool) -> Result<(), Failure> {
    let clips: Vec<_> = report.clips().collect();
    let (rows, total) = pipeline::category_table(&clips).map_err(other)?;
    if json {
        #[derive(Serialize)]
        struct Out<'a> {
            folder: &'a Path,
            #[serde(flatten)]
            report: &'a PipelineReport,
            categories: &'a [CategoryRow],
            total: &'a CategoryRow,
        }
        print_json(&Out {
            folder: out,
            report,
            categories: &rows,
            total: &total,
        })?;
    } else {
        print!("{}", pipeline::clip_table(report));
        print!("{}", pipeline::category_table_text(&rows, &total));
        println!("outputs in {}", out.display());
    }
    failures(report)
}

/// Fails (after the summary is printed) when a clip failed: exit code 2 when an input was at
/// fault, listing each failed clip with its error.
fn failures(report: &PipelineReport) -> Result<(), Failure> {
    if report.failed.is_empty() {
        return Ok(());
    }
    let lines: Vec<String> = report.failed.iter().map(|f| f.error.clone()).collect();
    let message = anyhow!(
        "{} of {} clips failed (the others finished): {}",
        report.failed.len(),
        report.failed.len() + report.processed.len() + report.skipped.len(),
        lines.join("; ")
    );
    if report.failed.iter().any(|f| f.bad_input) {
        Err(bad_input(message))
    } else {
        Err(other(message))
    }
}

/// What `pipeline bench` reports.
#[derive(Debug, Serialize)]
pub struct BenchReport {
    /// Clips scored.
    pub clips: usize,
    /// Frames scored.
    pub frames: usize,
    /// ADD-S AUC 0–10 cm over all frames.
    pub add_s_auc: Option<f64>,
    /// ADD AUC 0–10 cm over all frames.
    pub add_auc: Option<f64>,
    /// Automatic discard rate over all clips.
    pub discard_rate: f64,
    /// Per category.
    pub categories: Vec<CategoryRow>,
    /// Frames per second of each stage, per core (each clip runs on one core).
    pub fps: StageFps,
    /// Input mode: `rgb-d` (every clip tracked with depth), `rgb` (every clip from colour
    /// alone) or `mixed`.
    pub mode: &'static str,
    /// Wall time of the whole run (s) and the threads it used.
    pub wall_s: f64,
    /// Worker threads.
    pub threads: usize,
    /// Where the tracked clips are.
    pub folder: PathBuf,
    /// Clips that failed.
    pub failed: Vec<String>,
}

/// Frames per second of each stage.
#[derive(Debug, Serialize)]
pub struct StageFps {
    /// Reading and decoding.
    pub read: f64,
    /// The built-in segmenter.
    pub segment: f64,
    /// Registration and tracking.
    pub track: f64,
    /// Writing the outputs.
    pub write: f64,
}

fn run_bench(args: BenchArgs, quiet: bool) -> Result<(), Failure> {
    let out = out_folder(args.out.as_ref(), "bench")?;
    let run = RunArgs {
        inputs: vec![args.clips.clone()],
        tool: None,
        prompt: None,
        mesh: None,
        mesh_unit: LengthUnit::Metre,
        mask_from: None,
        intrinsics: None,
        object_id: None,
        fps: 30.0,
        camera: None,
        rgb_only: args.rgb_only,
        segment_model: None,
        mesh_model: args.mesh_model.clone(),
        refiner_model: args.refiner_model.clone(),
        scorer_model: args.scorer_model.clone(),
        fit_scale: args.fit_scale,
        out: Some(out.clone()),
        config: args.config.clone(),
        json: args.json,
    };
    let (report, out) = pipeline_report(&run, quiet)?;
    let clips: Vec<_> = report.clips().filter(|c| c.errors.is_some()).collect();
    if clips.is_empty() {
        return Err(bad_input(anyhow!(
            "{}: no clip with ground truth (/tool/pose_ground_truth) to score",
            args.clips.display()
        )));
    }
    let (rows, total) = pipeline::category_table(&clips).map_err(other)?;
    let sum = |f: fn(&pipeline::StageTimes) -> f64| clips.iter().map(|c| f(&c.times)).sum::<f64>();
    let frames: usize = clips.iter().map(|c| c.times.frames).sum();
    let rate = |s: f64| if s > 0.0 { frames as f64 / s } else { 0.0 };
    let bench = BenchReport {
        clips: clips.len(),
        frames,
        add_s_auc: total.add_s_auc,
        add_auc: total.add_auc,
        discard_rate: total.discard_rate,
        categories: rows.clone(),
        fps: StageFps {
            read: rate(sum(|t| t.read_s)),
            segment: rate(sum(|t| t.segment_s)),
            track: rate(sum(|t| t.track_s)),
            write: rate(sum(|t| t.write_s)),
        },
        mode: match (clips.iter().all(|c| c.rgb_only), clips.iter().any(|c| c.rgb_only)) {
            (true, _) => "rgb",
            (false, true) => "mixed",
            (false, false) => "rgb-d",
        },
        wall_s: report.wall_s,
        threads: rayon::current_num_threads(),
        folder: out,
        failed: report.failed.iter().map(|f| f.error.clone()).collect(),
    };
    if args.json {
        return print_json(&bench);
    }
    print!("{}", pipeline::category_table_text(&rows, &total));
    println!(
        "\n{} clips, {} frames ({}): ADD-S AUC {}, ADD AUC {}",
        bench.clips,
        bench.frames,
        bench.mode.to_uppercase(),
        bench.add_s_auc.map(|x| format!("{x:.3}")).unwrap_or_else(|| "-".into()),
        bench.add_auc.map(|x| format!("{x:.3}")).unwrap_or_else(|| "-".into()),
    );
    println!(
        "per core: read {:.0} fps, segment {:.0} fps, track {:.0} fps, write {:.0} fps; wall {:.1} s on {} threads",
        bench.fps.read, bench.fps.segment, bench.fps.track, bench.fps.write, bench.wall_s, bench.threads
    );
    println!("tracked clips in {}", bench.folder.display());
    failures(&report)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn prompts_name_categories() {
        assert_eq!(category_of_prompt("the hammer").unwrap(), ToolCategory::Hammer);
        assert_eq!(category_of_prompt("Two SPOONS, please").unwrap(), ToolCategory::Spoon);
        let err = category_of_prompt("a banana").unwrap_err();
        assert_eq!(err.exit_code(), 2);
        assert!(err.message().contains("banana") && err.message().contains("hammer"));
    }
}
