//! Episodes in [Rerun](https://rerun.io): an episode's robot, cameras, tool, predictions and
//! plots as one Rerun recording, written to an `.rrd` file or streamed to a running viewer.
//!
//! # Timelines
//! - `frame`: `round(t · fps)` with the episode's own `fps` (its metadata).
//! - `time`: `t` as a duration (s from the episode start).
//!
//! Static data (meshes, axes, the instruction) has no time.
//!
//! # Entity layout
//! | entity | what | when |
//! | --- | --- | --- |
//! | `world` | `ViewCoordinates` right-handed, z up | static |
//! | `world/robot` | `Transform3D` `world_from_<root link>` from `/tf` | per transform |
//! | `world/robot/<link>` | `Mesh3D` of the link's visuals (URDF colours), `Transform3D` `<root>_from_link` by FK | static / per joint state |
//! | `world/camera/<name>` | `Pinhole` (from the calibration), `Transform3D` `world_from_camera` | per calibration / transform |
//! | `world/camera/<name>/image` | `EncodedImage` (the JPEG/PNG bytes as recorded) | per image |
//! | `world/camera/<name>/depth` | `DepthImage` (u16 mm, `meter = 1000`) | per depth image |
//! | `world/camera/<name>/mask` | `EncodedImage` (PNG, half opaque) | per mask |
//! | `world/frames/<frame>` | `Transform3D` + axes of any other `/tf` child frame | per transform |
//! | `world/tool` | `Transform3D` `world_from_tool`, axes | per tool pose |
//! | `world/tool/mesh` | `Mesh3D` of the episode's tool | static |
//! | `world/tool_ground_truth` | `Transform3D` + axes of the simulator's ground truth (with the tool's mesh under it when the episode has no tracked pose, as simulated ones) | per ground-truth pose |
//! | `world/tool_trajectory/<k>` | `LineStrips3D`: the tool's path so far (the tracked pose, else the ground truth), in pieces of 256 points | per tool pose |
//! | `world/predicted` | `LineStrips3D` through the predicted tool positions | per prediction |
//! | `world/predicted/axes` | `Arrows3D`: x/y/z axes (2 cm) of each predicted pose | per prediction |
//! | `world/action_chunk` | `LineStrips3D`: the TCP path of the chunk's joint targets (FK) | per action chunk |
//! | `plots/joints/<joint>` | `Scalars`: joint positions (rad) | per joint state |
//! | `plots/gripper/{width,angle}` | `Scalars`: opening (m), driven joint (rad) | per gripper state |
//! | `plots/action/<joint>`, `plots/action/gripper` | `Scalars`: each action component | per action |
//! | `plots/tool/{x,y,z,rx,ry,rz}` | `Scalars`: tool position (m) and rotation vector (rad), as recorded | per tool pose |
//! | `plots/quality/<name>` | `Scalars`: each tracking-quality value | per quality record |
//! | `instruction` | `TextDocument`: the language instruction | static |
//!
//! The tool trajectory is logged in pieces so that each row holds at most 256 points: one entity
//! whose whole path is re-logged at every pose would grow quadratically with the episode.
//!
//! Frames: `/tf` transforms are composed from `world` (and the robot's root link, identity until
//! a transform says otherwise); a pose or transform in a frame not known yet is skipped with a
//! warning. Camera frames are the `/tf` children named `camera_<name>`, `<name>` (or either with
//! `_optical`); a camera frame is the optical frame (x right, y down, z forward), the one the
//! calibration's K maps. Distortion is not shown.
//!
//! Robot FK: the joint state's positions in the model's DoF order (6 arm joints, then
//! `finger_joint`); when the finger is missing, the latest gripper record's angle (0 before any).
//! The robot and tool meshes are logged only when the episode has joint states / tool poses.
//!
//! # Folders
//! A folder's episodes (every `*.mcap` directly inside it, in name order) become one recording
//! each, with its own recording id and the file stem as its name, so the viewer lists them side
//! by side on the same timelines. With an output file they all go into that one `.rrd`; with
//! `--connect` they are streamed in turn over one connection.

use std::collections::{BTreeSet, HashMap, HashSet};
use std::path::{Path, PathBuf};
use std::sync::Arc;
use std::time::Duration;

use anyhow::{Context, anyhow};
use nalgebra::Vector3;
use p2pt_engine::mesh::CREASE_ANGLE_DEG;
use serde::Serialize;

use p2pt_engine::episode::{EpisodeError, EpisodeReader, ImageFormat, Intrinsics, Record};
use p2pt_engine::mesh::TriMesh;
use p2pt_engine::pose::Pose;
use p2pt_engine::robot::{RobotModel, SerialChain};
use p2pt_engine::tool::ToolLibrary;

/// Rerun application id of every recording this module makes.
pub const APPLICATION_ID: &str = "p2pt";
/// The frame-index timeline.
pub const FRAME_TIMELINE: &str = "frame";
/// The seconds timeline.
pub const TIME_TIMELINE: &str = "time";
/// Where `--connect` goes when given without an address (the viewer's default gRPC port).
pub const DEFAULT_CONNECT_ADDR: &str = "127.0.0.1:9876";

/// Points per piece of the tool trajectory (see the module docs).
const TRAJECTORY_PIECE: usize = 256;
/// Axis length of the tool and ground-truth frames (m).
const TOOL_AXIS_LENGTH: f32 = 0.08;
/// Axis length of other `/tf` frames (m).
const FRAME_AXIS_LENGTH: f32 = 0.1;
/// Arrow length of predicted-pose axes (m).
const PREDICTED_AXIS_LENGTH: f64 = 0.02;
/// Distance of the image plane drawn in 3D from the camera (m).
const IMAGE_PLANE_DISTANCE: f32 = 0.15;
/// Colour of links whose URDF visual has none.
const DEFAULT_LINK_RGBA: [f64; 4] = [0.7, 0.7, 0.7, 1.0];
/// Colour of the tool mesh.
const TOOL_RGBA: [u8; 4] = [235, 140, 40, 255];
/// How long streaming waits for a viewer to take everything at the end of an episode.
const STREAM_FLUSH_TIMEOUT: Duration = Duration::from_secs(30);
/// How long `--connect` waits for the viewer to answer.
const CONNECT_TIMEOUT: Duration = Duration::from_secs(5);

