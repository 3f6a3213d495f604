//! Rerun recordings (`.rrd`, Rerun SDK 0.36) as [`Scene`]s: the file's 3D content at one time on
//! one timeline, for drawing headlessly (`p2pt render file.rrd --time T --timeline frame`; Rerun's
//! own viewer cannot render without a window).
//!
//! [`RrdFile::open`] decodes every message with Rerun's own decoder and keeps each recording's
//! component data by entity; [`Recording::scene_at`] then resolves Rerun's latest-at semantics
//! and turns what it finds into draw data.
//!
//! # Time
//! Each component of each entity shows its latest value at or before the asked time on the asked
//! timeline (ties broken by row id, as Rerun does); static data always applies and shadows
//! temporal data of the same component. Data logged without the asked timeline does not show.
//! Times are `f64`: the index on sequence timelines (`frame`), seconds on duration timelines
//! (`time`), seconds since the Unix epoch on timestamp timelines (`log_time`).
//!
//! `Clear`s are honoured as Rerun does at query time: a `Clear` on an entity, or a recursive one
//! on an ancestor, hides the entity's data logged before it (a static `Clear` hides all temporal
//! data).
//!
//! # Transforms
//! An entity's world pose is the product of the `Transform3D`s of all its ancestors and itself
//! (`translation · rotation_axis_angle · quaternion · scale · mat3x3`, inverted for
//! `relation = ChildFromParent`), each component by latest-at. Named transform frames
//! (`child_frame`/`parent_frame`, `CoordinateFrame`) and `InstancePoses3D` are ignored, as is
//! `ViewCoordinates` (the scene is drawn in the recording's own world axes).
//!
//! # What is drawn
//! | archetype | drawn as |
//! | --- | --- |
//! | `Mesh3D` | lit mesh: `vertex_positions`, `triangle_indices` (else consecutive triples), `vertex_normals`, `vertex_colors` × `albedo_factor`; translucent ones as ghosts. Textures are ignored. |
//! | `Asset3D` | lit mesh: GLB and self-contained glTF (`model/gltf-binary`, `model/gltf+json`: triangle primitives, node transforms, base-colour factors, vertex colours; no textures), STL (`model/stl`), OBJ (`model/obj`, no materials); others are skipped with a warning |
//! | `Points3D` | point sprites (`positions`, `radii`, `colors`) |
//! | `LineStrips3D` | ribbons (`strips`, `radii`, `colors`) |
//! | `Boxes3D` | solid meshes (`half_sizes`, `centers`, `quaternions`, `rotation_axis_angles`, `colors`); with an explicit wireframe `fill_mode`, their edges |
//! | `Arrows3D` | a ribbon shaft with a two-stroke head (`vectors`, `origins`, `radii`, `colors`) |
//! | `TransformAxes3D` | red/green/blue axes of `axis_length` (unless `show_frame` is false) |
//! | `Pinhole` | frustum lines to the image plane (`image_from_camera`, `resolution`, `camera_xyz` default RDF, `image_plane_distance`, `color`, `line_width`) |
//! | `EncodedImage` (JPEG, PNG), `Image` (L/RGB/RGBA/BGR/BGRA, 8/16-bit or float) | on the image plane of the pinhole on their entity or nearest ancestor, layered by `draw_order`, with `opacity` |
//! | `DepthImage` | back-projected through its pinhole as a point cloud coloured by depth (turbo), `meter`, `point_fill_ratio` |
//!
//! Content under a pinhole (other than images) lives in image space and is not drawn, as in
//! Rerun's 3D view; images not under a pinhole are skipped with a warning. Other archetypes with
//! geometry (ellipsoids, capsules, cylinders, 2D primitives, videos, segmentation images, …) are
//! skipped with a warning, once per archetype and entity. Labels are not drawn.
//!
//! Defaults: colours from a hash of the entity path (as Rerun's viewer does), light grey for
//! meshes and assets; radii 1.5 UI points (1 for frustums), UI points converted to metres at
//! each primitive's distance from the eye for [`SceneOptions::viewport_height`] pixels. Rerun's
//! colours are sRGB bytes with linear alpha; the scene gets linear RGBA.

use std::collections::{BTreeMap, HashMap, HashSet};
use std::io::{BufReader, Cursor};
use std::path::{Path, PathBuf};
use std::sync::{Arc, Mutex};

use nalgebra::{Matrix3, Matrix4, Point3, Quaternion, UnitQuaternion, Vector3};
use re_chunk::external::arrow::array::{Array, ArrayRef};
use re_chunk::{Chunk, ComponentIdentifier, RowId};
use re_log_types::{EntityPath, LogMsg, TimeType};
use re_sdk_types::archetypes;
use re_sdk_types::components;
use re_sdk_types::datatypes::{ChannelDatatype, ColorModel, ViewDir};
use re_sdk_types::{ComponentDescriptor, Loggable};

use crate::gpu::{MeshVertex, PointInstance};
use crate::scene::{ImagePlane, Scene, View};

/// Why a recording could not be read or queried.
#[derive(Debug, thiserror::Error)]
pub enum RrdError {
    /// The file could not be read.
    #[error("cannot read {}: {source}", path.display())]
    Io {
        /// The file.
        path: PathBuf,
        /// The OS error.
        source: std::io::Error,
    },
    /// The file is not a valid (complete) Rerun recording.
    #[error("{}: not a readable Rerun recording: {message}", path.display())]
    Decode {
        /// The file.
        path: PathBuf,
        /// What the decoder said.
        message: String,
    },
    /// The asked timeline is not in the recording.
    #[error("no timeline '{name}' in the recording (it has: {})", if known.is_empty() { "none".to_owned() } else { known.join(", ") })]
    UnknownTimeline {
        /// The asked timeline.
        name: String,
        /// The recording's timelines.
        known: Vec<String>,
    },
    /// The asked recording is not in the file.
    #[error("no recording '{name}' in the file (it has: {})", if known.is_empty() { "none".to_owned() } else { known.join(", ") })]
    UnknownRecording {
        /// The asked recording id or name.
        name: String,
        /// The file's recording ids.
        known: Vec<String>,
    },
    /// The asked time is not a finite number.
    #[error("time {time} on timeline '{timeline}' is not a finite number")]
    InvalidTime {
        /// The timeline.
        timeline: String,
        /// The asked time.
        time: f64,
    },
}

/// Axis-aligned bounds: the lowest and the highest corner.
pub type Bounds = (Point3<f64>, Point3<f64>);

/// What kind of values a timeline holds.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash)]
pub enum TimelineKind {
    /// Integer indices (frame numbers); times are the index as `f64`.
    Sequence,
    /// Durations; times are seconds.
    Duration,
    /// Absolute times; times are seconds since the Unix epoch.
    Timestamp,
}

impl TimelineKind {
    fn of(typ: TimeType) -> Self {
        match typ {
            TimeType::Sequence => Self::Sequence,
            TimeType::DurationNs => Self::Duration,
            TimeType::TimestampNs => Self::Timestamp,
        }
    }

    /// The raw Rerun time (index or nanoseconds) of `time` in this kind's unit.
    fn raw(self, time: f64) -> i64 {
        match self {
            Self::Sequence => {
                let rounded = time.round();
                // An index given as 2.9999999 means 3; 2.5 means "between 2 and 3", so 2.
                if (time - rounded).abs() < 1e-6 {
                    rounded as i64
                } else {
                    time.floor() as i64
                }
            }
            Self::Duration | Self::Timestamp => (time * 1e9).round() as i64,
        }
    }

    /// `raw` in this kind's unit.
    fn value(self, raw: i64) -> f64 {
        match self {
            Self::Sequence => raw as f64,
            Self::Duration | Self::Timestamp => raw as f64 * 1e-9,
        }
    }
}

/// One timeline of a recording and the span of its times.
#[derive(Debug, Clone, PartialEq)]
pub struct TimelineInfo {
    /// Its name (`frame`, `time`, `log_time`, …).
    pub name: String,
    /// Its kind, which sets the unit of `min`, `max` and of the times [`Recording::scene_at`] takes.
    pub kind: TimelineKind,
    /// The earliest time logged on it.
    pub min: f64,
    /// The latest time logged on it.
    pub max: f64,
}

/// How [`Recording::scene_at_with`] builds a scene.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct SceneOptions {
    /// Height (pixels) of the image the scene will be drawn into: Rerun radii in UI points are
    /// converted to metres so that they come out that many pixels wide.
    pub viewport_height: u32,
    /// At most this many points per depth image (the image is subsampled evenly).
    pub max_depth_points: usize,
}

impl Default for SceneOptions {
    fn default() -> Self {
        Self {
            viewport_height: 720,
            max_depth_points: 100_000,
        }
    }
}

/// A decoded `.rrd` file: every recording in it (blueprints are ignored), in the file's order.
#[derive(Debug)]
pub struct RrdFile {
    path: PathBuf,
    recordings: Vec<Recording>,
}

impl RrdFile {
    /// Reads and decodes `path`.
    pub fn open(path: impl AsRef<Path>) -> Result<Self, RrdError> {
        let path = path.as_ref();
        let bytes = std::fs::read(path).map_err(|source| RrdError::Io {
            path: path.to_owned(),
            source,
        })?;
        Self::from_bytes(path, &bytes)
    }

    /// Decodes an `.rrd` held in memory; `path` names it in errors.
    pub fn from_bytes(path: impl Into<PathBuf>, bytes: &[u8]) -> Result<Self, RrdError> {
        let path = path.into();
        let decode_error = |message: String| RrdError::Decode {
            path: path.clone(),
            message,
        };
        if bytes.is_empty() {
            return Err(decode_error("the file is empty".to_owned()));
        }
        // Rerun's decoder and arrow are not meant to panic on corrupt input, but a bad file must
        // never take the caller down: a panic becomes a decode error.
        let decoded =
            std::panic::catch_unwind(std::panic::AssertUnwindSafe(|| decode(bytes))).unwrap_or_else(|panic| {
                let what = panic
                    .downcast_ref::<&str>()
                    .map(|s| (*s).to_owned())
                    .or_else(|| panic.downcast_ref::<String>().cloned())
                    .unwrap_or_default();
                Err(format!("the decoder failed: {what}"))
            });
        let mut recordings = decoded.map_err(decode_error)?;
        for recording in &mut recordings {
            recording.finish();
        }
        Ok(Self { path, recordings })
    }

