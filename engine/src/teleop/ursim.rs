//! A UR controller emulator backed by the simulator, so that the real-robot path is tested on
//! machines without a robot: RTDE (protocol 2) on port 30004 with the real message formats and
//! variable table, enough of the Dashboard server (29999), of the secondary interface (30002)
//! and of the Robotiq URCap socket (63352) for [`super::ur::UrDriver`].
//!
//! - The controller steps the simulated UR10e + 2F-140 every 2 ms (500 Hz). It starts powered
//!   off; the Dashboard's `power on` and `brake release` bring it to running.
//! - The secondary interface accepts URScript. The driver's servo program (recognised by its
//!   header line, [`SERVO_PROGRAM_MARKER`]) runs as written: while `input_int_register_0` is 1
//!   it servos to `input_double_register_0..5`; it holds when the heartbeat in
//!   `input_int_register_1` stops changing for 100 ms. Other scripts are refused with a text
//!   message (the emulator does not interpret URScript in general).
//! - A robot link that would enter the table or a prop triggers a protective stop, as on the
//!   real arm; `unlock protective stop` on the Dashboard releases it. Tests inject safety states
//!   with [`Ursim::set_safety`].
//! - Malformed packets get a text message naming the problem and the connection is closed; the
//!   emulator keeps serving the others.

use std::io::{BufRead, BufReader, Write};
use std::net::{TcpListener, TcpStream};
use std::sync::atomic::{AtomicBool, AtomicU64, Ordering};
use std::sync::{Arc, Mutex};
use std::thread::JoinHandle;
use std::time::{Duration, Instant};

use crate::pose::Pose;
use crate::sim::{Action, SimAssets, SimConfig, TaskInstance, TaskKind, Thresholds, World};

use super::TeleopError;
use super::driver::{RobotMode, SafetyStatus};
use super::rtde::{self, DataType, Payload, Recipe, Value, code};

/// The first line of the driver's servo program, by which the emulator recognises it.
pub const SERVO_PROGRAM_MARKER: &str = "# p2pt servo program v1";

/// The controller's period (s): 500 Hz.
pub const CONTROLLER_DT: f64 = 0.002;

/// The heartbeat timeout of the servo program (s).
pub const HEARTBEAT_TIMEOUT_S: f64 = 0.1;

/// Settings of the emulator.
#[derive(Debug, Clone)]
pub struct UrsimConfig {
    /// Address to listen on.
    pub host: String,
    /// RTDE port (30004; 0 picks a free one).
    pub rtde_port: u16,
    /// Dashboard port (29999).
    pub dashboard_port: u16,
    /// Secondary interface port (30002).
    pub secondary_port: u16,
    /// Robotiq URCap socket port (63352).
    pub gripper_port: u16,
    /// The task whose scene the simulated arm stands in.
    pub task: TaskKind,
    /// Its seed.
    pub seed: u64,
    /// The URControl version reported (major, minor, bugfix, build).
    pub version: [u32; 4],
}

impl Default for UrsimConfig {
    fn default() -> Self {
        Self {
            host: "127.0.0.1".into(),
            rtde_port: rtde::PORT,
            dashboard_port: 29999,
            secondary_port: 30002,
            gripper_port: 63352,
            task: TaskKind::Hammer,
            seed: 0,
            version: [5, 15, 0, 0],
        }
    }
}

impl UrsimConfig {
    /// Every port 0: the system picks free ones (tests).
    pub fn ephemeral() -> Self {
        Self {
            rtde_port: 0,
            dashboard_port: 0,
            secondary_port: 0,
            gripper_port: 0,
            ..Self::default()
        }
    }
}

/// The ports the emulator listens on.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct UrsimPorts {
    /// RTDE.
    pub rtde: u16,
    /// Dashboard.
    pub dashboard: u16,
    /// Secondary interface.
    pub secondary: u16,
    /// Gripper socket.
    pub gripper: u16,
}

/// The Robotiq gripper's registers.
#[derive(Debug, Clone, Copy, Default)]
struct Gripper {
    act: u8,
    gto: u8,
    pos: u8,
    spe: u8,
    force: u8,
}