/// What [`log_episode`] logged.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, Serialize)]
pub struct LogSummary {
    /// Distinct entity paths logged to.
    pub entities: usize,
    /// Log calls (one archetype on one entity at one time, static ones included).
    pub messages: usize,
    /// Distinct `frame` indices at which something was logged.
    pub frames: usize,
}

/// One episode as [`log_path`] logged it.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct EpisodeLog {
    /// The episode file.
    pub file: PathBuf,
    /// Rerun recording id it was logged under.
    pub recording_id: String,
    /// Recording name shown in the viewer (the file stem).
    pub recording_name: String,
    /// What was logged.
    pub summary: LogSummary,
}

/// Where [`log_path`] sent its recordings.
#[derive(Debug, Clone, PartialEq, Eq, Serialize)]
#[serde(rename_all = "snake_case")]
pub enum Destination {
    /// An `.rrd` file holding every recording.
    File(PathBuf),
    /// A running viewer's gRPC endpoint (`rerun+http://…/proxy`).
    Viewer(String),
}

impl Destination {
    /// How long a recording may take to flush to it: a file as long as it takes, a viewer
    /// [`STREAM_FLUSH_TIMEOUT`].
    fn flush_timeout(&self) -> Duration {
        match self {
            Self::File(_) => Duration::MAX,
            Self::Viewer(_) => STREAM_FLUSH_TIMEOUT,
        }
    }
}

impl std::fmt::Display for Destination {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        match self {
            Self::File(path) => write!(f, "{}", path.display()),
            Self::Viewer(url) => f.write_str(url),
        }
    }
}

/// What [`log_path`] did.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct PathLog {
    /// Where the recordings went.
    pub destination: Destination,
    /// Each episode, in the order logged.
    pub episodes: Vec<EpisodeLog>,
}

/// An input that cannot be logged: a missing path, a folder without episodes, conflicting
/// destinations, a bad address or frame rate. (Unreadable episodes are
/// [`p2pt_engine::episode::EpisodeError`]s.) Callers tell bad input from other failures by
/// downcasting to these two types.
#[derive(Debug)]
pub struct InputError(pub String);

impl std::fmt::Display for InputError {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.write_str(&self.0)
    }
}

impl std::error::Error for InputError {}

fn input_error(message: impl Into<String>) -> anyhow::Error {
    anyhow::Error::new(InputError(message.into()))
}

/// The `*.mcap` episodes `path` names: the file itself, or every `*.mcap` directly inside a
/// folder, sorted by name.
pub fn episode_files(path: &Path) -> anyhow::Result<Vec<PathBuf>> {
    if path.is_file() {
        return Ok(vec![path.to_owned()]);
    }
    if !path.is_dir() {
        return Err(input_error(format!("{}: no such file or folder", path.display())));
    }
    let mut files: Vec<PathBuf> = std::fs::read_dir(path)
        .with_context(|| format!("cannot list {}", path.display()))?
        .filter_map(|entry| entry.ok().map(|e| e.path()))
        .filter(|p| p.extension().is_some_and(|x| x == "mcap") && p.is_file())
        .collect();
    files.sort();
    if files.is_empty() {
        return Err(input_error(format!(
            "{}: the folder holds no *.mcap episodes",
            path.display()
        )));
    }
    Ok(files)
}

/// The default output of `path`: `<stem>.rrd` in the current folder.
pub fn default_output(path: &Path) -> PathBuf {
    let stem = path
        .file_stem()
        .map(|s| s.to_string_lossy().into_owned())
        .filter(|s| !s.is_empty() && s != "." && s != "..")
        .unwrap_or_else(|| "episodes".to_owned());
    PathBuf::from(format!("{stem}.rrd"))
}

/// The viewer URL of a `--connect` address: `host:port` becomes `rerun+http://host:port/proxy`;
/// a full URL (`rerun+http://…`) is kept.
pub fn viewer_url(addr: &str) -> String {
    if addr.contains("://") {
        addr.to_owned()
    } else {
        format!("rerun+http://{addr}/proxy")
    }
}

/// A sink shared by the recordings of one run, so that a folder's episodes all land in one
/// `.rrd` (the file is finished, footer written, when the last holder drops it) or go through
/// one viewer connection.
struct SharedSink<S>(Arc<S>);

impl<S: rerun::sink::LogSink> rerun::sink::LogSink for SharedSink<S> {
    fn send(&self, msg: rerun::log::LogMsg) {
        self.0.send(msg);
    }

    fn flush_blocking(&self, timeout: Duration) -> Result<(), rerun::sink::SinkFlushError> {
        self.0.flush_blocking(timeout)
    }

    fn defers_finalization_to_shutdown(&self) -> bool {
        self.0.defers_finalization_to_shutdown()
    }
}

/// The open output of a run.
enum Output {
    File(Arc<rerun::sink::FileSink>),
    Viewer(Arc<rerun::sink::GrpcSink>),
}

impl Output {
    fn open(destination: &Destination) -> anyhow::Result<Self> {
        match destination {
            Destination::File(out) => Ok(Self::File(Arc::new(
                rerun::sink::FileSink::new(out).with_context(|| format!("cannot write {}", out.display()))?,
            ))),
            Destination::Viewer(url) => Ok(Self::Viewer(Arc::new(connect(url)?))),
        }
    }

    fn sink(&self) -> Box<dyn rerun::sink::LogSink> {
        match self {
            Self::File(sink) => Box::new(SharedSink(Arc::clone(sink))),
            Self::Viewer(sink) => Box::new(SharedSink(Arc::clone(sink))),
        }
    }

    /// Flushes and lets go of the sink, once every recording has dropped its handle.
    fn close(self, destination: &Destination) -> anyhow::Result<()> {
        match self {
            Self::File(sink) => {
                // Dropping the last handle writes the footer.
                let sink = Arc::try_unwrap(sink)
                    .map_err(|_| anyhow!("{destination}: the file is still held open by a recording"))?;
                sink.flush_blocking(Duration::MAX)
                    .map_err(|e| anyhow!("writing {destination}: {e}"))?;
                drop(sink);
            }
            Self::Viewer(sink) => {
                rerun::sink::LogSink::flush_blocking(&*sink, STREAM_FLUSH_TIMEOUT)
                    .map_err(|e| anyhow!("streaming to {destination}: {e}"))?;
            }
        }
        Ok(())
    }
}

