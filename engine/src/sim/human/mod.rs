//! Synthetic human demonstration clips, the Stage-1 corpus of P2P-T: a tool used by a human
//! hand (no robot) on a table, filmed by a static (allocentric) or head-mounted (egocentric)
//! RGB-D camera, written as episodes with the tool's ground-truth pose kept on its own channel.
//!
//! - [`generate_clip`] scripts one clip from a seed: a plausible use motion of the tool
//!   ([`Motion`]), the [`HandModel`] holding it by its grasp frame, a few props that give the
//!   motion its context (a bowl to scoop from, a nail to strike, a board to slice on), randomized
//!   lighting, background and table, and the camera path. Frames are rendered on demand
//!   ([`HumanClip::render_frame`]), so a clip holds poses, not images.
//! - [`write_clip`] renders and writes it as `human_<category>_<seed:08>.mcap`: per frame the
//!   camera pose on `/tf` (`world` → `camera_main`), the colour image, the depth image and the
//!   ground-truth tool pose on `/tool/pose_ground_truth` only (never on `/tool/pose`, so that
//!   the perception pipeline, which must estimate the pose itself, cannot read it).
//! - [`generate_corpus`] makes `N` clips with the category mix of the paper's corpus
//!   ([`CorpusMix::paper`], `assets/configs/human_corpus.toml`), in parallel over clips.
//!
//! Everything is a function of the seed: the same seed gives a byte-identical file
//! (`start_unix_ns = 0`, chunks closed on record time).
//!
//! # World
//! The table top is the plane z = 0 of the world frame, +z up. The person sits or stands at −y,
//! facing +y, and works with the right hand around the origin; their elbow is behind and to the
//! right of the hand, which is where the forearm of the [`HandModel`] points.

use std::collections::BTreeMap;
use std::f64::consts::{FRAC_PI_2, TAU};
use std::fmt;
use std::path::{Path, PathBuf};
use std::str::FromStr;
use std::sync::atomic::{AtomicBool, Ordering};

use nalgebra::{Point3, Vector3};
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;
use rayon::prelude::*;
use serde::{Deserialize, Serialize};

use super::depth_noise::StereoDepthNoise;
use super::hand::{HandError, HandModel, HandPosture, skin_tone};
use crate::episode::{
    EpisodeError, EpisodeMeta, EpisodeWriter, ImageFormat, Intrinsics, Record, Source, WriterOptions,
};
use crate::mesh::MeshError;
use crate::pose::Pose;
use crate::progress::Progress;
use crate::render::{Camera, Frame, Light, ObjectId, RenderError, Renderer, Scene};
use crate::tool::{ToolCategory, ToolLibrary};

mod motions;
mod scene;

pub use motions::Motion;
use motions::{Curve, Setup, elbow_offset, grip, hand_shift, max_hand_roll, script, uniform};
use scene::{SceneError, add_table, allocentric_camera, egocentric_cameras, hsv, material_colour};

/// Name of the clips' camera (topics `/camera/main/...`).
pub const CAMERA: &str = "main";
/// Frame id of the camera's optical frame on `/tf` (the Rerun logger maps `camera_<name>` to
/// the camera `<name>`).
pub const CAMERA_FRAME: &str = "camera_main";
/// Frame id of the world (the table frame).
pub const WORLD_FRAME: &str = "world";
/// Instance id of the tool in rendered masks.
pub const TOOL_INSTANCE: u16 = 1;
/// Instance id of the hand and forearm.
pub const HAND_INSTANCE: u16 = 2;
/// Instance id of the first prop; the others follow. The table is background (0).
pub const FIRST_PROP_INSTANCE: u16 = 3;
/// The category mix file, relative to the workspace root (embedded at build time).
pub const CORPUS_MIX_FILE: &str = "assets/configs/human_corpus.toml";

const CORPUS_MIX_TOML: &str = include_str!("../../../../assets/configs/human_corpus.toml");

/// A clip, for error messages: its category and seed.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct ClipId {
    /// The tool category.
    pub category: ToolCategory,
    /// The clip's seed.
    pub seed: u64,
}

impl ClipId {
    /// The file [`write_clip`] writes: `human_<category>_<seed:08>.mcap`.
    pub fn file_name(&self) -> String {
        format!("human_{}_{:08}.mcap", self.category, self.seed)
    }
}

impl fmt::Display for ClipId {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        write!(f, "{} clip with seed {}", self.category, self.seed)
    }
}

