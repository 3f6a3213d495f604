//! Policies: what turns an observation into an action chunk. The evaluation harness, the
//! demonstration collector and (later) the learned Stage-2 policy all go through [`Policy`].
//!
//! Available now: the scripted [`ExpertPolicy`] and [`ReplayPolicy`], a baseline that replays
//! the recorded demonstration whose tool start pose is nearest to the episode's.

use std::path::{Path, PathBuf};
use std::sync::Arc;

use serde::Serialize;

use crate::episode::{EpisodeReader, Record, topics};
use crate::pose::Pose;
use crate::render::{Camera, Frame};

use super::SimError;
use super::expert::{self, Plan};
use super::task::{TaskInstance, TaskKind, TaskStatus};
use super::world::{Action, RobotState, SimAssets};

/// What a policy sees at one control step.
#[derive(Debug)]
pub struct Observation<'a> {
    /// Robot and tool state (the tool pose stands in for the tracker's estimate).
    pub robot: &'a RobotState,
    /// The language instruction.
    pub instruction: &'a str,
    /// Rendered camera frames `(name, camera, frame)` (the camera's intrinsics and calibrated
    /// pose with each), when [`Policy::wants_images`].
    pub images: &'a [(String, Camera, Frame)],
    /// The success test's state (for logging; a fair policy ignores it).
    pub status: &'a TaskStatus,
}

/// A chunk of actions at the control rate, starting now.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct ActionChunk {
    /// The actions, one per control step.
    pub actions: Vec<Action>,
    /// How many of them to execute before asking again (receding horizon), ≥ 1.
    pub execute: usize,
    /// The policy considers the episode finished.
    pub done: bool,
}

/// How a policy's own estimate of the tool pose (its online tracker's) compared with the
/// simulator's over an episode: measured for the report, never fed back.
#[derive(Debug, Clone, Default, PartialEq, Serialize)]
pub struct PoseTracking {
    /// Plans that estimated the pose.
    pub plans: usize,
    /// Of those, plans whose track was lost.
    pub lost: usize,
    /// Median distance of the estimated tool position from the simulator's (cm).
    pub median_error_cm: f64,
    /// 90th percentile of that distance (cm).
    pub p90_error_cm: f64,
}

impl PoseTracking {
    /// Of per-plan errors (m) and the number of lost plans; `None` without plans.
    pub fn of(errors_m: &[f64], lost: usize) -> Option<Self> {
        if errors_m.is_empty() {
            return None;
        }
        let mut v: Vec<f64> = errors_m.iter().map(|e| e * 100.0).collect();
        v.sort_by(f64::total_cmp);
        let at = |q: f64| v[((v.len() - 1) as f64 * q).round() as usize];
        Some(Self {
            plans: v.len(),
            lost,
            median_error_cm: at(0.5),
            p90_error_cm: at(0.9),
        })
    }
}

/// Observation → action chunk; reset at the start of every episode.
pub trait Policy: Send {
    /// Name for reports.
    fn name(&self) -> String;
    /// Starts an episode. The instance carries the instruction and, for scripted policies,
    /// the layout.
    fn reset(&mut self, instance: &TaskInstance) -> Result<(), SimError>;
    /// The next chunk.
    fn act(&mut self, observation: &Observation<'_>) -> Result<ActionChunk, SimError>;
    /// Sees the state at every control step, before [`Policy::act`] when a chunk is due (a
    /// policy that keeps a history of the tool's poses records it here).
    fn observe(&mut self, _state: &RobotState) {}
    /// Whether observations need rendered images (rendering costs time).
    fn wants_images(&self) -> bool {
        false
    }
    /// The tool pose (`world_from_tool`) the last chunk was planned from, when the policy
    /// estimated it itself (its online tracker); recorded as `/tool/pose` in saved trials.
    fn tool_estimate(&self) -> Option<Pose> {
        None
    }
    /// Its tool-pose estimates against the simulator's so far this episode, when it makes any.
    fn pose_tracking(&self) -> Option<PoseTracking> {
        None
    }
    /// The future tool poses (`world_from_tool`, a step apart) the last chunk was planned
    /// towards, when the policy predicts them (its world model).
    fn predicted_tool_poses(&self) -> Option<Vec<Pose>> {
        None
    }
}

/// The scripted expert of [`expert::plan`], served in chunks.
#[derive(Debug)]
pub struct ExpertPolicy {
    assets: Arc<SimAssets>,
    control_hz: f64,
    chunk: usize,
    execute: usize,
    plan: Option<Plan>,
    cursor: usize,
}

impl ExpertPolicy {
    /// The expert at `control_hz`, emitting 64-step chunks of which 16 are executed.
    pub fn new(assets: Arc<SimAssets>, control_hz: f64) -> Self {
        Self {
            assets,
            control_hz,
            chunk: 64,
            execute: 16,
            plan: None,
            cursor: 0,
        }
    }

    /// The plan of the current episode.
    pub fn plan(&self) -> Option<&Plan> {
        self.plan.as_ref()
    }
}

impl Policy for ExpertPolicy {
    fn name(&self) -> String {
        "expert".into()
    }