    /// The file.
    pub fn path(&self) -> &Path {
        &self.path
    }

    /// Every recording in the file.
    pub fn recordings(&self) -> &[Recording] {
        &self.recordings
    }

    /// The recording with this id or name.
    pub fn recording(&self, id_or_name: &str) -> Result<&Recording, RrdError> {
        self.recordings
            .iter()
            .find(|r| r.id == id_or_name)
            .or_else(|| self.recordings.iter().find(|r| r.name().as_deref() == Some(id_or_name)))
            .ok_or_else(|| RrdError::UnknownRecording {
                name: id_or_name.to_owned(),
                known: self.recordings.iter().map(|r| r.id.clone()).collect(),
            })
    }

    /// The first recording (an empty one when the file holds none): what the methods below use.
    pub fn first(&self) -> &Recording {
        self.recordings.first().unwrap_or(&EMPTY)
    }

    /// [`Recording::timelines`] of the first recording.
    pub fn timelines(&self) -> Vec<TimelineInfo> {
        self.first().timelines()
    }

    /// [`Recording::scene_at`] of the first recording.
    pub fn scene_at(&self, timeline: &str, time: f64, view: &View) -> Result<Scene, RrdError> {
        self.first().scene_at(timeline, time, view)
    }

    /// [`Recording::scene_at_with`] of the first recording.
    pub fn scene_at_with(
        &self,
        timeline: &str,
        time: f64,
        view: &View,
        options: &SceneOptions,
    ) -> Result<Scene, RrdError> {
        self.first().scene_at_with(timeline, time, view, options)
    }

    /// [`Recording::bounds`] of the first recording.
    pub fn bounds(&self, timeline: &str, time: f64) -> Result<Option<Bounds>, RrdError> {
        self.first().bounds(timeline, time)
    }
}

/// Every recording's chunks in `bytes` (a whole `.rrd`).
fn decode(bytes: &[u8]) -> Result<Vec<Recording>, String> {
    let mut decoder =
        re_log_encoding::DecoderApp::decode_eager(BufReader::new(Cursor::new(bytes))).map_err(|e| e.to_string())?;
    let mut recordings: Vec<Recording> = Vec::new();
    let mut index: HashMap<String, usize> = HashMap::new();
    let mut slot = |recordings: &mut Vec<Recording>, id: &re_log_types::StoreId| -> usize {
        *index.entry(id.recording_id().as_str().to_owned()).or_insert_with(|| {
            recordings.push(Recording::new(
                id.recording_id().as_str().to_owned(),
                id.application_id().as_str().to_owned(),
            ));
            recordings.len() - 1
        })
    };
    for msg in decoder.by_ref() {
        match msg.map_err(|e| e.to_string())? {
            LogMsg::SetStoreInfo(info) => {
                if info.info.store_id.is_recording() {
                    slot(&mut recordings, &info.info.store_id);
                }
            }
            LogMsg::ArrowMsg(id, arrow) => {
                if !id.is_recording() {
                    continue;
                }
                let chunk = Chunk::from_arrow_msg(&arrow).map_err(|e| format!("bad chunk: {e}"))?;
                let k = slot(&mut recordings, &id);
                if let Some(recording) = recordings.get_mut(k) {
                    recording.add_chunk(&chunk);
                }
            }
            LogMsg::BlueprintActivationCommand(_) => {}
        }
    }
    let decoded = decoder.num_bytes_processed();
    if decoded < bytes.len() as u64 {
        return Err(format!(
            "the file ends inside a message (truncated?): {decoded} of {} bytes decoded",
            bytes.len()
        ));
    }
    Ok(recordings)
}

static EMPTY: std::sync::LazyLock<Recording> =
    std::sync::LazyLock::new(|| Recording::new(String::new(), String::new()));

/// The sort key of a component value: static data after all temporal data, then time, then row.
#[derive(Debug, Clone, Copy, PartialEq, Eq, PartialOrd, Ord)]
struct Index {
    is_static: bool,
    time: i64,
    row: RowId,
}

/// One component batch of one row.
#[derive(Debug, Clone)]
struct Cell {
    row: RowId,
    array: ArrayRef,
}

/// Every value of one component of one entity.
#[derive(Debug, Default)]
struct Column {
    /// The last static value (by row id).
    fixed: Option<Cell>,
    /// Per timeline, `(time, cell)` sorted by time then row id.
    temporal: HashMap<String, Vec<(i64, Cell)>>,
}

impl Column {
    fn latest(&self, query: &Query<'_>) -> Option<(Index, &ArrayRef)> {
        if let Some(cell) = &self.fixed {
            let index = Index {
                is_static: true,
                time: 0,
                row: cell.row,
            };
            return Some((index, &cell.array));
        }
        let (timeline, time) = query.at?;
        let cells = self.temporal.get(timeline)?;
        let n = cells.partition_point(|(t, _)| *t <= time);
        let (t, cell) = cells.get(n.checked_sub(1)?)?;
        let index = Index {
            is_static: false,
            time: *t,
            row: cell.row,
        };
        Some((index, &cell.array))
    }
}

/// Everything logged to one entity.
#[derive(Debug, Default)]
struct EntityData {
    components: HashMap<ComponentIdentifier, Column>,
    /// Short names of the archetypes its components belong to.
    archetypes: HashSet<String>,
}

/// One recording of an `.rrd` file: its component data by entity, ready for latest-at queries.
#[derive(Debug)]
pub struct Recording {
    id: String,
    application_id: String,
    entities: BTreeMap<EntityPath, EntityData>,
    /// Per timeline: kind, min and max raw time.
    timelines: BTreeMap<String, (TimelineKind, i64, i64)>,
    /// Parsed `Asset3D`s by row id.
    assets: Mutex<HashMap<RowId, ParsedAsset>>,
    /// Warnings given already.
    warned: Mutex<HashSet<String>>,
}

/// The time a query looks at: `None` for static data only.
#[derive(Debug, Clone, Copy)]
struct Query<'a> {
    at: Option<(&'a str, i64)>,
}

impl Recording {
    fn new(id: String, application_id: String) -> Self {
        Self {
            id,
            application_id,
            entities: BTreeMap::new(),
            timelines: BTreeMap::new(),
            assets: Mutex::new(HashMap::new()),
            warned: Mutex::new(HashSet::new()),
        }
    }

    fn add_chunk(&mut self, chunk: &Chunk) {
        let rows: Vec<RowId> = chunk.row_ids().collect();
        let mut times: Vec<(String, &[i64])> = Vec::new();
        for (name, column) in chunk.timelines() {
            let raw = column.times_raw();
            let kind = TimelineKind::of(column.timeline().typ());
            if let (Some(lo), Some(hi)) = (raw.iter().min(), raw.iter().max()) {
                let entry = self.timelines.entry(name.to_string()).or_insert((kind, *lo, *hi));
                entry.1 = entry.1.min(*lo);
                entry.2 = entry.2.max(*hi);
            }
            times.push((name.to_string(), raw));
        }
        let entity = self.entities.entry(chunk.entity_path().clone()).or_default();
        for column in chunk.components().values() {
            if let Some(archetype) = column.descriptor.archetype {
                entity.archetypes.insert(archetype.short_name().to_owned());
            }
            let list = &column.list_array;
            let target = entity.components.entry(column.descriptor.component).or_default();
            for (i, row) in rows.iter().enumerate().take(list.len()) {
                if list.is_null(i) {
                    continue;
                }
                let cell = Cell {
                    row: *row,
                    array: list.value(i),
                };
                if chunk.is_static() {
                    if target.fixed.as_ref().is_none_or(|old| old.row < cell.row) {
                        target.fixed = Some(cell);
                    }
                } else {
                    for (timeline, raw) in &times {
                        if let Some(t) = raw.get(i) {
                            target
                                .temporal
                                .entry(timeline.clone())
                                .or_default()
                                .push((*t, cell.clone()));
                        }
                    }
                }
            }
        }
    }

    fn finish(&mut self) {
        for entity in self.entities.values_mut() {
            for column in entity.components.values_mut() {
                for cells in column.temporal.values_mut() {
                    cells.sort_by_key(|(t, cell)| (*t, cell.row));
                }
            }
        }
    }

    /// The recording id.
    pub fn id(&self) -> &str {
        &self.id
    }

    /// The application id it was logged under.
    pub fn application_id(&self) -> &str {
        &self.application_id
    }

    /// The recording name from its properties (`RecordingInfo`), when it has one.
    pub fn name(&self) -> Option<String> {
        let data = self.entities.get(&EntityPath::properties())?;
        let column = data
            .components
            .get(&archetypes::RecordingInfo::descriptor_name().component)?;
        let (_, array) = column.latest(&Query { at: None })?;
        let names = components::Name::from_arrow(array.as_ref()).ok()?;
        names.first().map(|n| n.0.as_str().to_owned())
    }

    /// The paths of every entity logged to (Rerun's reserved `/__…` ones left out).
    pub fn entities(&self) -> Vec<String> {
        self.entities
            .keys()
            .filter(|e| !e.is_reserved())
            .map(|e| e.to_string())
            .collect()
    }

    /// The recording's timelines by name, with the span of their times.
    pub fn timelines(&self) -> Vec<TimelineInfo> {
        self.timelines
            .iter()
            .map(|(name, (kind, lo, hi))| TimelineInfo {
                name: name.clone(),
                kind: *kind,
                min: kind.value(*lo),
                max: kind.value(*hi),
            })
            .collect()
    }

    /// The 3D content at `time` on `timeline` seen from `view` (which orients ribbons and sizes
    /// UI-point radii), with the default [`SceneOptions`].
    pub fn scene_at(&self, timeline: &str, time: f64, view: &View) -> Result<Scene, RrdError> {
        self.scene_at_with(timeline, time, view, &SceneOptions::default())
    }

    /// [`Self::scene_at`] with options.
    pub fn scene_at_with(
        &self,
        timeline: &str,
        time: f64,
        view: &View,
        options: &SceneOptions,
    ) -> Result<Scene, RrdError> {
        let query = self.query(timeline, time)?;
        Ok(self.build(query, view, options))
    }

    /// The static content alone (what shows on any timeline at any time).
    pub fn static_scene(&self, view: &View, options: &SceneOptions) -> Scene {
        self.build(Query { at: None }, view, options)
    }