/// The controller's state.
struct Controller {
    world: World,
    stroke: f64,
    mode: RobotMode,
    safety: SafetyStatus,
    servo_program: bool,
    int_in: [i32; 48],
    double_in: [f64; 48],
    bits_in: u64,
    heartbeat: (i32, f64),
    target: [f64; 6],
    time: f64,
    gripper: Gripper,
    blocked: u64,
    messages: Vec<String>,
}

impl Controller {
    fn step(&mut self) -> Result<(), TeleopError> {
        let state = self.world.state();
        if self.int_in[1] != self.heartbeat.0 {
            self.heartbeat = (self.int_in[1], self.time);
        }
        let ready = self.mode == RobotMode::Running && self.safety == SafetyStatus::Normal;
        let fresh = self.time - self.heartbeat.1 <= HEARTBEAT_TIMEOUT_S;
        let wanted: [f64; 6] = std::array::from_fn(|i| self.double_in[i]);
        let servo = ready && self.servo_program && self.int_in[0] == 1 && fresh && wanted.iter().all(|v| v.is_finite());
        self.target = if servo { wanted } else { state.q };
        let gripper = if self.gripper.act == 1 && self.gripper.gto == 1 {
            self.stroke * (1.0 - f64::from(self.gripper.pos) / 255.0)
        } else {
            self.world.gripper_command()
        };
        self.world.step(&Action {
            joint_targets: self.target,
            gripper,
        })?;
        let blocked = self.world.counters().robot_blocked;
        if blocked > self.blocked && self.safety == SafetyStatus::Normal {
            self.safety = SafetyStatus::ProtectiveStop;
            self.messages
                .push("protective stop: a robot link hit an obstacle".into());
        }
        self.blocked = blocked;
        self.time += CONTROLLER_DT;
        Ok(())
    }

    fn runtime_state(&self) -> u32 {
        if self.servo_program && self.mode == RobotMode::Running {
            2
        } else {
            1
        }
    }

    /// The value of output variable `name` of type `t` now.
    fn output(&self, name: &str, t: DataType) -> Value {
        let s = self.world.state();
        let tcp = |p: &Pose| {
            let r = p.rotation().scaled_axis();
            let x = p.translation();
            [x.x, x.y, x.z, r.x, r.y, r.z]
        };
        let v = match name {
            "timestamp" => Value::Double(self.time),
            "actual_q" => Value::Vector6d(s.q),
            "actual_qd" => Value::Vector6d(s.qd),
            "target_q" => Value::Vector6d(self.target),
            "actual_TCP_pose" | "target_TCP_pose" => Value::Vector6d(tcp(&s.tcp)),
            "robot_mode" => Value::Int32(self.mode.code()),
            "safety_status" | "safety_mode" => Value::Int32(self.safety.code()),
            "runtime_state" => Value::Uint32(self.runtime_state()),
            "joint_mode" => Value::Vector6Int32([if self.mode == RobotMode::Running { 253 } else { 236 }; 6]),
            "speed_scaling" | "target_speed_fraction" => Value::Double(1.0),
            "robot_status_bits" => {
                let power = !matches!(self.mode, RobotMode::PowerOff | RobotMode::Disconnected);
                Value::Uint32(u32::from(power) | (u32::from(self.runtime_state() == 2) << 1))
            }
            "safety_status_bits" => Value::Uint32(match self.safety {
                SafetyStatus::Normal => 1,
                SafetyStatus::Reduced => 1 << 1,
                SafetyStatus::ProtectiveStop => 1 << 2,
                SafetyStatus::Recovery => 1 << 3,
                SafetyStatus::SafeguardStop => 1 << 4,
                SafetyStatus::SystemEmergencyStop => 1 << 5,
                SafetyStatus::RobotEmergencyStop => 1 << 6,
                SafetyStatus::Violation => 1 << 8,
                SafetyStatus::Fault => 1 << 9,
                SafetyStatus::Other(_) => 0,
            }),
            "actual_main_voltage" | "actual_robot_voltage" => Value::Double(48.0),
            _ => register_value(self, name).unwrap_or(Value::zero(t)),
        };
        if v.data_type() == t { v } else { Value::zero(t) }
    }