/// Errors generating or writing human clips; each names the field, file or clip concerned.
#[derive(Debug, thiserror::Error)]
pub enum HumanError {
    /// A [`HumanClipConfig`] field is out of range.
    #[error("human clip config: {field} = {value} ({reason})")]
    Config {
        /// The field (`"width"`, `"duration_s"`, …).
        field: &'static str,
        /// Its value, as written.
        value: String,
        /// What was expected.
        reason: &'static str,
    },
    /// A corpus mix table is malformed.
    #[error("corpus mix {origin}: {reason}")]
    Mix {
        /// The file (or text) it came from.
        origin: String,
        /// What is wrong.
        reason: String,
    },
    /// The tool library has no tool of the category.
    #[error("the tool library has no {category} tool")]
    MissingTool {
        /// The category asked for.
        category: ToolCategory,
    },
    /// The hand could not be built for the clip's tool.
    #[error("{clip}: {source}")]
    Hand {
        /// The clip.
        clip: ClipId,
        /// What the hand model said.
        source: HandError,
    },
    /// A prop's or the table's mesh could not be generated.
    #[error("{clip}: mesh of '{part}': {source}")]
    Mesh {
        /// The clip.
        clip: ClipId,
        /// The prop (`"bowl"`, `"table"`, …).
        part: &'static str,
        /// What the mesh generator said.
        source: MeshError,
    },
    /// A frame could not be encoded as JPEG.
    #[error("{clip}: JPEG encoding: {source}")]
    Image {
        /// The clip.
        clip: ClipId,
        /// What the encoder said.
        source: image::ImageError,
    },
    /// The scene or camera could not be rendered.
    #[error("{clip}: {source}")]
    Render {
        /// The clip.
        clip: ClipId,
        /// What the renderer said.
        source: RenderError,
    },
    /// A frame index past the clip's end.
    #[error("{clip}: no frame {index} (the clip has {count})")]
    NoFrame {
        /// The clip.
        clip: ClipId,
        /// The index asked for.
        index: usize,
        /// How many frames the clip has.
        count: usize,
    },
    /// The output file exists already; clips never overwrite.
    #[error("{} already exists; not overwriting it", path.display())]
    Exists {
        /// The file.
        path: PathBuf,
    },
    /// A folder or file could not be created or read.
    #[error("{}: {source}", path.display())]
    Io {
        /// The folder or file.
        path: PathBuf,
        /// The operating system's error.
        source: std::io::Error,
    },
    /// The episode could not be written (the error names the file).
    #[error(transparent)]
    Episode(#[from] EpisodeError),
}

/// Which kind of camera films a clip.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum ViewKind {
    /// A static camera on a tripod looking at the work area.
    Allocentric,
    /// A head-mounted camera above and behind the hand, following it with a lag and bobbing.
    Egocentric,
}

/// Settings of generated clips.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct HumanClipConfig {
    /// Image width (px, 16–4096); the camera is a RealSense D435 scaled to it.
    pub width: u32,
    /// Image height (px, 16–4096).
    pub height: u32,
    /// Frame rate (Hz, up to 240).
    pub fps: f64,
    /// Shortest and longest clip (s); each clip's duration is drawn uniformly in between.
    pub duration_s: [f64; 2],
    /// Fraction of clips filmed by the egocentric (moving) camera, 0–1; the rest are allocentric.
    pub egocentric_fraction: f64,
    /// Nearest and farthest allocentric camera from the work area (m); a camera is moved back
    /// further when the tool's motion would not fit in its view.
    pub camera_distance_m: [f64; 2],
    /// A stereo depth camera's errors on the depth images (`None`: the renderer's exact depth,
    /// in millimetres). The noise of clip `seed` is drawn from that seed alone.
    pub depth_noise: Option<StereoDepthNoise>,
}

impl Default for HumanClipConfig {
    /// 320 × 240 at 30 fps, 3–6 s clips, 40 % egocentric, static cameras 0.6–1.2 m away.
    fn default() -> Self {
        Self {
            width: 320,
            height: 240,
            fps: 30.0,
            duration_s: [3.0, 6.0],
            egocentric_fraction: 0.4,
            camera_distance_m: [0.6, 1.2],
            depth_noise: None,
        }
    }
}

impl HumanClipConfig {
    /// Small, short clips for previews and tests: 160 × 120 at 10 fps, 1 s.
    pub fn preview() -> Self {
        Self {
            width: 160,
            height: 120,
            fps: 10.0,
            duration_s: [1.0, 1.0],
            ..Self::default()
        }
    }

    /// The camera intrinsics of the clips.
    pub fn intrinsics(&self) -> Intrinsics {
        Intrinsics::d435(self.width, self.height)
    }

    /// Checks every field; the error names the first one out of range.
    pub fn validate(&self) -> Result<(), HumanError> {
        let bad = |field, value: String, reason| Err(HumanError::Config { field, value, reason });
        for (field, value) in [("width", self.width), ("height", self.height)] {
            if !(16..=4096).contains(&value) {
                return bad(field, value.to_string(), "between 16 and 4096 pixels");
            }
        }
        if !(self.fps.is_finite() && self.fps > 0.0 && self.fps <= 240.0) {
            return bad("fps", self.fps.to_string(), "positive, at most 240 Hz");
        }
        let [d0, d1] = self.duration_s;
        if !(d0.is_finite() && d1.is_finite() && d0 > 0.0 && d0 <= d1 && d1 <= 120.0) {
            return bad(
                "duration_s",
                format!("{:?}", self.duration_s),
                "0 < shortest ≤ longest ≤ 120 s",
            );
        }
        if !(0.0..=1.0).contains(&self.egocentric_fraction) {
            return bad(
                "egocentric_fraction",
                self.egocentric_fraction.to_string(),
                "between 0 and 1",
            );
        }
        let [c0, c1] = self.camera_distance_m;
        if !(c0.is_finite() && c1.is_finite() && c0 >= 0.2 && c0 <= c1 && c1 <= 5.0) {
            return bad(
                "camera_distance_m",
                format!("{:?}", self.camera_distance_m),
                "0.2 ≤ nearest ≤ farthest ≤ 5 m",
            );
        }
        if let Some(noise) = &self.depth_noise {
            noise.validate().map_err(|e| HumanError::Config {
                field: e.field,
                value: e.value,
                reason: e.reason,
            })?;
        }
        Ok(())
    }
}

