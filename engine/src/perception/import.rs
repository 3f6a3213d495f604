//! Inputs other than episodes — scenes in the BOP format and folders of images — imported into
//! an episode, so that every stage reads one format and the tracked episode carries the source
//! media like any other.
//!
//! - **BOP scene** (a folder with `scene_camera.json` and `rgb/`): per frame id `cam_K`
//!   (row-major) and `depth_scale` (depth PNG value × scale = mm), `rgb/<id:06>.png|jpg`,
//!   `depth/<id:06>.png` when the folder has `depth/`, the camera's pose in the world when
//!   `cam_R_w2c`/`cam_t_w2c` are given, and `scene_gt.json`'s pose of the tool's object id as
//!   the ground truth (`/tool/pose_ground_truth`, read only to score). Frame `id` is at
//!   `(id − first id) / fps`: BOP test frames are often keyframes of a video.
//! - **Image folder** (PNG or JPEG files, in file-name order, frame `i` at `i / fps`): colour
//!   only; its intrinsics are given ([`ImportSettings::intrinsics`]).
//! - **Video file** (`.mp4`, `.mov`, `.m4v`, `.mkv`, `.avi`, `.webm`: H.264, HEVC, … whatever the
//!   system FFmpeg decodes): colour only, its intrinsics given like an image folder's, each frame
//!   at its own presentation time. Decoded by the `ffmpeg` program through the `ffmpeg-sidecar`
//!   crate (raw RGB frames over a pipe): no FFmpeg C libraries to bind and build, and a machine
//!   without `ffmpeg` still builds and reads every other input. Frames are stored as JPEG
//!   (quality 95).
//!
//! The episode records `/camera/main/calibration`, `/camera/main/image` (the source bytes, not
//! re-encoded), `/camera/main/depth` and `/tf` `world → main_optical` when the input has them.

use std::collections::BTreeMap;
use std::path::{Path, PathBuf};

use nalgebra::{Matrix3, Vector3};
use serde::Deserialize;

use crate::episode::{EpisodeMeta, EpisodeWriter, ImageFormat, Intrinsics, Record, Source, WriterOptions};
use crate::pose::{Pose, project_to_so3};
use crate::tool::ToolCategory;

use super::PerceptionError;
use super::clip::check_intrinsics;

/// The camera name imported frames are recorded under.
pub const CAMERA: &str = "main";

/// What kind of input a path is.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum InputKind {
    /// An episode (`*.mcap`).
    Episode,
    /// A BOP scene folder (`scene_camera.json` and `rgb/`).
    BopScene,
    /// A folder of PNG or JPEG images.
    ImageFolder,
    /// A video file ([`VIDEO_EXTENSIONS`]).
    Video,
}

/// File extensions read as video (lower case, without the dot).
pub const VIDEO_EXTENSIONS: [&str; 6] = ["mp4", "mov", "m4v", "mkv", "avi", "webm"];

/// Whether `path` names a video file by its extension.
pub fn is_video(path: &Path) -> bool {
    path.extension()
        .and_then(|x| x.to_str())
        .is_some_and(|x| VIDEO_EXTENSIONS.contains(&x.to_ascii_lowercase().as_str()))
}

impl InputKind {
    /// The kind of `path`, `None` for anything else (a folder of episodes is expanded by the
    /// caller; a BOP split, a folder of scene folders, by [`bop_scenes`]).
    pub fn of(path: &Path) -> Option<InputKind> {
        if path.is_file() {
            if is_video(path) {
                return Some(InputKind::Video);
            }
            return path
                .extension()
                .is_some_and(|x| x.eq_ignore_ascii_case("mcap"))
                .then_some(InputKind::Episode);
        }
        if path.join("scene_camera.json").is_file() && path.join("rgb").is_dir() {
            return Some(InputKind::BopScene);
        }
        if image_files(path).is_ok_and(|f| !f.is_empty()) {
            return Some(InputKind::ImageFolder);
        }
        None
    }
}

