//! UR's Real-Time Data Exchange (RTDE) protocol, version 2, as the controller speaks it on TCP
//! port 30004: the packet framing, the message types both ways, the data types, and the table
//! of variable names with their types. The driver ([`super::ur`]) and the controller emulator
//! ([`super::ursim`]) both use this module, so a packet one writes is one the other reads.
//!
//! Framing (big-endian throughout): `u16 size` (including the 3-byte header), `u8 type`, then
//! the payload. Types: `V` request protocol version, `v` get URControl version, `M` text
//! message, `U` data package, `O` set up outputs, `I` set up inputs, `S` start, `P` pause.

use std::io::{Read, Write};

use super::TeleopError;

/// The protocol version this module speaks.
pub const PROTOCOL_VERSION: u16 = 2;
/// The RTDE port.
pub const PORT: u16 = 30004;
/// Largest packet accepted (the controller's own limit is below 4 KiB).
pub const MAX_PACKET: usize = 4096;

/// Packet type codes.
pub mod code {
    /// Request protocol version.
    pub const REQUEST_PROTOCOL_VERSION: u8 = b'V';
    /// Get URControl version.
    pub const GET_URCONTROL_VERSION: u8 = b'v';
    /// Text message.
    pub const TEXT_MESSAGE: u8 = b'M';
    /// Data package.
    pub const DATA_PACKAGE: u8 = b'U';
    /// Set up the output recipe.
    pub const SETUP_OUTPUTS: u8 = b'O';
    /// Set up an input recipe.
    pub const SETUP_INPUTS: u8 = b'I';
    /// Start streaming.
    pub const START: u8 = b'S';
    /// Pause streaming.
    pub const PAUSE: u8 = b'P';
}

/// An RTDE data type.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash)]
pub enum DataType {
    /// `BOOL`: one byte, 0 or 1.
    Bool,
    /// `UINT8`.
    Uint8,
    /// `UINT32`.
    Uint32,
    /// `UINT64`.
    Uint64,
    /// `INT32`.
    Int32,
    /// `DOUBLE`.
    Double,
    /// `VECTOR3D`: three doubles.
    Vector3d,
    /// `VECTOR6D`: six doubles.
    Vector6d,
    /// `VECTOR6INT32`: six int32.
    Vector6Int32,
    /// `VECTOR6UINT32`: six uint32.
    Vector6Uint32,
}

impl DataType {
    /// The protocol's name of the type.
    pub fn name(self) -> &'static str {
        match self {
            Self::Bool => "BOOL",
            Self::Uint8 => "UINT8",
            Self::Uint32 => "UINT32",
            Self::Uint64 => "UINT64",
            Self::Int32 => "INT32",
            Self::Double => "DOUBLE",
            Self::Vector3d => "VECTOR3D",
            Self::Vector6d => "VECTOR6D",
            Self::Vector6Int32 => "VECTOR6INT32",
            Self::Vector6Uint32 => "VECTOR6UINT32",
        }
    }

    /// The type of a protocol name.
    pub fn from_name(name: &str) -> Option<Self> {
        [
            Self::Bool,
            Self::Uint8,
            Self::Uint32,
            Self::Uint64,
            Self::Int32,
            Self::Double,
            Self::Vector3d,
            Self::Vector6d,
            Self::Vector6Int32,
            Self::Vector6Uint32,
        ]
        .into_iter()
        .find(|t| t.name() == name)
    }

    /// Encoded size in bytes.
    pub fn size(self) -> usize {
        match self {
            Self::Bool | Self::Uint8 => 1,
            Self::Uint32 | Self::Int32 => 4,
            Self::Uint64 | Self::Double => 8,
            Self::Vector3d => 24,
            Self::Vector6d => 48,
            Self::Vector6Int32 | Self::Vector6Uint32 => 24,
        }
    }
}

