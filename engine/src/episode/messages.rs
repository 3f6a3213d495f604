//! Encoding [`Record`]s as MCAP messages (Foxglove protobuf schemas, or JSON with a JSON
//! schema where Foxglove has no message type) and decoding them back.

use foxglove::messages as fg;
use foxglove::{Decode, Encode};
use nalgebra::{Quaternion, UnitQuaternion, Vector3};
use serde::{Deserialize, Serialize};

use super::{ImageFormat, Intrinsics, Record};
use crate::pose::Pose;

/// A message's channel description.
#[derive(Debug, Clone, PartialEq)]
pub(crate) struct ChannelSpec {
    pub topic: String,
    pub schema_name: String,
    pub schema_encoding: String,
    pub schema_data: Vec<u8>,
    pub message_encoding: String,
}

fn foxglove_spec<T: Encode>(topic: String) -> ChannelSpec {
    let schema = T::get_schema();
    ChannelSpec {
        topic,
        schema_name: schema.as_ref().map(|s| s.name.clone()).unwrap_or_default(),
        schema_encoding: schema.as_ref().map(|s| s.encoding.clone()).unwrap_or_default(),
        schema_data: schema.map(|s| s.data.into_owned()).unwrap_or_default(),
        message_encoding: T::get_message_encoding(),
    }
}

fn json_spec(topic: String, name: &str, schema: &str) -> ChannelSpec {
    ChannelSpec {
        topic,
        schema_name: name.into(),
        schema_encoding: "jsonschema".into(),
        schema_data: schema.as_bytes().to_vec(),
        message_encoding: "json".into(),
    }
}

const JOINT_STATE_SCHEMA: &str = r#"{"title":"p2pt.JointState","type":"object","properties":{"positions":{"type":"array","items":{"type":"number"},"description":"rad"},"velocities":{"type":"array","items":{"type":"number"},"description":"rad/s"}}}"#;
const GRIPPER_SCHEMA: &str = r#"{"title":"p2pt.Gripper","type":"object","properties":{"width":{"type":"number","description":"opening between the pads (m)"},"angle":{"type":"number","description":"driven joint (rad)"}}}"#;
const ACTION_SCHEMA: &str = r#"{"title":"p2pt.Action","type":"object","properties":{"joint_targets":{"type":"array","items":{"type":"number"},"description":"rad"},"gripper":{"type":"number","description":"opening command (m)"}}}"#;
const ACTION_CHUNK_SCHEMA: &str = r#"{"title":"p2pt.ActionChunk","type":"object","properties":{"dt":{"type":"number","description":"s"},"actions":{"type":"array","items":{"type":"array","items":{"type":"number"}}}}}"#;
const QUALITY_SCHEMA: &str = r#"{"title":"p2pt.Quality","type":"object","additionalProperties":{"type":"number"}}"#;

#[derive(Serialize, Deserialize)]
struct JointStateJson {
    positions: Vec<f64>,
    velocities: Vec<f64>,
}

#[derive(Serialize, Deserialize)]
struct GripperJson {
    width: f64,
    angle: f64,
}

#[derive(Serialize, Deserialize)]
struct ActionJson {
    joint_targets: Vec<f64>,
    gripper: f64,
}

#[derive(Serialize, Deserialize)]
struct ActionChunkJson {
    dt: f64,
    actions: Vec<Vec<f64>>,
}

/// The channel a record goes to.
pub(crate) fn channel_for(record: &Record) -> ChannelSpec {
    let topic = record.topic();
    match record {
        Record::Image { .. } | Record::Mask { .. } => foxglove_spec::<fg::CompressedImage>(topic),
        Record::Depth { .. } => foxglove_spec::<fg::RawImage>(topic),
        Record::Calibration { .. } => foxglove_spec::<fg::CameraCalibration>(topic),
        Record::Transform { .. } => foxglove_spec::<fg::FrameTransform>(topic),
        Record::ToolPose { .. } => foxglove_spec::<fg::PoseInFrame>(topic),
        Record::PredictedPoses { .. } => foxglove_spec::<fg::PosesInFrame>(topic),
        Record::JointState { .. } => json_spec(topic, "p2pt.JointState", JOINT_STATE_SCHEMA),
        Record::Gripper { .. } => json_spec(topic, "p2pt.Gripper", GRIPPER_SCHEMA),
        Record::Action { .. } => json_spec(topic, "p2pt.Action", ACTION_SCHEMA),
        Record::ActionChunk { .. } => json_spec(topic, "p2pt.ActionChunk", ACTION_CHUNK_SCHEMA),
        Record::Quality { .. } => json_spec(topic, "p2pt.Quality", QUALITY_SCHEMA),
    }
}