/// Connects to the viewer at `url`, waiting up to [`CONNECT_TIMEOUT`]: without a connection the
/// SDK's queue fills and logging would block for good.
fn connect(url: &str) -> anyhow::Result<rerun::sink::GrpcSink> {
    use rerun::external::re_uri::RedapUri;
    use rerun::sink::GrpcSinkConnectionState as State;
    let uri = match url.parse::<RedapUri>() {
        Ok(RedapUri::Proxy(uri)) => uri,
        Ok(_) => return Err(input_error(format!("--connect {url}: not a viewer (proxy) address"))),
        Err(e) => return Err(input_error(format!("--connect {url}: {e}"))),
    };
    let sink = rerun::sink::GrpcSink::new(uri);
    let start = std::time::Instant::now();
    loop {
        match sink.status() {
            State::Connected => return Ok(sink),
            State::Disconnected(result) => {
                return Err(anyhow!("the Rerun viewer at {url} closed the connection ({result:?})"));
            }
            State::Connecting { .. } if start.elapsed() > CONNECT_TIMEOUT => {
                return Err(anyhow!(
                    "no Rerun viewer answered at {url} within {} s (start one with `rerun`)",
                    CONNECT_TIMEOUT.as_secs()
                ));
            }
            State::Connecting { .. } => std::thread::sleep(Duration::from_millis(20)),
        }
    }
}

/// Logs an episode file, or every episode of a folder (one recording each, see the module docs),
/// to the `.rrd` file `out` or to the viewer at `connect` (`host:port` or a `rerun+http://` URL).
/// With neither, writes `<input stem>.rrd` in the current folder; giving both is an
/// [`InputError`]. The robot is the project's UR10e + 2F-140, the tools the built-in library.
///
/// The output is opened once the first episode has been read, so bad input writes nothing; an
/// episode that cannot be read stops the run with its error, and the `.rrd` then holds the
/// episodes before it.
pub fn log_path(path: &Path, out: Option<&Path>, connect: Option<String>) -> anyhow::Result<PathLog> {
    let destination = match (out, connect) {
        (Some(_), Some(_)) => return Err(input_error("give either an output file or --connect, not both")),
        (Some(out), None) => Destination::File(out.to_owned()),
        (None, Some(addr)) => Destination::Viewer(viewer_url(&addr)),
        (None, None) => Destination::File(default_output(path)),
    };
    let files = episode_files(path)?;
    let urdf = p2pt_engine::assets::ur10e_urdf();
    let model = RobotModel::from_urdf_file(&urdf).with_context(|| format!("loading the robot {}", urdf.display()))?;
    let tools = ToolLibrary::builtin();
    let mut output: Option<Output> = None;
    let mut episodes = Vec::with_capacity(files.len());
    for file in &files {
        let reader = EpisodeReader::open(file)?;
        let meta = reader.meta();
        let recording_name = file
            .file_stem()
            .map(|s| s.to_string_lossy().into_owned())
            .unwrap_or_default();
        let sink = match &output {
            Some(output) => output.sink(),
            None => output.insert(Output::open(&destination)?).sink(),
        };
        let rec = rerun::RecordingStreamBuilder::new(APPLICATION_ID)
            .recording_name(recording_name.clone())
            .recording_started(i64::try_from(meta.start_unix_ns).unwrap_or(i64::MAX))
            // This command exists to log: the `RERUN=off` switch for embedded logging does not apply.
            .enabled(true)
            .buffered()?;
        rec.set_sink(sink);
        rec.set_log_time_enabled(false);
        let recording_id = rec
            .store_info()
            .map(|info| info.store_id.recording_id().to_string())
            .unwrap_or_default();
        tracing::info!(episode = %file.display(), %recording_id, "logging to Rerun");
        // Episode errors name their file already.
        let summary = log_episode(&rec, &reader, &model, &tools).map_err(|e| {
            if e.is::<EpisodeError>() {
                e
            } else {
                e.context(file.display().to_string())
            }
        })?;
        rec.flush_with_timeout(destination.flush_timeout())
            .with_context(|| format!("{}: sending to {destination}", file.display()))?;
        drop(rec);
        episodes.push(EpisodeLog {
            file: file.clone(),
            recording_id,
            recording_name,
            summary,
        });
    }
    if let Some(output) = output {
        output.close(&destination)?;
    }
    Ok(PathLog { destination, episodes })
}

/// Logs one episode into `rec` (see the module docs for the layout): static robot and tool
/// meshes and the instruction, then every record on the `frame` and `time` timelines.
pub fn log_episode(
    rec: &rerun::RecordingStream,
    reader: &EpisodeReader,
    model: &RobotModel,
    tools: &ToolLibrary,
) -> anyhow::Result<LogSummary> {
    let meta = reader.meta();
    if !(meta.fps.is_finite() && meta.fps > 0.0) {
        return Err(input_error(format!("the frame rate {} fps is not positive", meta.fps)));
    }
    let topics = reader.topics();
    let cameras: BTreeSet<String> = topics.iter().filter_map(|t| camera_of(t)).collect();
    let has = |topic: &str| topics.iter().any(|t| t == topic);
    let mut log = Logger::new(rec, meta.fps);
    let mut state = EpisodeState::new(model, cameras);
    log_statics(&mut log, &mut state, meta, tools, &has)?;
    for record in reader.records() {
        let record = record?;
        log.set_time(record.time());
        log_record(&mut log, &mut state, record)?;
    }
    Ok(log.summary())
}