    fn write_input(&mut self, name: &str, value: &Value) {
        let index = |prefix: &str| name.strip_prefix(prefix).and_then(|n| n.parse::<usize>().ok());
        if let (Some(i), Value::Int32(v)) = (index("input_int_register_"), value) {
            if let Some(slot) = self.int_in.get_mut(i) {
                *slot = *v;
            }
        } else if let (Some(i), Value::Double(v)) = (index("input_double_register_"), value) {
            if let Some(slot) = self.double_in.get_mut(i) {
                *slot = *v;
            }
        } else if let (Some(i), Value::Bool(v)) = (index("input_bit_register_"), value)
            && (64..128).contains(&i)
        {
            let bit = 1u64 << (i - 64);
            self.bits_in = if *v { self.bits_in | bit } else { self.bits_in & !bit };
        }
    }
}

/// Input registers read back as outputs.
fn register_value(c: &Controller, name: &str) -> Option<Value> {
    let index = |prefix: &str| name.strip_prefix(prefix).and_then(|n| n.parse::<usize>().ok());
    if let Some(i) = index("input_int_register_") {
        return c.int_in.get(i).map(|v| Value::Int32(*v));
    }
    if let Some(i) = index("input_double_register_") {
        return c.double_in.get(i).map(|v| Value::Double(*v));
    }
    if let Some(i) = index("input_bit_register_") {
        return (64..128)
            .contains(&i)
            .then(|| Value::Bool(c.bits_in >> (i - 64) & 1 == 1));
    }
    None
}

struct Shared {
    controller: Mutex<Controller>,
    stop: AtomicBool,
    /// Bumped by [`Ursim::drop_clients`]: connections of an older generation close.
    generation: AtomicU64,
    version: [u32; 4],
}

impl Shared {
    fn lock(&self) -> std::sync::MutexGuard<'_, Controller> {
        self.controller.lock().unwrap_or_else(|e| e.into_inner())
    }
}

/// The running emulator; stops when dropped.
pub struct Ursim {
    shared: Arc<Shared>,
    ports: UrsimPorts,
    threads: Vec<JoinHandle<()>>,
}

impl std::fmt::Debug for Ursim {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("Ursim").field("ports", &self.ports).finish()
    }
}

fn bind(host: &str, port: u16, what: &str) -> Result<TcpListener, TeleopError> {
    let listener = TcpListener::bind((host, port)).map_err(|e| TeleopError::Protocol {
        peer: format!("{what} {host}:{port}"),
        message: format!("cannot listen: {e}"),
    })?;
    listener.set_nonblocking(true).map_err(|e| TeleopError::Protocol {
        peer: format!("{what} {host}:{port}"),
        message: e.to_string(),
    })?;
    Ok(listener)
}

impl Ursim {
    /// Starts the emulator: the controller thread and the four servers.
    pub fn start(assets: Arc<SimAssets>, config: &UrsimConfig) -> Result<Self, TeleopError> {
        let tool = assets.tool(config.task.tool())?;
        let instance = TaskInstance::generate(config.task, config.seed, tool, &Thresholds::shipped()?)?;
        let sim = SimConfig {
            control_hz: 1.0 / CONTROLLER_DT,
            physics_hz: 1.0 / CONTROLLER_DT,
            cameras: Vec::new(),
            ..SimConfig::default()
        };
        let stroke = assets.gripper.stroke;
        let world = World::new(assets, sim, instance, crate::sim::expert::HOME)?;
        let target = world.state().q;
        let controller = Controller {
            world,
            stroke,
            mode: RobotMode::PowerOff,
            safety: SafetyStatus::Normal,
            servo_program: false,
            int_in: [0; 48],
            double_in: [0.0; 48],
            bits_in: 0,
            heartbeat: (0, 0.0),
            target,
            time: 0.0,
            gripper: Gripper::default(),
            blocked: 0,
            messages: Vec::new(),
        };
        let shared = Arc::new(Shared {
            controller: Mutex::new(controller),
            stop: AtomicBool::new(false),
            generation: AtomicU64::new(0),
            version: config.version,
        });
        let rtde = bind(&config.host, config.rtde_port, "RTDE")?;
        let dashboard = bind(&config.host, config.dashboard_port, "dashboard")?;
        let secondary = bind(&config.host, config.secondary_port, "secondary")?;
        let gripper = bind(&config.host, config.gripper_port, "gripper")?;
        let port = |l: &TcpListener| l.local_addr().map(|a| a.port()).unwrap_or(0);
        let ports = UrsimPorts {
            rtde: port(&rtde),
            dashboard: port(&dashboard),
            secondary: port(&secondary),
            gripper: port(&gripper),
        };
        let mut threads = Vec::new();
        let s = shared.clone();
        threads.push(std::thread::spawn(move || controller_loop(&s)));
        for (listener, serve) in [
            (rtde, serve_rtde as fn(TcpStream, Arc<Shared>)),
            (dashboard, serve_dashboard),
            (secondary, serve_secondary),
            (gripper, serve_gripper),
        ] {
            let s = shared.clone();
            threads.push(std::thread::spawn(move || accept_loop(listener, s, serve)));
        }
        Ok(Self { shared, ports, threads })
    }