/// One value of a data package.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum Value {
    /// `BOOL`.
    Bool(bool),
    /// `UINT8`.
    Uint8(u8),
    /// `UINT32`.
    Uint32(u32),
    /// `UINT64`.
    Uint64(u64),
    /// `INT32`.
    Int32(i32),
    /// `DOUBLE`.
    Double(f64),
    /// `VECTOR3D`.
    Vector3d([f64; 3]),
    /// `VECTOR6D`.
    Vector6d([f64; 6]),
    /// `VECTOR6INT32`.
    Vector6Int32([i32; 6]),
    /// `VECTOR6UINT32`.
    Vector6Uint32([u32; 6]),
}

impl Value {
    /// The value's type.
    pub fn data_type(&self) -> DataType {
        match self {
            Self::Bool(_) => DataType::Bool,
            Self::Uint8(_) => DataType::Uint8,
            Self::Uint32(_) => DataType::Uint32,
            Self::Uint64(_) => DataType::Uint64,
            Self::Int32(_) => DataType::Int32,
            Self::Double(_) => DataType::Double,
            Self::Vector3d(_) => DataType::Vector3d,
            Self::Vector6d(_) => DataType::Vector6d,
            Self::Vector6Int32(_) => DataType::Vector6Int32,
            Self::Vector6Uint32(_) => DataType::Vector6Uint32,
        }
    }

    /// The zero of a type.
    pub fn zero(t: DataType) -> Self {
        match t {
            DataType::Bool => Self::Bool(false),
            DataType::Uint8 => Self::Uint8(0),
            DataType::Uint32 => Self::Uint32(0),
            DataType::Uint64 => Self::Uint64(0),
            DataType::Int32 => Self::Int32(0),
            DataType::Double => Self::Double(0.0),
            DataType::Vector3d => Self::Vector3d([0.0; 3]),
            DataType::Vector6d => Self::Vector6d([0.0; 6]),
            DataType::Vector6Int32 => Self::Vector6Int32([0; 6]),
            DataType::Vector6Uint32 => Self::Vector6Uint32([0; 6]),
        }
    }

    /// Appends the big-endian encoding.
    pub fn encode(&self, out: &mut Vec<u8>) {
        match self {
            Self::Bool(v) => out.push(u8::from(*v)),
            Self::Uint8(v) => out.push(*v),
            Self::Uint32(v) => out.extend(v.to_be_bytes()),
            Self::Uint64(v) => out.extend(v.to_be_bytes()),
            Self::Int32(v) => out.extend(v.to_be_bytes()),
            Self::Double(v) => out.extend(v.to_be_bytes()),
            Self::Vector3d(v) => v.iter().for_each(|x| out.extend(x.to_be_bytes())),
            Self::Vector6d(v) => v.iter().for_each(|x| out.extend(x.to_be_bytes())),
            Self::Vector6Int32(v) => v.iter().for_each(|x| out.extend(x.to_be_bytes())),
            Self::Vector6Uint32(v) => v.iter().for_each(|x| out.extend(x.to_be_bytes())),
        }
    }

    /// Decodes a value of type `t` from the front of `bytes` (which must hold it).
    fn decode(t: DataType, bytes: &[u8]) -> Self {
        let f = |k: usize| f64::from_be_bytes(std::array::from_fn(|j| bytes[8 * k + j]));
        let i = |k: usize| i32::from_be_bytes(std::array::from_fn(|j| bytes[4 * k + j]));
        let u = |k: usize| u32::from_be_bytes(std::array::from_fn(|j| bytes[4 * k + j]));
        match t {
            DataType::Bool => Self::Bool(bytes[0] != 0),
            DataType::Uint8 => Self::Uint8(bytes[0]),
            DataType::Uint32 => Self::Uint32(u(0)),
            DataType::Uint64 => Self::Uint64(u64::from_be_bytes(std::array::from_fn(|j| bytes[j]))),
            DataType::Int32 => Self::Int32(i(0)),
            DataType::Double => Self::Double(f(0)),
            DataType::Vector3d => Self::Vector3d(std::array::from_fn(f)),
            DataType::Vector6d => Self::Vector6d(std::array::from_fn(f)),
            DataType::Vector6Int32 => Self::Vector6Int32(std::array::from_fn(i)),
            DataType::Vector6Uint32 => Self::Vector6Uint32(std::array::from_fn(u)),
        }
    }