/// The BOP scene folders directly inside `dir` (a BOP split such as `test/`), sorted.
pub fn bop_scenes(dir: &Path) -> Vec<PathBuf> {
    let Ok(entries) = std::fs::read_dir(dir) else {
        return Vec::new();
    };
    let mut scenes: Vec<PathBuf> = entries
        .filter_map(|e| e.ok().map(|e| e.path()))
        .filter(|p| InputKind::of(p) == Some(InputKind::BopScene))
        .collect();
    scenes.sort();
    scenes
}

/// Pinhole intrinsics without the image size, which the images give.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Pinhole {
    /// Focal length x (px).
    pub fx: f64,
    /// Focal length y (px).
    pub fy: f64,
    /// Principal point x (px).
    pub cx: f64,
    /// Principal point y (px).
    pub cy: f64,
}

impl Pinhole {
    /// Parses `fx,fy,cx,cy` (as `--intrinsics` takes them) or reads a JSON file with those four
    /// fields, or with BOP's `cam_K` (row-major 3×3, as in BOP's `camera.json`).
    pub fn parse(text: &str) -> Result<Pinhole, PerceptionError> {
        let path = Path::new(text);
        if path.is_file() {
            return Self::read(path);
        }
        let bad = |message: String| PerceptionError::BadInput {
            path: PathBuf::from("--intrinsics"),
            message,
        };
        let values: Vec<f64> = text
            .split(',')
            .map(|v| {
                v.trim().parse::<f64>().map_err(|_| {
                    bad(format!(
                        "'{v}' in '{text}' is not a number (fx,fy,cx,cy in pixels, or a JSON file)"
                    ))
                })
            })
            .collect::<Result<_, _>>()?;
        let [fx, fy, cx, cy] = values[..] else {
            return Err(bad(format!(
                "'{text}' has {} values: give fx,fy,cx,cy in pixels, or a JSON file",
                values.len()
            )));
        };
        Ok(Pinhole { fx, fy, cx, cy })
    }

    fn read(path: &Path) -> Result<Pinhole, PerceptionError> {
        #[derive(Deserialize)]
        struct File {
            fx: Option<f64>,
            fy: Option<f64>,
            cx: Option<f64>,
            cy: Option<f64>,
            #[serde(rename = "cam_K")]
            cam_k: Option<[f64; 9]>,
        }
        let file: File = read_json(path)?;
        match file {
            File {
                fx: Some(fx),
                fy: Some(fy),
                cx: Some(cx),
                cy: Some(cy),
                ..
            } => Ok(Pinhole { fx, fy, cx, cy }),
            File { cam_k: Some(k), .. } => Ok(Pinhole::from_cam_k(&k)),
            _ => Err(PerceptionError::BadInput {
                path: path.to_owned(),
                message: "needs fx, fy, cx and cy (pixels) or cam_K (row-major 3×3)".into(),
            }),
        }
    }

    fn from_cam_k(k: &[f64; 9]) -> Pinhole {
        Pinhole {
            fx: k[0],
            fy: k[4],
            cx: k[2],
            cy: k[5],
        }
    }

    fn with_size(self, width: u32, height: u32) -> Intrinsics {
        Intrinsics {
            width,
            height,
            fx: self.fx,
            fy: self.fy,
            cx: self.cx,
            cy: self.cy,
            distortion: Vec::new(),
        }
    }
}

/// What an import records beside the frames.
#[derive(Debug, Clone)]
pub struct ImportSettings {
    /// The tool category the episode's metadata names.
    pub tool: ToolCategory,
    /// The instruction recorded with it.
    pub instruction: String,
    /// Frame rate (Hz).
    pub fps: f64,
    /// The tool's BOP object id: its `scene_gt.json` poses become the ground truth. `None`
    /// takes the only object of the scene when there is one, and no ground truth otherwise.
    pub object_id: Option<u32>,
    /// Intrinsics of an image folder (a BOP scene has its own).
    pub intrinsics: Option<Pinhole>,
}