    /// Axis-aligned bounds of everything drawn at `time` on `timeline` (`None` when nothing is),
    /// to frame a default camera.
    pub fn bounds(&self, timeline: &str, time: f64) -> Result<Option<Bounds>, RrdError> {
        let query = self.query(timeline, time)?;
        let camera = crate::camera::OrbitCamera::default();
        let view = View::orbit(&camera, 1280, 720);
        Ok(scene_bounds(&self.build(query, &view, &SceneOptions::default())))
    }

    fn query<'a>(&self, timeline: &'a str, time: f64) -> Result<Query<'a>, RrdError> {
        let Some((kind, _, _)) = self.timelines.get(timeline) else {
            return Err(RrdError::UnknownTimeline {
                name: timeline.to_owned(),
                known: self.timelines.keys().cloned().collect(),
            });
        };
        if !time.is_finite() {
            return Err(RrdError::InvalidTime {
                timeline: timeline.to_owned(),
                time,
            });
        }
        Ok(Query {
            at: Some((timeline, kind.raw(time))),
        })
    }

    fn warn_once(&self, key: String, message: impl FnOnce() -> String) {
        if let Ok(mut warned) = self.warned.lock()
            && warned.insert(key)
        {
            tracing::warn!("{}", message());
        }
    }

    fn build(&self, query: Query<'_>, view: &View, options: &SceneOptions) -> Scene {
        let mut builder = Builder {
            rec: self,
            query,
            view,
            options,
            clears: HashMap::new(),
            worlds: HashMap::new(),
            scene: Scene::new(),
            images: Vec::new(),
        };
        builder.run();
        builder.finish()
    }
}

/// Axis-aligned bounds of a scene's meshes, ghosts, ribbons, points and image planes.
pub fn scene_bounds(scene: &Scene) -> Option<Bounds> {
    let mut lo = Vector3::repeat(f64::INFINITY);
    let mut hi = Vector3::repeat(f64::NEG_INFINITY);
    let mut add = |p: [f64; 3], r: f64| {
        let p = Vector3::from(p);
        if p.iter().all(|c| c.is_finite()) {
            lo = lo.inf(&p.add_scalar(-r));
            hi = hi.sup(&p.add_scalar(r));
        }
    };
    let f64x3 = |p: [f32; 3]| p.map(f64::from);
    for v in scene.meshes.vertices.iter().chain(&scene.ghosts.vertices) {
        add(f64x3(v.position), 0.0);
    }
    for v in &scene.lines.vertices {
        add(f64x3(v.position), 0.0);
    }
    for p in &scene.points {
        add(f64x3(p.position), f64::from(p.size) / 2.0);
    }
    for image in &scene.images {
        for c in &image.corners {
            add([c.x, c.y, c.z], 0.0);
        }
    }
    (lo.x <= hi.x).then(|| (Point3::from(lo), Point3::from(hi)))
}

/// An `Asset3D` parsed (or why it could not be).
type ParsedAsset = Arc<Result<Vec<AssetMesh>, String>>;

/// A mesh parsed from an `Asset3D`, in the asset's frame.
#[derive(Debug)]
struct AssetMesh {
    positions: Vec<Point3<f64>>,
    triangles: Vec<[u32; 3]>,
    normals: Option<Vec<Vector3<f64>>>,
    /// Linear RGBA per vertex.
    colours: Option<Vec<[f32; 4]>>,
    /// Linear RGBA of the material.
    base: [f32; 4],
    asset_from_mesh: Matrix4<f64>,
}

/// An image waiting for its plane: planes on one pinhole are stacked by draw order.
struct PendingImage {
    pinhole: EntityPath,
    draw_order: f32,
    entity: EntityPath,
    width: u32,
    height: u32,
    rgba: Vec<u8>,
    opacity: f32,
}

/// A pinhole camera resolved at the query time.
#[derive(Debug, Clone, Copy)]
struct Camera {
    /// World from the optical frame (x right, y down, z forward; may scale).
    world_from_optical: Matrix4<f64>,
    /// `K⁻¹`: pixel (u, v, 1) to a ray in the optical frame.
    camera_from_image: Matrix3<f64>,
    resolution: [f64; 2],
    image_plane_distance: f64,
}

impl Camera {
    fn eye(&self) -> Point3<f64> {
        self.world_from_optical.transform_point(&Point3::origin())
    }

    /// The world point `depth` in front of the eye along pixel `(u, v)`.
    fn unproject(&self, u: f64, v: f64, depth: f64) -> Point3<f64> {
        let ray = self.camera_from_image * Vector3::new(u, v, 1.0);
        let ray = if ray.z.abs() > 1e-12 { ray / ray.z } else { ray };
        self.world_from_optical.transform_point(&Point3::from(ray * depth))
    }

    /// The corners (top left, top right, bottom right, bottom left) of a `width × height` image at 1 m.
    fn corners_at_one_metre(&self, width: f64, height: f64) -> [Point3<f64>; 4] {
        [(0.0, 0.0), (width, 0.0), (width, height), (0.0, height)].map(|(u, v)| self.unproject(u, v, 1.0))
    }
}

/// Archetypes with geometry this reader does not draw (warned about once per entity).
const UNSUPPORTED: [&str; 19] = [
    "Ellipsoids3D",
    "Capsules3D",
    "Cylinders3D",
    "InstancePoses3D",
    "CoordinateFrame",
    "GaussianSplats3D",
    "GridMap",
    "VoxelGridMap",
    "AssetVideo",
    "VideoFrameReference",
    "VideoStream",
    "EncodedDepthImage",
    "SegmentationImage",
    "Points2D",
    "LineStrips2D",
    "Boxes2D",
    "Arrows2D",
    "Ellipses2D",
    "Tensor",
];

/// Default colour of meshes and assets (sRGB).
const DEFAULT_MESH_SRGB: [u8; 4] = [190, 190, 190, 255];
/// Default colour of frustums (sRGB).
const DEFAULT_FRUSTUM_SRGB: [u8; 4] = [200, 200, 200, 255];
/// Default radius of points, lines, arrows and box edges (UI points).
const DEFAULT_RADIUS_UI: f64 = 1.5;
/// Default half width of frustum lines (UI points).
const DEFAULT_FRUSTUM_RADIUS_UI: f64 = 1.0;

struct Builder<'a> {
    rec: &'a Recording,
    query: Query<'a>,
    view: &'a View,
    options: &'a SceneOptions,
    /// The latest clear index affecting each entity (`None`: none).
    clears: HashMap<EntityPath, Option<Index>>,
    /// `world_from_entity` of each entity met.
    worlds: HashMap<EntityPath, Option<Matrix4<f64>>>,
    scene: Scene,
    images: Vec<PendingImage>,
}