    /// As a double, for `DOUBLE` values.
    pub fn as_f64(&self) -> Option<f64> {
        match self {
            Self::Double(v) => Some(*v),
            _ => None,
        }
    }

    /// As an integer, for the integer types and `BOOL`.
    pub fn as_i64(&self) -> Option<i64> {
        match self {
            Self::Bool(v) => Some(i64::from(*v)),
            Self::Uint8(v) => Some(i64::from(*v)),
            Self::Uint32(v) => Some(i64::from(*v)),
            Self::Int32(v) => Some(i64::from(*v)),
            Self::Uint64(v) => i64::try_from(*v).ok(),
            _ => None,
        }
    }

    /// As six doubles, for `VECTOR6D` values.
    pub fn as_vector6(&self) -> Option<[f64; 6]> {
        match self {
            Self::Vector6d(v) => Some(*v),
            _ => None,
        }
    }
}

/// The type of an output variable (what the controller sends), or `None` for an unknown name.
pub fn output_type(name: &str) -> Option<DataType> {
    use DataType::*;
    let fixed = match name {
        "timestamp"
        | "actual_execution_time"
        | "speed_scaling"
        | "target_speed_fraction"
        | "actual_momentum"
        | "actual_main_voltage"
        | "actual_robot_voltage"
        | "actual_robot_current"
        | "standard_analog_input0"
        | "standard_analog_input1"
        | "standard_analog_output0"
        | "standard_analog_output1"
        | "io_current"
        | "euromap67_24V_voltage"
        | "euromap67_24V_current"
        | "tool_analog_input0"
        | "tool_analog_input1"
        | "tool_output_current"
        | "tool_temperature"
        | "tcp_force_scalar"
        | "payload"
        | "joint_position_deviation_ratio"
        | "collision_detection_ratio"
        | "speed_slider_fraction"
        | "target_execution_time" => Some(Double),
        "target_q"
        | "target_qd"
        | "target_qdd"
        | "target_current"
        | "target_moment"
        | "actual_q"
        | "actual_qd"
        | "actual_current"
        | "joint_control_output"
        | "actual_TCP_pose"
        | "actual_TCP_speed"
        | "actual_TCP_force"
        | "target_TCP_pose"
        | "target_TCP_speed"
        | "joint_temperatures"
        | "actual_joint_voltage"
        | "payload_inertia"
        | "ft_raw_wrench"
        | "actual_current_window"
        | "actual_current_as_torque"
        | "target_current_window"
        | "tcp_offset"
        | "actual_TCP_acceleration"
        | "target_TCP_acceleration"
        | "wrench_calc_from_currents"
        | "target_base_acceleration"
        | "target_base_wrench" => Some(Vector6d),
        "actual_tool_accelerometer" | "elbow_position" | "elbow_velocity" | "payload_cog" | "target_gravity" => {
            Some(Vector3d)
        }
        "joint_mode" => Some(Vector6Int32),
        "robot_mode"
        | "safety_mode"
        | "safety_status"
        | "tool_output_voltage"
        | "time_scale_source"
        | "encoder0_raw"
        | "encoder1_raw" => Some(Int32),
        "actual_digital_input_bits"
        | "actual_digital_output_bits"
        | "actual_configurable_digital_input_bits"
        | "actual_configurable_digital_output_bits"
        | "control_step" => Some(Uint64),
        "runtime_state"
        | "robot_status_bits"
        | "safety_status_bits"
        | "analog_io_types"
        | "euromap67_input_bits"
        | "euromap67_output_bits"
        | "tool_mode"
        | "tool_analog_input_types"
        | "output_bit_registers0_to_31"
        | "output_bit_registers32_to_63"
        | "input_bit_registers0_to_31"
        | "input_bit_registers32_to_63"
        | "script_control_line"
        | "speed_slider_mask" => Some(Uint32),
        "tool_output_mode" | "tool_digital_output0_mode" | "tool_digital_output1_mode" => Some(Uint8),
        _ => None,
    };
    fixed.or_else(|| register_type(name, &["output", "input"]))
}