/// The static part of an episode's recording: coordinates, instruction, the robot's meshes when
/// it has joint states, the tool's mesh and axes when it has tool poses (`has` says which
/// topics the episode holds).
fn log_statics(
    log: &mut Logger<'_>,
    state: &mut EpisodeState<'_>,
    meta: &p2pt_engine::episode::EpisodeMeta,
    tools: &ToolLibrary,
    has: &dyn Fn(&str) -> bool,
) -> anyhow::Result<()> {
    log.log_static(entity(&["world"]), &rerun::ViewCoordinates::RIGHT_HAND_Z_UP())?;
    log.log_static(
        entity(&["instruction"]),
        &rerun::TextDocument::new(meta.instruction.clone()),
    )?;
    if has(p2pt_engine::episode::topics::JOINT_STATE) {
        for (link, mesh) in robot_meshes(state.model)? {
            log.log_static(entity(&["world", "robot", &link]), &mesh)?;
        }
    }
    // Simulated episodes carry only the ground truth: the tool mesh and trajectory follow it.
    let tracked = has(p2pt_engine::episode::topics::TOOL_POSE);
    let ground_truth_only = !tracked && has(p2pt_engine::episode::topics::TOOL_POSE_GROUND_TRUTH);
    state.ground_truth_drives_tool = ground_truth_only;
    let tool_entity = if tracked { "tool" } else { "tool_ground_truth" };
    if tracked || ground_truth_only {
        match tools.get(meta.tool) {
            Some(tool) => {
                let mesh = shaded_mesh(&tool.mesh, None).with_albedo_factor(rerun::Rgba32::from_unmultiplied_rgba(
                    TOOL_RGBA[0],
                    TOOL_RGBA[1],
                    TOOL_RGBA[2],
                    TOOL_RGBA[3],
                ));
                log.log_static(entity(&["world", tool_entity, "mesh"]), &mesh)?;
            }
            None => tracing::warn!(tool = %meta.tool, "no mesh for the episode's tool; logging its poses only"),
        }
        log.log_static(
            entity(&["world", "tool"]),
            &rerun::TransformAxes3D::new(TOOL_AXIS_LENGTH),
        )?;
    }
    if has(p2pt_engine::episode::topics::TOOL_POSE_GROUND_TRUTH) {
        log.log_static(
            entity(&["world", "tool_ground_truth"]),
            &rerun::TransformAxes3D::new(TOOL_AXIS_LENGTH),
        )?;
    }
    Ok(())
}

/// A live view of episodes as they are recorded (teleop): each episode is one recording, like
/// a folder's in [`log_path`], all into one `.rrd` or one viewer connection. A thread per
/// episode logs the records it is sent, so the caller's control loop never waits for Rerun;
/// a batch that finds the queue full is left out of the view (never out of the episode).
pub struct LiveView {
    destination: Destination,
    output: Output,
    model: Arc<RobotModel>,
    episode: Option<LiveEpisode>,
    /// Batches left out of the view because its queue was full.
    pub dropped: usize,
}

struct LiveEpisode {
    tx: std::sync::mpsc::SyncSender<Vec<Record>>,
    thread: std::thread::JoinHandle<anyhow::Result<LogSummary>>,
}

/// Record batches (control periods) a live episode's queue holds.
const LIVE_QUEUE: usize = 256;

impl LiveView {
    /// Opens `destination` (an `.rrd` file, or a viewer: an error when none answers).
    pub fn open(destination: Destination) -> anyhow::Result<Self> {
        let output = Output::open(&destination)?;
        let urdf = p2pt_engine::assets::ur10e_urdf();
        let model =
            RobotModel::from_urdf_file(&urdf).with_context(|| format!("loading the robot {}", urdf.display()))?;
        Ok(Self {
            destination,
            output,
            model: Arc::new(model),
            episode: None,
            dropped: 0,
        })
    }

    /// Where the view goes.
    pub fn destination(&self) -> &Destination {
        &self.destination
    }

    /// Starts the recording of episode `name` (the one under way is finished first), its
    /// statics from the topics of `first`, its first period's records (which it then logs).
    pub fn begin(
        &mut self,
        name: &str,
        meta: &p2pt_engine::episode::EpisodeMeta,
        first: &[Record],
    ) -> anyhow::Result<()> {
        self.end()?;
        let rec = rerun::RecordingStreamBuilder::new(APPLICATION_ID)
            .recording_name(name)
            .recording_started(i64::try_from(meta.start_unix_ns).unwrap_or(i64::MAX))
            .enabled(true)
            .buffered()?;
        rec.set_sink(self.output.sink());
        rec.set_log_time_enabled(false);
        let (tx, rx) = std::sync::mpsc::sync_channel::<Vec<Record>>(LIVE_QUEUE);
        let model = Arc::clone(&self.model);
        let meta = meta.clone();
        let topics: Vec<String> = first.iter().map(Record::topic).collect();
        let cameras: BTreeSet<String> = topics.iter().filter_map(|t| camera_of(t)).collect();
        let timeout = self.destination.flush_timeout();
        let thread = std::thread::Builder::new()
            .name("rerun live".into())
            .spawn(move || -> anyhow::Result<LogSummary> {
                let tools = ToolLibrary::builtin();
                let mut log = Logger::new(&rec, meta.fps);
                let mut state = EpisodeState::new(&model, cameras);
                let has = |topic: &str| topics.iter().any(|t| t == topic);
                log_statics(&mut log, &mut state, &meta, &tools, &has)?;
                while let Ok(batch) = rx.recv() {
                    for record in batch {
                        log.set_time(record.time());
                        log_record(&mut log, &mut state, record)?;
                    }
                }
                rec.flush_with_timeout(timeout)?;
                Ok(log.summary())
            })
            .context("cannot start the live view's thread")?;
        self.episode = Some(LiveEpisode { tx, thread });
        self.send(first);
        Ok(())
    }

    /// Sends one period's records to the episode under way (none: nothing to do).
    pub fn send(&mut self, records: &[Record]) {
        if let Some(episode) = &self.episode
            && episode.tx.try_send(records.to_vec()).is_err()
        {
            self.dropped += 1;
        }
    }

    /// Finishes the episode under way: what it logged, or its error.
    pub fn end(&mut self) -> anyhow::Result<Option<LogSummary>> {
        let Some(LiveEpisode { tx, thread }) = self.episode.take() else {
            return Ok(None);
        };
        // The thread logs what is queued, then ends with the channel.
        drop(tx);
        match thread.join() {
            Ok(result) => result.map(Some),
            Err(_) => Err(anyhow!("{}: the live view's thread failed", self.destination)),
        }
    }

    /// Finishes the episode under way and the file (or flushes the viewer connection).
    pub fn close(mut self) -> anyhow::Result<()> {
        self.end()?;
        self.output.close(&self.destination)
    }
}