/// How many clips of each tool category a corpus has: the long tail of the paper's 3,094 clips
/// (see `assets/configs/human_corpus.toml`), or a user's table in the same format.
#[derive(Debug, Clone, PartialEq, Eq, Serialize)]
pub struct CorpusMix {
    /// Every category in [`ToolCategory::ALL`] order with its count (0 when absent).
    counts: Vec<(ToolCategory, u64)>,
}

/// The TOML layout of a mix file.
#[derive(Debug, Deserialize)]
#[serde(deny_unknown_fields)]
struct MixFile {
    /// Sum of the counts, checked when given.
    total: Option<u64>,
    /// Clips per category name.
    clips: BTreeMap<String, u64>,
}

impl CorpusMix {
    /// The paper's mix: `assets/configs/human_corpus.toml`, embedded in the build (the paper's
    /// published counts, and our assumption for the eight categories its list elides).
    pub fn paper() -> Result<Self, HumanError> {
        Self::from_toml(CORPUS_MIX_TOML, CORPUS_MIX_FILE)
    }

    /// A mix from a TOML file in the layout of `assets/configs/human_corpus.toml`.
    pub fn load(path: impl AsRef<Path>) -> Result<Self, HumanError> {
        let path = path.as_ref();
        let text = std::fs::read_to_string(path).map_err(|source| HumanError::Io {
            path: path.to_owned(),
            source,
        })?;
        Self::from_toml(&text, &path.display().to_string())
    }

    /// A mix from TOML text; `origin` names it in errors. Unknown and repeated categories are
    /// errors; a category left out gets no clips.
    pub fn from_toml(text: &str, origin: &str) -> Result<Self, HumanError> {
        let err = |reason: String| HumanError::Mix {
            origin: origin.to_owned(),
            reason,
        };
        let file: MixFile = toml::from_str(text).map_err(|e| err(e.to_string()))?;
        let mut counts = Vec::with_capacity(file.clips.len());
        for (name, count) in &file.clips {
            let category = ToolCategory::from_str(name).map_err(|e| err(format!("[clips] {e}")))?;
            counts.push((category, *count));
        }
        let mix = Self::from_counts(&counts).map_err(|e| match e {
            HumanError::Mix { reason, .. } => err(reason),
            other => other,
        })?;
        if let Some(total) = file.total
            && total != mix.total()
        {
            return Err(err(format!(
                "total = {total}, but the [clips] counts add up to {}",
                mix.total()
            )));
        }
        Ok(mix)
    }

    /// A mix from counts per category; each category at most once, at least one clip in all.
    pub fn from_counts(counts: &[(ToolCategory, u64)]) -> Result<Self, HumanError> {
        let err = |reason: String| HumanError::Mix {
            origin: "counts".into(),
            reason,
        };
        let mut all: Vec<(ToolCategory, u64)> = ToolCategory::ALL.iter().map(|&c| (c, 0)).collect();
        let mut seen = Vec::new();
        for &(category, count) in counts {
            if seen.contains(&category) {
                return Err(err(format!("{category} is listed twice")));
            }
            seen.push(category);
            if let Some(slot) = all.iter_mut().find(|(c, _)| *c == category) {
                slot.1 = count;
            }
        }
        let mix = Self { counts: all };
        if mix.total() == 0 {
            return Err(err("no clips in any category".into()));
        }
        Ok(mix)
    }

    /// Every category in [`ToolCategory::ALL`] order with its count.
    pub fn counts(&self) -> &[(ToolCategory, u64)] {
        &self.counts
    }

    /// The count of one category.
    pub fn count(&self, category: ToolCategory) -> u64 {
        self.counts.iter().find(|(c, _)| *c == category).map_or(0, |(_, n)| *n)
    }

    /// Total clips of the mix.
    pub fn total(&self) -> u64 {
        self.counts.iter().map(|(_, n)| n).sum()
    }

    /// Splits `clips` over the categories in proportion to the mix, by largest remainder: each
    /// category gets the floor of its exact share, and the clips left over go to the largest
    /// fractional parts (ties to the larger category, then to the earlier one). The result sums
    /// to `clips`, is deterministic, never differs from the exact share by a whole clip, and
    /// keeps the mix's order (a more common category never gets fewer clips); a small `clips`
    /// leaves out the rarest categories. Every category is listed, in [`ToolCategory::ALL`]
    /// order.
    pub fn allocate(&self, clips: usize) -> Vec<(ToolCategory, usize)> {
        let total = u128::from(self.total());
        if total == 0 {
            return self.counts.iter().map(|&(c, _)| (c, 0)).collect();
        }
        let n = clips as u128;
        let mut out: Vec<(ToolCategory, usize)> = Vec::with_capacity(self.counts.len());
        let mut order: Vec<(u128, u64, usize)> = Vec::with_capacity(self.counts.len());
        let mut given = 0u128;
        for (index, &(category, count)) in self.counts.iter().enumerate() {
            let share = n * u128::from(count);
            let floor = share / total;
            given += floor;
            out.push((category, floor as usize));
            order.push((share % total, count, index));
        }
        order.sort_by(|a, b| b.0.cmp(&a.0).then(b.1.cmp(&a.1)).then(a.2.cmp(&b.2)));
        let left = (n - given) as usize;
        for &(_, _, index) in order.iter().take(left) {
            if let Some(slot) = out.get_mut(index) {
                slot.1 += 1;
            }
        }
        out
    }
}