    /// The ports listened on.
    pub fn ports(&self) -> UrsimPorts {
        self.ports
    }

    /// Sets the safety status (fault injection: a protective stop, an emergency stop …).
    pub fn set_safety(&self, safety: SafetyStatus) {
        self.shared.lock().safety = safety;
    }

    /// The safety status now.
    pub fn safety(&self) -> SafetyStatus {
        self.shared.lock().safety
    }

    /// The robot mode now.
    pub fn mode(&self) -> RobotMode {
        self.shared.lock().mode
    }

    /// The arm's joint positions now.
    pub fn q(&self) -> [f64; 6] {
        self.shared.lock().world.state().q
    }

    /// The gripper's opening now (m).
    pub fn gripper_width(&self) -> f64 {
        self.shared.lock().world.state().gripper_width
    }

    /// The controller's clock (s).
    pub fn time(&self) -> f64 {
        self.shared.lock().time
    }

    /// Closes every open connection (a cable pulled); new ones are accepted.
    pub fn drop_clients(&self) {
        self.shared.generation.fetch_add(1, Ordering::SeqCst);
    }
}

impl Drop for Ursim {
    fn drop(&mut self) {
        self.shared.stop.store(true, Ordering::SeqCst);
        self.shared.generation.fetch_add(1, Ordering::SeqCst);
        for t in self.threads.drain(..) {
            let _ = t.join();
        }
    }
}

fn controller_loop(shared: &Shared) {
    let start = Instant::now();
    for k in 1u64.. {
        if shared.stop.load(Ordering::Relaxed) {
            return;
        }
        if let Err(e) = shared.lock().step() {
            tracing::error!("ursim: the simulated controller failed: {e}");
            return;
        }
        let due = start + Duration::from_secs_f64(k as f64 * CONTROLLER_DT);
        if let Some(wait) = due.checked_duration_since(Instant::now()) {
            std::thread::sleep(wait);
        }
    }
}

fn accept_loop(listener: TcpListener, shared: Arc<Shared>, serve: fn(TcpStream, Arc<Shared>)) {
    let mut handlers: Vec<JoinHandle<()>> = Vec::new();
    while !shared.stop.load(Ordering::Relaxed) {
        match listener.accept() {
            Ok((stream, _)) => {
                let _ = stream.set_nonblocking(false);
                let _ = stream.set_nodelay(true);
                let s = shared.clone();
                handlers.push(std::thread::spawn(move || serve(stream, s)));
            }
            Err(e) if e.kind() == std::io::ErrorKind::WouldBlock => std::thread::sleep(Duration::from_millis(5)),
            Err(e) => {
                tracing::warn!("ursim: accept failed: {e}");
                std::thread::sleep(Duration::from_millis(50));
            }
        }
        handlers.retain(|h| !h.is_finished());
    }
    for h in handlers {
        let _ = h.join();
    }
}

/// Whether a connection of `generation` must close.
fn closing(shared: &Shared, generation: u64) -> bool {
    shared.stop.load(Ordering::Relaxed) || shared.generation.load(Ordering::Relaxed) != generation
}

/// One RTDE connection's state.
struct RtdeConnection {
    output: Option<(Recipe, f64)>,
    inputs: Vec<Recipe>,
    next_id: u8,
    streaming: Option<(Arc<AtomicBool>, JoinHandle<()>)>,
}