fn stamp(start_unix_ns: u64, t: f64) -> u64 {
    start_unix_ns.saturating_add((t.max(0.0) * 1e9).round() as u64)
}

fn timestamp(ns: u64) -> fg::Timestamp {
    fg::Timestamp::new((ns / 1_000_000_000) as u32, (ns % 1_000_000_000) as u32)
}

fn fg_pose(p: &Pose) -> fg::Pose {
    let t = p.translation();
    let q = p.rotation();
    fg::Pose {
        position: Some(fg::Vector3 { x: t.x, y: t.y, z: t.z }),
        orientation: Some(fg::Quaternion {
            x: q.i,
            y: q.j,
            z: q.k,
            w: q.w,
        }),
    }
}

fn pose_from_fg(p: Option<&fg::Pose>) -> Result<Pose, String> {
    let p = p.ok_or("missing pose")?;
    let t = p.position.as_ref().ok_or("missing position")?;
    let q = p.orientation.as_ref().ok_or("missing orientation")?;
    parts_to_pose(t, q)
}

fn parts_to_pose(t: &fg::Vector3, q: &fg::Quaternion) -> Result<Pose, String> {
    let quat = Quaternion::new(q.w, q.x, q.y, q.z);
    let values = [t.x, t.y, t.z, q.w, q.x, q.y, q.z];
    if values.iter().any(|v| !v.is_finite()) || quat.norm() < 1e-9 {
        return Err(format!("invalid pose values {values:?}"));
    }
    // Stored quaternions are unit up to rounding; renormalising keeps poses exact to 1e-12.
    Ok(Pose::from_parts(
        Vector3::new(t.x, t.y, t.z),
        UnitQuaternion::new_unchecked(quat),
    ))
}

fn encode_fg<T: Encode>(msg: &T) -> Result<Vec<u8>, String> {
    let mut buf = Vec::with_capacity(msg.encoded_len().unwrap_or(256));
    msg.encode(&mut buf).map_err(|e| e.to_string())?;
    Ok(buf)
}

fn json<T: Serialize>(value: &T) -> Result<Vec<u8>, String> {
    serde_json::to_vec(value).map_err(|e| e.to_string())
}