/// Counts what goes into the recording.
struct Logger<'a> {
    rec: &'a rerun::RecordingStream,
    fps: f64,
    frame: i64,
    entities: HashSet<rerun::EntityPath>,
    messages: usize,
    frames: BTreeSet<i64>,
}

impl<'a> Logger<'a> {
    fn new(rec: &'a rerun::RecordingStream, fps: f64) -> Self {
        Self {
            rec,
            fps,
            frame: 0,
            entities: HashSet::new(),
            messages: 0,
            frames: BTreeSet::new(),
        }
    }

    fn set_time(&mut self, t: f64) {
        self.frame = (t * self.fps).round() as i64;
        self.rec.set_time_sequence(FRAME_TIMELINE, self.frame);
        self.rec.set_duration_secs(TIME_TIMELINE, t);
    }

    fn log(&mut self, path: rerun::EntityPath, what: &impl rerun::AsComponents) -> anyhow::Result<()> {
        self.rec.log(path.clone(), what)?;
        self.entities.insert(path);
        self.messages += 1;
        self.frames.insert(self.frame);
        Ok(())
    }

    fn log_static(&mut self, path: rerun::EntityPath, what: &impl rerun::AsComponents) -> anyhow::Result<()> {
        self.rec.log_static(path.clone(), what)?;
        self.entities.insert(path);
        self.messages += 1;
        Ok(())
    }

    fn scalar(&mut self, parts: &[&str], value: f64) -> anyhow::Result<()> {
        self.log(entity(parts), &rerun::Scalars::single(value))
    }

    fn summary(&self) -> LogSummary {
        LogSummary {
            entities: self.entities.len(),
            messages: self.messages,
            frames: self.frames.len(),
        }
    }
}

/// What logging an episode remembers between records.
struct EpisodeState<'m> {
    model: &'m RobotModel,
    root: String,
    dof_names: Vec<String>,
    /// The arm's chain to the TCP, for action chunks (`None` when the model has no `tcp`).
    tcp_chain: Option<SerialChain>,
    cameras: BTreeSet<String>,
    /// `world_from_<frame>` of every frame met so far.
    world_from_frame: HashMap<String, Pose>,
    gripper_angle: Option<f64>,
    trajectory: Vec<[f32; 3]>,
    trajectory_piece: usize,
    /// Frames given axes already.
    framed: HashSet<String>,
    /// Warnings given once.
    warned: HashSet<String>,
    /// No tracked pose in the episode: the ground truth carries the tool mesh and trajectory.
    ground_truth_drives_tool: bool,
}

impl<'m> EpisodeState<'m> {
    fn new(model: &'m RobotModel, cameras: BTreeSet<String>) -> Self {
        let root = model
            .links
            .get(model.root)
            .map(|l| l.name.clone())
            .unwrap_or_else(|| "base".to_owned());
        let tcp_chain = SerialChain::new(model, &root, "tcp").ok();
        let world_from_frame =
            HashMap::from([("world".to_owned(), Pose::identity()), (root.clone(), Pose::identity())]);
        Self {
            model,
            dof_names: model.dof_names().into_iter().map(str::to_owned).collect(),
            root,
            tcp_chain,
            cameras,
            world_from_frame,
            gripper_angle: None,
            trajectory: Vec::new(),
            trajectory_piece: 0,
            framed: HashSet::new(),
            warned: HashSet::new(),
            ground_truth_drives_tool: false,
        }
    }

    fn warn_once(&mut self, key: String, message: impl FnOnce() -> String) {
        if self.warned.insert(key) {
            tracing::warn!("{}", message());
        }
    }

    /// `world_from_<frame>`, warning once when the frame is unknown.
    fn world_from(&mut self, frame: &str, what: &str) -> Option<Pose> {
        let pose = self.world_from_frame.get(frame).copied();
        if pose.is_none() {
            self.warn_once(format!("frame {frame}"), || {
                format!("{what} in frame '{frame}', which no transform from 'world' reaches yet: skipped")
            });
        }
        pose
    }

    /// The camera a `/tf` child frame belongs to.
    fn camera_of_frame(&self, child: &str) -> Option<String> {
        let base = child.strip_suffix("_optical").unwrap_or(child);
        let name = base
            .strip_prefix("camera_")
            .filter(|n| self.cameras.contains(*n))
            .unwrap_or(base);
        self.cameras.contains(name).then(|| name.to_owned())
    }

    fn joint_name(&self, index: usize) -> String {
        self.dof_names
            .get(index)
            .cloned()
            .unwrap_or_else(|| format!("joint_{index}"))
    }
}