impl Builder<'_> {
    fn run(&mut self) {
        let rec = self.rec;
        for (path, data) in &rec.entities {
            if path.is_reserved() {
                continue;
            }
            for name in &data.archetypes {
                if UNSUPPORTED.contains(&name.as_str()) {
                    rec.warn_once(format!("unsupported {name} {path}"), || {
                        format!("{path}: {name} is not drawn by the .rrd renderer")
                    });
                }
            }
            let pinhole = self.pinhole_of(path);
            // The pinhole entity's own pose is 3D; it and everything below it is image space.
            if let Some(camera_path) = &pinhole {
                if camera_path == path {
                    self.pinhole(path);
                }
                self.images(path, camera_path);
                continue;
            }
            if self.has_images(path) {
                rec.warn_once(format!("image without pinhole {path}"), || {
                    format!("{path}: an image not under a Pinhole is not drawn")
                });
            }
            let Some(world) = self.world_from(path) else {
                continue;
            };
            self.mesh(path, &world);
            self.asset(path, &world);
            self.points(path, &world);
            self.line_strips(path, &world);
            self.boxes(path, &world);
            self.arrows(path, &world);
            self.axes(path, &world);
        }
    }

    fn finish(mut self) -> Scene {
        // Planes on one camera stacked by draw order: later ones a little closer to the eye.
        let mut images = std::mem::take(&mut self.images);
        images.sort_by(|a, b| {
            a.draw_order
                .total_cmp(&b.draw_order)
                .then_with(|| a.pinhole.cmp(&b.pinhole))
                .then_with(|| a.entity.cmp(&b.entity))
        });
        let mut rank: HashMap<EntityPath, usize> = HashMap::new();
        for image in images {
            let Some(camera) = self.camera(&image.pinhole) else {
                continue;
            };
            let k = rank.entry(image.pinhole.clone()).or_default();
            let depth = camera.image_plane_distance * (1.0 - 0.002 * (*k).min(100) as f64);
            *k += 1;
            let eye = camera.eye();
            let corners = crate::draw::corners_at_depth(
                &eye,
                camera.corners_at_one_metre(f64::from(image.width), f64::from(image.height)),
                depth,
            );
            self.scene.images.push(ImagePlane {
                corners,
                width: image.width,
                height: image.height,
                rgba: image.rgba,
                opacity: image.opacity,
            });
        }
        self.scene
    }

    // --- Queries -------------------------------------------------------------------------------

    /// The latest clear index affecting `path`: its own `Clear`, or a recursive one of an ancestor.
    fn clear_index(&mut self, path: &EntityPath) -> Option<Index> {
        if let Some(index) = self.clears.get(path) {
            return *index;
        }
        let component = archetypes::Clear::descriptor_is_recursive().component;
        let mut best: Option<Index> = None;
        let mut at = Some(path.clone());
        while let Some(entity) = at {
            if let Some((index, array)) = self
                .rec
                .entities
                .get(&entity)
                .and_then(|d| d.components.get(&component))
                .and_then(|c| c.latest(&self.query))
            {
                let recursive = components::ClearIsRecursive::from_arrow(array.as_ref())
                    .ok()
                    .and_then(|v| v.first().map(|c| c.0.0))
                    .unwrap_or(false);
                if (&entity == path || recursive) && best.is_none_or(|b| index > b) {
                    best = Some(index);
                }
            }
            at = entity.parent();
        }
        self.clears.insert(path.clone(), best);
        best
    }

    /// The visible value of one component of `path`, deserialized; `None` when absent or cleared
    /// (`Some(empty)` when logged empty).
    fn read<C: Loggable>(&mut self, path: &EntityPath, descriptor: &ComponentDescriptor) -> Option<Vec<C>> {
        self.read_indexed(path, descriptor).map(|(_, v)| v)
    }

    fn read_indexed<C: Loggable>(
        &mut self,
        path: &EntityPath,
        descriptor: &ComponentDescriptor,
    ) -> Option<(Index, Vec<C>)> {
        let rec = self.rec;
        let (index, array) = rec
            .entities
            .get(path)?
            .components
            .get(&descriptor.component)?
            .latest(&self.query)?;
        if self.clear_index(path).is_some_and(|clear| index <= clear) {
            return None;
        }
        match C::from_arrow(array.as_ref()) {
            Ok(values) => Some((index, values)),
            Err(e) => {
                let component = descriptor.component;
                rec.warn_once(format!("decode {path} {component}"), || {
                    format!("{path}: cannot read {component}: {e}")
                });
                None
            }
        }
    }

    /// The first value of a component.
    fn mono<C: Loggable>(&mut self, path: &EntityPath, descriptor: &ComponentDescriptor) -> Option<C> {
        self.read::<C>(path, descriptor).and_then(|v| v.into_iter().next())
    }

    fn has(&mut self, path: &EntityPath, descriptor: &ComponentDescriptor) -> bool {
        let rec = self.rec;
        let Some((index, array)) = rec
            .entities
            .get(path)
            .and_then(|d| d.components.get(&descriptor.component))
            .and_then(|c| c.latest(&self.query))
        else {
            return false;
        };
        !array.is_empty() && self.clear_index(path).is_none_or(|clear| index > clear)
    }

    /// The nearest entity at or above `path` with a pinhole projection.
    fn pinhole_of(&mut self, path: &EntityPath) -> Option<EntityPath> {
        let descriptor = archetypes::Pinhole::descriptor_image_from_camera();
        let mut at = Some(path.clone());
        while let Some(entity) = at {
            if self.has(&entity, &descriptor) {
                return Some(entity);
            }
            at = entity.parent();
        }
        None
    }

    fn has_images(&mut self, path: &EntityPath) -> bool {
        self.has(path, &archetypes::EncodedImage::descriptor_blob())
            || self.has(path, &archetypes::Image::descriptor_buffer())
            || self.has(path, &archetypes::DepthImage::descriptor_buffer())
    }

    /// `world_from_entity`: the entity's and its ancestors' transforms; `None` when one of them
    /// is invalid (Rerun then does not draw the subtree).
    fn world_from(&mut self, path: &EntityPath) -> Option<Matrix4<f64>> {
        if let Some(m) = self.worlds.get(path) {
            return *m;
        }
        let parent = match path.parent() {
            Some(parent) => self.world_from(&parent),
            None => Some(Matrix4::identity()),
        };
        let world = match (parent, self.local_transform(path)) {
            (Some(parent), Ok(local)) => Some(parent * local),
            (None, _) => None,
            (Some(_), Err(message)) => {
                self.rec.warn_once(format!("transform {path}"), || {
                    format!("{path}: {message}: the entity and its children are not drawn")
                });
                None
            }
        };
        self.worlds.insert(path.clone(), world);
        world
    }

    /// The latest row (index) that holds any of `descriptors` on `path`, not cleared: Rerun
    /// reads transforms atomically, all components from that one row.
    fn atomic_row(&mut self, path: &EntityPath, descriptors: &[ComponentDescriptor]) -> Option<Index> {
        let data = self.rec.entities.get(path)?;
        let row = descriptors
            .iter()
            .filter_map(|d| {
                data.components
                    .get(&d.component)?
                    .latest(&self.query)
                    .map(|(index, _)| index)
            })
            .max()?;
        self.clear_index(path).is_none_or(|clear| row > clear).then_some(row)
    }

    /// The first value of a component in the row `row`, `None` when that row does not hold it.
    fn mono_in_row<C: Loggable>(
        &mut self,
        path: &EntityPath,
        descriptor: &ComponentDescriptor,
        row: Index,
    ) -> Option<C> {
        let (index, values) = self.read_indexed::<C>(path, descriptor)?;
        if index == row { values.into_iter().next() } else { None }
    }

    /// The entity's own `Transform3D` (parent from entity), read atomically as Rerun does; an
    /// error for transforms Rerun rejects (zero scale or axis, singular matrix).
    fn local_transform(&mut self, path: &EntityPath) -> Result<Matrix4<f64>, String> {
        use archetypes::Transform3D as T;
        // A transform on the root has no parent to relate to: Rerun ignores it.
        if path.is_root() {
            return Ok(Matrix4::identity());
        }
        let descriptors = [
            T::descriptor_translation(),
            T::descriptor_rotation_axis_angle(),
            T::descriptor_quaternion(),
            T::descriptor_scale(),
            T::descriptor_mat3x3(),
            T::descriptor_relation(),
            T::descriptor_child_frame(),
            T::descriptor_parent_frame(),
        ];
        let Some(row) = self.atomic_row(path, &descriptors) else {
            return Ok(Matrix4::identity());
        };
        let [
            translation,
            axis_angle_d,
            quaternion_d,
            scale,
            mat3x3,
            relation,
            child_frame,
            parent_frame,
        ] = descriptors;
        if self.has(path, &child_frame) || self.has(path, &parent_frame) {
            self.rec.warn_once(format!("frames {path}"), || {
                format!("{path}: named transform frames are not supported; the transform applies to the entity path")
            });
        }
        let mut m = Matrix4::identity();
        if let Some(t) = self.mono_in_row::<components::Translation3D>(path, &translation, row) {
            m *= Matrix4::new_translation(&vec3(t.0.0));
        }
        if let Some(r) = self.mono_in_row::<components::RotationAxisAngle>(path, &axis_angle_d, row) {
            m *= axis_angle(&r.0)
                .ok_or("an axis-angle rotation with a zero axis")?
                .to_homogeneous();
        }
        if let Some(q) = self.mono_in_row::<components::RotationQuat>(path, &quaternion_d, row) {
            m *= quaternion(q.0.0).ok_or("a zero quaternion")?.to_homogeneous();
        }
        if let Some(s) = self.mono_in_row::<components::Scale3D>(path, &scale, row) {
            let s = vec3(s.0.0);
            if s == Vector3::zeros() {
                return Err("a zero scale".to_owned());
            }
            m *= Matrix4::new_nonuniform_scaling(&s);
        }
        if let Some(mat) = self.mono_in_row::<components::TransformMat3x3>(path, &mat3x3, row) {
            let mat = mat3(mat.0.0);
            if mat.determinant() == 0.0 {
                return Err("a singular mat3x3".to_owned());
            }
            m *= mat.to_homogeneous();
        }
        if self.mono_in_row::<components::TransformRelation>(path, &relation, row)
            == Some(components::TransformRelation::ChildFromParent)
        {
            m = m
                .try_inverse()
                .ok_or("a child-from-parent transform that cannot be inverted")?;
        }
        if m.iter().all(|v: &f64| v.is_finite()) {
            Ok(m)
        } else {
            Err("a transform that is not finite".to_owned())
        }
    }

    // --- Sizes and colours ---------------------------------------------------------------------

    /// Metres per pixel at `p` for the options' viewport.
    fn metres_per_pixel(&self, p: &Point3<f64>) -> f64 {
        let distance = (p - self.view.eye).norm();
        let focal = self.view.clip_from_view[(1, 1)].abs().max(1e-6);
        2.0 * distance / (focal * f64::from(self.options.viewport_height.max(1)))
    }

    /// A Rerun radius (positive: metres, negative: UI points) as a width in metres at `p`.
    fn width(&self, radius: f64, p: &Point3<f64>) -> f64 {
        let r = if radius >= 0.0 {
            radius
        } else {
            -radius * self.metres_per_pixel(p)
        };
        2.0 * r
    }

    fn radii(&mut self, path: &EntityPath, descriptor: &ComponentDescriptor) -> Vec<f64> {
        self.read::<components::Radius>(path, descriptor)
            .unwrap_or_default()
            .into_iter()
            .map(|r| f64::from(r.0.0))
            .filter(|r| r.is_finite())
            .collect()
    }

    fn colours(&mut self, path: &EntityPath, descriptor: &ComponentDescriptor) -> Vec<[f32; 4]> {
        self.read::<components::Color>(path, descriptor)
            .unwrap_or_default()
            .into_iter()
            .map(|c| linear_rgba(c.0.to_array()))
            .collect()
    }

    // --- 3D archetypes -------------------------------------------------------------------------

    fn mesh(&mut self, path: &EntityPath, world: &Matrix4<f64>) {
        use archetypes::Mesh3D as M;
        let Some(positions) = self.read::<components::Position3D>(path, &M::descriptor_vertex_positions()) else {
            return;
        };
        let positions: Vec<Point3<f64>> = positions.iter().map(|p| Point3::from(vec3(p.0.0))).collect();
        let triangles: Vec<[u32; 3]> =
            match self.read::<components::TriangleIndices>(path, &M::descriptor_triangle_indices()) {
                Some(t) if !t.is_empty() => t.iter().map(|t| t.0.0).collect(),
                _ => (0..(positions.len() / 3) as u32)
                    .map(|k| [3 * k, 3 * k + 1, 3 * k + 2])
                    .collect(),
            };
        let normals: Option<Vec<Vector3<f64>>> = self
            .read::<components::Vector3D>(path, &M::descriptor_vertex_normals())
            .map(|n| n.iter().map(|n| vec3(n.0.0)).collect())
            .filter(|n: &Vec<_>| n.len() == positions.len());
        let vertex_colours = self.colours(path, &M::descriptor_vertex_colors());
        let albedo = self
            .mono::<components::AlbedoFactor>(path, &M::descriptor_albedo_factor())
            .map(|a| linear_rgba(a.0.to_array()));
        let (colours, base) = if vertex_colours.len() == positions.len() {
            let factor = albedo.unwrap_or([1.0; 4]);
            (
                Some(vertex_colours.iter().map(|c| mul(*c, factor)).collect::<Vec<_>>()),
                factor,
            )
        } else {
            (None, albedo.unwrap_or(linear_rgba(DEFAULT_MESH_SRGB)))
        };
        add_mesh(
            &mut self.scene,
            world,
            &positions,
            &triangles,
            normals.as_deref(),
            colours.as_deref(),
            base,
        );
    }

    fn asset(&mut self, path: &EntityPath, world: &Matrix4<f64>) {
        use archetypes::Asset3D as A;
        let Some((index, blobs)) = self.read_indexed::<components::Blob>(path, &A::descriptor_blob()) else {
            return;
        };
        let Some(blob) = blobs.first() else {
            return;
        };
        let media = self
            .mono::<components::MediaType>(path, &A::descriptor_media_type())
            .map(|m| m.0.as_str().to_owned());
        let albedo = self
            .mono::<components::AlbedoFactor>(path, &A::descriptor_albedo_factor())
            .map(|a| linear_rgba(a.0.to_array()));
        let rec = self.rec;
        let cached = rec.assets.lock().ok().and_then(|a| a.get(&index.row).cloned());
        let parsed = cached.unwrap_or_else(|| {
            let parsed = Arc::new(parse_asset(&blob.0, media.as_deref()));
            if let Ok(mut assets) = rec.assets.lock() {
                assets.insert(index.row, Arc::clone(&parsed));
            }
            parsed
        });
        match parsed.as_ref() {
            Ok(meshes) => {
                for mesh in meshes {
                    let base = match albedo {
                        Some(factor) => mul(mesh.base, factor),
                        None => mesh.base,
                    };
                    add_mesh(
                        &mut self.scene,
                        &(world * mesh.asset_from_mesh),
                        &mesh.positions,
                        &mesh.triangles,
                        mesh.normals.as_deref(),
                        mesh.colours.as_deref(),
                        base,
                    );
                }
            }
            Err(message) => rec.warn_once(format!("asset {path}"), || {
                format!("{path}: Asset3D not drawn: {message}")
            }),
        }
    }

    fn points(&mut self, path: &EntityPath, world: &Matrix4<f64>) {
        use archetypes::Points3D as P;
        let Some(positions) = self.read::<components::Position3D>(path, &P::descriptor_positions()) else {
            return;
        };
        let radii = self.radii(path, &P::descriptor_radii());
        let colours = self.colours(path, &P::descriptor_colors());
        let auto = auto_colour(path);
        for (i, p) in positions.iter().enumerate() {
            let p = world.transform_point(&Point3::from(vec3(p.0.0)));
            let radius = clamped(&radii, i).unwrap_or(-DEFAULT_RADIUS_UI);
            self.scene.points.push(PointInstance {
                position: f32x3(&p),
                size: self.width(radius, &p) as f32,
                colour: clamped(&colours, i).unwrap_or(auto),
            });
        }
    }

    fn line_strips(&mut self, path: &EntityPath, world: &Matrix4<f64>) {
        use archetypes::LineStrips3D as L;
        let Some(strips) = self.read::<components::LineStrip3D>(path, &L::descriptor_strips()) else {
            return;
        };
        let radii = self.radii(path, &L::descriptor_radii());
        let colours = self.colours(path, &L::descriptor_colors());
        let auto = auto_colour(path);
        for (i, strip) in strips.iter().enumerate() {
            let points: Vec<Point3<f64>> = strip
                .0
                .iter()
                .map(|p| world.transform_point(&Point3::from(vec3(p.0))))
                .collect();
            let radius = clamped(&radii, i).unwrap_or(-DEFAULT_RADIUS_UI);
            let colour = clamped(&colours, i).unwrap_or(auto);
            self.polyline(&points, radius, colour);
        }
    }

    /// A polyline one segment at a time, each facing the eye and sized at its middle.
    fn polyline(&mut self, points: &[Point3<f64>], radius: f64, colour: [f32; 4]) {
        for pair in points.windows(2) {
            let mid = Point3::from((pair[0].coords + pair[1].coords) / 2.0);
            let width = self.width(radius, &mid);
            let dir = self.view.direction_to(&mid);
            self.scene.lines.polyline(pair, width, &dir, colour, false);
        }
    }

    fn boxes(&mut self, path: &EntityPath, world: &Matrix4<f64>) {
        use archetypes::Boxes3D as B;
        let Some(half_sizes) = self.read::<components::HalfSize3D>(path, &B::descriptor_half_sizes()) else {
            return;
        };
        let centres: Vec<Vector3<f64>> = self
            .read::<components::Translation3D>(path, &B::descriptor_centers())
            .unwrap_or_default()
            .iter()
            .map(|c| vec3(c.0.0))
            .collect();
        let quaternions: Vec<UnitQuaternion<f64>> = self
            .read::<components::RotationQuat>(path, &B::descriptor_quaternions())
            .unwrap_or_default()
            .iter()
            .map(|q| quaternion(q.0.0).unwrap_or_else(UnitQuaternion::identity))
            .collect();
        let axis_angles: Vec<UnitQuaternion<f64>> = self
            .read::<components::RotationAxisAngle>(path, &B::descriptor_rotation_axis_angles())
            .unwrap_or_default()
            .iter()
            .map(|r| axis_angle(&r.0).unwrap_or_else(UnitQuaternion::identity))
            .collect();
        let colours = self.colours(path, &B::descriptor_colors());
        let radii = self.radii(path, &B::descriptor_radii());
        let fill = self.mono::<components::FillMode>(path, &B::descriptor_fill_mode());
        let wireframe = matches!(
            fill,
            Some(components::FillMode::MajorWireframe | components::FillMode::DenseWireframe)
        );
        let auto = auto_colour(path);
        let (corners, triangles) = unit_cube();
        for (i, half) in half_sizes.iter().enumerate() {
            let half = vec3(half.0.0);
            let centre = clamped(&centres, i).unwrap_or_else(Vector3::zeros);
            let rotation = clamped(&axis_angles, i).unwrap_or_else(UnitQuaternion::identity)
                * clamped(&quaternions, i).unwrap_or_else(UnitQuaternion::identity);
            let pose = world
                * Matrix4::new_translation(&centre)
                * rotation.to_homogeneous()
                * Matrix4::new_nonuniform_scaling(&half);
            let colour = clamped(&colours, i).unwrap_or(auto);
            if wireframe {
                let radius = clamped(&radii, i).unwrap_or(-DEFAULT_RADIUS_UI);
                for [a, b] in CUBE_EDGES {
                    if let (Some(a), Some(b)) = (corners.get(a), corners.get(b)) {
                        let ends = [pose.transform_point(a), pose.transform_point(b)];
                        self.polyline(&ends, radius, colour);
                    }
                }
            } else {
                add_mesh(&mut self.scene, &pose, &corners, &triangles, None, None, colour);
            }
        }
    }

    fn arrows(&mut self, path: &EntityPath, world: &Matrix4<f64>) {
        use archetypes::Arrows3D as A;
        let Some(vectors) = self.read::<components::Vector3D>(path, &A::descriptor_vectors()) else {
            return;
        };
        let origins: Vec<Vector3<f64>> = self
            .read::<components::Position3D>(path, &A::descriptor_origins())
            .unwrap_or_default()
            .iter()
            .map(|o| vec3(o.0.0))
            .collect();
        let radii = self.radii(path, &A::descriptor_radii());
        let colours = self.colours(path, &A::descriptor_colors());
        let auto = auto_colour(path);
        for (i, v) in vectors.iter().enumerate() {
            let origin = Point3::from(clamped(&origins, i).unwrap_or_else(Vector3::zeros));
            let tip = origin + vec3(v.0.0);
            let (origin, tip) = (world.transform_point(&origin), world.transform_point(&tip));
            let along = tip - origin;
            let length = along.norm();
            if length < 1e-9 {
                continue;
            }
            let radius = clamped(&radii, i).unwrap_or(-DEFAULT_RADIUS_UI);
            let colour = clamped(&colours, i).unwrap_or(auto);
            self.polyline(&[origin, tip], radius, colour);
            // The head: two strokes back from the tip, in the plane facing the eye.
            let dir = along / length;
            let side = dir
                .cross(&self.view.direction_to(&tip))
                .try_normalize(1e-12)
                .unwrap_or_else(|| dir.cross(&Vector3::z()).try_normalize(1e-12).unwrap_or(Vector3::x()));
            let head = (0.2 * length).min(6.0 * self.width(radius, &tip).max(1e-6));
            for s in [-1.0, 1.0] {
                let back = tip - dir * head + side * (s * head * 0.5);
                self.polyline(&[tip, back], radius, colour);
            }
        }
    }

    fn axes(&mut self, path: &EntityPath, world: &Matrix4<f64>) {
        use archetypes::TransformAxes3D as X;
        let Some(length) = self.mono::<components::AxisLength>(path, &X::descriptor_axis_length()) else {
            return;
        };
        let show = self
            .mono::<components::ShowLabels>(path, &X::descriptor_show_frame())
            .is_none_or(|s| s.0.0);
        let length = f64::from(length.0.0);
        if !(show && length.is_finite() && length > 0.0) {
            return;
        }
        let origin = world.transform_point(&Point3::origin());
        let axes = [0, 1, 2].map(|k| world.fixed_view::<3, 1>(0, k).into_owned());
        let dir = self.view.direction_to(&origin);
        self.scene.lines.axes(&origin, axes, length, &dir);
    }

    // --- Cameras and images --------------------------------------------------------------------

    fn camera(&mut self, path: &EntityPath) -> Option<Camera> {
        use archetypes::Pinhole as P;
        // Intrinsics and resolution are read atomically (Rerun's rule for projections).
        let projection = [P::descriptor_image_from_camera(), P::descriptor_resolution()];
        let row = self.atomic_row(path, &projection)?;
        let [image_from_camera, resolution] = projection;
        let k = mat3(
            self.mono_in_row::<components::PinholeProjection>(path, &image_from_camera, row)?
                .0
                .0,
        );
        let camera_from_image = k.try_inverse()?;
        let resolution = self
            .mono_in_row::<components::Resolution>(path, &resolution, row)
            .map(|r| r.0.0.map(f64::from))
            .filter(|r| r.iter().all(|v| v.is_finite() && *v > 0.0))
            .unwrap_or([2.0 * k[(0, 2)], 2.0 * k[(1, 2)]]);
        let xyz = self
            .mono::<components::ViewCoordinates>(path, &P::descriptor_camera_xyz())
            .map_or([ViewDir::Right, ViewDir::Down, ViewDir::Forward], |v| v.0.0);
        let distance = self
            .mono::<components::ImagePlaneDistance>(path, &P::descriptor_image_plane_distance())
            .map_or(1.0, |d| f64::from(d.0.0));
        let distance = if distance.is_finite() && distance > 0.0 {
            distance
        } else {
            1.0
        };
        let world_from_camera = self.world_from(path)?;
        Some(Camera {
            world_from_optical: world_from_camera * camera_from_optical(xyz).to_homogeneous(),
            camera_from_image,
            resolution,
            image_plane_distance: distance,
        })
    }

    fn pinhole(&mut self, path: &EntityPath) {
        use archetypes::Pinhole as P;
        let Some(camera) = self.camera(path) else {
            self.rec.warn_once(format!("pinhole {path}"), || {
                format!("{path}: a Pinhole whose image_from_camera cannot be inverted is not drawn")
            });
            return;
        };
        let colour = self
            .mono::<components::Color>(path, &P::descriptor_color())
            .map_or(linear_rgba(DEFAULT_FRUSTUM_SRGB), |c| linear_rgba(c.0.to_array()));
        let radius = self
            .mono::<components::Radius>(path, &P::descriptor_line_width())
            .map(|r| f64::from(r.0.0))
            .filter(|r| r.is_finite())
            .unwrap_or(-DEFAULT_FRUSTUM_RADIUS_UI);
        let eye = camera.eye();
        let [w, h] = camera.resolution;
        let corners = camera.corners_at_one_metre(w, h);
        let depth = camera.image_plane_distance;
        let far = crate::draw::corners_at_depth(&eye, corners, depth);
        let centre = Point3::from(far.iter().map(|c| c.coords).sum::<Vector3<f64>>() / 4.0);
        let width = self.width(radius, &Point3::from((eye.coords + centre.coords) / 2.0));
        let dir = self.view.direction_to(&eye);
        self.scene.lines.frustum(&eye, corners, depth, width, &dir, colour);
    }

    /// Images on `path`, drawn on the plane of the pinhole `camera` (or back-projected).
    fn images(&mut self, path: &EntityPath, camera: &EntityPath) {
        self.encoded_image(path, camera);
        self.raw_image(path, camera);
        self.depth_image(path, camera);
    }

    fn encoded_image(&mut self, path: &EntityPath, camera: &EntityPath) {
        use archetypes::EncodedImage as E;
        let Some(blob) = self.mono::<components::Blob>(path, &E::descriptor_blob()) else {
            return;
        };
        let media = self
            .mono::<components::MediaType>(path, &E::descriptor_media_type())
            .map(|m| m.0.as_str().to_owned());
        let decoded = decode_encoded(&blob.0, media.as_deref());
        let look = [E::descriptor_opacity(), E::descriptor_draw_order()];
        self.queue_image(path, camera, "EncodedImage", &look, decoded);
    }

    fn raw_image(&mut self, path: &EntityPath, camera: &EntityPath) {
        use archetypes::Image as I;
        let Some(buffer) = self.mono::<components::ImageBuffer>(path, &I::descriptor_buffer()) else {
            return;
        };
        let Some(format) = self.mono::<components::ImageFormat>(path, &I::descriptor_format()) else {
            return;
        };
        let decoded = decode_raw(&buffer.0.0, &format.0).map(|rgba| (format.0.width, format.0.height, rgba));
        let look = [I::descriptor_opacity(), I::descriptor_draw_order()];
        self.queue_image(path, camera, "Image", &look, decoded);
    }

    /// Queues `path`'s decoded picture (width, height, RGBA) for the plane of the pinhole
    /// `camera`, with the archetype's opacity and draw order (`look`: their descriptors); a picture
    /// that did not decode is warned about once.
    fn queue_image(
        &mut self,
        path: &EntityPath,
        camera: &EntityPath,
        archetype: &str,
        [opacity, draw_order]: &[ComponentDescriptor; 2],
        decoded: Result<(u32, u32, Vec<u8>), String>,
    ) {
        let opacity = self.mono::<components::Opacity>(path, opacity).map_or(1.0, |o| o.0.0);
        let draw_order = self
            .mono::<components::DrawOrder>(path, draw_order)
            .map_or(components::DrawOrder::DEFAULT_IMAGE.0.0, |d| d.0.0);
        match decoded {
            Ok((width, height, rgba)) => self.images.push(PendingImage {
                pinhole: camera.clone(),
                draw_order,
                entity: path.clone(),
                width,
                height,
                rgba,
                opacity,
            }),
            Err(message) => self.rec.warn_once(format!("{archetype} {path}"), || {
                format!("{path}: {archetype} not drawn: {message}")
            }),
        }
    }

    fn depth_image(&mut self, path: &EntityPath, camera_path: &EntityPath) {
        use archetypes::DepthImage as D;
        let Some(buffer) = self.mono::<components::ImageBuffer>(path, &D::descriptor_buffer()) else {
            return;
        };
        let Some(format) = self.mono::<components::ImageFormat>(path, &D::descriptor_format()) else {
            return;
        };
        let Some(camera) = self.camera(camera_path) else {
            return;
        };
        let meter = self
            .mono::<components::DepthMeter>(path, &D::descriptor_meter())
            .map_or(1.0, |m| f64::from(m.0.0));
        let fill = self
            .mono::<components::FillRatio>(path, &D::descriptor_point_fill_ratio())
            .map_or(1.0, |f| f64::from(f.0.0));
        let format = format.0;
        let values = match depth_values(&buffer.0.0, &format) {
            Ok(values) => values,
            Err(message) => {
                self.rec.warn_once(format!("depth {path}"), || {
                    format!("{path}: DepthImage not drawn: {message}")
                });
                return;
            }
        };
        if !(meter.is_finite() && meter > 0.0) {
            return;
        }
        let (w, h) = (format.width as usize, format.height as usize);
        let stride = ((w * h) as f64 / self.options.max_depth_points.max(1) as f64)
            .sqrt()
            .ceil()
            .max(1.0) as usize;
        let depth_at = |u: usize, v: usize| {
            values
                .get(v * w + u)
                .map(|d| d / meter)
                .filter(|d| d.is_finite() && *d > 0.0)
        };
        let mut samples = Vec::new();
        for v in (0..h).step_by(stride) {
            for u in (0..w).step_by(stride) {
                if let Some(d) = depth_at(u, v) {
                    samples.push((u, v, d));
                }
            }
        }
        let (lo, hi) = samples.iter().fold((f64::INFINITY, f64::NEG_INFINITY), |(lo, hi), s| {
            (lo.min(s.2), hi.max(s.2))
        });
        // Pixel footprint at 1 m: the distance between neighbouring pixels' rays.
        let pixel = (camera.unproject(1.0, 0.0, 1.0) - camera.unproject(0.0, 0.0, 1.0)).norm();
        for (u, v, d) in samples {
            let p = camera.unproject(u as f64 + 0.5, v as f64 + 0.5, d);
            let x = if hi > lo { (d - lo) / (hi - lo) } else { 0.5 };
            self.scene.points.push(PointInstance {
                position: f32x3(&p),
                size: (fill * d * pixel * stride as f64) as f32,
                colour: turbo(x),
            });
        }
    }
}