fn serve_rtde(stream: TcpStream, shared: Arc<Shared>) {
    let generation = shared.generation.load(Ordering::SeqCst);
    let peer = stream
        .peer_addr()
        .map(|a| format!("RTDE client {a}"))
        .unwrap_or_else(|_| "RTDE client".into());
    let Ok(writer) = stream.try_clone() else { return };
    let writer = Arc::new(Mutex::new(writer));
    let mut reader = stream;
    let _ = reader.set_read_timeout(Some(Duration::from_millis(50)));
    let mut conn = RtdeConnection {
        output: None,
        inputs: Vec::new(),
        next_id: 1,
        streaming: None,
    };
    let mut pending = Vec::new();
    loop {
        if closing(&shared, generation) {
            break;
        }
        match read_with_timeout(&mut reader, &mut pending, &peer) {
            Ok(None) => continue,
            Ok(Some((kind, payload))) => {
                if let Err(e) = handle_rtde(kind, &payload, &mut conn, &writer, &shared, generation, &peer) {
                    let text = rtde::text_message(&e.to_string(), "ursim", 2);
                    let _ = rtde::write_packet(&mut *lock(&writer), code::TEXT_MESSAGE, &text, &peer);
                    break;
                }
            }
            Err(e) => {
                if !matches!(e, TeleopError::Disconnected(_)) {
                    let text = rtde::text_message(&e.to_string(), "ursim", 2);
                    let _ = rtde::write_packet(&mut *lock(&writer), code::TEXT_MESSAGE, &text, &peer);
                }
                break;
            }
        }
    }
    if let Some((flag, handle)) = conn.streaming.take() {
        flag.store(false, Ordering::SeqCst);
        let _ = handle.join();
    }
    let _ = lock(&writer).shutdown(std::net::Shutdown::Both);
}

fn lock<T>(m: &Mutex<T>) -> std::sync::MutexGuard<'_, T> {
    m.lock().unwrap_or_else(|e| e.into_inner())
}

/// Reads a packet, returning `None` when the read timed out before a whole packet arrived
/// (the bytes so far stay in `pending`).
fn read_with_timeout(
    stream: &mut TcpStream,
    pending: &mut Vec<u8>,
    peer: &str,
) -> Result<Option<(u8, Vec<u8>)>, TeleopError> {
    use std::io::Read;
    let mut buf = [0u8; 4096];
    loop {
        if pending.len() >= 3 {
            let size = u16::from_be_bytes([pending[0], pending[1]]) as usize;
            if !(3..=rtde::MAX_PACKET).contains(&size) {
                return Err(TeleopError::Protocol {
                    peer: peer.to_owned(),
                    message: format!(
                        "packet size {size} outside 3–{} (type byte {:#04x})",
                        rtde::MAX_PACKET,
                        pending[2]
                    ),
                });
            }
            if pending.len() >= size {
                let kind = pending[2];
                let payload = pending[3..size].to_vec();
                pending.drain(..size);
                return Ok(Some((kind, payload)));
            }
        }
        match stream.read(&mut buf) {
            Ok(0) => return Err(TeleopError::Disconnected(format!("{peer} closed the connection"))),
            Ok(n) => pending.extend_from_slice(&buf[..n]),
            Err(e) if matches!(e.kind(), std::io::ErrorKind::WouldBlock | std::io::ErrorKind::TimedOut) => {
                return Ok(None);
            }
            Err(e) => return Err(TeleopError::Disconnected(format!("{peer}: {e}"))),
        }
    }
}