/// An imported input.
#[derive(Debug, Clone, PartialEq)]
pub struct Imported {
    /// The episode written.
    pub episode: PathBuf,
    /// Each frame's name: the source image's file stem (`000003` for BOP frame 3), the name a
    /// mask made elsewhere has (`--mask-from`).
    pub frame_names: Vec<String>,
    /// Whether every frame has depth.
    pub has_depth: bool,
    /// Frames with a ground-truth pose.
    pub ground_truth_frames: usize,
    /// The BOP object id scored as the tool, when there was ground truth.
    pub object_id: Option<u32>,
}

impl Imported {
    /// Colour frames without depth or ground truth (image folders, videos), written to `out`.
    fn colour_only(out: &Path, frame_names: Vec<String>) -> Self {
        Self {
            episode: out.to_owned(),
            frame_names,
            has_depth: false,
            ground_truth_frames: 0,
            object_id: None,
        }
    }
}

/// One frame of `scene_camera.json`.
#[derive(Debug, Deserialize)]
struct SceneCamera {
    #[serde(rename = "cam_K")]
    cam_k: [f64; 9],
    #[serde(default = "one")]
    depth_scale: f64,
    #[serde(rename = "cam_R_w2c", default)]
    cam_r_w2c: Option<[f64; 9]>,
    #[serde(default)]
    cam_t_w2c: Option<[f64; 3]>,
}

fn one() -> f64 {
    1.0
}

/// One object of a `scene_gt.json` frame.
#[derive(Debug, Deserialize)]
struct SceneGtEntry {
    #[serde(rename = "cam_R_m2c")]
    cam_r_m2c: [f64; 9],
    cam_t_m2c: [f64; 3],
    obj_id: u32,
}

fn read_json<T: serde::de::DeserializeOwned>(path: &Path) -> Result<T, PerceptionError> {
    let text = std::fs::read_to_string(path).map_err(|source| PerceptionError::Io {
        path: path.to_owned(),
        source,
    })?;
    serde_json::from_str(&text).map_err(|e| PerceptionError::BadInput {
        path: path.to_owned(),
        message: e.to_string(),
    })
}

/// A rigid pose from BOP's row-major rotation and translation in millimetres; a matrix that is
/// not a rotation (beyond the rounding of the file) is refused, naming the file and frame.
fn bop_pose(path: &Path, key: &str, r: &[f64; 9], t_mm: &[f64; 3]) -> Result<Pose, PerceptionError> {
    let m = Matrix3::from_row_slice(r);
    let (rotation, _) = project_to_so3(&m, 1e-2).map_err(|e| PerceptionError::BadInput {
        path: path.to_owned(),
        message: format!("frame {key}: the rotation is not a rotation: {e}"),
    })?;
    let t = Vector3::from_column_slice(t_mm) * 1e-3;
    if !t.iter().all(|v| v.is_finite()) {
        return Err(PerceptionError::BadInput {
            path: path.to_owned(),
            message: format!("frame {key}: translation {t_mm:?} is not finite"),
        });
    }
    Ok(Pose::from_parts(t, rotation))
}

/// The PNG and JPEG files of `dir`, sorted by name.
fn image_files(dir: &Path) -> Result<Vec<PathBuf>, PerceptionError> {
    let entries = std::fs::read_dir(dir).map_err(|source| PerceptionError::Io {
        path: dir.to_owned(),
        source,
    })?;
    let mut files: Vec<PathBuf> = entries
        .filter_map(|e| e.ok().map(|e| e.path()))
        .filter(|p| p.is_file() && image_format(p).is_some())
        .collect();
    files.sort();
    Ok(files)
}

fn image_format(path: &Path) -> Option<ImageFormat> {
    let ext = path.extension()?.to_str()?.to_ascii_lowercase();
    match ext.as_str() {
        "png" => Some(ImageFormat::Png),
        "jpg" | "jpeg" => Some(ImageFormat::Jpeg),
        _ => None,
    }
}

/// A source image: its bytes as they are, their format, and the image's size.
type SourceImage = (Vec<u8>, ImageFormat, (u32, u32));