// --- Geometry helpers ----------------------------------------------------------------------------

fn vec3(v: [f32; 3]) -> Vector3<f64> {
    Vector3::new(f64::from(v[0]), f64::from(v[1]), f64::from(v[2]))
}

fn f32x3(p: &Point3<f64>) -> [f32; 3] {
    [p.x as f32, p.y as f32, p.z as f32]
}

/// A column-major 3×3 matrix.
fn mat3(flat: [f32; 9]) -> Matrix3<f64> {
    Matrix3::from_column_slice(&flat.map(f64::from))
}

/// A rotation from xyzw (normalised); `None` when zero or not finite.
fn quaternion(xyzw: [f32; 4]) -> Option<UnitQuaternion<f64>> {
    let [x, y, z, w] = xyzw.map(f64::from);
    let q = Quaternion::new(w, x, y, z);
    (q.norm() > 1e-12 && q.coords.iter().all(|c| c.is_finite())).then(|| UnitQuaternion::from_quaternion(q))
}

/// A rotation about an axis (not necessarily unit); `None` when the axis is zero or not finite.
fn axis_angle(r: &re_sdk_types::datatypes::RotationAxisAngle) -> Option<UnitQuaternion<f64>> {
    let angle = f64::from(r.angle.radians);
    let axis = nalgebra::Unit::try_new(vec3(r.axis.0), 1e-12)?;
    angle.is_finite().then(|| UnitQuaternion::from_axis_angle(&axis, angle))
}