fn log_record(log: &mut Logger<'_>, state: &mut EpisodeState<'_>, record: Record) -> anyhow::Result<()> {
    match record {
        Record::Image {
            camera, format, data, ..
        } => {
            let media_type = match format {
                ImageFormat::Jpeg => rerun::MediaType::jpeg(),
                ImageFormat::Png => rerun::MediaType::png(),
            };
            log.log(
                entity(&["world", "camera", &camera, "image"]),
                &rerun::EncodedImage::new(data).with_media_type(media_type),
            )?;
        }
        Record::Depth {
            camera,
            width,
            height,
            millimetres,
            ..
        } => {
            if millimetres.len() != (width as usize) * (height as usize) {
                state.warn_once(format!("depth {camera}"), || {
                    format!(
                        "depth of camera '{camera}' has {} values for {width}x{height}: skipped",
                        millimetres.len()
                    )
                });
                return Ok(());
            }
            let bytes: Vec<u8> = millimetres.iter().flat_map(|v| v.to_le_bytes()).collect();
            log.log(
                entity(&["world", "camera", &camera, "depth"]),
                &rerun::DepthImage::from_gray16(bytes, [width, height]).with_meter(1000.0),
            )?;
        }
        Record::Mask { camera, png, .. } => {
            log.log(
                entity(&["world", "camera", &camera, "mask"]),
                &rerun::EncodedImage::new(png)
                    .with_media_type(rerun::MediaType::png())
                    .with_opacity(0.5),
            )?;
        }
        Record::Calibration { camera, intrinsics, .. } => {
            log.log(entity(&["world", "camera", &camera]), &pinhole(&intrinsics))?;
        }
        Record::Transform {
            parent,
            child,
            parent_from_child,
            ..
        } => {
            let Some(world_from_parent) = state.world_from(&parent, &format!("transform to '{child}'")) else {
                return Ok(());
            };
            let world_from_child = world_from_parent * parent_from_child;
            state.world_from_frame.insert(child.clone(), world_from_child);
            if child == state.root {
                log.log(entity(&["world", "robot"]), &transform(&world_from_child))?;
            } else if let Some(camera) = state.camera_of_frame(&child) {
                log.log(entity(&["world", "camera", &camera]), &transform(&world_from_child))?;
            } else {
                let path = entity(&["world", "frames", &child]);
                if state.framed.insert(child.clone()) {
                    log.log_static(path.clone(), &rerun::TransformAxes3D::new(FRAME_AXIS_LENGTH))?;
                }
                log.log(path, &transform(&world_from_child))?;
            }
        }
        Record::ToolPose {
            frame,
            frame_from_tool,
            ground_truth,
            ..
        } => {
            let what = if ground_truth {
                "ground-truth tool pose"
            } else {
                "tool pose"
            };
            let Some(world_from_frame) = state.world_from(&frame, what) else {
                return Ok(());
            };
            let world_from_tool = world_from_frame * frame_from_tool;
            if ground_truth {
                log.log(entity(&["world", "tool_ground_truth"]), &transform(&world_from_tool))?;
                if state.ground_truth_drives_tool {
                    log_trajectory(log, state, position(&world_from_tool))?;
                }
                return Ok(());
            }
            log.log(entity(&["world", "tool"]), &transform(&world_from_tool))?;
            log_trajectory(log, state, position(&world_from_tool))?;
            let t = frame_from_tool.translation();
            let r = frame_from_tool.axis_angle();
            for (name, value) in [
                ("x", t.x),
                ("y", t.y),
                ("z", t.z),
                ("rx", r.x),
                ("ry", r.y),
                ("rz", r.z),
            ] {
                log.scalar(&["plots", "tool", name], value)?;
            }
        }
        Record::JointState { positions, .. } => {
            for (i, value) in positions.iter().enumerate() {
                log.scalar(&["plots", "joints", &state.joint_name(i)], *value)?;
            }
            log_robot_pose(log, state, &positions)?;
        }
        Record::Gripper { width, angle, .. } => {
            state.gripper_angle = Some(angle);
            log.scalar(&["plots", "gripper", "width"], width)?;
            log.scalar(&["plots", "gripper", "angle"], angle)?;
        }
        Record::Action {
            joint_targets, gripper, ..
        } => {
            for (i, value) in joint_targets.iter().enumerate() {
                log.scalar(&["plots", "action", &state.joint_name(i)], *value)?;
            }
            log.scalar(&["plots", "action", "gripper"], gripper)?;
        }
        Record::ActionChunk { actions, .. } => log_action_chunk(log, state, &actions)?,
        Record::PredictedPoses { frame, poses, .. } => {
            let Some(world_from_frame) = state.world_from(&frame, "predicted poses") else {
                return Ok(());
            };
            let path = entity(&["world", "predicted"]);
            if poses.is_empty() {
                log.log(path, &rerun::Clear::recursive())?;
                return Ok(());
            }
            let world_from_tools: Vec<Pose> = poses.iter().map(|p| world_from_frame * *p).collect();
            let points: Vec<[f32; 3]> = world_from_tools.iter().map(position).collect();
            log.log(path, &rerun::LineStrips3D::new([points]).with_radii([0.002]))?;
            let mut origins = Vec::with_capacity(3 * poses.len());
            let mut vectors = Vec::with_capacity(3 * poses.len());
            let mut colors = Vec::with_capacity(3 * poses.len());
            for pose in &world_from_tools {
                let origin = position(pose);
                for (axis, color) in [
                    (Vector3::x(), [230, 50, 50]),
                    (Vector3::y(), [50, 200, 50]),
                    (Vector3::z(), [60, 90, 230]),
                ] {
                    let v = pose.transform_vector(&(axis * PREDICTED_AXIS_LENGTH));
                    origins.push(origin);
                    vectors.push([v.x as f32, v.y as f32, v.z as f32]);
                    colors.push(rerun::Color::from_rgb(color[0], color[1], color[2]));
                }
            }
            log.log(
                entity(&["world", "predicted", "axes"]),
                &rerun::Arrows3D::from_vectors(vectors)
                    .with_origins(origins)
                    .with_colors(colors),
            )?;
        }
        Record::Quality { values, .. } => {
            for (name, value) in values {
                log.scalar(&["plots", "quality", &name], value)?;
            }
        }
    }
    Ok(())
}

/// Per-link transforms by FK: the arm's joints from the joint state, the finger from the joint
/// state when it has it, otherwise from the latest gripper record (0 before any).
fn log_robot_pose(log: &mut Logger<'_>, state: &mut EpisodeState<'_>, positions: &[f64]) -> anyhow::Result<()> {
    let model = state.model;
    let q = model.complete_configuration(positions, state.gripper_angle.unwrap_or(0.0));
    let poses = match model.forward_kinematics(&q) {
        Ok(poses) => poses,
        Err(e) => {
            state.warn_once("joint state".into(), || {
                format!(
                    "joint state with {} positions cannot pose the robot ({e}): skipped",
                    positions.len()
                )
            });
            return Ok(());
        }
    };
    for (link, root_from_link) in model.links.iter().zip(&poses.0) {
        log.log(entity(&["world", "robot", &link.name]), &transform(root_from_link))?;
    }
    Ok(())
}

/// The TCP path of an action chunk's joint targets, in the world.
fn log_action_chunk(log: &mut Logger<'_>, state: &mut EpisodeState<'_>, actions: &[Vec<f64>]) -> anyhow::Result<()> {
    let Some(chain) = &state.tcp_chain else {
        state.warn_once("tcp chain".into(), || {
            "the robot model has no 'tcp' link: action chunks are not drawn".to_owned()
        });
        return Ok(());
    };
    let world_from_base = state.world_from_frame.get(&state.root).copied().unwrap_or_default();
    let points: Vec<[f32; 3]> = actions
        .iter()
        .filter_map(|a| a.get(..chain.dof()))
        .filter_map(|q| chain.forward_kinematics(q).ok())
        .map(|base_from_tcp| position(&(world_from_base * base_from_tcp)))
        .collect();
    let path = entity(&["world", "action_chunk"]);
    if points.is_empty() {
        log.log(path, &rerun::Clear::flat())
    } else {
        log.log(path, &rerun::LineStrips3D::new([points]).with_radii([0.003]))
    }
}