/// A source image's bytes, format and size; an unreadable or undecodable file is an error naming it.
fn read_image(path: &Path) -> Result<SourceImage, PerceptionError> {
    let format = image_format(path).ok_or_else(|| PerceptionError::BadInput {
        path: path.to_owned(),
        message: "not a PNG or JPEG file".into(),
    })?;
    let data = std::fs::read(path).map_err(|source| PerceptionError::Io {
        path: path.to_owned(),
        source,
    })?;
    let kind = match format {
        ImageFormat::Png => image::ImageFormat::Png,
        ImageFormat::Jpeg => image::ImageFormat::Jpeg,
    };
    let size = image::ImageReader::with_format(std::io::Cursor::new(&data), kind)
        .into_dimensions()
        .map_err(|e| PerceptionError::BadInput {
            path: path.to_owned(),
            message: format!("unreadable {} image: {e}", format.as_str()),
        })?;
    Ok((data, format, size))
}

/// A depth PNG (16-bit, value × `scale` = mm) as millimetres, checked against the image size.
fn read_depth(path: &Path, scale: f64, size: (u32, u32)) -> Result<Vec<u16>, PerceptionError> {
    let bad = |message: String| PerceptionError::BadInput {
        path: path.to_owned(),
        message,
    };
    let img = image::open(path).map_err(|e| bad(format!("unreadable depth image: {e}")))?;
    if img.color() != image::ColorType::L16 {
        return Err(bad(format!(
            "depth must be a 16-bit single-channel PNG, this one is {:?}",
            img.color()
        )));
    }
    let img = img.into_luma16();
    if img.dimensions() != size {
        return Err(bad(format!(
            "depth is {}×{}, the colour image {}×{}",
            img.width(),
            img.height(),
            size.0,
            size.1
        )));
    }
    Ok(img
        .pixels()
        .map(|p| (f64::from(p.0[0]) * scale).round().clamp(0.0, f64::from(u16::MAX)) as u16)
        .collect())
}

fn check_fps(fps: f64) -> Result<(), PerceptionError> {
    if fps.is_finite() && fps > 0.0 {
        Ok(())
    } else {
        Err(PerceptionError::Config {
            field: "fps",
            value: fps.to_string(),
            reason: "must be a positive frame rate",
        })
    }
}

/// The episode an import writes, with the camera's calibration recorded first.
fn start_episode(
    out: &Path,
    settings: &ImportSettings,
    source: &Path,
    intrinsics: Intrinsics,
) -> Result<EpisodeWriter, PerceptionError> {
    let writer = EpisodeWriter::create(out, &meta(settings, source), WriterOptions::deterministic())?;
    writer.write(Record::Calibration {
        t: 0.0,
        camera: CAMERA.into(),
        intrinsics,
    })?;
    Ok(writer)
}

/// A pose in BOP's layout: the rotation row-major and the translation in millimetres
/// (`cam_R_m2c`, `cam_t_m2c`).
pub fn to_bop(pose: &Pose) -> ([f64; 9], [f64; 3]) {
    let r = pose.rotation_matrix();
    let t = pose.translation() * 1e3;
    (
        [
            r[(0, 0)],
            r[(0, 1)],
            r[(0, 2)],
            r[(1, 0)],
            r[(1, 1)],
            r[(1, 2)],
            r[(2, 0)],
            r[(2, 1)],
            r[(2, 2)],
        ],
        [t.x, t.y, t.z],
    )
}

fn meta(settings: &ImportSettings, source: &Path) -> EpisodeMeta {
    let mut meta = EpisodeMeta::new(
        settings.tool.name(),
        settings.tool,
        settings.instruction.clone(),
        Source::Human,
        settings.fps,
    );
    meta.note = format!("imported from {}", source.display());
    meta
}