/// The camera frame (axes as `camera_xyz` says) from the optical frame (right, down, forward).
fn camera_from_optical(xyz: [ViewDir; 3]) -> Matrix3<f64> {
    let in_optical = |d: ViewDir| match d {
        ViewDir::Right => Vector3::x(),
        ViewDir::Left => -Vector3::x(),
        ViewDir::Down => Vector3::y(),
        ViewDir::Up => -Vector3::y(),
        ViewDir::Forward => Vector3::z(),
        ViewDir::Back => -Vector3::z(),
    };
    // Rows: each camera axis in optical coordinates.
    let columns: [Vector3<f64>; 3] = xyz.map(in_optical);
    let optical_from_camera = Matrix3::from_columns(&columns);
    if optical_from_camera.determinant().abs() < 0.5 {
        // A degenerate convention (an axis given twice): fall back to RDF.
        return Matrix3::identity();
    }
    optical_from_camera.transpose()
}

/// The value at `i`, else the last one (Rerun's clamping of short component batches).
fn clamped<T: Copy>(values: &[T], i: usize) -> Option<T> {
    values.get(i).or(values.last()).copied()
}

/// Corners of the cube [-1, 1]³ and its 12 outward (counter-clockwise) triangles.
fn unit_cube() -> (Vec<Point3<f64>>, Vec<[u32; 3]>) {
    let corners = (0..8)
        .map(|i| {
            let s = |bit: u32| if i & bit == 0 { -1.0 } else { 1.0 };
            Point3::new(s(1), s(2), s(4))
        })
        .collect();
    let faces: [[u32; 4]; 6] = [
        [0, 2, 3, 1],
        [4, 5, 7, 6],
        [0, 1, 5, 4],
        [2, 6, 7, 3],
        [0, 4, 6, 2],
        [1, 3, 7, 5],
    ];
    let triangles = faces
        .iter()
        .flat_map(|f| [[f[0], f[1], f[2]], [f[0], f[2], f[3]]])
        .collect();
    (corners, triangles)
}