fn handle_rtde(
    kind: u8,
    payload: &[u8],
    conn: &mut RtdeConnection,
    writer: &Arc<Mutex<TcpStream>>,
    shared: &Arc<Shared>,
    generation: u64,
    peer: &str,
) -> Result<(), TeleopError> {
    let reply = |kind: u8, body: &[u8]| rtde::write_packet(&mut *lock(writer), kind, body, peer);
    match kind {
        code::REQUEST_PROTOCOL_VERSION => {
            let version = Payload::new(payload, "request protocol version", peer).u16()?;
            reply(kind, &[u8::from(version == rtde::PROTOCOL_VERSION)])
        }
        code::GET_URCONTROL_VERSION => {
            let mut body = Vec::new();
            for v in shared.version {
                body.extend(v.to_be_bytes());
            }
            reply(kind, &body)
        }
        code::SETUP_OUTPUTS => {
            let mut p = Payload::new(payload, "setup outputs", peer);
            let frequency = p.f64()?;
            // Clients (ur_rtde) end the list with a comma: empty names are not variables.
            let names: Vec<String> = p
                .rest_text()?
                .split(',')
                .map(|s| s.trim().to_owned())
                .filter(|s| !s.is_empty())
                .collect();
            let types: Vec<Option<DataType>> = names.iter().map(|n| rtde::output_type(n)).collect();
            let text: Vec<&str> = types.iter().map(|t| t.map_or("NOT_FOUND", DataType::name)).collect();
            let valid = frequency.is_finite() && frequency > 0.0 && frequency <= 500.0;
            let found = types.iter().all(Option::is_some) && valid;
            let id = if found { conn.next_id } else { 0 };
            if found {
                conn.next_id = conn.next_id.wrapping_add(1).max(1);
                conn.output = Some((
                    Recipe {
                        id,
                        names,
                        types: types.into_iter().flatten().collect(),
                    },
                    frequency,
                ));
            }
            let mut body = vec![id];
            body.extend(rtde::join(&text));
            reply(kind, &body)
        }
        code::SETUP_INPUTS => {
            let names: Vec<String> = Payload::new(payload, "setup inputs", peer)
                .rest_text()?
                .split(',')
                .map(|s| s.trim().to_owned())
                .filter(|s| !s.is_empty())
                .collect();
            let types: Vec<Option<DataType>> = names.iter().map(|n| rtde::input_type(n)).collect();
            let text: Vec<&str> = types.iter().map(|t| t.map_or("NOT_FOUND", DataType::name)).collect();
            let found = types.iter().all(Option::is_some);
            let id = if found { conn.next_id } else { 0 };
            if found {
                conn.next_id = conn.next_id.wrapping_add(1).max(1);
                conn.inputs.push(Recipe {
                    id,
                    names,
                    types: types.into_iter().flatten().collect(),
                });
            }
            let mut body = vec![id];
            body.extend(rtde::join(&text));
            reply(kind, &body)
        }
        code::START => {
            let Some((recipe, frequency)) = conn.output.clone() else {
                return reply(kind, &[0]);
            };
            // The reply goes out before the stream's first package: a controller answers the
            // start request, then streams.
            reply(kind, &[1])?;
            if conn.streaming.is_none() {
                let flag = Arc::new(AtomicBool::new(true));
                let (f, w, s, p) = (flag.clone(), writer.clone(), shared.clone(), peer.to_owned());
                let handle = std::thread::spawn(move || stream_outputs(&recipe, frequency, &f, &w, &s, generation, &p));
                conn.streaming = Some((flag, handle));
            }
            Ok(())
        }
        code::PAUSE => {
            if let Some((flag, handle)) = conn.streaming.take() {
                flag.store(false, Ordering::SeqCst);
                let _ = handle.join();
            }
            reply(kind, &[1])
        }
        code::DATA_PACKAGE => {
            let mut p = Payload::new(payload, "data package", peer);
            let id = p.u8()?;
            let recipe = conn
                .inputs
                .iter()
                .find(|r| r.id == id)
                .ok_or_else(|| TeleopError::Protocol {
                    peer: peer.to_owned(),
                    message: format!("data package for input recipe {id}, which was never set up"),
                })?;
            let values = p.values(&recipe.types)?;
            let mut c = shared.lock();
            for (name, value) in recipe.names.iter().zip(&values) {
                c.write_input(name, value);
            }
            Ok(())
        }
        code::TEXT_MESSAGE => Ok(()),
        other => Err(TeleopError::Protocol {
            peer: peer.to_owned(),
            message: format!("unknown packet type {other:#04x}"),
        }),
    }
}

fn stream_outputs(
    recipe: &Recipe,
    frequency: f64,
    running: &AtomicBool,
    writer: &Mutex<TcpStream>,
    shared: &Shared,
    generation: u64,
    peer: &str,
) {
    let period = 1.0 / frequency;
    let start = Instant::now();
    for k in 1u64.. {
        if !running.load(Ordering::Relaxed) || closing(shared, generation) {
            return;
        }
        let (values, messages) = {
            let mut c = shared.lock();
            let values: Vec<Value> = recipe
                .names
                .iter()
                .zip(&recipe.types)
                .map(|(n, t)| c.output(n, *t))
                .collect();
            (values, std::mem::take(&mut c.messages))
        };
        let Ok(body) = recipe.encode(&values, peer) else { return };
        let mut w = lock(writer);
        for m in messages {
            let _ = rtde::write_packet(&mut *w, code::TEXT_MESSAGE, &rtde::text_message(&m, "ursim", 1), peer);
        }
        if rtde::write_packet(&mut *w, code::DATA_PACKAGE, &body, peer).is_err() {
            return;
        }
        drop(w);
        let due = start + Duration::from_secs_f64(k as f64 * period);
        if let Some(wait) = due.checked_duration_since(Instant::now()) {
            std::thread::sleep(wait);
        }
    }
}