/// The seed of clip `index` of a corpus generated with `corpus_seed`: `corpus_seed · 10⁶ +
/// index`, so that [`generate_clip`] with it reproduces that clip and file names sort by clip.
pub fn clip_seed(corpus_seed: u64, index: usize) -> u64 {
    corpus_seed.wrapping_mul(1_000_000).wrapping_add(index as u64)
}

/// The clips of a corpus in order: category and seed of each, categories in
/// [`ToolCategory::ALL`] order with [`CorpusMix::allocate`]'s counts.
pub fn corpus_plan(mix: &CorpusMix, clips: usize, corpus_seed: u64) -> Vec<(ToolCategory, u64)> {
    mix.allocate(clips)
        .into_iter()
        .flat_map(|(category, count)| std::iter::repeat_n(category, count))
        .enumerate()
        .map(|(index, category)| (category, clip_seed(corpus_seed, index)))
        .collect()
}

/// Every file a corpus of [`corpus_plan`] written into `dir` consists of, for
/// [`crate::outputs::claim`].
pub fn planned_files(mix: &CorpusMix, clips: usize, corpus_seed: u64, dir: &Path) -> Vec<PathBuf> {
    corpus_plan(mix, clips, corpus_seed)
        .into_iter()
        .map(|(category, seed)| dir.join(ClipId { category, seed }.file_name()))
        .collect()
}

/// The language instruction of a category's clips.
pub fn instruction(category: ToolCategory) -> &'static str {
    match category {
        ToolCategory::Spoon => "scoop from the bowl with the spoon",
        ToolCategory::Knife => "slice the cucumber with the knife",
        ToolCategory::Roller => "roll out the dough with the rolling pin",
        ToolCategory::Spatula => "flip the pancake with the spatula",
        ToolCategory::Hammer => "hammer the nail",
        ToolCategory::Brush => "sweep the table with the brush",
        ToolCategory::Cup => "pour from the cup into the bowl",
        ToolCategory::Screwdriver => "turn the screw with the screwdriver",
        ToolCategory::Plate => "lift the plate and tilt it",
        ToolCategory::Glue => "apply glue to the paper",
        ToolCategory::Soap => "rub the soap on the cloth",
        ToolCategory::Fork => "pick up a piece of potato with the fork",
        ToolCategory::Ladle => "ladle soup from the pot into the bowl",
        ToolCategory::Whisk => "whisk the batter in the bowl",
        ToolCategory::Scissors => "cut the paper with the scissors",
        ToolCategory::Wrench => "tighten the bolt with the wrench",
        ToolCategory::Bottle => "pour from the bottle into the glass",
    }
}

/// The task name of a category's clips: the category's name (`hammer`, `cup`, `brush`,
/// `screwdriver`, `knife`, `spoon` for the paper's six tasks).
pub fn task(category: ToolCategory) -> &'static str {
    category.name()
}

/// One frame of a clip: when, where the tool is and where the camera is.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct ClipFrame {
    /// Time from the clip start (s).
    pub t: f64,
    /// The tool's ground-truth pose.
    pub world_from_tool: Pose,
    /// The camera's optical frame (+x right, +y down, +z forward).
    pub world_from_camera: Pose,
}

/// A generated clip: its metadata, per-frame poses and the scene to render its frames from.
pub struct HumanClip {
    id: ClipId,
    meta: EpisodeMeta,
    view: ViewKind,
    intrinsics: Intrinsics,
    frames: Vec<ClipFrame>,
    motion: Motion,
    hand: HandModel,
    tool_from_hand: Pose,
    world_from_hands: Vec<Pose>,
    scene: Scene,
    renderer: Renderer,
    tool_objects: Vec<(ObjectId, Pose)>,
    hand_objects: Vec<ObjectId>,
    props: Vec<(ObjectId, Curve)>,
    depth_noise: Option<StereoDepthNoise>,
}

impl fmt::Debug for HumanClip {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        f.debug_struct("HumanClip")
            .field("id", &self.id)
            .field("view", &self.view)
            .field("frames", &self.frames.len())
            .field("meta", &self.meta)
            .finish()
    }
}

impl HumanClip {
    /// The episode metadata (source human, seed, no wall-clock start).
    pub fn meta(&self) -> &EpisodeMeta {
        &self.meta
    }

    /// The tool category.
    pub fn category(&self) -> ToolCategory {
        self.id.category
    }

    /// The seed it was generated from.
    pub fn seed(&self) -> u64 {
        self.id.seed
    }

    /// Static or head-mounted camera.
    pub fn view(&self) -> ViewKind {
        self.view
    }

    /// The camera intrinsics.
    pub fn intrinsics(&self) -> &Intrinsics {
        &self.intrinsics
    }

    /// The frames, at `k / fps`.
    pub fn frames(&self) -> &[ClipFrame] {
        &self.frames
    }