/// Imports the BOP scene `dir` into the episode `out`.
pub fn import_bop_scene(dir: &Path, settings: &ImportSettings, out: &Path) -> Result<Imported, PerceptionError> {
    check_fps(settings.fps)?;
    let camera_path = dir.join("scene_camera.json");
    let cameras: BTreeMap<String, SceneCamera> = read_json(&camera_path)?;
    let mut frames: Vec<(u32, SceneCamera)> = cameras
        .into_iter()
        .map(|(key, camera)| {
            key.parse::<u32>()
                .map(|id| (id, camera))
                .map_err(|_| PerceptionError::BadInput {
                    path: camera_path.clone(),
                    message: format!("key '{key}' is not a frame id"),
                })
        })
        .collect::<Result<_, _>>()?;
    frames.sort_by_key(|(id, _)| *id);
    let Some(&(first_id, ref first)) = frames.first() else {
        return Err(PerceptionError::BadInput {
            path: camera_path,
            message: "no frames".into(),
        });
    };
    let k = first.cam_k;
    for (id, camera) in &frames {
        let differs = camera
            .cam_k
            .iter()
            .zip(&k)
            .any(|(a, b)| (a - b).abs() > 1e-6 * b.abs().max(1.0));
        if differs {
            return Err(PerceptionError::BadInput {
                path: camera_path.clone(),
                message: format!(
                    "frame {id}: cam_K {:?} differs from frame {first_id}'s {k:?}: one clip has one camera calibration",
                    camera.cam_k
                ),
            });
        }
        if !(camera.depth_scale.is_finite() && camera.depth_scale > 0.0) {
            return Err(PerceptionError::BadInput {
                path: camera_path.clone(),
                message: format!("frame {id}: depth_scale {} must be positive", camera.depth_scale),
            });
        }
    }
    let truth = ground_truth(dir, settings.object_id)?;
    let depth_dir = dir.join("depth");
    let has_depth = depth_dir.is_dir();

    let rgb_dir = dir.join("rgb");
    let source_image = |id: u32| -> Result<PathBuf, PerceptionError> {
        ["png", "jpg", "jpeg"]
            .iter()
            .map(|ext| rgb_dir.join(format!("{id:06}.{ext}")))
            .find(|p| p.is_file())
            .ok_or_else(|| PerceptionError::BadInput {
                path: rgb_dir.join(format!("{id:06}.png")),
                message: format!("frame {id} of scene_camera.json has no colour image"),
            })
    };
    let (_, _, size) = read_image(&source_image(first_id)?)?;
    let intrinsics = Pinhole::from_cam_k(&k).with_size(size.0, size.1);
    check_intrinsics(&camera_path, &intrinsics)?;

    let writer = start_episode(out, settings, dir, intrinsics)?;
    let mut names = Vec::with_capacity(frames.len());
    let mut ground_truth_frames = 0;
    for (id, camera) in &frames {
        let t = f64::from(id - first_id) / settings.fps;
        let path = source_image(*id)?;
        let (data, format, frame_size) = read_image(&path)?;
        if frame_size != size {
            return Err(PerceptionError::BadInput {
                path,
                message: format!(
                    "is {}×{}, frame {first_id} is {}×{}",
                    frame_size.0, frame_size.1, size.0, size.1
                ),
            });
        }
        if let (Some(r), Some(t_mm)) = (&camera.cam_r_w2c, &camera.cam_t_w2c) {
            let camera_from_world = bop_pose(&camera_path, &id.to_string(), r, t_mm)?;
            writer.write(Record::Transform {
                t,
                parent: "world".into(),
                child: format!("{CAMERA}_optical"),
                parent_from_child: camera_from_world.inverse(),
            })?;
        }
        writer.write(Record::Image {
            t,
            camera: CAMERA.into(),
            format,
            data,
        })?;
        if has_depth {
            let depth_path = depth_dir.join(format!("{id:06}.png"));
            if !depth_path.is_file() {
                return Err(PerceptionError::BadInput {
                    path: depth_path,
                    message: format!("frame {id} has no depth image, though the scene has depth/"),
                });
            }
            writer.write(Record::Depth {
                t,
                camera: CAMERA.into(),
                width: size.0,
                height: size.1,
                millimetres: read_depth(&depth_path, camera.depth_scale, size)?,
            })?;
        }
        if let Some((_, poses)) = &truth
            && let Some(pose) = poses.get(id)
        {
            writer.write(Record::ToolPose {
                t,
                frame: format!("{CAMERA}_optical"),
                frame_from_tool: *pose,
                ground_truth: true,
            })?;
            ground_truth_frames += 1;
        }
        names.push(format!("{id:06}"));
    }
    writer.finish()?;
    Ok(Imported {
        episode: out.to_owned(),
        frame_names: names,
        has_depth,
        ground_truth_frames,
        object_id: truth.map(|(id, _)| id),
    })
}