/// Encodes a record: (log time ns, payload).
pub(crate) fn encode(record: &Record, start_unix_ns: u64) -> Result<(u64, Vec<u8>), String> {
    let ns = stamp(start_unix_ns, record.time());
    let ts = Some(timestamp(ns));
    let data = match record {
        Record::Image {
            camera, format, data, ..
        } => encode_fg(&fg::CompressedImage {
            timestamp: ts,
            frame_id: format!("{camera}_optical"),
            data: data.clone().into(),
            format: format.as_str().into(),
        })?,
        Record::Mask { camera, png, .. } => encode_fg(&fg::CompressedImage {
            timestamp: ts,
            frame_id: format!("{camera}_optical"),
            data: png.clone().into(),
            format: "png".into(),
        })?,
        Record::Depth {
            camera,
            width,
            height,
            millimetres,
            ..
        } => {
            if millimetres.len() != (*width as usize) * (*height as usize) {
                return Err(format!("depth has {} values for {width}x{height}", millimetres.len()));
            }
            let bytes: Vec<u8> = millimetres.iter().flat_map(|v| v.to_le_bytes()).collect();
            encode_fg(&fg::RawImage {
                timestamp: ts,
                frame_id: format!("{camera}_optical"),
                width: *width,
                height: *height,
                encoding: "16UC1".into(),
                step: width * 2,
                data: bytes.into(),
            })?
        }
        Record::Calibration {
            camera, intrinsics: k, ..
        } => encode_fg(&fg::CameraCalibration {
            timestamp: ts,
            frame_id: format!("{camera}_optical"),
            width: k.width,
            height: k.height,
            distortion_model: if k.distortion.is_empty() {
                String::new()
            } else {
                "plumb_bob".into()
            },
            d: k.distortion.clone(),
            k: vec![k.fx, 0.0, k.cx, 0.0, k.fy, k.cy, 0.0, 0.0, 1.0],
            r: vec![1.0, 0.0, 0.0, 0.0, 1.0, 0.0, 0.0, 0.0, 1.0],
            p: vec![k.fx, 0.0, k.cx, 0.0, 0.0, k.fy, k.cy, 0.0, 0.0, 0.0, 1.0, 0.0],
        })?,
        Record::Transform {
            parent,
            child,
            parent_from_child,
            ..
        } => {
            let p = fg_pose(parent_from_child);
            encode_fg(&fg::FrameTransform {
                timestamp: ts,
                parent_frame_id: parent.clone(),
                child_frame_id: child.clone(),
                translation: p.position,
                rotation: p.orientation,
            })?
        }
        Record::ToolPose {
            frame, frame_from_tool, ..
        } => encode_fg(&fg::PoseInFrame {
            timestamp: ts,
            frame_id: frame.clone(),
            pose: Some(fg_pose(frame_from_tool)),
        })?,
        Record::PredictedPoses { frame, poses, .. } => encode_fg(&fg::PosesInFrame {
            timestamp: ts,
            frame_id: frame.clone(),
            poses: poses.iter().map(fg_pose).collect(),
        })?,
        Record::JointState {
            positions, velocities, ..
        } => json(&JointStateJson {
            positions: positions.clone(),
            velocities: velocities.clone(),
        })?,
        Record::Gripper { width, angle, .. } => json(&GripperJson {
            width: *width,
            angle: *angle,
        })?,
        Record::Action {
            joint_targets, gripper, ..
        } => json(&ActionJson {
            joint_targets: joint_targets.clone(),
            gripper: *gripper,
        })?,
        Record::ActionChunk { dt, actions, .. } => json(&ActionChunkJson {
            dt: *dt,
            actions: actions.clone(),
        })?,
        Record::Quality { values, .. } => {
            let map: serde_json::Map<String, serde_json::Value> =
                values.iter().map(|(k, v)| (k.clone(), serde_json::json!(v))).collect();
            json(&map)?
        }
    };
    Ok((ns, data))
}

fn camera_of(topic: &str) -> Option<String> {
    let rest = topic.strip_prefix("/camera/")?;
    let (name, _) = rest.rsplit_once('/')?;
    Some(name.to_owned())
}

fn seconds(log_time: u64, start_unix_ns: u64) -> f64 {
    log_time.saturating_sub(start_unix_ns) as f64 / 1e9
}

/// The schema each topic must have.
pub(crate) fn expected_schema(topic: &str) -> Option<&'static str> {
    use super::topics::*;
    Some(match topic {
        TF => "foxglove.FrameTransform",
        TOOL_POSE | TOOL_POSE_GROUND_TRUTH => "foxglove.PoseInFrame",
        PREDICTED_POSES => "foxglove.PosesInFrame",
        JOINT_STATE => "p2pt.JointState",
        GRIPPER => "p2pt.Gripper",
        ACTION => "p2pt.Action",
        ACTION_CHUNK => "p2pt.ActionChunk",
        QUALITY => "p2pt.Quality",
        t if t.starts_with("/camera/") && (t.ends_with("/image") || t.ends_with("/mask")) => "foxglove.CompressedImage",
        t if t.starts_with("/camera/") && t.ends_with("/depth") => "foxglove.RawImage",
        t if t.starts_with("/camera/") && t.ends_with("/calibration") => "foxglove.CameraCalibration",
        _ => return None,
    })
}

fn text(e: impl std::fmt::Display) -> String {
    e.to_string()
}

fn from_json<'a, T: Deserialize<'a>>(data: &'a [u8]) -> Result<T, String> {
    serde_json::from_slice(data).map_err(|e| e.to_string())
}

