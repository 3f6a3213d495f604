//! `p2pt render`: pictures of recordings on machines without a GPU (Mesa's software Vulkan/GL),
//! with the same renderer as the app's 3D view.

use std::path::{Path, PathBuf};

use anyhow::{Context, anyhow};
use clap::Args;
use nalgebra::Point3;
use p2pt_engine::sim::SimAssets;
use p2pt_viewer::camera::OrbitCamera;
use p2pt_viewer::offscreen::Offscreen;
use p2pt_viewer::scene::View;

use super::output::{Failure, bad_input, other, parse_numbers};
use super::progress::TerminalProgress;
use crate::playback::Playback;
use crate::scene3d::{Layers, SceneBuilder};
use p2pt_engine::progress::Progress;

/// Arguments of `p2pt render`.
#[derive(Debug, Args)]
pub struct RenderArgs {
    /// An episode (`.mcap`) or a Rerun recording (`.rrd`).
    pub input: PathBuf,
    /// Frame to render (episode frames at its fps; for `.rrd` the time on `--timeline`).
    #[arg(long, conflicts_with_all = ["all", "time"])]
    pub frame: Option<usize>,
    /// Time to render (s from the start; for `.rrd` the value on `--timeline`).
    #[arg(long, conflicts_with = "all")]
    pub time: Option<f64>,
    /// Every frame, into the folder `-o` names (`frame_00000.png`, …).
    #[arg(long)]
    pub all: bool,
    /// `3d` (orbit view of the scene) or a camera of the episode (its picture with overlays).
    #[arg(long, default_value = "3d")]
    pub view: String,
    /// Image size, WIDTHxHEIGHT (a camera view defaults to the camera's resolution).
    #[arg(long, value_parser = parse_size)]
    pub size: Option<[u32; 2]>,
    /// Eye position x,y,z (m, world) of the 3D view; default: the work cell from the front left.
    #[arg(long, allow_hyphen_values = true)]
    pub eye: Option<String>,
    /// Point the 3D view looks at, x,y,z (m, world).
    #[arg(long, allow_hyphen_values = true)]
    pub target: Option<String>,
    /// Timeline of a `.rrd` (`frame` or `time` for the project's recordings).
    #[arg(long, default_value = "frame")]
    pub timeline: String,
    /// Also draw point clouds from depth.
    #[arg(long)]
    pub points: bool,
    /// Samples per pixel (1, or 4 for anti-aliasing).
    #[arg(long, default_value_t = 4)]
    pub samples: u32,
    /// Encode all frames into this video (needs `ffmpeg` on PATH).
    #[arg(long)]
    pub video: Option<PathBuf>,
    /// Output: a `.png` for one frame, a folder with `--all`.
    #[arg(short, long)]
    pub output: Option<PathBuf>,
}

/// Output sizes of `p2pt render` (and `p2pt bench render`).
pub fn parse_size(text: &str) -> Result<[u32; 2], String> {
    super::output::parse_size(text, 1..=8192)
}

fn point(text: &Option<String>, what: &str) -> Result<Option<Point3<f64>>, Failure> {
    let Some(text) = text else {
        return Ok(None);
    };
    let v = parse_numbers(std::slice::from_ref(text), what)?;
    match v.as_slice() {
        [x, y, z] => Ok(Some(Point3::new(*x, *y, *z))),
        _ => Err(bad_input(anyhow!("{what}: '{text}' is not x,y,z"))),
    }
}

/// The orbit camera for `--eye`/`--target` (either alone keeps the default for the other).
pub fn orbit_camera(eye: Option<Point3<f64>>, target: Option<Point3<f64>>) -> OrbitCamera {
    let mut camera = OrbitCamera::default();
    if let Some(target) = target {
        camera.target = target;
    }
    let eye = eye.unwrap_or_else(|| camera.eye());
    let d = eye - camera.target;
    camera.distance = d.norm().max(1e-3);
    camera.yaw = d.y.atan2(d.x);
    // Off the poles, like the orbit controls: straight down would leave no "up" for the view.
    camera.pitch = (d.z / camera.distance).clamp(-1.0, 1.0).asin().clamp(-1.55, 1.55);
    camera
}