/// An object id and its `camera_from_object` per frame id.
type ObjectTrack = (u32, BTreeMap<u32, Pose>);

/// The object id scored as the tool and its `camera_from_object` per frame id, from the scene's
/// `scene_gt.json` (none without the file). `object_id` `None` takes the scene's only object;
/// a scene with several needs it named.
fn ground_truth(dir: &Path, object_id: Option<u32>) -> Result<Option<ObjectTrack>, PerceptionError> {
    let path = dir.join("scene_gt.json");
    if !path.is_file() {
        return Ok(None);
    }
    let gt: BTreeMap<String, Vec<SceneGtEntry>> = read_json(&path)?;
    let mut ids: Vec<u32> = gt.values().flatten().map(|e| e.obj_id).collect();
    ids.sort_unstable();
    ids.dedup();
    let object = match object_id {
        Some(id) if ids.contains(&id) => id,
        Some(id) => {
            return Err(PerceptionError::BadInput {
                path,
                message: format!("object id {id} is not in the scene; its objects are {ids:?}"),
            });
        }
        None => match ids[..] {
            [only] => only,
            [] => return Ok(None),
            _ => {
                return Err(PerceptionError::BadInput {
                    path,
                    message: format!("the scene has objects {ids:?}: name the tool's object id (--object-id)"),
                });
            }
        },
    };
    let mut poses = BTreeMap::new();
    for (key, entries) in &gt {
        let id: u32 = key.parse().map_err(|_| PerceptionError::BadInput {
            path: path.clone(),
            message: format!("key '{key}' is not a frame id"),
        })?;
        let mine: Vec<&SceneGtEntry> = entries.iter().filter(|e| e.obj_id == object).collect();
        match mine[..] {
            [] => {}
            [entry] => {
                poses.insert(id, bop_pose(&path, key, &entry.cam_r_m2c, &entry.cam_t_m2c)?);
            }
            _ => {
                return Err(PerceptionError::BadInput {
                    path,
                    message: format!(
                        "frame {key} has {} instances of object {object}: the tool must be one object",
                        mine.len()
                    ),
                });
            }
        }
    }
    Ok(Some((object, poses)))
}

/// Imports the image folder `dir` (colour only) into the episode `out`.
pub fn import_image_folder(dir: &Path, settings: &ImportSettings, out: &Path) -> Result<Imported, PerceptionError> {
    check_fps(settings.fps)?;
    let files = image_files(dir)?;
    let Some(first) = files.first() else {
        return Err(PerceptionError::BadInput {
            path: dir.to_owned(),
            message: "no PNG or JPEG images".into(),
        });
    };
    let pinhole = settings.intrinsics.ok_or_else(|| PerceptionError::BadInput {
        path: dir.to_owned(),
        message: "a folder of images carries no calibration: give --intrinsics fx,fy,cx,cy or a JSON file".into(),
    })?;
    let (_, _, size) = read_image(first)?;
    let intrinsics = pinhole.with_size(size.0, size.1);
    check_intrinsics(dir, &intrinsics)?;
    let writer = start_episode(out, settings, dir, intrinsics)?;
    let mut names = Vec::with_capacity(files.len());
    for (i, path) in files.iter().enumerate() {
        let (data, format, frame_size) = read_image(path)?;
        if frame_size != size {
            return Err(PerceptionError::BadInput {
                path: path.clone(),
                message: format!(
                    "is {}×{}, the first image {} is {}×{}",
                    frame_size.0,
                    frame_size.1,
                    first.display(),
                    size.0,
                    size.1
                ),
            });
        }
        writer.write(Record::Image {
            t: i as f64 / settings.fps,
            camera: CAMERA.into(),
            format,
            data,
        })?;
        names.push(
            path.file_stem()
                .map(|s| s.to_string_lossy().into_owned())
                .unwrap_or_default(),
        );
    }
    writer.finish()?;
    Ok(Imported::colour_only(out, names))
}