    /// The tool motion the frames sample.
    pub fn motion(&self) -> &Motion {
        &self.motion
    }

    /// The hand holding the tool.
    pub fn hand(&self) -> &HandModel {
        &self.hand
    }

    /// Where the hand holds the tool: the frame of the hand's meshes, the tool's grasp frame
    /// (shifted along the handle for a few categories: the soap bar held by one end, the
    /// scissors by their loops).
    pub fn tool_from_hand(&self) -> Pose {
        self.tool_from_hand
    }

    /// The hand's pose in frame `index`: `world_from_tool · tool_from_hand`, except for the
    /// rolling pin, whose barrel turns while the hand does not.
    pub fn world_from_hand(&self, index: usize) -> Option<Pose> {
        self.world_from_hands.get(index).copied()
    }

    /// The file [`write_clip`] writes: `human_<category>_<seed:08>.mcap`.
    pub fn file_name(&self) -> String {
        self.id.file_name()
    }

    /// Shows or hides the hand and forearm (to measure how much of the tool it hides).
    pub fn set_hand_visible(&mut self, visible: bool) -> Result<(), HumanError> {
        for &object in &self.hand_objects {
            self.scene
                .object_mut(object)
                .map_err(|source| HumanError::Render { clip: self.id, source })?
                .visible = visible;
        }
        Ok(())
    }

    /// Renders frame `index` (RGB, depth, instance mask: tool [`TOOL_INSTANCE`], hand
    /// [`HAND_INSTANCE`], props from [`FIRST_PROP_INSTANCE`], table and background 0).
    pub fn render_frame(&mut self, index: usize, frame: &mut Frame) -> Result<(), HumanError> {
        let clip_frame = self.place_objects(index)?;
        let camera = Camera::new(self.intrinsics.clone(), clip_frame.world_from_camera);
        let id = self.id;
        self.renderer
            .render(&self.scene, &camera, frame)
            .map_err(|source| HumanError::Render { clip: id, source })
    }

    /// The fewest tool pixels over five frames spread over the clip, seen from
    /// `world_from_camera` at 80 × 60 (depth and mask only).
    fn view_score(&mut self, world_from_camera: Pose) -> Result<usize, HumanError> {
        let id = self.id;
        let camera = Camera::new(Intrinsics::d435(80, 60), world_from_camera);
        let mut frame = Frame::new(80, 60);
        let n = self.frames.len();
        let samples = n.min(5);
        let mut worst = usize::MAX;
        for s in 0..samples {
            let index = if samples > 1 { s * (n - 1) / (samples - 1) } else { 0 };
            self.place_objects(index)?;
            self.renderer
                .render_depth_mask(&self.scene, &camera, &mut frame)
                .map_err(|source| HumanError::Render { clip: id, source })?;
            worst = worst.min(frame.count_instance(TOOL_INSTANCE));
        }
        Ok(if samples == 0 { 0 } else { worst })
    }

    /// Moves the tool, hand and props to frame `index`.
    fn place_objects(&mut self, index: usize) -> Result<ClipFrame, HumanError> {
        let id = self.id;
        let render_err = |source| HumanError::Render { clip: id, source };
        let Some(&clip_frame) = self.frames.get(index) else {
            return Err(HumanError::NoFrame {
                clip: id,
                index,
                count: self.frames.len(),
            });
        };
        let world_from_tool = clip_frame.world_from_tool;
        for &(object, tool_from_part) in &self.tool_objects {
            self.scene
                .set_pose(object, world_from_tool * tool_from_part)
                .map_err(render_err)?;
        }
        let world_from_hand = self
            .world_from_hands
            .get(index)
            .copied()
            .unwrap_or(world_from_tool * self.tool_from_hand);
        for &object in &self.hand_objects {
            self.scene.set_pose(object, world_from_hand).map_err(render_err)?;
        }
        for (object, curve) in &self.props {
            self.scene.set_pose(*object, curve(clip_frame.t)).map_err(render_err)?;
        }
        Ok(clip_frame)
    }
}