/// Serves a line protocol: `answer` turns each line into the reply (None closes).
fn serve_lines(
    stream: TcpStream,
    shared: &Shared,
    greeting: Option<&str>,
    mut answer: impl FnMut(&str) -> Option<String>,
) {
    let generation = shared.generation.load(Ordering::SeqCst);
    let Ok(mut writer) = stream.try_clone() else { return };
    let _ = stream.set_read_timeout(Some(Duration::from_millis(50)));
    if let Some(g) = greeting
        && writeln!(writer, "{g}").is_err()
    {
        return;
    }
    let mut reader = BufReader::new(stream);
    let mut line = String::new();
    loop {
        if closing(shared, generation) {
            break;
        }
        match reader.read_line(&mut line) {
            Ok(0) => break,
            Ok(_) => {
                let text = line.trim().to_owned();
                line.clear();
                if text.is_empty() {
                    continue;
                }
                match answer(&text) {
                    Some(reply) => {
                        if writeln!(writer, "{reply}").is_err() {
                            break;
                        }
                    }
                    None => break,
                }
            }
            Err(e) if matches!(e.kind(), std::io::ErrorKind::WouldBlock | std::io::ErrorKind::TimedOut) => {}
            Err(_) => break,
        }
    }
    let _ = writer.shutdown(std::net::Shutdown::Both);
}

fn serve_dashboard(stream: TcpStream, shared: Arc<Shared>) {
    serve_lines(
        stream,
        &shared,
        Some("Connected: Universal Robots Dashboard Server"),
        |command| {
            let mut c = shared.lock();
            let lower = command.to_ascii_lowercase();
            Some(match lower.as_str() {
                "power on" => {
                    if matches!(c.mode, RobotMode::PowerOff) {
                        c.mode = RobotMode::Idle;
                    }
                    "Powering on".into()
                }
                "power off" => {
                    c.mode = RobotMode::PowerOff;
                    c.servo_program = false;
                    "Powering off".into()
                }
                "brake release" => {
                    if matches!(c.mode, RobotMode::Idle | RobotMode::PowerOn) {
                        c.mode = RobotMode::Running;
                    }
                    "Brake releasing".into()
                }
                "robotmode" => format!("Robotmode: {}", robot_mode_name(c.mode)),
                "safetystatus" | "safetymode" => format!("Safetystatus: {}", safety_name(c.safety)),
                "unlock protective stop" => {
                    if c.safety == SafetyStatus::ProtectiveStop {
                        c.safety = SafetyStatus::Normal;
                        "Protective stop releasing".into()
                    } else {
                        "Cannot unlock protective stop until 5s after occurrence. Always inspect cause of protective stop before unlocking".into()
                    }
                }
                "close safety popup" | "close popup" => "closing safety popup".into(),
                "stop" => {
                    c.servo_program = false;
                    "Stopped".into()
                }
                "programstate" => {
                    if c.servo_program {
                        "PLAYING p2pt_servo".into()
                    } else {
                        "STOPPED <unnamed>".into()
                    }
                }
                "running" => format!("Program running: {}", c.servo_program),
                "is in remote control" => "true".into(),
                "polyscopeversion" => {
                    let v = shared.version;
                    format!("URSoftware {}.{}.{}.{} (ursim emulator)", v[0], v[1], v[2], v[3])
                }
                "quit" => return None,
                _ => format!("could not understand: '{command}'"),
            })
        },
    );
}

