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
use std::f64::consts::{FRAC_PI_2, PI, TAU};
use std::fmt;
use std::path::{Path, PathBuf};
use std::str::FromStr;
use std::sync::Arc;
use std::sync::atomic::{AtomicBool, Ordering};

use nalgebra::{Matrix3, Point3, Rotation3, Unit, UnitQuaternion, Vector3};
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;
use rayon::prelude::*;
use serde::{Deserialize, Serialize};

use super::hand::{HandError, HandGrip, HandModel, HandPosture, skin_tone};
use crate::episode::{
    EpisodeError, EpisodeMeta, EpisodeWriter, ImageFormat, Intrinsics, Record, Source, WriterOptions,
};
use crate::mesh::{MeshError, TriMesh, primitives};
use crate::pose::Pose;
use crate::progress::Progress;
use crate::render::{Camera, Frame, Light, ObjectId, RenderError, Renderer, Scene};
use crate::tool::{Tool, ToolCategory, ToolLibrary};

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

const CORPUS_MIX_TOML: &str = include_str!("../../../assets/configs/human_corpus.toml");

/// A clip, for error messages: its category and seed.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct ClipId {
    /// The tool category.
    pub category: ToolCategory,
    /// The clip's seed.
    pub seed: u64,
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

/// A pose as a function of time.
type Curve = Arc<dyn Fn(f64) -> Pose + Send + Sync>;

/// A scripted tool motion: `world_from_tool` as a smooth (C¹) function of time over the clip.
#[derive(Clone)]
pub struct Motion {
    duration_s: f64,
    world_from_tool: Curve,
}

impl fmt::Debug for Motion {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        f.debug_struct("Motion").field("duration_s", &self.duration_s).finish()
    }
}

impl Motion {
    /// Length of the motion (s).
    pub fn duration_s(&self) -> f64 {
        self.duration_s
    }