/// Generates one clip of `category` from `seed` (see the module docs). The library must hold a
/// tool of the category; its first is used.
pub fn generate_clip(
    library: &ToolLibrary,
    category: ToolCategory,
    seed: u64,
    config: &HumanClipConfig,
) -> Result<HumanClip, HumanError> {
    config.validate()?;
    let tool = library.get(category).ok_or(HumanError::MissingTool { category })?;
    let id = ClipId { category, seed };
    let mesh_err = |(part, source): (&'static str, MeshError)| HumanError::Mesh { clip: id, part, source };
    let mut rng = ChaCha8Rng::seed_from_u64(seed);

    let [d0, d1] = config.duration_s;
    let duration = uniform(&mut rng, d0, d1);
    let frame_count = ((duration * config.fps).round() as usize).max(1);
    let setup = Setup {
        tool,
        duration,
        work: Vector3::new(uniform(&mut rng, -0.05, 0.05), uniform(&mut rng, -0.02, 0.06), 0.0),
        heading: FRAC_PI_2 + uniform(&mut rng, -0.2, 0.2),
    };
    let script = script(category, &setup, &mut rng).map_err(mesh_err)?;
    let motion = Motion {
        duration_s: duration,
        world_from_tool: script.tool.clone(),
    };
    let hand_anchor = script.hand_anchor.clone().unwrap_or_else(|| script.tool.clone());
    let times: Vec<f64> = (0..frame_count).map(|k| k as f64 / config.fps).collect();
    let world_from_tool: Vec<Pose> = times.iter().map(|&t| motion.world_from_tool(t)).collect();
    let world_from_anchor: Vec<Pose> = times.iter().map(|&t| hand_anchor(t)).collect();

    // The hand, its forearm pointing at the elbow on average over the clip.
    let elbow_in_world = setup.work
        + elbow_offset(category)
        + Vector3::new(
            uniform(&mut rng, -0.04, 0.04),
            uniform(&mut rng, -0.04, 0.04),
            uniform(&mut rng, -0.03, 0.05),
        );
    let tool_from_grasp = tool.tool_from_grasp;
    let mut elbow_in_grasp = Vector3::zeros();
    for world_from_anchor in &world_from_anchor {
        let world_from_grasp = world_from_anchor * &tool_from_grasp;
        let towards = elbow_in_world - world_from_grasp.translation();
        if let Some(dir) = towards.try_normalize(1e-9) {
            elbow_in_grasp += world_from_grasp.inverse().transform_vector(&dir);
        }
    }
    let mut posture = HandPosture::towards(&elbow_in_grasp, max_hand_roll(category), uniform(&mut rng, 0.9, 1.1));
    let tool_from_hand = tool_from_grasp * Pose::from_translation(hand_shift(category), 0.0, 0.0);
    // The upper arm, from the elbow towards the shoulder (above and behind the elbow).
    let shoulder_in_world = elbow_in_world + Vector3::new(-0.03, -0.10, 0.28);
    let elbow_in_hand = HandModel::with_grip(grip(category, tool), posture)
        .map_err(|source| HumanError::Hand { clip: id, source })?
        .elbow_in_grasp();
    let mut shoulder_in_hand = Vector3::zeros();
    for world_from_anchor in &world_from_anchor {
        let world_from_hand = world_from_anchor * &tool_from_hand;
        let elbow = world_from_hand.transform_point(&elbow_in_hand).coords;
        if let Some(dir) = (shoulder_in_world - elbow).try_normalize(1e-9) {
            shoulder_in_hand += world_from_hand.inverse().transform_vector(&dir);
        }
    }
    if script.upper_arm {
        posture.upper_arm_direction = shoulder_in_hand.try_normalize(1e-9);
    }
    let hand =
        HandModel::with_grip(grip(category, tool), posture).map_err(|source| HumanError::Hand { clip: id, source })?;
    let skin = skin_tone(rng.random::<f64>());
    let sleeve_colour = hsv(
        rng.random::<f64>(),
        uniform(&mut rng, 0.1, 0.7),
        uniform(&mut rng, 0.2, 0.9),
    );

    // Appearance: light, background, table.
    let (light_azimuth, light_elevation) = (uniform(&mut rng, 0.0, TAU), uniform(&mut rng, 0.6, 1.5));
    let light = Light {
        direction_in_world: Vector3::new(
            light_elevation.cos() * light_azimuth.cos(),
            light_elevation.cos() * light_azimuth.sin(),
            light_elevation.sin(),
        ),
        ambient: uniform(&mut rng, 0.2, 0.45) as f32,
        diffuse: uniform(&mut rng, 0.45, 0.8) as f32,
    };
    let background = hsv(
        rng.random::<f64>(),
        uniform(&mut rng, 0.05, 0.35),
        uniform(&mut rng, 0.35, 0.9),
    );

    // The camera path.
    let intrinsics = config.intrinsics();
    let view = if rng.random::<f64>() < config.egocentric_fraction {
        ViewKind::Egocentric
    } else {
        ViewKind::Allocentric
    };
    let centre_in_tool = tool.mesh.bounds().map_or(Point3::origin(), |b| b.center());
    let tool_centres: Vec<Vector3<f64>> = world_from_tool
        .iter()
        .map(|p| p.transform_point(&centre_in_tool).coords)
        .collect();
    let camera_err = |source| HumanError::Render { clip: id, source };
    // Egocentric: the head's path. Allocentric: candidate tripods, the best chosen below.
    let (cameras, candidates) = match view {
        ViewKind::Egocentric => (
            egocentric_cameras(&tool_centres, &times, &mut rng).map_err(camera_err)?,
            Vec::new(),
        ),
        ViewKind::Allocentric => {
            let candidates = (0..ALLOCENTRIC_CANDIDATES)
                .map(|_| allocentric_camera(&tool_centres, tool.diameter(), &intrinsics, config, &mut rng))
                .collect::<Result<Vec<_>, _>>()
                .map_err(camera_err)?;
            (vec![Pose::identity(); times.len()], candidates)
        }
    };

    // The scene.
    let render_err = |source| HumanError::Render { clip: id, source };
    let mut scene = Scene::new();
    let centre = tool_centres.first().copied().unwrap_or_else(Vector3::zeros);
    add_table(&mut scene, &centre, &mut rng).map_err(|e| match e {
        SceneError::Mesh(source) => HumanError::Mesh {
            clip: id,
            part: "table",
            source,
        },
        SceneError::Render(source) => HumanError::Render { clip: id, source },
    })?;
    let first_pose = world_from_tool.first().copied().unwrap_or_default();
    let mut tool_objects = Vec::new();
    let tinted = rng.random::<f64>();
    if tool.parts.is_empty() {
        let object = scene
            .add(&tool.mesh, first_pose, TOOL_INSTANCE, [170, 170, 170])
            .map_err(render_err)?;
        tool_objects.push((object, Pose::identity()));
    }
    for part in &tool.parts {
        let colour = material_colour(&part.material.name, tinted, &mut rng);
        let object = scene
            .add(&part.mesh, first_pose * part.tool_from_part, TOOL_INSTANCE, colour)
            .map_err(render_err)?;
        tool_objects.push((object, part.tool_from_part));
    }
    let world_from_hand = world_from_anchor.first().copied().unwrap_or_default() * tool_from_hand;
    let hand_objects = vec![
        scene
            .add(hand.mesh(), world_from_hand, HAND_INSTANCE, skin)
            .map_err(render_err)?,
        scene
            .add(hand.sleeve(), world_from_hand, HAND_INSTANCE, sleeve_colour)
            .map_err(render_err)?,
    ];
    let mut props = Vec::new();
    for (k, prop) in script.props.into_iter().enumerate() {
        let instance = FIRST_PROP_INSTANCE.saturating_add(k as u16);
        let object = scene
            .add(&prop.mesh, (prop.pose)(0.0), instance, prop.colour)
            .map_err(render_err)?;
        props.push((object, prop.pose));
    }
    let mut renderer = Renderer::new();
    renderer.light = light;
    renderer.background = background;

    let frames = times
        .iter()
        .zip(&world_from_tool)
        .zip(&cameras)
        .map(|((&t, &world_from_tool), &world_from_camera)| ClipFrame {
            t,
            world_from_tool,
            world_from_camera,
        })
        .collect();
    let world_from_hands = world_from_anchor.iter().map(|p| p * &tool_from_hand).collect();
    let mut meta = EpisodeMeta::new(
        task(category),
        category,
        instruction(category),
        Source::Human,
        config.fps,
    );
    meta.seed = Some(seed);
    meta.start_unix_ns = 0;
    let mut clip = HumanClip {
        id,
        meta,
        view,
        intrinsics,
        frames,
        motion,
        hand,
        tool_from_hand,
        world_from_hands,
        scene,
        renderer,
        tool_objects,
        hand_objects,
        props,
        depth_noise: config.depth_noise.clone(),
    };
    // The tripod that sees the most of the tool in its worst sampled frame: a camera that the
    // hand or arm would hide the tool from is one a person filming would move.
    let mut best: Option<(usize, Pose)> = None;
    for candidate in candidates {
        let score = clip.view_score(candidate)?;
        if best.is_none_or(|(s, _)| score > s) {
            best = Some((score, candidate));
        }
    }
    if let Some((_, world_from_camera)) = best {
        for frame in &mut clip.frames {
            frame.world_from_camera = world_from_camera;
        }
    }
    Ok(clip)
}

/// Mixed into a clip's seed for its depth noise's random stream.
const DEPTH_NOISE_STREAM: u64 = 0xD435_D435_D435_D435;

/// Candidate static cameras drawn per allocentric clip.
const ALLOCENTRIC_CANDIDATES: usize = 4;

/// Renders `clip` and writes it to `dir/<clip.file_name()>` (the folder is created): the
/// calibration at t = 0, then per frame the camera transform (`world` → `camera_main`), the
/// JPEG image (quality [`JPEG_QUALITY`]), the depth (mm) and the ground-truth tool pose on
/// `/tool/pose_ground_truth`. An existing file is an error, never overwritten; a file left
/// half-written by an error is removed.
pub fn write_clip(clip: &mut HumanClip, dir: &Path) -> Result<PathBuf, HumanError> {
    std::fs::create_dir_all(dir).map_err(|source| HumanError::Io {
        path: dir.to_owned(),
        source,
    })?;
    let path = dir.join(clip.file_name());
    if path.exists() {
        return Err(HumanError::Exists { path });
    }
    let writer = EpisodeWriter::create(&path, &clip.meta, WriterOptions::deterministic()).map_err(|e| match e {
        EpisodeError::Io { source, path } if source.kind() == std::io::ErrorKind::AlreadyExists => {
            HumanError::Exists { path }
        }
        other => HumanError::Episode(other),
    })?;
    let result = write_frames(clip, &writer).and_then(|()| writer.finish().map_err(HumanError::Episode));
    if let Err(error) = result {
        if let Err(remove) = std::fs::remove_file(&path) {
            tracing::warn!(path = %path.display(), %remove, "could not remove the half-written clip");
        }
        return Err(error);
    }
    Ok(path)
}

fn write_frames(clip: &mut HumanClip, writer: &EpisodeWriter) -> Result<(), HumanError> {
    let (width, height) = (clip.intrinsics.width, clip.intrinsics.height);
    writer.write(Record::Calibration {
        t: 0.0,
        camera: CAMERA.into(),
        intrinsics: clip.intrinsics.clone(),
    })?;
    let mut frame = Frame::new(width, height);
    // The sensor noise's own stream: the clip's geometry does not change with it.
    let mut noise_rng = ChaCha8Rng::seed_from_u64(clip.id.seed ^ DEPTH_NOISE_STREAM);
    for index in 0..clip.frames.len() {
        clip.render_frame(index, &mut frame)?;
        let mut millimetres = frame.depth_millimetres();
        if let Some(noise) = &clip.depth_noise {
            noise.apply(
                &mut millimetres,
                width as usize,
                height as usize,
                clip.intrinsics.fx,
                &mut noise_rng,
            );
        }
        let Some(&ClipFrame {
            t,
            world_from_tool,
            world_from_camera,
        }) = clip.frames.get(index)
        else {
            break;
        };
        writer.write(Record::Transform {
            t,
            parent: WORLD_FRAME.into(),
            child: CAMERA_FRAME.into(),
            parent_from_child: world_from_camera,
        })?;
        writer.write(Record::Image {
            t,
            camera: CAMERA.into(),
            format: ImageFormat::Jpeg,
            data: frame
                .encode_jpeg(JPEG_QUALITY)
                .map_err(|source| HumanError::Image { clip: clip.id, source })?,
        })?;
        writer.write(Record::Depth {
            t,
            camera: CAMERA.into(),
            width,
            height,
            millimetres,
        })?;
        writer.write(Record::ToolPose {
            t,
            frame: WORLD_FRAME.into(),
            frame_from_tool: world_from_tool,
            ground_truth: true,
        })?;
    }
    Ok(())
}

/// What [`generate_corpus`] made.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct CorpusReport {
    /// The episode files, in clip order.
    pub files: Vec<PathBuf>,
    /// Clips per category, every category in [`ToolCategory::ALL`] order.
    pub per_category: Vec<(ToolCategory, usize)>,
    /// Clips filmed by the egocentric camera.
    pub egocentric: usize,
    /// Frames over all clips.
    pub frames: usize,
    /// Footage over all clips (s).
    pub seconds: f64,
    /// Bytes written.
    pub bytes: u64,
}