    fn reset(&mut self, instance: &TaskInstance) -> Result<(), SimError> {
        self.plan = Some(expert::plan(&self.assets, instance, self.control_hz)?);
        self.cursor = 0;
        Ok(())
    }

    fn act(&mut self, _observation: &Observation<'_>) -> Result<ActionChunk, SimError> {
        let plan = self.plan.as_ref().ok_or_else(|| SimError::Policy {
            policy: self.name(),
            message: "act before reset".into(),
        })?;
        chunk_of(
            plan.steps.iter().map(|s| s.action).collect::<Vec<_>>().as_slice(),
            &mut self.cursor,
            self.chunk,
            self.execute,
        )
    }
}

/// The chunk of `actions` at `cursor`, padded with the last one, advancing the cursor.
fn chunk_of(actions: &[Action], cursor: &mut usize, chunk: usize, execute: usize) -> Result<ActionChunk, SimError> {
    let last = actions.last().copied().ok_or_else(|| SimError::Policy {
        policy: "chunk".into(),
        message: "no actions".into(),
    })?;
    let start = (*cursor).min(actions.len());
    let out: Vec<Action> = (0..chunk)
        .map(|k| actions.get(start + k).copied().unwrap_or(last))
        .collect();
    let remaining = actions.len() - start;
    let execute = execute.min(remaining).max(1);
    *cursor = start + execute;
    Ok(ActionChunk {
        actions: out,
        execute,
        done: remaining <= execute,
    })
}

/// One recorded demonstration, as the replay baseline keeps it.
#[derive(Debug, Clone)]
pub struct Demo {
    path: PathBuf,
    task: String,
    start: Pose,
    actions: Vec<Action>,
}

/// Replays the demonstration (from a folder of episodes) whose task matches and whose tool
/// start pose is nearest: translation distance plus 0.1 m per radian of rotation.
#[derive(Debug)]
pub struct ReplayPolicy {
    demos: Vec<Demo>,
    current: Option<usize>,
    cursor: usize,
}

impl ReplayPolicy {
    /// Loads every `.mcap` robot episode under `dir` (recursively) that has actions.
    pub fn load(dir: &Path) -> Result<Self, SimError> {
        let mut files = Vec::new();
        collect_mcaps(dir, &mut files)?;
        files.sort();
        let mut demos = Vec::new();
        for path in files {
            let reader = EpisodeReader::open(&path)?;
            let task = reader.meta().task.clone();
            let mut start = None;
            for topic in [topics::TOOL_POSE_GROUND_TRUTH, topics::TOOL_POSE] {
                if start.is_none()
                    && let Some(record) = reader.records_on(topic).next()
                    && let Record::ToolPose { frame_from_tool, .. } = record?
                {
                    start = Some(frame_from_tool);
                }
            }
            let mut actions = Vec::new();
            for record in reader.records_on(topics::ACTION) {
                if let Record::Action {
                    joint_targets, gripper, ..
                } = record?
                {
                    let joint_targets: [f64; 6] =
                        joint_targets
                            .get(..6)
                            .and_then(|s| s.try_into().ok())
                            .ok_or_else(|| SimError::Policy {
                                policy: "replay".into(),
                                message: format!("{}: an action has fewer than 6 joint targets", path.display()),
                            })?;
                    actions.push(Action { joint_targets, gripper });
                }
            }
            if let (Some(start), false) = (start, actions.is_empty()) {
                demos.push(Demo {
                    path,
                    task,
                    start,
                    actions,
                });
            }
        }
        if demos.is_empty() {
            return Err(SimError::Policy {
                policy: "replay".into(),
                message: format!("no episodes with actions and a tool pose under {}", dir.display()),
            });
        }
        Ok(Self {
            demos,
            current: None,
            cursor: 0,
        })
    }

    /// Number of demonstrations loaded.
    pub fn len(&self) -> usize {
        self.demos.len()
    }

    /// Whether none were loaded (never true for a loaded policy).
    pub fn is_empty(&self) -> bool {
        self.demos.is_empty()
    }

    /// The file replayed in the current episode.
    pub fn current_demo(&self) -> Option<&Path> {
        self.current.and_then(|i| self.demos.get(i)).map(|d| d.path.as_path())
    }
}

fn collect_mcaps(dir: &Path, out: &mut Vec<PathBuf>) -> Result<(), SimError> {
    let io = |source| SimError::Io {
        path: dir.to_owned(),
        source,
    };
    for entry in std::fs::read_dir(dir).map_err(io)? {
        let path = entry.map_err(io)?.path();
        if path.is_dir() {
            collect_mcaps(&path, out)?;
        } else if path.extension().is_some_and(|e| e == "mcap") {
            out.push(path);
        }
    }
    Ok(())
}

impl Policy for ReplayPolicy {
    fn name(&self) -> String {
        "replay".into()
    }