/// Appends to the tool trajectory and logs the piece it lands in (see the module docs).
fn log_trajectory(log: &mut Logger<'_>, state: &mut EpisodeState<'_>, point: [f32; 3]) -> anyhow::Result<()> {
    if state.trajectory.len() >= TRAJECTORY_PIECE {
        // Start the next piece at the last point so the path stays connected.
        let last = state.trajectory.last().copied().unwrap_or(point);
        state.trajectory.clear();
        state.trajectory.push(last);
        state.trajectory_piece += 1;
    }
    state.trajectory.push(point);
    let piece = state.trajectory_piece.to_string();
    log.log(
        entity(&["world", "tool_trajectory", &piece]),
        &rerun::LineStrips3D::new([state.trajectory.clone()]).with_radii([0.002]),
    )
}

/// An entity path from unescaped parts (names from files may hold `/`, spaces, …).
fn entity(parts: &[&str]) -> rerun::EntityPath {
    rerun::EntityPath::new(parts.iter().map(|p| rerun::EntityPathPart::from(*p)).collect())
}

/// The camera of a `/camera/<name>/<kind>` topic.
fn camera_of(topic: &str) -> Option<String> {
    let rest = topic.strip_prefix("/camera/")?;
    let (name, _) = rest.rsplit_once('/')?;
    Some(name.to_owned())
}

fn position(pose: &Pose) -> [f32; 3] {
    let t = pose.translation();
    [t.x as f32, t.y as f32, t.z as f32]
}

fn transform(parent_from_child: &Pose) -> rerun::Transform3D {
    let q = parent_from_child.rotation();
    rerun::Transform3D::from_translation_rotation(
        position(parent_from_child),
        rerun::Quaternion::from_xyzw([q.i as f32, q.j as f32, q.k as f32, q.w as f32]),
    )
}

fn pinhole(k: &Intrinsics) -> rerun::Pinhole {
    rerun::Pinhole::from_focal_length_and_resolution([k.fx as f32, k.fy as f32], [k.width as f32, k.height as f32])
        .with_principal_point([k.cx as f32, k.cy as f32])
        .with_camera_xyz(rerun::components::ViewCoordinates::RDF)
        .with_image_plane_distance(IMAGE_PLANE_DISTANCE)
}

fn rgba8(rgba: [f64; 4]) -> [u8; 4] {
    rgba.map(|c| (c.clamp(0.0, 1.0) * 255.0).round() as u8)
}

/// One `Mesh3D` per link with visuals, in the link frame: the visuals merged, coloured by their
/// URDF rgba (an albedo factor when they share one, vertex colours otherwise).
fn robot_meshes(model: &RobotModel) -> anyhow::Result<Vec<(String, rerun::Mesh3D)>> {
    let mut out = Vec::new();
    for link in &model.links {
        if link.visuals.is_empty() {
            continue;
        }
        let mut merged = TriMesh::default();
        let mut triangle_rgba: Vec<[u8; 4]> = Vec::new();
        for visual in &link.visuals {
            let mesh = visual
                .geometry
                .mesh()
                .with_context(|| format!("visual of link '{}'", link.name))?
                .transformed(&visual.link_from_shape);
            let rgba = rgba8(visual.rgba.unwrap_or(DEFAULT_LINK_RGBA));
            triangle_rgba.extend(std::iter::repeat_n(rgba, mesh.triangles.len()));
            merged.append(&mesh);
        }
        let uniform = triangle_rgba.windows(2).all(|w| w[0] == w[1]);
        let mesh = if uniform {
            let [r, g, b, a] = triangle_rgba.first().copied().unwrap_or(rgba8(DEFAULT_LINK_RGBA));
            shaded_mesh(&merged, None).with_albedo_factor(rerun::Rgba32::from_unmultiplied_rgba(r, g, b, a))
        } else {
            shaded_mesh(&merged, Some(&triangle_rgba))
        };
        out.push((link.name.clone(), mesh));
    }
    Ok(out)
}