/// The cube's 12 edges (corner indices of [`unit_cube`]).
const CUBE_EDGES: [[usize; 2]; 12] = [
    [0, 1],
    [2, 3],
    [4, 5],
    [6, 7],
    [0, 2],
    [1, 3],
    [4, 6],
    [5, 7],
    [0, 4],
    [1, 5],
    [2, 6],
    [3, 7],
];

/// Adds a mesh placed by `world_from_mesh` (any affine map): opaque triangles to the meshes,
/// translucent ones (any corner's alpha below 1) to the ghosts. Corner normals are the given
/// vertex normals (mapped by the normal matrix) or the face's; `colours` per vertex, else
/// `base`. Triangles with an index out of range or no area are skipped; returns how many were added.
fn add_mesh(
    scene: &mut Scene,
    world_from_mesh: &Matrix4<f64>,
    positions: &[Point3<f64>],
    triangles: &[[u32; 3]],
    normals: Option<&[Vector3<f64>]>,
    colours: Option<&[[f32; 4]]>,
    base: [f32; 4],
) -> usize {
    let linear = world_from_mesh.fixed_view::<3, 3>(0, 0).into_owned();
    let mirrored = linear.determinant() < 0.0;
    let normal_matrix = linear.try_inverse().map(|m| m.transpose());
    let world: Vec<Point3<f64>> = positions.iter().map(|p| world_from_mesh.transform_point(p)).collect();
    let mut added = 0;
    for t in triangles {
        // Keep the winding counter-clockwise from outside under a mirroring transform.
        let t = if mirrored { [t[0], t[2], t[1]] } else { *t };
        let corner = |i: u32| world.get(i as usize).copied();
        let (Some(a), Some(b), Some(c)) = (corner(t[0]), corner(t[1]), corner(t[2])) else {
            continue;
        };
        let Some(face) = (b - a).cross(&(c - a)).try_normalize(1e-18) else {
            continue;
        };
        let vertex = |i: u32, p: Point3<f64>| {
            let n = normals
                .and_then(|n| n.get(i as usize))
                .zip(normal_matrix.as_ref())
                .and_then(|(n, m)| (m * n).try_normalize(1e-12))
                .filter(|n| n.iter().all(|c| c.is_finite()))
                .unwrap_or(face);
            let colour = colours.and_then(|c| c.get(i as usize)).copied().unwrap_or(base);
            MeshVertex {
                position: f32x3(&p),
                normal: [n.x as f32, n.y as f32, n.z as f32],
                colour,
            }
        };
        let corners = [vertex(t[0], a), vertex(t[1], b), vertex(t[2], c)];
        let batch = if corners.iter().any(|v| v.colour[3] < 0.999) {
            &mut scene.ghosts
        } else {
            &mut scene.meshes
        };
        batch.vertices.extend(corners);
        added += 1;
    }
    added
}

// --- Colours -------------------------------------------------------------------------------------

fn srgb_to_linear(c: f32) -> f32 {
    if c <= 0.04045 {
        c / 12.92
    } else {
        ((c + 0.055) / 1.055).powf(2.4)
    }
}

/// sRGB bytes with linear alpha (Rerun's colours) to linear RGBA.
fn linear_rgba(rgba: [u8; 4]) -> [f32; 4] {
    let [r, g, b, a] = rgba.map(|c| f32::from(c) / 255.0);
    [srgb_to_linear(r), srgb_to_linear(g), srgb_to_linear(b), a]
}

fn mul(a: [f32; 4], b: [f32; 4]) -> [f32; 4] {
    [a[0] * b[0], a[1] * b[1], a[2] * b[2], a[3] * b[3]]
}

/// A colour per entity path, from a hash of it (golden-ratio hues, as Rerun's viewer picks them).
fn auto_colour(path: &EntityPath) -> [f32; 4] {
    let hash = path.to_string().bytes().fold(0xcbf2_9ce4_8422_2325_u64, |h, b| {
        (h ^ u64::from(b)).wrapping_mul(0x0100_0000_01b3)
    });
    let hue = ((hash % 4096) as f64 * 0.618_033_988_749_895).fract();
    let (s, v) = (0.7, 0.9);
    let h6 = hue * 6.0;
    let c = v * s;
    let x = c * (1.0 - (h6 % 2.0 - 1.0).abs());
    let (r, g, b) = match h6 as u32 {
        0 => (c, x, 0.0),
        1 => (x, c, 0.0),
        2 => (0.0, c, x),
        3 => (0.0, x, c),
        4 => (x, 0.0, c),
        _ => (c, 0.0, x),
    };
    let m = v - c;
    let byte = |f: f64| ((f + m) * 255.0).round().clamp(0.0, 255.0) as u8;
    linear_rgba([byte(r), byte(g), byte(b), 255])
}

/// The turbo colour map at `x` in 0–1 (a polynomial fit), linear RGBA.
fn turbo(x: f64) -> [f32; 4] {
    let x = x.clamp(0.0, 1.0);
    let poly = |c: [f64; 6]| c[0] + x * (c[1] + x * (c[2] + x * (c[3] + x * (c[4] + x * c[5]))));
    let r = poly([
        0.135_721_38,
        4.615_392_60,
        -42.660_322_58,
        132.131_082_34,
        -152.942_393_96,
        59.286_379_43,
    ]);
    let g = poly([
        0.091_402_61,
        2.194_188_39,
        4.842_966_58,
        -14.185_033_33,
        4.277_298_57,
        2.829_566_04,
    ]);
    let b = poly([
        0.106_673_30,
        12.641_946_08,
        -60.582_048_36,
        110.362_767_71,
        -89.903_109_12,
        27.348_249_73,
    ]);
    let byte = |f: f64| (f.clamp(0.0, 1.0) * 255.0).round() as u8;
    linear_rgba([byte(r), byte(g), byte(b), 255])
}

// --- Images --------------------------------------------------------------------------------------

/// Decodes a JPEG or PNG (by media type, else by its bytes) to RGBA8.
fn decode_encoded(bytes: &[u8], media: Option<&str>) -> Result<(u32, u32, Vec<u8>), String> {
    let format = match media {
        Some(components::MediaType::JPEG) => Some(image::ImageFormat::Jpeg),
        Some(components::MediaType::PNG) => Some(image::ImageFormat::Png),
        _ => image::guess_format(bytes).ok(),
    };
    let Some(format) = format else {
        return Err(format!("unknown image format (media type {})", media.unwrap_or("none")));
    };
    let decoded = image::load_from_memory_with_format(bytes, format).map_err(|e| e.to_string())?;
    let rgba = decoded.to_rgba8();
    Ok((rgba.width(), rgba.height(), rgba.into_raw()))
}

/// Reads channel values (0–1 for integers, as they are for floats) of a raw image.
fn channel_values(bytes: &[u8], datatype: ChannelDatatype, count: usize) -> Result<Vec<f64>, String> {
    let size = match datatype {
        ChannelDatatype::U8 | ChannelDatatype::I8 => 1,
        ChannelDatatype::U16 | ChannelDatatype::I16 | ChannelDatatype::F16 => 2,
        ChannelDatatype::U32 | ChannelDatatype::I32 | ChannelDatatype::F32 => 4,
        ChannelDatatype::U64 | ChannelDatatype::I64 | ChannelDatatype::F64 => 8,
    };
    if bytes.len() < count * size {
        return Err(format!("{} bytes for {count} {datatype} values", bytes.len()));
    }
    let values = bytes.chunks_exact(size).take(count).map(|b| {
        let mut le = [0u8; 8];
        le[..size].copy_from_slice(b);
        let u = u64::from_le_bytes(le);
        match datatype {
            ChannelDatatype::U8 | ChannelDatatype::U16 | ChannelDatatype::U32 | ChannelDatatype::U64 => u as f64,
            ChannelDatatype::I8 => f64::from(b[0] as i8),
            ChannelDatatype::I16 => f64::from(u as u16 as i16),
            ChannelDatatype::I32 => f64::from(u as u32 as i32),
            ChannelDatatype::I64 => u as i64 as f64,
            ChannelDatatype::F16 => half_to_f64(u as u16),
            ChannelDatatype::F32 => f64::from(f32::from_bits(u as u32)),
            ChannelDatatype::F64 => f64::from_bits(u),
        }
    });
    Ok(values.collect())
}

/// An IEEE half-precision float.
fn half_to_f64(bits: u16) -> f64 {
    let sign = if bits & 0x8000 != 0 { -1.0 } else { 1.0 };
    let exponent = i32::from((bits >> 10) & 0x1f);
    let mantissa = f64::from(bits & 0x3ff);
    match exponent {
        0 => sign * mantissa * 2f64.powi(-24),
        31 if mantissa == 0.0 => sign * f64::INFINITY,
        31 => f64::NAN,
        e => sign * (1.0 + mantissa / 1024.0) * 2f64.powi(e - 15),
    }
}

/// A raw `Image` (no chroma-subsampled pixel formats) to RGBA8.
fn decode_raw(bytes: &[u8], format: &re_sdk_types::datatypes::ImageFormat) -> Result<Vec<u8>, String> {
    if let Some(pixel_format) = format.pixel_format {
        return Err(format!("pixel format {pixel_format} is not supported"));
    }
    let model = format.color_model();
    let datatype = format.datatype();
    let channels = match model {
        ColorModel::L => 1,
        ColorModel::RGB | ColorModel::BGR => 3,
        ColorModel::RGBA | ColorModel::BGRA => 4,
    };
    let pixels = format.width as usize * format.height as usize;
    let values = channel_values(bytes, datatype, pixels * channels)?;
    let scale = match datatype {
        ChannelDatatype::U8 => 255.0,
        ChannelDatatype::U16 => 65535.0,
        ChannelDatatype::U32 => f64::from(u32::MAX),
        ChannelDatatype::I8 => 127.0,
        ChannelDatatype::I16 => 32767.0,
        ChannelDatatype::I32 => f64::from(i32::MAX),
        ChannelDatatype::U64
        | ChannelDatatype::I64
        | ChannelDatatype::F16
        | ChannelDatatype::F32
        | ChannelDatatype::F64 => 1.0,
    };
    let byte = |v: f64| ((v / scale).clamp(0.0, 1.0) * 255.0).round() as u8;
    let mut rgba = Vec::with_capacity(pixels * 4);
    for px in values.chunks_exact(channels) {
        let out = match (model, px) {
            (ColorModel::L, [l]) => [byte(*l), byte(*l), byte(*l), 255],
            (ColorModel::RGB, [r, g, b]) => [byte(*r), byte(*g), byte(*b), 255],
            (ColorModel::BGR, [b, g, r]) => [byte(*r), byte(*g), byte(*b), 255],
            (ColorModel::RGBA, [r, g, b, a]) => [byte(*r), byte(*g), byte(*b), byte(*a)],
            (ColorModel::BGRA, [b, g, r, a]) => [byte(*r), byte(*g), byte(*b), byte(*a)],
            _ => [0, 0, 0, 0],
        };
        rgba.extend_from_slice(&out);
    }
    Ok(rgba)
}