/// Decodes a message of `topic` (whose schema was checked) back into a record.
pub(crate) fn decode(topic: &str, data: &[u8], log_time: u64, start_unix_ns: u64) -> Result<Record, String> {
    use super::topics::*;
    let t = seconds(log_time, start_unix_ns);
    let camera = || camera_of(topic).ok_or_else(|| format!("topic '{topic}' names no camera"));
    Ok(match topic {
        TF => {
            let m = fg::FrameTransform::decode(data).map_err(text)?;
            let (tr, rot) = (
                m.translation.ok_or("missing translation")?,
                m.rotation.ok_or("missing rotation")?,
            );
            Record::Transform {
                t,
                parent: m.parent_frame_id,
                child: m.child_frame_id,
                parent_from_child: parts_to_pose(&tr, &rot)?,
            }
        }
        TOOL_POSE | TOOL_POSE_GROUND_TRUTH => {
            let m = fg::PoseInFrame::decode(data).map_err(text)?;
            Record::ToolPose {
                t,
                frame: m.frame_id,
                frame_from_tool: pose_from_fg(m.pose.as_ref())?,
                ground_truth: topic == TOOL_POSE_GROUND_TRUTH,
            }
        }
        PREDICTED_POSES => {
            let m = fg::PosesInFrame::decode(data).map_err(text)?;
            let poses = m
                .poses
                .iter()
                .map(|p| pose_from_fg(Some(p)))
                .collect::<Result<_, _>>()?;
            Record::PredictedPoses {
                t,
                frame: m.frame_id,
                poses,
            }
        }
        JOINT_STATE => {
            let m: JointStateJson = from_json(data)?;
            Record::JointState {
                t,
                positions: m.positions,
                velocities: m.velocities,
            }
        }
        GRIPPER => {
            let m: GripperJson = from_json(data)?;
            Record::Gripper {
                t,
                width: m.width,
                angle: m.angle,
            }
        }
        ACTION => {
            let m: ActionJson = from_json(data)?;
            Record::Action {
                t,
                joint_targets: m.joint_targets,
                gripper: m.gripper,
            }
        }
        ACTION_CHUNK => {
            let m: ActionChunkJson = from_json(data)?;
            Record::ActionChunk {
                t,
                dt: m.dt,
                actions: m.actions,
            }
        }
        QUALITY => {
            let m: serde_json::Map<String, serde_json::Value> = from_json(data)?;
            let values = m
                .into_iter()
                .map(|(k, v)| {
                    v.as_f64()
                        .map(|v| (k.clone(), v))
                        .ok_or(format!("quality value '{k}' is not a number"))
                })
                .collect::<Result<_, _>>()?;
            Record::Quality { t, values }
        }
        _ if topic.ends_with("/image") || topic.ends_with("/mask") => {
            let m = fg::CompressedImage::decode(data).map_err(text)?;
            if topic.ends_with("/mask") {
                Record::Mask {
                    t,
                    camera: camera()?,
                    png: m.data.to_vec(),
                }
            } else {
                let format = match m.format.as_str() {
                    "jpeg" | "jpg" => ImageFormat::Jpeg,
                    "png" => ImageFormat::Png,
                    other => return Err(format!("unsupported image format '{other}'")),
                };
                Record::Image {
                    t,
                    camera: camera()?,
                    format,
                    data: m.data.to_vec(),
                }
            }
        }
        _ if topic.ends_with("/depth") => {
            let m = fg::RawImage::decode(data).map_err(text)?;
            if m.encoding != "16UC1" {
                return Err(format!("depth encoding '{}' is not 16UC1", m.encoding));
            }
            let expected = (m.width as usize) * (m.height as usize) * 2;
            if m.data.len() != expected || m.step != m.width * 2 {
                return Err(format!(
                    "depth {}x{} has {} bytes (step {}), expected {expected}",
                    m.width,
                    m.height,
                    m.data.len(),
                    m.step
                ));
            }
            let millimetres = m
                .data
                .chunks_exact(2)
                .map(|b| u16::from_le_bytes([b[0], b[1]]))
                .collect();
            Record::Depth {
                t,
                camera: camera()?,
                width: m.width,
                height: m.height,
                millimetres,
            }
        }
        _ if topic.ends_with("/calibration") => {
            let m = fg::CameraCalibration::decode(data).map_err(text)?;
            if m.k.len() != 9 {
                return Err(format!("calibration K has {} values, expected 9", m.k.len()));
            }
            Record::Calibration {
                t,
                camera: camera()?,
                intrinsics: Intrinsics {
                    width: m.width,
                    height: m.height,
                    fx: m.k[0],
                    fy: m.k[4],
                    cx: m.k[2],
                    cy: m.k[5],
                    distortion: m.d,
                },
            }
        }
        _ => return Err(format!("unknown topic '{topic}'")),
    })
}