/// A `Mesh3D` with three corners per triangle and crease-aware vertex normals
/// ([`TriMesh::corner_normals`] at [`CREASE_ANGLE_DEG`]): curved surfaces look smooth and edges
/// stay sharp. `triangle_rgba` (one per triangle of `mesh`) becomes vertex colours. Triangles
/// with indices out of range are left out.
fn shaded_mesh(mesh: &TriMesh, triangle_rgba: Option<&[[u8; 4]]>) -> rerun::Mesh3D {
    let corner_normals = mesh.corner_normals(CREASE_ANGLE_DEG);
    let mut positions = Vec::with_capacity(3 * mesh.triangles.len());
    let mut normals = Vec::with_capacity(3 * mesh.triangles.len());
    let mut colors = Vec::new();
    for (f, corner) in corner_normals.iter().enumerate() {
        let (Some(points), Some(corner)) = (mesh.triangle(f), corner) else {
            continue;
        };
        for (point, n) in points.iter().zip(corner) {
            positions.push([point.x as f32, point.y as f32, point.z as f32]);
            normals.push([n.x as f32, n.y as f32, n.z as f32]);
        }
        if let Some(rgba) = triangle_rgba {
            let [r, g, b, a] = rgba.get(f).copied().unwrap_or(rgba8(DEFAULT_LINK_RGBA));
            colors.extend([rerun::Color::from_unmultiplied_rgba(r, g, b, a); 3]);
        }
    }
    let triangles = (0..(positions.len() / 3) as u32).map(|f| [3 * f, 3 * f + 1, 3 * f + 2]);
    let out = rerun::Mesh3D::new(positions)
        .with_vertex_normals(normals)
        .with_triangle_indices(triangles);
    if triangle_rgba.is_some() {
        out.with_vertex_colors(colors)
    } else {
        out
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use p2pt_engine::mesh::primitives;
    use rerun::AsComponents;

    /// The f32 triples of one component of a serialized archetype.
    fn triples(what: &impl AsComponents, component: &str) -> Vec<[f32; 3]> {
        use rerun::external::arrow::array::{Array, FixedSizeListArray, Float32Array};
        let batch = what
            .as_serialized_batches()
            .into_iter()
            .find(|b| b.descriptor.component.as_str() == component)
            .unwrap_or_else(|| panic!("no {component}"));
        let list = batch.array.as_any().downcast_ref::<FixedSizeListArray>().unwrap();
        let values = list.values().as_any().downcast_ref::<Float32Array>().unwrap();
        values.values().chunks_exact(3).map(|c| [c[0], c[1], c[2]]).collect()
    }

    #[test]
    fn a_box_is_shaded_flat_and_a_cylinder_smooth_around() {
        let cube = shaded_mesh(&primitives::box_mesh([1.0, 2.0, 3.0]).unwrap(), None);
        let normals = triples(&cube, "Mesh3D:vertex_normals");
        assert_eq!(normals.len(), 36);
        assert_eq!(triples(&cube, "Mesh3D:vertex_positions").len(), 36);
        for n in &normals {
            // Every corner normal of a box is a face normal: one ±1 component, two zeros.
            let mut sorted = n.map(f32::abs);
            sorted.sort_by(f32::total_cmp);
            assert!(
                sorted[0] < 1e-6 && sorted[1] < 1e-6 && (sorted[2] - 1.0).abs() < 1e-6,
                "{n:?}"
            );
        }

        let cylinder = shaded_mesh(&primitives::cylinder(0.1, 0.5, 32).unwrap(), None);
        let positions = triples(&cylinder, "Mesh3D:vertex_positions");
        let normals = triples(&cylinder, "Mesh3D:vertex_normals");
        let mut radial = 0;
        for (p, n) in positions.iter().zip(&normals) {
            let len = (n[0] * n[0] + n[1] * n[1] + n[2] * n[2]).sqrt();
            assert!((len - 1.0).abs() < 1e-5, "{n:?}");
            if n[2].abs() < 1e-6 {
                // Side corners point straight out from the axis, through the vertex (smooth).
                let r = (p[0] * p[0] + p[1] * p[1]).sqrt();
                assert!(
                    (n[0] - p[0] / r).abs() < 1e-4 && (n[1] - p[1] / r).abs() < 1e-4,
                    "{p:?} {n:?}"
                );
                radial += 1;
            } else {
                // Cap corners keep the cap's normal (the rim is a crease).
                assert!((n[2].abs() - 1.0).abs() < 1e-6, "{p:?} {n:?}");
            }
        }
        assert!(radial >= 6 * 32, "{radial} side corners");
    }

    #[test]
    fn out_of_range_triangles_are_left_out() {
        let mut mesh = primitives::box_mesh([1.0, 1.0, 1.0]).unwrap();
        mesh.triangles.push([0, 1, 99]);
        let rgba = vec![[10, 20, 30, 255]; mesh.triangles.len()];
        let shaded = shaded_mesh(&mesh, Some(&rgba));
        assert_eq!(triples(&shaded, "Mesh3D:vertex_positions").len(), 36);
        let colors = shaded
            .as_serialized_batches()
            .into_iter()
            .find(|b| b.descriptor.component.as_str() == "Mesh3D:vertex_colors")
            .unwrap();
        assert_eq!(colors.array.len(), 36);
    }

    #[test]
    fn addresses_outputs_and_camera_frames() {
        assert_eq!(viewer_url("127.0.0.1:9876"), "rerun+http://127.0.0.1:9876/proxy");
        assert_eq!(viewer_url("rerun+https://host/proxy"), "rerun+https://host/proxy");
        assert_eq!(default_output(Path::new("data/ep_01.mcap")), PathBuf::from("ep_01.rrd"));
        assert_eq!(default_output(Path::new("data/run")), PathBuf::from("run.rrd"));
        assert_eq!(default_output(Path::new(".")), PathBuf::from("episodes.rrd"));

        let urdf = p2pt_engine::assets::ur10e_urdf();
        let model = RobotModel::from_urdf_file(urdf).unwrap();
        let cameras = BTreeSet::from(["front".to_owned(), "camera_top".to_owned()]);
        let state = EpisodeState::new(&model, cameras);
        assert_eq!(state.camera_of_frame("camera_front").as_deref(), Some("front"));
        assert_eq!(state.camera_of_frame("front").as_deref(), Some("front"));
        assert_eq!(state.camera_of_frame("front_optical").as_deref(), Some("front"));
        assert_eq!(state.camera_of_frame("camera_front_optical").as_deref(), Some("front"));
        // A camera whose own name starts with `camera_`.
        assert_eq!(state.camera_of_frame("camera_top").as_deref(), Some("camera_top"));
        assert_eq!(state.camera_of_frame("tool0"), None);
        assert_eq!(state.root, "base");
        assert!(state.tcp_chain.is_some_and(|c| c.dof() == 6));
    }

    #[test]
    fn transforms_carry_the_pose() {
        let pose = Pose::from_translation_axis_angle(Vector3::new(1.0, 2.0, 3.0), Vector3::new(0.0, 0.0, 0.5));
        let t = transform(&pose);
        assert_eq!(triples(&t, "Transform3D:translation"), vec![[1.0, 2.0, 3.0]]);
        let q = pose.rotation();
        let batch = t
            .as_serialized_batches()
            .into_iter()
            .find(|b| b.descriptor.component.as_str() == "Transform3D:quaternion")
            .unwrap();
        use rerun::external::arrow::array::{Array, FixedSizeListArray, Float32Array};
        let list = batch.array.as_any().downcast_ref::<FixedSizeListArray>().unwrap();
        let xyzw = list
            .values()
            .as_any()
            .downcast_ref::<Float32Array>()
            .unwrap()
            .values()
            .to_vec();
        let want = [q.i as f32, q.j as f32, q.k as f32, q.w as f32];
        for (a, b) in xyzw.iter().zip(want) {
            assert!((a - b).abs() < 1e-6, "{xyzw:?} vs {want:?}");
        }
    }
}