/// Generates `clips` clips with the paper's category mix into `dir` (see
/// [`generate_corpus_with`]).
pub fn generate_corpus(
    library: &ToolLibrary,
    clips: usize,
    seed: u64,
    config: &HumanClipConfig,
    dir: &Path,
    progress: &dyn Progress,
) -> Result<CorpusReport, HumanError> {
    generate_corpus_with(library, &CorpusMix::paper()?, clips, seed, config, dir, progress)
}

/// Generates the clips of [`corpus_plan`] into `dir`, in parallel over clips on rayon's pool
/// (each clip is a function of its seed alone, so the files do not depend on the number of
/// threads), reporting one unit of progress per clip. An error stops the clips not yet started;
/// the first error in clip order is returned, and the clips written before it stay.
pub fn generate_corpus_with(
    library: &ToolLibrary,
    mix: &CorpusMix,
    clips: usize,
    seed: u64,
    config: &HumanClipConfig,
    dir: &Path,
    progress: &dyn Progress,
) -> Result<CorpusReport, HumanError> {
    config.validate()?;
    std::fs::create_dir_all(dir).map_err(|source| HumanError::Io {
        path: dir.to_owned(),
        source,
    })?;
    let plan = corpus_plan(mix, clips, seed);
    progress.begin("human clips", plan.len() as u64);
    let failed = AtomicBool::new(false);
    let one = |category: ToolCategory, clip_seed: u64| -> Result<ClipSummary, HumanError> {
        let mut clip = generate_clip(library, category, clip_seed, config)?;
        let path = write_clip(&mut clip, dir)?;
        let bytes = std::fs::metadata(&path)
            .map_err(|source| HumanError::Io {
                path: path.clone(),
                source,
            })?
            .len();
        Ok(ClipSummary {
            path,
            egocentric: clip.view == ViewKind::Egocentric,
            frames: clip.frames.len(),
            seconds: clip.frames.len() as f64 / config.fps,
            bytes,
        })
    };
    // After a failure the clips not yet started are skipped (None).
    let mut results: Vec<(usize, Option<Result<ClipSummary, HumanError>>)> = plan
        .par_iter()
        .enumerate()
        .map(|(index, &(category, clip_seed))| {
            if failed.load(Ordering::Relaxed) {
                return (index, None);
            }
            let result = one(category, clip_seed);
            if result.is_err() {
                failed.store(true, Ordering::Relaxed);
            }
            progress.advance(1);
            (index, Some(result))
        })
        .collect();
    progress.end();
    results.sort_by_key(|(index, _)| *index);
    let mut report = CorpusReport {
        files: Vec::with_capacity(results.len()),
        per_category: mix.allocate(clips),
        egocentric: 0,
        frames: 0,
        seconds: 0.0,
        bytes: 0,
    };
    for (_, result) in results {
        let Some(result) = result else { continue };
        let summary = result?;
        report.egocentric += usize::from(summary.egocentric);
        report.frames += summary.frames;
        report.seconds += summary.seconds;
        report.bytes += summary.bytes;
        report.files.push(summary.path);
    }
    Ok(report)
}

struct ClipSummary {
    path: PathBuf,
    egocentric: bool,
    frames: usize,
    seconds: f64,
    bytes: u64,
}

// ---------------------------------------------------------------------------------------------
// Encoding.

/// JPEG quality of the colour images.
pub const JPEG_QUALITY: u8 = 90;