/// The raw values of a depth image (one channel).
fn depth_values(bytes: &[u8], format: &re_sdk_types::datatypes::ImageFormat) -> Result<Vec<f64>, String> {
    if let Some(pixel_format) = format.pixel_format {
        return Err(format!("pixel format {pixel_format} is not a depth format"));
    }
    channel_values(bytes, format.datatype(), format.width as usize * format.height as usize)
}

// --- Assets --------------------------------------------------------------------------------------

/// Parses an `Asset3D` blob by media type (else by its bytes).
fn parse_asset(bytes: &[u8], media: Option<&str>) -> Result<Vec<AssetMesh>, String> {
    let media = match media {
        Some(m) => m.to_owned(),
        None => guess_asset(bytes)
            .ok_or("no media type and the bytes are no known mesh format")?
            .to_owned(),
    };
    match media.as_str() {
        components::MediaType::GLB | components::MediaType::GLTF => parse_gltf(bytes),
        components::MediaType::STL => parse_stl(bytes),
        components::MediaType::OBJ => parse_obj(bytes),
        other => Err(format!(
            "media type {other} is not supported (GLB, glTF, STL and OBJ are)"
        )),
    }
}

fn guess_asset(bytes: &[u8]) -> Option<&'static str> {
    let head = String::from_utf8_lossy(bytes.get(..bytes.len().min(512))?);
    let trimmed = head.trim_start();
    if bytes.starts_with(b"glTF") || trimmed.starts_with('{') {
        Some(components::MediaType::GLB)
    } else if trimmed.starts_with("solid") || (bytes.len() >= 84 && bytes.len() % 50 == 34) {
        Some(components::MediaType::STL)
    } else if trimmed
        .lines()
        .any(|l| l.starts_with("v ") || l.starts_with("o ") || l.starts_with("mtllib"))
    {
        Some(components::MediaType::OBJ)
    } else {
        None
    }
}

fn parse_gltf(bytes: &[u8]) -> Result<Vec<AssetMesh>, String> {
    let gltf::Gltf { document, blob } = gltf::Gltf::from_slice(bytes).map_err(|e| e.to_string())?;
    let buffers = gltf::import_buffers(&document, None, blob).map_err(|e| e.to_string())?;
    let mut out = Vec::new();
    match document.default_scene().or_else(|| document.scenes().next()) {
        Some(scene) => {
            for node in scene.nodes() {
                gltf_node(&node, &Matrix4::identity(), &buffers, &mut out, 0);
            }
        }
        None => {
            for mesh in document.meshes() {
                gltf_mesh(&mesh, &Matrix4::identity(), &buffers, &mut out);
            }
        }
    }
    Ok(out)
}

fn gltf_node(
    node: &gltf::Node<'_>,
    parent: &Matrix4<f64>,
    buffers: &[gltf::buffer::Data],
    out: &mut Vec<AssetMesh>,
    depth: usize,
) {
    // Node graphs are trees; the depth limit guards against malformed cyclic files.
    if depth > 64 {
        return;
    }
    let local: Matrix4<f64> = Matrix4::from(node.transform().matrix()).cast();
    let world = parent * local;
    if let Some(mesh) = node.mesh() {
        gltf_mesh(&mesh, &world, buffers, out);
    }
    for child in node.children() {
        gltf_node(&child, &world, buffers, out, depth + 1);
    }
}

fn gltf_mesh(mesh: &gltf::Mesh<'_>, world: &Matrix4<f64>, buffers: &[gltf::buffer::Data], out: &mut Vec<AssetMesh>) {
    for primitive in mesh.primitives() {
        if primitive.mode() != gltf::mesh::Mode::Triangles {
            continue;
        }
        let reader = primitive.reader(|b| buffers.get(b.index()).map(|d| d.0.as_slice()));
        let Some(positions) = reader.read_positions() else {
            continue;
        };
        let positions: Vec<Point3<f64>> = positions.map(|p| Point3::from(vec3(p))).collect();
        let indices: Vec<u32> = match reader.read_indices() {
            Some(indices) => indices.into_u32().collect(),
            None => (0..positions.len() as u32).collect(),
        };
        let normals = reader
            .read_normals()
            .map(|n| n.map(vec3).collect::<Vec<_>>())
            .filter(|n| n.len() == positions.len());
        let colours = reader
            .read_colors(0)
            .map(|c| c.into_rgba_f32().collect::<Vec<_>>())
            .filter(|c| c.len() == positions.len());
        let base = primitive.material().pbr_metallic_roughness().base_color_factor();
        let colours = colours.map(|c| c.into_iter().map(|v| mul(v, base)).collect());
        out.push(AssetMesh {
            triangles: indices.chunks_exact(3).map(|c| [c[0], c[1], c[2]]).collect(),
            positions,
            normals,
            colours,
            base,
            asset_from_mesh: *world,
        });
    }
}

fn parse_stl(bytes: &[u8]) -> Result<Vec<AssetMesh>, String> {
    let mesh = stl_io::read_stl(&mut Cursor::new(bytes)).map_err(|e| e.to_string())?;
    let triangles = mesh
        .faces
        .iter()
        .filter_map(|f| {
            let [a, b, c] = f.vertices.map(|i| u32::try_from(i).ok());
            Some([a?, b?, c?])
        })
        .collect();
    Ok(vec![AssetMesh {
        positions: mesh.vertices.iter().map(|v| Point3::from(vec3(v.0))).collect(),
        triangles,
        normals: None,
        colours: None,
        base: linear_rgba(DEFAULT_MESH_SRGB),
        asset_from_mesh: Matrix4::identity(),
    }])
}

fn parse_obj(bytes: &[u8]) -> Result<Vec<AssetMesh>, String> {
    // One index per vertex, triangles only.
    let options = tobj::GPU_LOAD_OPTIONS;
    let (models, _) = tobj::load_obj_buf(&mut Cursor::new(bytes), &options, |_| {
        Err(tobj::LoadError::OpenFileFailed)
    })
    .map_err(|e| e.to_string())?;
    Ok(models
        .into_iter()
        .map(|model| {
            let mesh = model.mesh;
            let positions = mesh
                .positions
                .chunks_exact(3)
                .map(|p| Point3::new(f64::from(p[0]), f64::from(p[1]), f64::from(p[2])))
                .collect::<Vec<_>>();
            let normals = Some(
                mesh.normals
                    .chunks_exact(3)
                    .map(|n| Vector3::new(f64::from(n[0]), f64::from(n[1]), f64::from(n[2])))
                    .collect::<Vec<_>>(),
            )
            .filter(|n| n.len() == positions.len());
            AssetMesh {
                triangles: mesh.indices.chunks_exact(3).map(|c| [c[0], c[1], c[2]]).collect(),
                positions,
                normals,
                colours: None,
                base: linear_rgba(DEFAULT_MESH_SRGB),
                asset_from_mesh: Matrix4::identity(),
            }
        })
        .collect())
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn times_convert_per_timeline_kind() {
        assert_eq!(TimelineKind::Sequence.raw(3.0), 3);
        assert_eq!(TimelineKind::Sequence.raw(2.9999999), 3);
        assert_eq!(TimelineKind::Sequence.raw(2.5), 2);
        assert_eq!(TimelineKind::Duration.raw(0.3), 300_000_000);
        assert!((TimelineKind::Duration.value(1_500_000_000) - 1.5).abs() < 1e-12);
    }

    #[test]
    fn camera_conventions_map_to_the_optical_frame() {
        let rdf = camera_from_optical([ViewDir::Right, ViewDir::Down, ViewDir::Forward]);
        assert_eq!(rdf, Matrix3::identity());
        // OpenGL-style RUB: optical forward (+z) is camera −z, optical down (+y) is camera −y.
        let rub = camera_from_optical([ViewDir::Right, ViewDir::Up, ViewDir::Back]);
        assert_eq!(rub * Vector3::z(), -Vector3::z());
        assert_eq!(rub * Vector3::y(), -Vector3::y());
    }

    #[test]
    fn colours_are_linearised_and_half_floats_read() {
        assert_eq!(linear_rgba([255, 255, 255, 255]), [1.0; 4]);
        let [r, _, _, a] = linear_rgba([128, 0, 0, 128]);
        assert!((r - 0.2158).abs() < 1e-3 && (a - 0.502).abs() < 1e-3, "{r} {a}");
        assert_eq!(half_to_f64(0x3c00), 1.0);
        assert_eq!(half_to_f64(0xc000), -2.0);
        let t = turbo(0.0);
        assert!(t.iter().all(|c| (0.0..=1.0).contains(c)));
    }

    #[test]
    fn mirrored_meshes_keep_outward_normals() {
        let (corners, triangles) = unit_cube();
        let mut scene = Scene::new();
        let mirror = Matrix4::new_nonuniform_scaling(&Vector3::new(-1.0, 1.0, 1.0));
        assert_eq!(
            add_mesh(&mut scene, &mirror, &corners, &triangles, None, None, [1.0; 4]),
            12
        );
        for tri in scene.meshes.vertices.chunks_exact(3) {
            let centre: Vector3<f64> = tri.iter().map(|v| vec3(v.position)).sum::<Vector3<f64>>() / 3.0;
            assert!(centre.dot(&vec3(tri[0].normal)) > 0.0, "{centre:?} {:?}", tri[0].normal);
        }
    }
}