/// The type of an input variable (what a client may write), or `None` for an unknown name.
pub fn input_type(name: &str) -> Option<DataType> {
    use DataType::*;
    let fixed = match name {
        "speed_slider_mask" | "input_bit_registers0_to_31" | "input_bit_registers32_to_63" => Some(Uint32),
        "speed_slider_fraction" | "standard_analog_output_0" | "standard_analog_output_1" => Some(Double),
        "standard_digital_output_mask"
        | "standard_digital_output"
        | "configurable_digital_output_mask"
        | "configurable_digital_output"
        | "tool_digital_output_mask"
        | "tool_digital_output"
        | "standard_analog_output_mask"
        | "standard_analog_output_type" => Some(Uint8),
        "external_force_torque" => Some(Vector6d),
        _ => None,
    };
    fixed.or_else(|| register_type(name, &["input"]))
}

/// `<side>_int_register_N` (INT32), `<side>_double_register_N` (DOUBLE), N in 0–47, and
/// `<side>_bit_register_N` (BOOL), N in 64–127.
fn register_type(name: &str, sides: &[&str]) -> Option<DataType> {
    for side in sides {
        let Some(rest) = name.strip_prefix(side).and_then(|r| r.strip_prefix('_')) else {
            continue;
        };
        let index = |prefix: &str| rest.strip_prefix(prefix).and_then(|n| n.parse::<u32>().ok());
        if index("int_register_").is_some_and(|n| n < 48) {
            return Some(DataType::Int32);
        }
        if index("double_register_").is_some_and(|n| n < 48) {
            return Some(DataType::Double);
        }
        if index("bit_register_").is_some_and(|n| (64..128).contains(&n)) {
            return Some(DataType::Bool);
        }
    }
    None
}

/// A protocol error: what was wrong and with whom.
fn protocol(peer: &str, message: impl Into<String>) -> TeleopError {
    TeleopError::Protocol {
        peer: peer.to_owned(),
        message: message.into(),
    }
}

/// Reads one packet: `(type, payload)`. `peer` names the other side in errors.
pub fn read_packet(stream: &mut impl Read, peer: &str) -> Result<(u8, Vec<u8>), TeleopError> {
    let mut header = [0u8; 3];
    stream.read_exact(&mut header).map_err(|e| match e.kind() {
        std::io::ErrorKind::UnexpectedEof => TeleopError::Disconnected(format!("{peer} closed the connection")),
        _ => io_error(peer, e),
    })?;
    let size = u16::from_be_bytes([header[0], header[1]]) as usize;
    if !(3..=MAX_PACKET).contains(&size) {
        return Err(protocol(
            peer,
            format!(
                "packet size {size} outside 3–{MAX_PACKET} (type byte {:#04x})",
                header[2]
            ),
        ));
    }
    let mut payload = vec![0u8; size - 3];
    stream.read_exact(&mut payload).map_err(|e| io_error(peer, e))?;
    Ok((header[2], payload))
}

fn io_error(peer: &str, e: std::io::Error) -> TeleopError {
    match e.kind() {
        std::io::ErrorKind::UnexpectedEof | std::io::ErrorKind::ConnectionReset | std::io::ErrorKind::BrokenPipe => {
            TeleopError::Disconnected(format!("{peer}: {e}"))
        }
        _ => TeleopError::Protocol {
            peer: peer.to_owned(),
            message: e.to_string(),
        },
    }
}

/// Writes one packet.
pub fn write_packet(stream: &mut impl Write, kind: u8, payload: &[u8], peer: &str) -> Result<(), TeleopError> {
    let size = payload.len() + 3;
    if size > MAX_PACKET {
        return Err(protocol(peer, format!("packet of {size} bytes is too large")));
    }
    let mut packet = Vec::with_capacity(size);
    packet.extend((size as u16).to_be_bytes());
    packet.push(kind);
    packet.extend_from_slice(payload);
    stream.write_all(&packet).map_err(|e| io_error(peer, e))
}

/// A cursor over a payload that names the packet in its errors.
pub struct Payload<'a> {
    bytes: &'a [u8],
    at: usize,
    what: &'static str,
    peer: &'a str,
}

impl<'a> Payload<'a> {
    /// A cursor over `bytes` of packet `what` from `peer`.
    pub fn new(bytes: &'a [u8], what: &'static str, peer: &'a str) -> Self {
        Self {
            bytes,
            at: 0,
            what,
            peer,
        }
    }