fn robot_mode_name(mode: RobotMode) -> &'static str {
    match mode {
        RobotMode::Disconnected => "DISCONNECTED",
        RobotMode::ConfirmSafety => "CONFIRM_SAFETY",
        RobotMode::Booting => "BOOTING",
        RobotMode::PowerOff => "POWER_OFF",
        RobotMode::PowerOn => "POWER_ON",
        RobotMode::Idle => "IDLE",
        RobotMode::Backdrive => "BACKDRIVE",
        RobotMode::Running => "RUNNING",
        RobotMode::Other(_) => "UNKNOWN",
    }
}

fn safety_name(safety: SafetyStatus) -> &'static str {
    match safety {
        SafetyStatus::Normal => "NORMAL",
        SafetyStatus::Reduced => "REDUCED",
        SafetyStatus::ProtectiveStop => "PROTECTIVE_STOP",
        SafetyStatus::Recovery => "RECOVERY",
        SafetyStatus::SafeguardStop => "SAFEGUARD_STOP",
        SafetyStatus::SystemEmergencyStop => "SYSTEM_EMERGENCY_STOP",
        SafetyStatus::RobotEmergencyStop => "ROBOT_EMERGENCY_STOP",
        SafetyStatus::Violation => "VIOLATION",
        SafetyStatus::Fault => "FAULT",
        SafetyStatus::Other(_) => "UNDEFINED_SAFETY_MODE",
    }
}

fn serve_secondary(stream: TcpStream, shared: Arc<Shared>) {
    use std::io::Read;
    let generation = shared.generation.load(Ordering::SeqCst);
    let mut stream = stream;
    let _ = stream.set_read_timeout(Some(Duration::from_millis(50)));
    let mut script = Vec::new();
    let mut buf = [0u8; 4096];
    loop {
        if closing(&shared, generation) {
            break;
        }
        match stream.read(&mut buf) {
            Ok(0) => break,
            Ok(n) => {
                script.extend_from_slice(&buf[..n]);
                let text = String::from_utf8_lossy(&script).into_owned();
                // A program is complete at its closing `end` line.
                if text.lines().any(|l| l.trim() == "end") {
                    let mut c = shared.lock();
                    if text.lines().any(|l| l.trim() == SERVO_PROGRAM_MARKER) {
                        c.servo_program = true;
                        c.heartbeat = (c.int_in[1], c.time);
                    } else {
                        c.messages
                            .push("ursim runs only the p2pt servo program; the script was refused".into());
                    }
                    script.clear();
                }
            }
            Err(e) if matches!(e.kind(), std::io::ErrorKind::WouldBlock | std::io::ErrorKind::TimedOut) => {}
            Err(_) => break,
        }
    }
}

fn serve_gripper(stream: TcpStream, shared: Arc<Shared>) {
    serve_lines(stream, &shared, None, |command| {
        let mut c = shared.lock();
        let words: Vec<&str> = command.split_whitespace().collect();
        Some(match words.as_slice() {
            ["SET", rest @ ..] => {
                for pair in rest.chunks(2) {
                    let (Some(name), Some(value)) = (pair.first(), pair.get(1).and_then(|v| v.parse::<u8>().ok()))
                    else {
                        return Some("?".into());
                    };
                    match *name {
                        "ACT" => c.gripper.act = value.min(1),
                        "GTO" => c.gripper.gto = value.min(1),
                        "POS" => c.gripper.pos = value,
                        "SPE" => c.gripper.spe = value,
                        "FOR" => c.gripper.force = value,
                        _ => return Some("?".into()),
                    }
                }
                "ack".into()
            }
            ["GET", name] => {
                let state = c.world.state();
                let pos = ((1.0 - state.gripper_width / c.stroke).clamp(0.0, 1.0) * 255.0).round() as u8;
                match *name {
                    "ACT" => format!("ACT {}", c.gripper.act),
                    "GTO" => format!("GTO {}", c.gripper.gto),
                    "STA" => format!("STA {}", if c.gripper.act == 1 { 3 } else { 0 }),
                    "PRE" => format!("PRE {:03}", c.gripper.pos),
                    "POS" => format!("POS {pos}"),
                    "SPE" => format!("SPE {}", c.gripper.spe),
                    "FOR" => format!("FOR {}", c.gripper.force),
                    // 2: stopped on an object while closing; 3: at the requested position.
                    "OBJ" => format!("OBJ {}", if state.holding { 2 } else { 3 }),
                    _ => "?".into(),
                }
            }
            _ => "?".into(),
        })
    });
}