    fn reset(&mut self, instance: &TaskInstance) -> Result<(), SimError> {
        let distance = |d: &Demo| {
            d.start.translation_distance(&instance.world_from_tool)
                + 0.1 * d.start.rotation_distance_deg(&instance.world_from_tool).to_radians()
        };
        self.current = self
            .demos
            .iter()
            .enumerate()
            .filter(|(_, d)| d.task == instance.task.name())
            .min_by(|a, b| distance(a.1).total_cmp(&distance(b.1)))
            .map(|(i, _)| i);
        self.cursor = 0;
        if self.current.is_none() {
            return Err(SimError::Policy {
                policy: self.name(),
                message: format!("no demonstration of task '{}'", instance.task),
            });
        }
        Ok(())
    }

    fn act(&mut self, _observation: &Observation<'_>) -> Result<ActionChunk, SimError> {
        let demo = self
            .current
            .and_then(|i| self.demos.get(i))
            .ok_or_else(|| SimError::Policy {
                policy: "replay".into(),
                message: "act before reset".into(),
            })?;
        chunk_of(&demo.actions, &mut self.cursor, 64, 16)
    }
}

/// Which policy to run, as written on the command line: `expert` or `replay:<folder>`.
#[derive(Debug, Clone, PartialEq, Eq)]
pub enum PolicySpec {
    /// The scripted expert.
    Expert,
    /// Nearest-demonstration replay from a folder of episodes.
    Replay(PathBuf),
    /// A trained Stage-2 policy (`p2pt train policy` run folder).
    Learned(PathBuf),
}

impl std::str::FromStr for PolicySpec {
    type Err = SimError;

    fn from_str(s: &str) -> Result<Self, Self::Err> {
        match s.split_once(':') {
            None if s == "expert" => Ok(PolicySpec::Expert),
            Some(("replay", dir)) if !dir.is_empty() => Ok(PolicySpec::Replay(PathBuf::from(dir))),
            Some(("run", dir)) if !dir.is_empty() => Ok(PolicySpec::Learned(PathBuf::from(dir))),
            // A path to a run folder: a trained policy.
            None if Path::new(s).join("model.safetensors").is_file() || s.ends_with(".safetensors") => {
                Ok(PolicySpec::Learned(PathBuf::from(s)))
            }
            _ => Err(SimError::Policy {
                policy: s.to_owned(),
                message:
                    "unknown policy; use 'expert', 'replay:<folder of episodes>', or a `p2pt train policy` run folder"
                        .into(),
            }),
        }
    }
}

impl PolicySpec {
    /// Builds the policy (loading what it needs once); `make` then clones it per worker. A
    /// learned policy acts on the online tracker's tool pose, or with `oracle_pose` on the
    /// simulator's (reported as "oracle pose").
    pub fn factory(
        &self,
        assets: &Arc<SimAssets>,
        control_hz: f64,
        oracle_pose: bool,
    ) -> Result<PolicyFactory, SimError> {
        Ok(match self {
            PolicySpec::Expert => PolicyFactory::Expert(assets.clone(), control_hz),
            PolicySpec::Replay(dir) => PolicyFactory::Replay(Arc::new(ReplayPolicy::load(dir)?.demos)),
            PolicySpec::Learned(run) => {
                use crate::model::run_policy::{LearnedPolicy, PoseInput};
                let execute = LEARNED_EXECUTE;
                let pose = if oracle_pose {
                    PoseInput::Oracle
                } else {
                    PoseInput::Tracked(assets.clone())
                };
                let name = LearnedPolicy::check(run, execute, pose.clone()).map_err(|e| SimError::Policy {
                    policy: run.display().to_string(),
                    message: e.to_string(),
                })?;
                PolicyFactory::Learned(run.clone(), execute, pose, name)
            }
        })
    }
}

/// Makes fresh policies for parallel rollouts.
#[derive(Debug, Clone)]
pub enum PolicyFactory {
    /// Expert policies.
    Expert(Arc<SimAssets>, f64),
    /// Replay policies sharing the loaded demonstrations.
    Replay(Arc<Vec<Demo>>),
    /// Learned policies of a run folder, each executing this many actions per chunk, with
    /// their pose input (and the policy's name).
    Learned(PathBuf, usize, crate::model::run_policy::PoseInput, String),
}

/// Actions of each 64-step chunk a learned policy executes before it plans again (RDT's
/// receding horizon).
pub const LEARNED_EXECUTE: usize = 16;

impl PolicyFactory {
    /// A new policy.
    pub fn make(&self) -> Box<dyn Policy> {
        match self {
            PolicyFactory::Expert(assets, hz) => Box::new(ExpertPolicy::new(assets.clone(), *hz)),
            PolicyFactory::Replay(demos) => Box::new(ReplayPolicy {
                demos: demos.as_ref().clone(),
                current: None,
                cursor: 0,
            }),
            PolicyFactory::Learned(run, execute, pose, name) => Box::new(crate::model::run_policy::LearnedPolicy::new(
                run,
                *execute,
                pose.clone(),
                name,
            )),
        }
    }
}

/// Tasks named on the command line: `all` or a comma-separated list.
pub fn parse_tasks(s: &str) -> Result<Vec<TaskKind>, SimError> {
    if s.trim() == "all" {
        return Ok(TaskKind::ALL.to_vec());
    }
    s.split(',').map(|t| t.parse()).collect()
}