    /// The tool pose at time `t` (s from the clip start; defined for any `t`, held outside the
    /// clip).
    pub fn world_from_tool(&self, t: f64) -> Pose {
        (self.world_from_tool)(t)
    }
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
        format!("human_{}_{:08}.mcap", self.id.category, self.id.seed)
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
    for index in 0..clip.frames.len() {
        clip.render_frame(index, &mut frame)?;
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
            data: encode_jpeg(width, height, frame.rgb_bytes())
                .map_err(|source| HumanError::Image { clip: clip.id, source })?,
        })?;
        writer.write(Record::Depth {
            t,
            camera: CAMERA.into(),
            width,
            height,
            millimetres: frame.depth().iter().map(|&d| depth_mm(d)).collect(),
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

/// Depth in metres (0 = none) to millimetres (0 = none), saturating at 65.535 m.
fn depth_mm(metres: f32) -> u16 {
    if metres.is_finite() && metres > 0.0 {
        (metres * 1000.0).round().clamp(1.0, 65535.0) as u16
    } else {
        0
    }
}

/// JPEG quality of the colour images.
pub const JPEG_QUALITY: u8 = 90;

/// A JPEG of 8-bit RGB pixels at [`JPEG_QUALITY`].
fn encode_jpeg(width: u32, height: u32, rgb: &[u8]) -> Result<Vec<u8>, image::ImageError> {
    let mut out = Vec::with_capacity(rgb.len() / 8);
    image::codecs::jpeg::JpegEncoder::new_with_quality(&mut out, JPEG_QUALITY).encode(
        rgb,
        width,
        height,
        image::ExtendedColorType::Rgb8,
    )?;
    Ok(out)
}

// ---------------------------------------------------------------------------------------------
// Appearance.

/// A colour from hue, saturation and value in `[0, 1]`.
fn hsv(hue: f64, saturation: f64, value: f64) -> [u8; 3] {
    let h = (hue.rem_euclid(1.0)) * 6.0;
    let c = value * saturation;
    let x = c * (1.0 - ((h % 2.0) - 1.0).abs());
    let (r, g, b) = match h as u32 {
        0 => (c, x, 0.0),
        1 => (x, c, 0.0),
        2 => (0.0, c, x),
        3 => (0.0, x, c),
        4 => (x, 0.0, c),
        _ => (c, 0.0, x),
    };
    let m = value - c;
    [r, g, b].map(|v| ((v + m).clamp(0.0, 1.0) * 255.0).round() as u8)
}

/// `colour` with each channel scaled by `factor`.
fn shade(colour: [u8; 3], factor: f64) -> [u8; 3] {
    colour.map(|v| (f64::from(v) * factor).round().clamp(0.0, 255.0) as u8)
}

fn mix_colour(a: [u8; 3], b: [u8; 3], s: f64) -> [u8; 3] {
    std::array::from_fn(|k| (f64::from(a[k]) * (1.0 - s) + f64::from(b[k]) * s).round() as u8)
}

/// A plausible colour for a tool part of `material`; `tint` picks the plastic colour, shared by
/// the parts of one tool.
fn material_colour(material: &str, tint: f64, rng: &mut ChaCha8Rng) -> [u8; 3] {
    const PLASTICS: [[u8; 3]; 8] = [
        [35, 35, 38],
        [200, 40, 35],
        [40, 75, 170],
        [35, 130, 65],
        [230, 185, 40],
        [235, 235, 230],
        [230, 110, 30],
        [120, 60, 150],
    ];
    let plastic = PLASTICS[((tint * PLASTICS.len() as f64) as usize).min(PLASTICS.len() - 1)];
    let jitter = uniform(rng, 0.9, 1.1);
    let base = match material {
        "wood" => mix_colour([150, 98, 55], [215, 170, 115], rng.random::<f64>()),
        "steel" => mix_colour([140, 145, 152], [205, 208, 212], rng.random::<f64>()),
        "aluminium" => [200, 202, 206],
        "ceramic" => mix_colour([240, 236, 226], plastic, 0.35 * rng.random::<f64>()),
        "nylon bristles (bundle)" => mix_colour([40, 35, 30], [200, 170, 120], rng.random::<f64>()),
        "soap" => hsv(rng.random::<f64>(), 0.25, 0.95),
        "stick glue" => [238, 236, 228],
        "PET bottle full of water" => [170, 200, 228],
        _ => plastic,
    };
    shade(base, jitter)
}

enum SceneError {
    Mesh(MeshError),
    Render(RenderError),
}

/// The table: planks of one wood or laminate, each a little lighter or darker, top at z = 0,
/// 1.8 × 1.6 m around `centre`.
fn add_table(scene: &mut Scene, centre: &Vector3<f64>, rng: &mut ChaCha8Rng) -> Result<(), SceneError> {
    const TOPS: [[u8; 3]; 6] = [
        [196, 150, 100],
        [150, 100, 62],
        [225, 215, 195],
        [120, 122, 125],
        [90, 120, 95],
        [235, 235, 232],
    ];
    let base = shade(
        TOPS[((rng.random::<f64>() * TOPS.len() as f64) as usize).min(TOPS.len() - 1)],
        uniform(rng, 0.85, 1.1),
    );
    let along_x = rng.random::<f64>() < 0.5;
    let planks = 8;
    let (long, wide) = (1.8, 1.6 / f64::from(planks));
    let size = if along_x {
        [long, wide, 0.03]
    } else {
        [wide, long, 0.03]
    };
    let mesh = primitives::box_mesh(size).map_err(SceneError::Mesh)?;
    let id = scene.add_mesh(&mesh).map_err(SceneError::Render)?;
    for k in 0..planks {
        let offset = (f64::from(k) - (f64::from(planks) - 1.0) / 2.0) * wide;
        let (x, y) = if along_x { (0.0, offset) } else { (offset, 0.0) };
        let colour = shade(base, uniform(rng, 0.9, 1.1));
        scene
            .add_object(
                id,
                Pose::from_translation(centre.x + x, centre.y + 0.1 + y, -0.015),
                0,
                colour,
            )
            .map_err(SceneError::Render)?;
    }
    Ok(())
}

// ---------------------------------------------------------------------------------------------
// Cameras.

/// A static camera looking at the middle of the tool's path from a random direction (never
/// from straight behind the person), far enough for the whole path to stay in view.
fn allocentric_camera(
    tool_centres: &[Vector3<f64>],
    tool_diameter: f64,
    intrinsics: &Intrinsics,
    config: &HumanClipConfig,
    rng: &mut ChaCha8Rng,
) -> Result<Pose, RenderError> {
    let (centre, radius) = bounding_sphere(tool_centres);
    let radius = radius + 0.5 * tool_diameter;
    let half_fov = (intrinsics.cy / intrinsics.fy)
        .atan()
        .min((intrinsics.cx / intrinsics.fx).atan());
    let fit = radius / (0.85 * half_fov).sin();
    let [c0, c1] = config.camera_distance_m;
    let distance = uniform(rng, c0, c1).max(fit);
    let azimuth = -FRAC_PI_2 + uniform(rng, 0.6, TAU - 0.6);
    let elevation = uniform(rng, 25f64.to_radians(), 65f64.to_radians());
    let eye = centre
        + distance
            * Vector3::new(
                elevation.cos() * azimuth.cos(),
                elevation.cos() * azimuth.sin(),
                elevation.sin(),
            );
    let roll = uniform(rng, -0.07, 0.07);
    let camera = Camera::look_at(
        intrinsics.clone(),
        Point3::from(eye),
        Point3::from(centre),
        Vector3::z(),
    )?;
    Ok(camera.world_from_camera * Pose::from_rotation(rot(&Vector3::z(), roll)))
}

/// A head-mounted camera: above and behind the hand, looking at the tool through a first-order
/// lag (the gaze follows the hand late), the head drifting a little after it and bobbing.
fn egocentric_cameras(
    tool_centres: &[Vector3<f64>],
    times: &[f64],
    rng: &mut ChaCha8Rng,
) -> Result<Vec<Pose>, RenderError> {
    let (centre, _) = bounding_sphere(tool_centres);
    let head = centre
        + Vector3::new(
            uniform(rng, -0.10, 0.02),
            uniform(rng, -0.45, -0.35),
            uniform(rng, 0.38, 0.50),
        );
    let lag_s = uniform(rng, 0.12, 0.25);
    let follow = uniform(rng, 0.2, 0.4);
    let bob_hz = uniform(rng, 1.4, 2.2);
    let bob_phase = uniform(rng, 0.0, TAU);
    let bob = Vector3::new(
        uniform(rng, 0.002, 0.006),
        uniform(rng, 0.002, 0.005),
        uniform(rng, 0.004, 0.010),
    );
    let sway_hz = uniform(rng, 0.2, 0.5);
    let roll_amplitude = uniform(rng, 0.01, 0.04);
    let intrinsics = Intrinsics::d435(64, 48);
    let mut gaze = tool_centres.first().copied().unwrap_or(centre);
    let mut previous_t = times.first().copied().unwrap_or(0.0);
    let mut out = Vec::with_capacity(times.len());
    for (&t, tool_centre) in times.iter().zip(tool_centres) {
        let alpha = 1.0 - (-(t - previous_t).max(0.0) / lag_s).exp();
        previous_t = t;
        gaze += alpha * (tool_centre - gaze);
        let target = gaze + 0.4 * (tool_centre - gaze);
        let phase = TAU * bob_hz * t + bob_phase;
        let wobble = Vector3::new(
            bob.x * (0.5 * phase).sin() + 0.02 * (TAU * sway_hz * t).sin(),
            bob.y * (0.5 * phase).cos(),
            bob.z * phase.sin(),
        );
        let eye = head + follow * (gaze - centre) + wobble;
        let camera = Camera::look_at(
            intrinsics.clone(),
            Point3::from(eye),
            Point3::from(target),
            Vector3::z(),
        )?;
        let roll = roll_amplitude * (TAU * sway_hz * t + 1.0).sin();
        out.push(camera.world_from_camera * Pose::from_rotation(rot(&Vector3::z(), roll)));
    }
    Ok(out)
}

/// Centre of the points' bounding box and the largest distance from it.
fn bounding_sphere(points: &[Vector3<f64>]) -> (Vector3<f64>, f64) {
    let Some(first) = points.first() else {
        return (Vector3::zeros(), 0.0);
    };
    let (lo, hi) = points
        .iter()
        .fold((*first, *first), |(lo, hi), p| (lo.inf(p), hi.sup(p)));
    let centre = (lo + hi) / 2.0;
    let radius = points.iter().map(|p| (p - centre).norm()).fold(0.0, f64::max);
    (centre, radius)
}

// ---------------------------------------------------------------------------------------------
// How each category is held.

/// Where the elbow is relative to the work area, per category (m): behind and to the right at
/// elbow height, higher for tools used upright (the forearm then runs along the tool).
fn elbow_offset(category: ToolCategory) -> Vector3<f64> {
    match category {
        ToolCategory::Screwdriver => Vector3::new(0.14, -0.32, 0.30),
        ToolCategory::Glue | ToolCategory::Whisk => Vector3::new(0.12, -0.25, 0.38),
        _ => Vector3::new(0.22, -0.38, 0.14),
    }
}

/// How far the hand sits from the grasp centre along the handle (m, + towards the working
/// end): the soap bar is held by one end so that the palm does not cover it all, the scissors
/// over their loops and the spanner nearer its ring, leaving the working ends in view.
fn hand_shift(category: ToolCategory) -> f64 {
    match category {
        ToolCategory::Soap => 0.035,
        ToolCategory::Scissors => -0.03,
        ToolCategory::Wrench => -0.02,
        _ => 0.0,
    }
}

/// How far the hand may turn about the handle (rad): not at all for the mug's handle, the
/// plate's rim and the soap bar, whose palm side is fixed.
fn max_hand_roll(category: ToolCategory) -> f64 {
    match category {
        ToolCategory::Cup | ToolCategory::Plate | ToolCategory::Soap => 0.3,
        _ => PI,
    }
}

/// The handle cross-section the hand closes on: the tool's grasp width across the fingers, and
/// per category the thickness from the palm (a closed fist for flat handles) and how far the
/// fingers curl (round the side only, for the plate's rim and the soap bar).
fn grip(category: ToolCategory, tool: &Tool) -> HandGrip {
    let width = tool.grasp_width_m.clamp(0.004, 0.085);
    let (height, curl_deg) = match category {
        ToolCategory::Spoon | ToolCategory::Fork | ToolCategory::Ladle | ToolCategory::Wrench => (0.012, 300.0),
        ToolCategory::Scissors => (0.012, 300.0),
        ToolCategory::Knife => (0.014, 300.0),
        ToolCategory::Spatula => (0.017, 300.0),
        ToolCategory::Hammer => (0.025, 300.0),
        ToolCategory::Plate => (0.026, 100.0),
        ToolCategory::Soap => (0.025, 100.0),
        _ => (width, 300.0),
    };
    HandGrip {
        width_m: width,
        height_m: height.clamp(0.004, 0.085),
        max_curl_rad: f64::to_radians(curl_deg),
    }
}

// ---------------------------------------------------------------------------------------------
// Motion building blocks.

/// A number drawn uniformly in `[lo, hi)` (`lo` when the range is empty).
fn uniform(rng: &mut ChaCha8Rng, lo: f64, hi: f64) -> f64 {
    if hi > lo { rng.random_range(lo..hi) } else { lo }
}

/// ±1 at random.
fn sign(rng: &mut ChaCha8Rng) -> f64 {
    if rng.random::<bool>() { 1.0 } else { -1.0 }
}

/// The minimum-jerk profile on `[0, 1]` (zero velocity and acceleration at both ends),
/// clamped outside.
fn smooth(s: f64) -> f64 {
    let s = s.clamp(0.0, 1.0);
    s * s * s * (10.0 + s * (6.0 * s - 15.0))
}

/// [`smooth`] from 0 at `t0` to 1 at `t1`.
fn ramp(t: f64, t0: f64, t1: f64) -> f64 {
    if t1 > t0 {
        smooth((t - t0) / (t1 - t0))
    } else if t >= t1 {
        1.0
    } else {
        0.0
    }
}

fn rot(axis: &Vector3<f64>, angle: f64) -> UnitQuaternion<f64> {
    Unit::try_new(*axis, 1e-12).map_or_else(UnitQuaternion::identity, |a| UnitQuaternion::from_axis_angle(&a, angle))
}

fn rz(angle: f64) -> UnitQuaternion<f64> {
    rot(&Vector3::z(), angle)
}

fn ry(angle: f64) -> UnitQuaternion<f64> {
    rot(&Vector3::y(), angle)
}

fn rx(angle: f64) -> UnitQuaternion<f64> {
    rot(&Vector3::x(), angle)
}

/// The horizontal unit vector at `heading` (rad from +x towards +y).
fn planar(heading: f64) -> Vector3<f64> {
    Vector3::new(heading.cos(), heading.sin(), 0.0)
}

fn up(z: f64) -> Vector3<f64> {
    Vector3::new(0.0, 0.0, z)
}

/// The tool held with its x axis along `heading`, tipped down by `pitch` (working end lower)
/// and turned about its own axis by `roll`.
fn held(heading: f64, pitch: f64, roll: f64) -> UnitQuaternion<f64> {
    rz(heading) * ry(pitch) * rx(roll)
}

/// The rotation whose x axis is `x` and whose z axis is as close as possible to `z_hint`.
fn frame_xz(x: &Vector3<f64>, z_hint: &Vector3<f64>) -> UnitQuaternion<f64> {
    let x = x.try_normalize(1e-12).unwrap_or_else(Vector3::x);
    let z = (z_hint - x * x.dot(z_hint))
        .try_normalize(1e-9)
        .or_else(|| x.cross(&Vector3::y()).try_normalize(1e-9))
        .unwrap_or_else(Vector3::z);
    let y = z.cross(&x);
    UnitQuaternion::from_rotation_matrix(&Rotation3::from_matrix_unchecked(Matrix3::from_columns(&[x, y, z])))
}

/// The tool pose that puts its point `point_in_tool` at `point_in_world`, rotated by `rotation`.
fn placing(point_in_tool: &Vector3<f64>, point_in_world: Vector3<f64>, rotation: UnitQuaternion<f64>) -> Pose {
    Pose::from_parts(point_in_world - rotation * point_in_tool, rotation)
}

/// Poses at key times, joined by minimum-jerk segments (the bell-shaped speed profile of human
/// point-to-point reaching): C² and at rest at each key.
#[derive(Debug, Clone)]
struct Keys(Vec<(f64, Pose)>);

impl Keys {
    /// Keys at fractions of `duration`.
    fn at_fractions(duration: f64, keys: &[(f64, Pose)]) -> Self {
        Self(keys.iter().map(|&(f, p)| (f * duration, p)).collect())
    }

    fn at(&self, t: f64) -> Pose {
        let Some(&(t_first, first)) = self.0.first() else {
            return Pose::identity();
        };
        if t <= t_first {
            return first;
        }
        for pair in self.0.windows(2) {
            if let [(t0, p0), (t1, p1)] = pair
                && t <= *t1
            {
                return p0.interpolate(p1, ramp(t, *t0, *t1));
            }
        }
        self.0.last().map_or(first, |&(_, p)| p)
    }

    /// A curve of the tool pose when the keys place the point `point_in_tool` (their poses are
    /// `world_from_point`, with the tool's rotation).
    fn placing(self, point_in_tool: Vector3<f64>) -> Curve {
        let point_from_tool = Pose::from_translation(-point_in_tool.x, -point_in_tool.y, -point_in_tool.z);
        Arc::new(move |t| self.at(t) * point_from_tool)
    }

    /// A curve of the keys' poses as they are.
    fn curve(self) -> Curve {
        Arc::new(move |t| self.at(t))
    }
}

/// A pose that does not change.
fn fixed(pose: Pose) -> Curve {
    Arc::new(move |_| pose)
}

/// A prop picked up by the tool at `attach_t` (it then moves rigidly with the tool) and,
/// optionally, let go at `release.0` to fly to `release.2`, landing at `release.1`.
fn carried(rest: Pose, attach_t: f64, tool: &Curve, release: Option<(f64, f64, Pose)>) -> Curve {
    let tool = tool.clone();
    let tool_from_prop = tool(attach_t).inverse() * rest;
    let released =
        release.map(|(t_release, t_land, landed)| (t_release, t_land, landed, tool(t_release) * tool_from_prop));
    Arc::new(move |t| {
        if t < attach_t {
            return rest;
        }
        match released {
            Some((t_release, t_land, landed, start)) if t >= t_release => {
                let s = ramp(t, t_release, t_land);
                let linear = ((t - t_release) / (t_land - t_release).max(1e-6)).clamp(0.0, 1.0);
                let hop = 0.05 * 4.0 * linear * (1.0 - linear);
                let pose = start.interpolate(&landed, s);
                Pose::from_parts(pose.translation() + up(hop), pose.rotation())
            }
            _ => tool(t) * tool_from_prop,
        }
    })
}

/// A mesh that stays put or moves with the scene, with its colour.
struct Prop {
    mesh: TriMesh,
    colour: [u8; 3],
    pose: Curve,
}

fn prop(name: &'static str, mesh: Result<TriMesh, MeshError>, colour: [u8; 3], pose: Curve) -> Result<Prop, PropError> {
    Ok(Prop {
        mesh: mesh.map_err(named(name))?,
        colour,
        pose,
    })
}

/// A prop's mesh that could not be generated, and the prop.
type PropError = (&'static str, MeshError);

fn named(name: &'static str) -> impl Fn(MeshError) -> PropError {
    move |e| (name, e)
}

/// An open bowl (or pot, or glass) standing on z = 0: `radius` at the rim, `height`, `wall`
/// thick, with a flat bottom of 2/3 the rim radius (pots and glasses have straight sides when
/// `straight`).
fn vessel(radius: f64, height: f64, wall: f64, straight: bool) -> Result<TriMesh, MeshError> {
    let foot = if straight { radius } else { radius * 0.66 };
    let inner_foot = foot - wall;
    primitives::lathe(
        &[
            [0.0, 0.0],
            [foot, 0.0],
            [radius, height],
            [radius - wall, height],
            [inner_foot.max(0.001), wall],
            [0.0, wall],
        ],
        40,
    )
}

/// A flat disc of `radius` and `height` lying on z = 0.
fn disc(radius: f64, height: f64) -> Result<TriMesh, MeshError> {
    Ok(primitives::cylinder(radius, height, 32)?.transformed(&Pose::from_translation(0.0, 0.0, height / 2.0)))
}

/// A box of `size` lying on z = 0.
fn block(size: [f64; 3]) -> Result<TriMesh, MeshError> {
    Ok(primitives::box_mesh(size)?.transformed(&Pose::from_translation(0.0, 0.0, size[2] / 2.0)))
}

fn at(position: Vector3<f64>, yaw: f64) -> Pose {
    Pose::from_parts(position, rz(yaw))
}

// ---------------------------------------------------------------------------------------------
// The scripts.

/// What a script starts from: the tool, the clip length, the centre of the work area on the
/// table and the direction the person faces.
struct Setup<'a> {
    tool: &'a Tool,
    duration: f64,
    work: Vector3<f64>,
    heading: f64,
}

impl Setup<'_> {
    fn function_point(&self) -> Vector3<f64> {
        self.tool.tool_from_function.translation()
    }
}

/// A clip's scripted content: the tool's motion and the props.
struct Script {
    tool: Curve,
    /// The pose the hand and arm move with, when it is not the tool's (a rolling pin turns in
    /// the hand).
    hand_anchor: Option<Curve>,
    /// Whether to draw an upper arm: not when the tool twists about its axis (the hand's roll
    /// would swing a rigid upper arm round the screw).
    upper_arm: bool,
    props: Vec<Prop>,
}

impl Script {
    fn new(tool: Curve, props: Vec<Prop>) -> Self {
        Self {
            tool,
            hand_anchor: None,
            upper_arm: true,
            props,
        }
    }
}

fn script(category: ToolCategory, setup: &Setup<'_>, rng: &mut ChaCha8Rng) -> Result<Script, PropError> {
    match category {
        ToolCategory::Spoon => spoon(setup, rng),
        ToolCategory::Knife => knife(setup, rng),
        ToolCategory::Roller => roller(setup, rng),
        ToolCategory::Spatula => spatula(setup, rng),
        ToolCategory::Hammer => hammer(setup, rng),
        ToolCategory::Brush => brush(setup, rng),
        ToolCategory::Cup => pour(setup, rng, Vessel::Cup),
        ToolCategory::Screwdriver => screwdriver(setup, rng),
        ToolCategory::Plate => plate(setup, rng),
        ToolCategory::Glue => glue(setup, rng),
        ToolCategory::Soap => soap(setup, rng),
        ToolCategory::Fork => fork(setup, rng),
        ToolCategory::Ladle => ladle(setup, rng),
        ToolCategory::Whisk => whisk(setup, rng),
        ToolCategory::Scissors => scissors(setup, rng),
        ToolCategory::Wrench => wrench(setup, rng),
        ToolCategory::Bottle => pour(setup, rng, Vessel::Bottle),
    }
}

const CERAMICS: [[u8; 3]; 5] = [
    [238, 234, 225],
    [205, 90, 70],
    [80, 120, 170],
    [225, 205, 150],
    [120, 160, 120],
];

fn ceramic(rng: &mut ChaCha8Rng) -> [u8; 3] {
    shade(
        CERAMICS[((rng.random::<f64>() * CERAMICS.len() as f64) as usize).min(CERAMICS.len() - 1)],
        uniform(rng, 0.9, 1.05),
    )
}

/// Spoon: dips into a bowl of rice with the bowl tipped down, scoops through it, lifts out
/// level and brings the food up towards the mouth.
fn spoon(s: &Setup<'_>, rng: &mut ChaCha8Rng) -> Result<Script, PropError> {
    let h = s.heading + uniform(rng, -0.3, 0.3);
    let (fwd, left) = (planar(h), planar(h + FRAC_PI_2));
    let bowl = s.work + fwd * 0.05 + left * uniform(rng, -0.03, 0.03);
    let depth = uniform(rng, 0.0, 0.008);
    let j = |f: f64, rng: &mut ChaCha8Rng| f + uniform(rng, -0.03, 0.03);
    let keys = [
        (0.0, bowl - fwd * 0.02 + up(0.11), held(h, 10f64.to_radians(), 0.0)),
        (
            j(0.22, rng),
            bowl - fwd * 0.035 + up(0.032 - depth),
            held(h, 35f64.to_radians(), 0.0),
        ),
        (
            j(0.45, rng),
            bowl + fwd * 0.02 + up(0.022 - depth),
            held(h, 8f64.to_radians(), 0.0),
        ),
        (
            j(0.62, rng),
            bowl + fwd * 0.03 + up(0.07),
            held(h, -3f64.to_radians(), 0.0),
        ),
        (
            1.0,
            bowl - fwd * uniform(rng, 0.06, 0.12) + left * 0.03 + up(uniform(rng, 0.15, 0.2)),
            held(h - 0.3, -8f64.to_radians(), 0.0),
        ),
    ]
    .map(|(f, p, r)| (f, Pose::from_parts(p, r)));
    let tool = Keys::at_fractions(s.duration, &keys).placing(s.function_point());
    let props = vec![
        prop(
            "bowl",
            vessel(0.075, 0.05, 0.005, false),
            ceramic(rng),
            fixed(at(bowl, 0.0)),
        )?,
        prop(
            "rice",
            disc(0.052, 0.012),
            shade([240, 236, 220], uniform(rng, 0.9, 1.0)),
            fixed(at(bowl + up(0.005), 0.0)),
        )?,
    ];
    Ok(Script::new(tool, props))
}

/// Knife: saws back and forth along the blade (1–1.6 Hz) while the edge descends through a
/// cucumber on a board, lifts at the end of each cut and steps sideways for the next slice.
fn knife(s: &Setup<'_>, rng: &mut ChaCha8Rng) -> Result<Script, PropError> {
    let h = s.heading + uniform(rng, -0.3, 0.3);
    let (fwd, left) = (planar(h), planar(h + FRAC_PI_2));
    let board = s.work + fwd * 0.06;
    let board_top = 0.018;
    let radius = uniform(rng, 0.018, 0.026);
    let cucumber = board + left * uniform(rng, 0.0, 0.03) + up(board_top + radius);
    let top = board_top + 2.0 * radius + 0.012;
    let bottom = board_top + 0.001;
    let lateral0 = uniform(rng, -0.035, -0.01);
    let step = uniform(rng, 0.008, 0.015);
    let cuts = ((s.duration / 1.6).round() as usize).max(1);
    let cut_s = s.duration / cuts as f64;
    let saw_hz = uniform(rng, 1.0, 1.6);
    let amplitude = uniform(rng, 0.025, 0.045);
    let phase = uniform(rng, 0.0, TAU);
    let pitch = uniform(rng, 10.0, 15.0).to_radians();
    let edge = s.function_point();
    let centre = cucumber - up(board_top + radius);
    let tool: Curve = Arc::new(move |t| {
        let cut = ((t / cut_s).floor().max(0.0) as usize).min(cuts - 1);
        let u = t / cut_s - cut as f64;
        let height = bottom + (top - bottom) * (1.0 - ramp(u, 0.08, 0.75) + ramp(u, 0.82, 1.0));
        let lateral = lateral0 + step * (cut as f64 + ramp(u, 0.82, 1.0));
        let angle = TAU * saw_hz * t + phase;
        let point = centre + left * lateral + fwd * (amplitude * angle.sin()) + up(height);
        placing(&edge, point, held(h, pitch + 4f64.to_radians() * angle.cos(), 0.0))
    });
    let props = vec![
        prop(
            "board",
            block([0.34, 0.24, board_top]),
            mix_colour([160, 110, 65], [215, 175, 120], rng.random::<f64>()),
            fixed(at(board, h)),
        )?,
        prop(
            "cucumber",
            primitives::capsule(radius, 0.16, 20, 4),
            shade([55, 115, 45], uniform(rng, 0.85, 1.1)),
            fixed(Pose::from_parts(cucumber, rz(h) * rx(FRAC_PI_2))),
        )?,
    ];
    Ok(Script::new(tool, props))
}

/// Rolling pin: rolls back and forth over a sheet of dough, turning about its axis exactly as
/// rolling without slipping requires (angle = distance / barrel radius); the hand follows the
/// pin without turning (the handle turns in it).
fn roller(s: &Setup<'_>, rng: &mut ChaCha8Rng) -> Result<Script, PropError> {
    let axis_heading = PI + uniform(rng, -0.2, 0.2);
    let base = rz(axis_heading);
    let roll_dir = planar(axis_heading + FRAC_PI_2);
    let spin_axis = Vector3::z().cross(&roll_dir);
    let dough = s.work + Vector3::new(uniform(rng, -0.03, 0.03), 0.05, 0.0);
    let (thickness, barrel_radius) = (0.012, 0.025);
    let barrel_in_tool = Vector3::new(0.2, 0.0, 0.0);
    let amplitude = uniform(rng, 0.05, 0.08);
    let hz = uniform(rng, 0.45, 0.8);
    let phase = uniform(rng, 0.0, TAU);
    let centre0 = dough + up(thickness + barrel_radius);
    let tool: Curve = Arc::new(move |t| {
        let distance = amplitude * (TAU * hz * t + phase).sin();
        let rotation = rot(&spin_axis, distance / barrel_radius) * base;
        placing(&barrel_in_tool, centre0 + roll_dir * distance, rotation)
    });
    // The hand moves with the pin but does not turn with it: the handle turns in the hand.
    let hand: Curve = Arc::new(move |t| {
        let distance = amplitude * (TAU * hz * t + phase).sin();
        placing(&barrel_in_tool, centre0 + roll_dir * distance, base)
    });
    let props = vec![prop(
        "dough",
        primitives::rounded_box([0.28, 0.24, thickness], 0.05, 6)
            .map(|m| m.transformed(&Pose::from_translation(0.0, 0.0, thickness / 2.0))),
        shade([238, 218, 172], uniform(rng, 0.9, 1.03)),
        fixed(at(dough, axis_heading + uniform(rng, -0.3, 0.3))),
    )?];
    Ok(Script {
        hand_anchor: Some(hand),
        ..Script::new(tool, props)
    })
}

/// Spatula: slides along the table under a pancake, lifts it, flips it over with a turn of the
/// wrist (the pancake flies off and lands upside down beside) and comes back level.
fn spatula(s: &Setup<'_>, rng: &mut ChaCha8Rng) -> Result<Script, PropError> {
    let h = s.heading + uniform(rng, -0.3, 0.3);
    let (fwd, left) = (planar(h), planar(h + FRAC_PI_2));
    let pancake = s.work + fwd * 0.08 + left * uniform(rng, -0.03, 0.03);
    let side = sign(rng);
    let flip = side * uniform(rng, 130.0, 160.0).to_radians();
    let deg = f64::to_radians;
    let keys = [
        (0.0, pancake - fwd * 0.13 + up(0.05), held(h, deg(14.0), 0.0)),
        (0.25, pancake - fwd * 0.055 + up(0.002), held(h, deg(10.0), 0.0)),
        (0.45, pancake + fwd * 0.045 + up(0.002), held(h, deg(6.0), 0.0)),
        (0.62, pancake + fwd * 0.02 + up(0.10), held(h, deg(-2.0), 0.0)),
        (0.80, pancake + left * (0.05 * side) + up(0.13), held(h, 0.0, flip)),
        (1.0, pancake + left * (0.03 * side) + up(0.11), held(h, deg(-2.0), 0.0)),
    ]
    .map(|(f, p, r)| (f, Pose::from_parts(p, r)));
    let tool = Keys::at_fractions(s.duration, &keys).placing(s.function_point());
    let rest = at(pancake, 0.0);
    let landed = Pose::from_parts(pancake + left * (0.07 * side), rot(&fwd, PI));
    let t_release = 0.72 * s.duration;
    let pancake_pose = carried(
        rest,
        0.45 * s.duration,
        &tool,
        Some((
            t_release,
            t_release + 0.35,
            landed * Pose::from_translation(0.0, 0.0, -0.012),
        )),
    );
    let props = vec![prop(
        "pancake",
        disc(0.04, 0.012),
        mix_colour([200, 150, 80], [150, 95, 45], rng.random::<f64>()),
        pancake_pose,
    )?];
    Ok(Script::new(tool, props))
}

/// Hammer: repeated strikes on a nail in a block. Each cycle (0.7–1.1 s) raises the hammer
/// about the wrist and elbow, holds, swings down fast (under 0.2 s, minimum-jerk, so the head
/// reaches the nail at speed and stops within a frame or two) and rests on the nail, which
/// each strike drives a few millimetres in.
fn hammer(s: &Setup<'_>, rng: &mut ChaCha8Rng) -> Result<Script, PropError> {
    let h = s.heading + uniform(rng, -0.25, 0.25);
    let fwd = planar(h);
    let block_centre = s.work + fwd * 0.1;
    let block_top = 0.045;
    let nail = block_centre + planar(h + FRAC_PI_2) * uniform(rng, -0.02, 0.02);
    let exposed = uniform(rng, 0.02, 0.035);
    let drive = uniform(rng, 0.003, 0.006);
    let drives = ((exposed - 0.002) / drive).floor().max(0.0);
    let period = uniform(rng, 0.7, 1.1);
    let lift = uniform(rng, 30.0, 45.0).to_radians();
    let start = uniform(rng, 0.0, 0.45);
    let face = s.function_point();
    let r_impact = rz(h);
    let axis = r_impact * Vector3::y();
    let pivot_in_tool = Point3::new(-0.10, 0.0, 0.0);
    let nail_head = 0.0015;
    // Strikes completed by t (a step at each impact), and the same eased for the hammer, which
    // settles onto the nail over a tenth of a cycle after the impact.
    let cycle = move |t: f64| {
        let tau = t / period + start;
        (tau.floor(), tau - tau.floor())
    };
    let tool: Curve = Arc::new(move |t| {
        let (n, phase) = cycle(t);
        let theta = lift * (ramp(phase, 0.0, 0.5) - ramp(phase, 0.62, 0.80));
        let settled = (n + ramp(phase, 0.80, 0.90)).min(drives);
        let top = nail + up(block_top + exposed - drive * settled + nail_head);
        let impact = placing(&face, top, r_impact);
        let pivot = impact.transform_point(&pivot_in_tool).coords;
        let swing = rot(&axis, -theta);
        Pose::from_parts(
            pivot + swing * (impact.translation() - pivot),
            swing * impact.rotation(),
        )
    });
    let nail_pose: Curve = Arc::new(move |t| {
        let (n, phase) = cycle(t);
        let struck = (n + if phase >= 0.80 { 1.0 } else { 0.0 }).min(drives);
        at(nail + up(block_top + exposed - drive * struck), 0.0)
    });
    let mut nail_mesh = primitives::cylinder(0.0015, 0.05, 10)
        .map_err(named("nail"))?
        .transformed(&Pose::from_translation(0.0, 0.0, -0.025));
    nail_mesh.append(&disc(0.0045, nail_head).map_err(named("nail"))?);
    let props = vec![
        prop(
            "nail block",
            block([0.14, 0.09, block_top]),
            mix_colour([170, 120, 70], [220, 185, 135], rng.random::<f64>()),
            fixed(at(block_centre, h)),
        )?,
        prop("nail", Ok(nail_mesh), [150, 150, 155], nail_pose)?,
    ];
    Ok(Script::new(tool, props))
}

/// Brush: sideways sweeping strokes (0.9–1.5 Hz) with the bristles on the table, tilting into
/// each stroke, drifting forward across crumbs; it comes down at the start and lifts at the end.
fn brush(s: &Setup<'_>, rng: &mut ChaCha8Rng) -> Result<Script, PropError> {
    let h = s.heading + uniform(rng, -0.3, 0.3);
    let (fwd, left) = (planar(h), planar(h + FRAC_PI_2));
    let centre = s.work + fwd * 0.05;
    let amplitude = uniform(rng, 0.05, 0.09);
    let hz = uniform(rng, 0.9, 1.5);
    let phase = uniform(rng, 0.0, TAU);
    let tilt = uniform(rng, 6.0, 10.0).to_radians();
    let duration = s.duration;
    let bristles = s.function_point();
    let tool: Curve = Arc::new(move |t| {
        let angle = TAU * hz * t + phase;
        let roll = tilt * angle.cos();
        let lift = 0.04 * (1.0 - ramp(t, 0.0, 0.15 * duration) + ramp(t, 0.85 * duration, duration));
        let drift = -0.04 + 0.08 * ramp(t, 0.0, duration);
        let lean = 0.022 * (roll.sin().powi(2) + 1e-4).sqrt();
        let point = centre + left * (amplitude * angle.sin()) + fwd * drift + up(lean + lift);
        placing(&bristles, point, held(h, 3f64.to_radians(), roll))
    });
    let mut props = Vec::new();
    for _ in 0..6 {
        let size = uniform(rng, 0.004, 0.008);
        let spot = centre + left * uniform(rng, -0.12, 0.12) + fwd * uniform(rng, -0.05, 0.08);
        props.push(prop(
            "crumb",
            block([size, size * 0.8, size * 0.6]),
            mix_colour([60, 45, 30], [200, 170, 120], rng.random::<f64>()),
            fixed(at(spot, uniform(rng, 0.0, PI))),
        )?);
    }
    Ok(Script::new(tool, props))
}

/// What [`pour`] pours from.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
enum Vessel {
    Cup,
    Bottle,
}

/// Cup and bottle: lift from the table, carry over a bowl (or glass) to the left, tilt the lip
/// over it by 95–130°, hold and pour a little further, return upright and put it down.
fn pour(s: &Setup<'_>, rng: &mut ChaCha8Rng, vessel_kind: Vessel) -> Result<Script, PropError> {
    let start = s.work + Vector3::new(0.10 + uniform(rng, -0.03, 0.03), uniform(rng, -0.02, 0.04), 0.0);
    let towards = planar(PI + uniform(rng, -0.35, 0.35));
    let (gap, rim) = match vessel_kind {
        Vessel::Cup => (0.20, 0.055),
        Vessel::Bottle => (0.18, 0.10),
    };
    let target = start + towards * (gap + uniform(rng, -0.02, 0.02));
    let lip = s.function_point();
    let yaw = match vessel_kind {
        // The pour lip (−x of the mug) towards the bowl, the handle away from it.
        Vessel::Cup => (-towards.y).atan2(-towards.x),
        // The hand (on +x of the bottle) towards the person.
        Vessel::Bottle => (-1.0f64).atan2(0.4) + uniform(rng, -0.3, 0.3),
    };
    let axis = Vector3::z().cross(&towards);
    let tilt = uniform(rng, 95.0, 120.0).to_radians() + if vessel_kind == Vessel::Bottle { 0.15 } else { 0.0 };
    let upright = rz(yaw);
    let keys = [
        (0.0, Pose::from_parts(start, rz(yaw + uniform(rng, -0.3, 0.3)))),
        (0.22, Pose::from_parts(start + up(0.12) + towards * 0.06, upright)),
        (
            0.45,
            placing(
                &lip,
                target - towards * 0.015 + up(rim + 0.045),
                rot(&axis, tilt) * upright,
            ),
        ),
        (
            0.68,
            placing(
                &lip,
                target - towards * 0.005 + up(rim + 0.035),
                rot(&axis, tilt + 0.2) * upright,
            ),
        ),
        (0.85, Pose::from_parts(start + up(0.10) + towards * 0.04, upright)),
        (
            1.0,
            Pose::from_parts(
                start + Vector3::new(uniform(rng, -0.02, 0.02), uniform(rng, -0.02, 0.02), 0.0),
                rz(yaw + uniform(rng, -0.3, 0.3)),
            ),
        ),
    ];
    let tool = Keys::at_fractions(s.duration, &keys).curve();
    let props = match vessel_kind {
        Vessel::Cup => vec![prop(
            "bowl",
            vessel(0.08, rim, 0.005, false),
            ceramic(rng),
            fixed(at(target, 0.0)),
        )?],
        Vessel::Bottle => vec![prop(
            "glass",
            vessel(0.035, rim, 0.003, true),
            shade([185, 215, 230], uniform(rng, 0.9, 1.05)),
            fixed(at(target, 0.0)),
        )?],
    };
    Ok(Script::new(tool, props))
}

/// Screwdriver: comes down onto a screw in a block, tip down, then twists back and forth about
/// its axis (50–90° strokes at 0.7–1.1 Hz, wobbling a little); the screw turns with each
/// forward stroke only and sinks by its thread pitch.
fn screwdriver(s: &Setup<'_>, rng: &mut ChaCha8Rng) -> Result<Script, PropError> {
    let block_centre = s.work + Vector3::new(uniform(rng, -0.03, 0.03), 0.08, 0.0);
    let block_top = 0.04;
    let screw = block_centre + Vector3::new(uniform(rng, -0.02, 0.02), uniform(rng, -0.02, 0.02), 0.0);
    let protrusion = uniform(rng, 0.008, 0.014);
    let sink_per_rad = 0.0015 / TAU;
    let stroke = uniform(rng, 50.0, 90.0).to_radians();
    let hz = uniform(rng, 0.7, 1.1);
    let yaw0 = uniform(rng, 0.0, TAU);
    let approach = 0.15 * s.duration;
    let tip = s.function_point();
    let head = 0.003;
    // Turned angle of the hand, and of the screw (forward strokes only), after the approach.
    let turns = move |t: f64| {
        let tau = (t - approach).max(0.0) * hz;
        let (n, phase) = (tau.floor(), tau - tau.floor());
        let hand = 0.5 * stroke * (1.0 - (TAU * tau).cos());
        let screw_turn = stroke * n + if phase < 0.5 { hand } else { stroke };
        (hand, screw_turn)
    };
    let tool: Curve = Arc::new(move |t| {
        let (hand, turned) = turns(t);
        let wobble = rx(0.035 * (TAU * 0.7 * t).sin()) * ry(0.035 * (TAU * 0.5 * t).cos());
        let height = block_top + protrusion - sink_per_rad * turned + head + 0.05 * (1.0 - ramp(t, 0.0, approach));
        placing(&tip, screw + up(height), wobble * rz(yaw0 + hand) * ry(FRAC_PI_2))
    });
    let screw_pose: Curve = Arc::new(move |t| {
        let (_, turned) = turns(t);
        at(
            screw + up(block_top + protrusion - sink_per_rad * turned),
            yaw0 + turned,
        )
    });
    let mut screw_mesh = disc(0.0048, head).map_err(named("screw"))?;
    screw_mesh.append(
        &primitives::cylinder(0.002, 0.03, 10)
            .map_err(named("screw"))?
            .transformed(&Pose::from_translation(0.0, 0.0, -0.015)),
    );
    let mut slots = block([0.008, 0.0012, 0.0006]).map_err(named("screw"))?;
    slots.append(&block([0.0012, 0.008, 0.0006]).map_err(named("screw"))?);
    let slots = slots.transformed(&Pose::from_translation(0.0, 0.0, head));
    let props = vec![
        prop(
            "screw block",
            block([0.12, 0.10, block_top]),
            mix_colour([170, 125, 75], [225, 190, 140], rng.random::<f64>()),
            fixed(at(block_centre, uniform(rng, 0.0, PI))),
        )?,
        prop("screw", Ok(screw_mesh), [170, 165, 150], screw_pose.clone())?,
        prop("screw slots", Ok(slots), [60, 58, 55], screw_pose)?,
    ];
    Ok(Script {
        upper_arm: false,
        ..Script::new(tool, props)
    })
}

/// Plate: lifted by the rim from the table, tilted about the rim (20–40°), then rocked about
/// the radial axis the other way, and put back down.
fn plate(s: &Setup<'_>, rng: &mut ChaCha8Rng) -> Result<Script, PropError> {
    let centre = s.work + Vector3::new(uniform(rng, -0.03, 0.03), 0.06, 0.0);
    // The grasp (+x of the plate) towards the person's right hand.
    let yaw = (-1.0f64).atan2(0.35) + uniform(rng, -0.3, 0.3);
    let rest = rz(yaw);
    let grasp = s.tool.tool_from_grasp.translation();
    let lift = uniform(rng, 0.10, 0.15);
    let lifted = Pose::from_parts(centre + up(lift), rest);
    let grasp_lifted = lifted.transform_point(&Point3::from(grasp)).coords;
    let tangent = rest * Vector3::y();
    let radial = rest * Vector3::x();
    let tilt = sign(rng) * uniform(rng, 20.0, 40.0).to_radians();
    let rock = -tilt.signum() * uniform(rng, 10.0, 20.0).to_radians();
    let keys = [
        (0.0, Pose::from_parts(centre, rest)),
        (0.28, lifted),
        (0.52, placing(&grasp, grasp_lifted, rot(&tangent, tilt) * rest)),
        (
            0.74,
            placing(&grasp, grasp_lifted + up(0.02), rot(&radial, rock) * rest),
        ),
        (
            1.0,
            Pose::from_parts(
                centre + Vector3::new(uniform(rng, -0.02, 0.02), uniform(rng, -0.02, 0.02), 0.0),
                rz(yaw + uniform(rng, -0.2, 0.2)),
            ),
        ),
    ];
    let tool = Keys::at_fractions(s.duration, &keys).curve();
    let props = vec![prop(
        "napkin",
        block([0.16, 0.16, 0.002]),
        hsv(rng.random::<f64>(), uniform(rng, 0.1, 0.5), uniform(rng, 0.7, 0.95)),
        fixed(at(centre + planar(yaw + PI) * 0.2, uniform(rng, 0.0, PI))),
    )?];
    Ok(Script::new(tool, props))
}

/// Glue stick: tip down on a sheet of paper, leaning back a little, rubbing back-and-forth
/// strokes (0.8–1.4 Hz) that drift across the sheet; it comes down at the start and lifts at
/// the end.
fn glue(s: &Setup<'_>, rng: &mut ChaCha8Rng) -> Result<Script, PropError> {
    let paper_yaw = s.heading + uniform(rng, -0.4, 0.4);
    let paper = s.work + Vector3::new(0.0, 0.06, 0.0);
    let stroke_dir = planar(paper_yaw + uniform(rng, -0.3, 0.3));
    let across = Vector3::z().cross(&stroke_dir);
    let amplitude = uniform(rng, 0.03, 0.06);
    let hz = uniform(rng, 0.8, 1.4);
    let phase = uniform(rng, 0.0, TAU);
    let lean = uniform(rng, 10.0, 25.0).to_radians();
    let spin = uniform(rng, 0.0, TAU);
    let duration = s.duration;
    let tip = s.function_point();
    let paper_top = 0.0008;
    let tool: Curve = Arc::new(move |t| {
        let angle = TAU * hz * t + phase;
        let lift = 0.04 * (1.0 - ramp(t, 0.0, 0.12 * duration) + ramp(t, 0.88 * duration, duration));
        let drift = -0.05 + 0.10 * ramp(t, 0.1 * duration, 0.9 * duration);
        let point = paper + stroke_dir * (amplitude * angle.sin()) + across * drift + up(paper_top + 0.0003 + lift);
        let trail = rot(&across, 0.1 * angle.cos());
        placing(&tip, point, trail * rx(lean) * rz(spin) * ry(FRAC_PI_2))
    });
    let props = vec![prop(
        "paper",
        block([0.21, 0.297, paper_top]),
        shade([242, 242, 236], uniform(rng, 0.92, 1.02)),
        fixed(at(paper, paper_yaw)),
    )?];
    Ok(Script::new(tool, props))
}

/// Soap: lying flat on a cloth under the palm, rubbed in small circles (1–1.4 Hz) while turning
/// a little about the vertical; put down at the start, lifted at the end.
fn soap(s: &Setup<'_>, rng: &mut ChaCha8Rng) -> Result<Script, PropError> {
    let cloth = s.work + Vector3::new(0.0, 0.05, 0.0);
    let yaw = PI + uniform(rng, -0.3, 0.3);
    let radius = uniform(rng, 0.025, 0.045);
    let hz = uniform(rng, 0.9, 1.4) * sign(rng);
    let phase = uniform(rng, 0.0, TAU);
    let duration = s.duration;
    let (cloth_top, half_thickness) = (0.004, 0.0125);
    let tool: Curve = Arc::new(move |t| {
        let angle = TAU * hz * t + phase;
        let lift = 0.04 * (1.0 - ramp(t, 0.0, 0.15 * duration) + ramp(t, 0.85 * duration, duration));
        let point =
            cloth + radius * Vector3::new(angle.cos(), angle.sin(), 0.0) + up(cloth_top + half_thickness + lift);
        Pose::from_parts(point, rz(yaw + 0.15 * (angle + 1.0).sin()) * rx(0.04 * angle.sin()))
    });
    let props = vec![prop(
        "cloth",
        primitives::rounded_box([0.24, 0.20, cloth_top], 0.02, 4)
            .map(|m| m.transformed(&Pose::from_translation(0.0, 0.0, cloth_top / 2.0))),
        hsv(rng.random::<f64>(), uniform(rng, 0.3, 0.7), uniform(rng, 0.5, 0.9)),
        fixed(at(cloth, uniform(rng, 0.0, PI))),
    )?];
    Ok(Script::new(tool, props))
}

/// Fork: tines pointing down at 55–70°, comes down onto a piece of potato on a saucer, stabs
/// into it, lifts it and brings it up towards the mouth.
fn fork(s: &Setup<'_>, rng: &mut ChaCha8Rng) -> Result<Script, PropError> {
    let h = s.heading + uniform(rng, -0.3, 0.3);
    let (fwd, left) = (planar(h), planar(h + FRAC_PI_2));
    let saucer = s.work + fwd * 0.08;
    let (saucer_top, piece_size) = (0.012, 0.02);
    let piece = saucer + left * uniform(rng, -0.02, 0.02) + up(saucer_top);
    let piece_top = piece + up(piece_size);
    let stab = uniform(rng, 55.0, 70.0).to_radians();
    let function_from_tool = s.tool.tool_from_function.inverse();
    let tines_down = move |angle: f64| {
        let z = fwd * angle.cos() - Vector3::z() * angle.sin();
        let y = left;
        let x = y.cross(&z);
        UnitQuaternion::from_rotation_matrix(&Rotation3::from_matrix_unchecked(Matrix3::from_columns(&[x, y, z])))
    };
    let deg = f64::to_radians;
    let keys = [
        (0.0, piece_top + up(0.08) - fwd * 0.03, tines_down(stab - deg(15.0))),
        (0.30, piece_top + up(0.006), tines_down(stab)),
        (0.45, piece_top - up(0.012), tines_down(stab)),
        (0.70, piece_top + up(0.12), tines_down(stab - deg(20.0))),
        (
            1.0,
            piece_top + up(uniform(rng, 0.15, 0.2)) - fwd * uniform(rng, 0.08, 0.14),
            tines_down(stab - deg(45.0)),
        ),
    ]
    .map(|(f, p, r)| (f, Pose::from_parts(p, r)));
    let keys = Keys::at_fractions(s.duration, &keys);
    let tool: Curve = Arc::new(move |t| keys.at(t) * function_from_tool);
    let potato = mix_colour([235, 210, 130], [210, 170, 90], rng.random::<f64>());
    let mut props = vec![
        prop("saucer", disc(0.09, saucer_top), ceramic(rng), fixed(at(saucer, 0.0)))?,
        prop(
            "potato",
            block([piece_size; 3]),
            potato,
            carried(at(piece, uniform(rng, 0.0, PI)), 0.45 * s.duration, &tool, None),
        )?,
    ];
    for k in 0..2 {
        let spot = saucer + planar(h + 2.0 + 1.5 * f64::from(k)) * 0.045 + up(saucer_top);
        props.push(prop(
            "potato",
            block([piece_size; 3]),
            shade(potato, uniform(rng, 0.9, 1.05)),
            fixed(at(spot, uniform(rng, 0.0, PI))),
        )?);
    }
    Ok(Script::new(tool, props))
}

/// Ladle: dips into the soup in a pot, drags and tilts to fill, lifts out, carries over to a
/// bowl on the left and tips it out.
fn ladle(s: &Setup<'_>, rng: &mut ChaCha8Rng) -> Result<Script, PropError> {
    let h = s.heading + uniform(rng, -0.25, 0.25);
    let (fwd, left) = (planar(h), planar(h + FRAC_PI_2));
    let pot = s.work + fwd * 0.1;
    let (pot_radius, pot_height, soup) = (0.11, 0.11, 0.067);
    let bowl = pot + left * 0.22 + fwd * uniform(rng, -0.04, 0.02);
    let deg = f64::to_radians;
    let keys = [
        (0.0, pot + up(0.17), held(h, deg(30.0), 0.0)),
        (0.25, pot - fwd * 0.025 + up(soup - 0.022), held(h, deg(36.0), 0.0)),
        (0.42, pot + fwd * 0.025 + up(soup - 0.024), held(h, deg(32.0), 0.35)),
        (0.58, pot + up(soup + 0.03), held(h, deg(30.0), 0.0)),
        (0.80, pot + left * 0.08 + up(0.20), held(h + 0.2, deg(30.0), 0.0)),
        (1.0, bowl + up(0.11), held(h + 0.5, deg(30.0), uniform(rng, 0.9, 1.3))),
    ]
    .map(|(f, p, r)| (f, Pose::from_parts(p, r)));
    let tool = Keys::at_fractions(s.duration, &keys).placing(s.function_point());
    let props = vec![
        prop(
            "pot",
            vessel(pot_radius, pot_height, 0.005, true),
            shade([175, 178, 185], uniform(rng, 0.85, 1.05)),
            fixed(at(pot, 0.0)),
        )?,
        prop(
            "soup",
            disc(pot_radius - 0.006, 0.004),
            mix_colour([200, 90, 40], [230, 180, 60], rng.random::<f64>()),
            fixed(at(pot + up(soup - 0.004), 0.0)),
        )?,
        prop(
            "bowl",
            vessel(0.07, 0.05, 0.005, false),
            ceramic(rng),
            fixed(at(bowl, 0.0)),
        )?,
    ];
    Ok(Script::new(tool, props))
}

/// Whisk: the tip circles near the bottom of a bowl of batter (1.5–2.5 turns a second) while
/// the handle circles opposite, higher up, so the whisk pivots about a point between.
fn whisk(s: &Setup<'_>, rng: &mut ChaCha8Rng) -> Result<Script, PropError> {
    let h = s.heading + uniform(rng, -0.3, 0.3);
    let fwd = planar(h);
    let bowl = s.work + fwd * 0.08;
    let tip_height = 0.022;
    let radius = uniform(rng, 0.025, 0.045);
    let lean = uniform(rng, 20.0, 35.0).to_radians();
    let butt0 = bowl + up(tip_height) + (-fwd * lean.sin() + Vector3::z() * lean.cos()) * 0.27;
    let omega = TAU * uniform(rng, 1.5, 2.5) * sign(rng);
    let phase = uniform(rng, 0.0, TAU);
    let tip_in_tool = s.function_point();
    let tool: Curve = Arc::new(move |t| {
        let angle = omega * t + phase;
        let ring = Vector3::new(angle.cos(), angle.sin(), 0.0);
        let tip = bowl + up(tip_height) + ring * radius;
        let butt = butt0 - ring * (0.3 * radius);
        let axis = tip - butt;
        placing(&tip_in_tool, tip, frame_xz(&axis, &(-fwd)))
    });
    let props = vec![
        prop(
            "bowl",
            vessel(0.10, 0.075, 0.005, false),
            ceramic(rng),
            fixed(at(bowl, 0.0)),
        )?,
        prop(
            "batter",
            disc(0.072, 0.012),
            shade([240, 215, 120], uniform(rng, 0.9, 1.03)),
            fixed(at(bowl + up(0.004), 0.0)),
        )?,
    ];
    Ok(Script::new(tool, props))
}

/// Scissors: blades upright, cutting into a sheet of paper that overhangs a book, snip by snip
/// (0.45–0.7 s each): each snip advances the blades 12–20 mm with a small rocking.
fn scissors(s: &Setup<'_>, rng: &mut ChaCha8Rng) -> Result<Script, PropError> {
    let book = s.work + Vector3::new(-0.05, 0.06, 0.0);
    let book_height = 0.045;
    let paper = book + Vector3::new(0.10, 0.0, book_height);
    let paper_edge_x = paper.x + 0.105;
    let heading = PI + uniform(rng, -0.2, 0.2);
    let cut_y = paper.y + uniform(rng, -0.05, 0.05);
    let snip = uniform(rng, 0.45, 0.7);
    // At most 85 mm of cutting over the clip, so the blades stay in the overhanging paper.
    let advance = uniform(rng, 0.012, 0.02).min(0.085 * snip / s.duration);
    let tip = s.function_point();
    let tool: Curve = Arc::new(move |t| {
        let tau = t / snip;
        let (n, phase) = (tau.floor(), tau - tau.floor());
        let travelled = advance * (n + ramp(phase, 0.0, 0.6));
        let point = Vector3::new(paper_edge_x + 0.02 - travelled, cut_y, paper.z);
        let rock = 0.06 * (TAU * tau).sin();
        placing(&tip, point, held(heading, rock, 0.0))
    });
    let props = vec![
        prop(
            "book",
            block([0.22, 0.16, book_height]),
            hsv(rng.random::<f64>(), uniform(rng, 0.3, 0.7), uniform(rng, 0.3, 0.8)),
            fixed(at(book, 0.0)),
        )?,
        prop(
            "paper",
            block([0.21, 0.15, 0.0008]),
            shade([242, 242, 236], uniform(rng, 0.92, 1.02)),
            fixed(at(paper, 0.0)),
        )?,
    ];
    Ok(Script::new(tool, props))
}

/// Wrench: its jaw on a bolt head on a post, turning it 60° at a time: turn (tightening,
/// clockwise), lift off, swing back, drop back on; the bolt turns with the forward strokes.
fn wrench(s: &Setup<'_>, rng: &mut ChaCha8Rng) -> Result<Script, PropError> {
    let post = s.work + Vector3::new(uniform(rng, -0.03, 0.03), 0.08, 0.0);
    let post_height = 0.06;
    let bolt_height = 0.008;
    let plane = post_height + bolt_height / 2.0;
    // The handle from the bolt towards the person's right hand.
    let yaw0 = 1.0f64.atan2(-0.5) + uniform(rng, -0.3, 0.3);
    let stroke = 60f64.to_radians();
    let period = uniform(rng, 1.2, 1.8);
    let start = uniform(rng, 0.0, 0.3);
    let nut_in_tool = Vector3::new(0.155, 0.0, 0.0);
    let cycle = move |t: f64| {
        let tau = t / period + start;
        (tau.floor(), tau - tau.floor())
    };
    let tool: Curve = Arc::new(move |t| {
        let (_, phase) = cycle(t);
        let turn = stroke * (ramp(phase, 0.0, 0.45) - ramp(phase, 0.55, 0.85));
        let lift = 0.015 * (ramp(phase, 0.45, 0.55) - ramp(phase, 0.85, 1.0));
        placing(&nut_in_tool, post + up(plane + lift), rz(yaw0 - turn))
    });
    let bolt_pose: Curve = Arc::new(move |t| {
        let (n, phase) = cycle(t);
        at(post + up(post_height), yaw0 - stroke * (n + ramp(phase, 0.0, 0.45)))
    });
    let mut bolt = primitives::cylinder(0.0075, bolt_height, 6)
        .map_err(named("bolt"))?
        .transformed(&Pose::from_translation(0.0, 0.0, bolt_height / 2.0));
    bolt.append(&disc(0.0105, 0.0015).map_err(named("bolt"))?);
    let props = vec![
        prop(
            "post",
            primitives::cylinder(0.018, post_height, 24)
                .map(|m| m.transformed(&Pose::from_translation(0.0, 0.0, post_height / 2.0))),
            shade([120, 125, 130], uniform(rng, 0.8, 1.2)),
            fixed(at(post, 0.0)),
        )?,
        prop("bolt", Ok(bolt), [165, 168, 172], bolt_pose)?,
    ];
    Ok(Script::new(tool, props))
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn smooth_is_a_minimum_jerk_step() {
        assert_eq!(smooth(0.0), 0.0);
        assert_eq!(smooth(1.0), 1.0);
        assert!((smooth(0.5) - 0.5).abs() < 1e-12);
        let h = 1e-6;
        assert!((smooth(h) - smooth(0.0)) / h < 1e-6);
        assert_eq!(ramp(2.0, 0.0, 1.0), 1.0);
        assert_eq!(ramp(-1.0, 0.0, 1.0), 0.0);
    }

    #[test]
    fn depth_is_written_in_millimetres_with_zero_for_none() {
        assert_eq!(depth_mm(0.0), 0);
        assert_eq!(depth_mm(f32::NAN), 0);
        assert_eq!(depth_mm(0.5004), 500);
        assert_eq!(depth_mm(0.0001), 1);
        assert_eq!(depth_mm(100.0), 65535);
    }

    #[test]
    fn hsv_primaries() {
        assert_eq!(hsv(0.0, 1.0, 1.0), [255, 0, 0]);
        assert_eq!(hsv(1.0 / 3.0, 1.0, 1.0), [0, 255, 0]);
        assert_eq!(hsv(0.5, 0.0, 0.5), [128, 128, 128]);
    }
}