/// Runs `p2pt render`.
pub fn run(args: RenderArgs, quiet: bool) -> Result<(), Failure> {
    if !args.input.exists() {
        return Err(bad_input(anyhow!("{}: no such file", args.input.display())));
    }
    if args.all && args.output.is_none() {
        return Err(bad_input(anyhow!(
            "--all writes one PNG per frame: name the folder with -o DIR"
        )));
    }
    let is_rrd = args.input.extension().is_some_and(|e| e.eq_ignore_ascii_case("rrd"));
    if is_rrd {
        return render_rrd(&args, quiet);
    }
    let camera = orbit_camera(point(&args.eye, "--eye")?, point(&args.target, "--target")?);
    let playback = Playback::open(&args.input).map_err(bad_input)?;
    let assets = SimAssets::load().map_err(other)?;
    let mut builder = SceneBuilder::new(assets, &playback);
    let layers = Layers {
        points: args.points,
        ..Layers::default()
    };
    if args.view != "3d" && !playback.cameras.contains_key(&args.view) {
        let known: Vec<&str> = playback.cameras.keys().map(String::as_str).collect();
        return Err(bad_input(anyhow!(
            "{}: no camera '{}' (views: 3d, {})",
            args.input.display(),
            args.view,
            known.join(", ")
        )));
    }
    let mut renderer = Offscreen::new(args.samples).map_err(other)?;
    tracing::info!("rendering on {}", renderer.describe());
    let frames: Vec<usize> = if args.all || args.video.is_some() {
        (0..playback.frames()).collect()
    } else if let Some(t) = args.time {
        vec![playback.frame_at(t)]
    } else {
        vec![args.frame.unwrap_or(0).min(playback.frames() - 1)]
    };
    let mut render_frame = |frame: usize| -> Result<image::RgbaImage, Failure> {
        let t = playback.time_of(frame);
        let (scene, view, [w, h]) = if args.view == "3d" {
            let [w, h] = args.size.unwrap_or([1280, 720]);
            let view = View::orbit(&camera, w, h);
            (builder.scene(&playback, t, &layers, &view), view, [w, h])
        } else {
            builder
                .camera_view(&playback, &args.view, t, &layers, args.size)
                .ok_or_else(|| bad_input(anyhow!("camera '{}' has no pose or calibration at {t:.3} s", args.view)))?
        };
        renderer.render(&scene, &view, w, h).map_err(other)
    };
    if frames.len() == 1 && args.video.is_none() {
        let image = render_frame(frames[0])?;
        let out = args
            .output
            .clone()
            .unwrap_or_else(|| default_png(&args.input, frames[0]));
        save_png(&image, &out)?;
        if !quiet {
            println!(
                "{} ({}x{}, frame {})",
                out.display(),
                image.width(),
                image.height(),
                frames[0]
            );
        }
        return Ok(());
    }
    // Every frame (`--all` or `--video`): frame k of the episode is `frame_<k>.png`.
    write_sequence(&args, quiet, playback.fps(), frames.len(), |k| render_frame(frames[k]))
}

/// `count` pictures, `render(k)` for k = 0, 1, …, written as `frame_<k>.png` into `-o DIR` and/or
/// encoded into `--video` at `fps`, with progress.
fn write_sequence(
    args: &RenderArgs,
    quiet: bool,
    fps: f64,
    count: usize,
    mut render: impl FnMut(usize) -> Result<image::RgbaImage, Failure>,
) -> Result<(), Failure> {
    let dir = args.output.clone();
    if let Some(dir) = &dir {
        std::fs::create_dir_all(dir)
            .with_context(|| format!("creating {}", dir.display()))
            .map_err(other)?;
    }
    let mut video = match &args.video {
        Some(path) => Some(Video::start(path, fps)?),
        None => None,
    };
    let progress = TerminalProgress::new(quiet);
    progress.begin("rendering", count as u64);
    for k in 0..count {
        let image = render(k)?;
        if let Some(dir) = &dir {
            save_png(&image, &dir.join(format!("frame_{k:05}.png")))?;
        }
        if let Some(video) = &mut video {
            video.push(&image)?;
        }
        progress.advance(1);
    }
    progress.end();
    if let Some(video) = video {
        video.finish()?;
    }
    if !quiet {
        if let Some(dir) = &dir {
            println!("{count} frames in {}", dir.display());
        }
        if let Some(path) = &args.video {
            println!("{}", path.display());
        }
    }
    Ok(())
}

fn default_png(input: &Path, frame: usize) -> PathBuf {
    let stem = input
        .file_stem()
        .map(|s| s.to_string_lossy().into_owned())
        .unwrap_or_else(|| "render".into());
    input.with_file_name(format!("{stem}_frame{frame:05}.png"))
}

fn save_png(image: &image::RgbaImage, path: &Path) -> Result<(), Failure> {
    if let Some(parent) = path.parent().filter(|p| !p.as_os_str().is_empty()) {
        std::fs::create_dir_all(parent)
            .with_context(|| format!("creating {}", parent.display()))
            .map_err(other)?;
    }
    image
        .save_with_format(path, image::ImageFormat::Png)
        .with_context(|| format!("writing {}", path.display()))
        .map_err(other)
}

/// Frames piped into `ffmpeg` (raw RGBA in, H.264 out).
struct Video {
    child: std::process::Child,
    path: PathBuf,
    size: Option<(u32, u32)>,
    fps: f64,
}

impl Video {
    fn start(path: &Path, fps: f64) -> Result<Self, Failure> {
        super::output::find_on_path("ffmpeg").ok_or_else(|| {
            bad_input(anyhow!(
                "--video needs ffmpeg on PATH (Debian: apt-get install ffmpeg); \
                 without it, write frames with --all -o DIR and encode them elsewhere"
            ))
        })?;
        // Started on the first frame, when the size is known.
        Ok(Self {
            child: std::process::Command::new("true").spawn().map_err(other)?,
            path: path.to_owned(),
            size: None,
            fps,
        })
    }