/// Imports a video file (see the module docs) into the episode `out`.
pub fn import_video(path: &Path, settings: &ImportSettings, out: &Path) -> Result<Imported, PerceptionError> {
    use ffmpeg_sidecar::command::{FfmpegCommand, ffmpeg_is_installed};
    use ffmpeg_sidecar::event::{FfmpegEvent, LogLevel};
    let bad = |message: String| PerceptionError::BadInput {
        path: path.to_owned(),
        message,
    };
    if !path.is_file() {
        return Err(bad("no such video file".into()));
    }
    let pinhole = settings
        .intrinsics
        .ok_or_else(|| bad("a video carries no calibration: give --intrinsics fx,fy,cx,cy or a JSON file".into()))?;
    if !ffmpeg_is_installed() {
        return Err(bad(
            "reading video needs the ffmpeg program on the PATH (scripts/setup.sh installs Debian's ffmpeg)".into(),
        ));
    }
    let mut child = FfmpegCommand::new()
        .hide_banner()
        .input(path.as_os_str())
        .rawvideo()
        .spawn()
        .map_err(|source| PerceptionError::Io {
            path: path.to_owned(),
            source,
        })?;
    let events = child.iter().map_err(|e| bad(format!("ffmpeg: {e}")))?;
    let mut writer: Option<(EpisodeWriter, (u32, u32))> = None;
    let mut names = Vec::new();
    let mut errors = Vec::new();
    let mut failure: Option<PerceptionError> = None;
    for event in events {
        match event {
            FfmpegEvent::OutputFrame(frame) => {
                let size = (frame.width, frame.height);
                if writer.is_none() {
                    let intrinsics = pinhole.with_size(size.0, size.1);
                    if let Err(e) = check_intrinsics(path, &intrinsics) {
                        failure = Some(e);
                        break;
                    }
                    match start_episode(out, settings, path, intrinsics) {
                        Ok(w) => writer = Some((w, size)),
                        Err(e) => {
                            failure = Some(e);
                            break;
                        }
                    }
                }
                let Some((episode, first)) = writer.as_ref() else { break };
                if size != *first {
                    failure = Some(bad(format!(
                        "frame {} is {}×{}, the first {}×{}",
                        names.len(),
                        size.0,
                        size.1,
                        first.0,
                        first.1
                    )));
                    break;
                }
                let Some(image) = image::RgbImage::from_raw(frame.width, frame.height, frame.data) else {
                    failure = Some(bad(format!("frame {}: short raw frame from ffmpeg", names.len())));
                    break;
                };
                let mut data = Vec::new();
                if let Err(e) = image::codecs::jpeg::JpegEncoder::new_with_quality(&mut data, 95).encode_image(&image) {
                    failure = Some(bad(format!("frame {}: {e}", names.len())));
                    break;
                }
                let record = Record::Image {
                    t: f64::from(frame.timestamp).max(0.0),
                    camera: CAMERA.into(),
                    format: ImageFormat::Jpeg,
                    data,
                };
                if let Err(e) = episode.write(record) {
                    failure = Some(e.into());
                    break;
                }
                names.push(format!("{:06}", names.len()));
            }
            FfmpegEvent::Log(LogLevel::Error | LogLevel::Fatal, message) | FfmpegEvent::Error(message) => {
                errors.push(message)
            }
            _ => {}
        }
    }
    if failure.is_some() {
        let _ = child.kill();
    }
    let _ = child.wait();
    if let Some(e) = failure {
        return Err(e);
    }
    let Some((episode, _)) = writer else {
        let why = if errors.is_empty() {
            "no video frames".to_string()
        } else {
            format!("no video frames: ffmpeg says {}", errors.join("; "))
        };
        return Err(bad(why));
    };
    episode.finish()?;
    Ok(Imported::colour_only(out, names))
}