    fn take(&mut self, n: usize) -> Result<&'a [u8], TeleopError> {
        if self.at + n > self.bytes.len() {
            return Err(protocol(
                self.peer,
                format!(
                    "{} packet too short: {} bytes, needed {}",
                    self.what,
                    self.bytes.len(),
                    self.at + n
                ),
            ));
        }
        let out = &self.bytes[self.at..self.at + n];
        self.at += n;
        Ok(out)
    }

    /// A `u8`.
    pub fn u8(&mut self) -> Result<u8, TeleopError> {
        Ok(self.take(1)?[0])
    }

    /// A `u16`.
    pub fn u16(&mut self) -> Result<u16, TeleopError> {
        let b = self.take(2)?;
        Ok(u16::from_be_bytes([b[0], b[1]]))
    }

    /// A `u32`.
    pub fn u32(&mut self) -> Result<u32, TeleopError> {
        let b = self.take(4)?;
        Ok(u32::from_be_bytes([b[0], b[1], b[2], b[3]]))
    }

    /// An `f64`.
    pub fn f64(&mut self) -> Result<f64, TeleopError> {
        let b = self.take(8)?;
        Ok(f64::from_be_bytes(std::array::from_fn(|i| b[i])))
    }

    /// The rest as UTF-8 text.
    pub fn rest_text(&mut self) -> Result<String, TeleopError> {
        let b = self.take(self.bytes.len() - self.at)?;
        String::from_utf8(b.to_vec())
            .map_err(|_| protocol(self.peer, format!("{} packet: text is not UTF-8", self.what)))
    }

    /// A `u8`-length-prefixed string.
    pub fn short_text(&mut self) -> Result<String, TeleopError> {
        let n = self.u8()? as usize;
        let b = self.take(n)?;
        Ok(String::from_utf8_lossy(b).into_owned())
    }

    /// Values of `types`, in order; the payload must end with them.
    pub fn values(&mut self, types: &[DataType]) -> Result<Vec<Value>, TeleopError> {
        let needed: usize = types.iter().map(|t| t.size()).sum();
        let left = self.bytes.len() - self.at;
        if left != needed {
            return Err(protocol(
                self.peer,
                format!(
                    "{} packet: {left} bytes of values, the recipe needs {needed}",
                    self.what
                ),
            ));
        }
        let mut out = Vec::with_capacity(types.len());
        for t in types {
            out.push(Value::decode(*t, self.take(t.size())?));
        }
        Ok(out)
    }
}

/// A recipe: its id, names and types.
#[derive(Debug, Clone, PartialEq)]
pub struct Recipe {
    /// Recipe id.
    pub id: u8,
    /// Variable names.
    pub names: Vec<String>,
    /// Their types.
    pub types: Vec<DataType>,
}

impl Recipe {
    /// The index of a variable.
    pub fn index(&self, name: &str) -> Option<usize> {
        self.names.iter().position(|n| n == name)
    }

    /// Encodes a data package of this recipe from `values` (one per variable, in order).
    pub fn encode(&self, values: &[Value], peer: &str) -> Result<Vec<u8>, TeleopError> {
        if values.len() != self.types.len() || values.iter().zip(&self.types).any(|(v, t)| v.data_type() != *t) {
            return Err(protocol(peer, format!("values do not match recipe {}", self.id)));
        }
        let mut out = vec![self.id];
        for v in values {
            v.encode(&mut out);
        }
        Ok(out)
    }
}

/// The payload of a text message (protocol 2): message, source, warning level.
pub fn text_message(message: &str, source: &str, level: u8) -> Vec<u8> {
    let clip = |s: &str| {
        let b = s.as_bytes();
        b[..b.len().min(255)].to_vec()
    };
    let (m, s) = (clip(message), clip(source));
    let mut out = vec![m.len() as u8];
    out.extend(m);
    out.push(s.len() as u8);
    out.extend(s);
    out.push(level);
    out
}

/// Comma-separated names or types.
pub fn join(items: &[&str]) -> Vec<u8> {
    items.join(",").into_bytes()
}