    fn push(&mut self, image: &image::RgbaImage) -> Result<(), Failure> {
        use std::io::Write;
        if self.size.is_none() {
            let _ = self.child.wait();
            let (w, h) = image.dimensions();
            self.child = std::process::Command::new("ffmpeg")
                .args(["-y", "-loglevel", "error", "-f", "rawvideo", "-pix_fmt", "rgba", "-s"])
                .arg(format!("{w}x{h}"))
                .arg("-r")
                .arg(format!("{}", self.fps))
                .args(["-i", "-", "-pix_fmt", "yuv420p", "-vf", "pad=ceil(iw/2)*2:ceil(ih/2)*2"])
                .arg(&self.path)
                .stdin(std::process::Stdio::piped())
                .spawn()
                .context("starting ffmpeg")
                .map_err(other)?;
            self.size = Some((w, h));
        }
        let stdin = self
            .child
            .stdin
            .as_mut()
            .ok_or_else(|| other(anyhow!("ffmpeg has no stdin")))?;
        stdin
            .write_all(image.as_raw())
            .context("writing to ffmpeg")
            .map_err(other)
    }

    fn finish(mut self) -> Result<(), Failure> {
        drop(self.child.stdin.take());
        let status = self.child.wait().context("waiting for ffmpeg").map_err(other)?;
        if !status.success() {
            return Err(other(anyhow!(
                "ffmpeg failed ({status}) writing {}",
                self.path.display()
            )));
        }
        Ok(())
    }
}

/// The default camera for a recording of another producer: the default heading and pitch,
/// aimed at the centre of what is drawn, far enough back to see all of it.
fn framing(bounds: Option<p2pt_viewer::rrd::Bounds>) -> OrbitCamera {
    let mut camera = OrbitCamera::default();
    if let Some((lo, hi)) = bounds {
        let centre = nalgebra::center(&lo, &hi);
        let radius = ((hi - lo).norm() / 2.0).max(0.05);
        camera.target = centre;
        camera.distance = (radius / (camera.fov_y / 2.0).sin() * 1.1).clamp(0.1, 40.0);
    }
    camera
}

/// `.rrd` input: its 3D content at `--time` (or `--frame`) on `--timeline`, or every step of
/// the timeline with `--all`.
fn render_rrd(args: &RenderArgs, quiet: bool) -> Result<(), Failure> {
    use p2pt_viewer::rrd::{RrdFile, SceneOptions, TimelineKind};
    if args.view != "3d" {
        return Err(bad_input(anyhow!(
            "{}: a Rerun recording is drawn in 3D only (--view 3d)",
            args.input.display()
        )));
    }
    let file = RrdFile::open(&args.input).map_err(bad_input)?;
    let timelines = file.timelines();
    let timeline = timelines.iter().find(|t| t.name == args.timeline).ok_or_else(|| {
        let known: Vec<&str> = timelines.iter().map(|t| t.name.as_str()).collect();
        bad_input(anyhow!(
            "{}: no timeline '{}' (timelines: {})",
            args.input.display(),
            args.timeline,
            if known.is_empty() {
                "none".to_owned()
            } else {
                known.join(", ")
            }
        ))
    })?;
    let times: Vec<f64> = if args.all || args.video.is_some() {
        let step = match timeline.kind {
            TimelineKind::Sequence => 1.0,
            TimelineKind::Duration | TimelineKind::Timestamp => 1.0 / 30.0,
        };
        let n = ((timeline.max - timeline.min) / step).floor().max(0.0) as usize;
        (0..=n.min(100_000)).map(|k| timeline.min + k as f64 * step).collect()
    } else {
        vec![args.time.or(args.frame.map(|f| f as f64)).unwrap_or(timeline.max)]
    };
    let [w, h] = args.size.unwrap_or([1280, 720]);
    let options = SceneOptions {
        viewport_height: h,
        ..SceneOptions::default()
    };
    let camera = if args.eye.is_some() || args.target.is_some() {
        orbit_camera(point(&args.eye, "--eye")?, point(&args.target, "--target")?)
    } else if file.first().application_id() == crate::rerun_log::APPLICATION_ID {
        // This project's recordings: the work cell as the app frames it.
        OrbitCamera::default()
    } else {
        framing(file.bounds(&timeline.name, times[times.len() / 2]).map_err(bad_input)?)
    };
    let view = View::orbit(&camera, w, h);
    let mut renderer = Offscreen::new(args.samples).map_err(other)?;
    let mut render_at = |time: f64| -> Result<image::RgbaImage, Failure> {
        let scene = file
            .scene_at_with(&timeline.name, time, &view, &options)
            .map_err(bad_input)?;
        renderer.render(&scene, &view, w, h).map_err(other)
    };
    if times.len() == 1 && args.video.is_none() {
        let image = render_at(times[0])?;
        let out = args
            .output
            .clone()
            .unwrap_or_else(|| default_png(&args.input, times[0].max(0.0) as usize));
        save_png(&image, &out)?;
        if !quiet {
            println!("{} ({w}x{h}, {} = {})", out.display(), timeline.name, times[0]);
        }
        return Ok(());
    }
    write_sequence(args, quiet, 30.0, times.len(), |k| render_at(times[k]))
}
