//! The real UR10e + Robotiq 2F-140 as a [`RobotDriver`]: RTDE (protocol 2, port 30004) for the
//! state at 500 Hz and the joint targets, a URScript servo program sent to the secondary
//! interface (30002) that runs `servoj` at 500 Hz on what the input registers hold, the
//! Dashboard server (29999) for power and brake release, and the gripper through the Robotiq
//! URCap socket (63352).
//!
//! Registers: `input_int_register_0` is the mode (1 servo, 0 stop), `input_int_register_1` a
//! heartbeat the driver changes with every command (the program stops the arm when it has not
//! changed for 100 ms), `input_double_register_0..5` the joint targets (rad).
//!
//! Tested against [`super::ursim`], the emulator, which speaks the same protocols.

use std::io::{BufRead, BufReader, Write};
use std::net::{TcpStream, ToSocketAddrs};
use std::sync::atomic::{AtomicBool, AtomicU64, Ordering};
use std::sync::{Arc, Mutex};
use std::thread::JoinHandle;
use std::time::{Duration, Instant};

use nalgebra::Vector3;

use crate::pose::Pose;

use super::TeleopError;
use super::driver::{DriverState, JointCommand, RobotDriver, RobotMode, SafetyStatus};
use super::rtde::{self, DataType, Payload, Recipe, Value, code};
use super::ursim::SERVO_PROGRAM_MARKER;

/// The outputs the driver asks for, in this order.
pub const OUTPUTS: [&str; 7] = [
    "timestamp",
    "actual_q",
    "actual_qd",
    "actual_TCP_pose",
    "runtime_state",
    "robot_mode",
    "safety_status",
];

/// The inputs it writes: mode, heartbeat, six joint targets.
pub const INPUTS: [&str; 8] = [
    "input_int_register_0",
    "input_int_register_1",
    "input_double_register_0",
    "input_double_register_1",
    "input_double_register_2",
    "input_double_register_3",
    "input_double_register_4",
    "input_double_register_5",
];

/// The servo program the driver sends to the secondary interface.
pub fn servo_program() -> String {
    format!(
        "def p2pt_servo():
  {SERVO_PROGRAM_MARKER}
  textmsg(\"p2pt servo program started\")
  last = read_input_integer_register(1)
  silent = 0
  moving = False
  while True:
    beat = read_input_integer_register(1)
    if beat != last:
      last = beat
      silent = 0
    else:
      silent = silent + 1
    end
    if read_input_integer_register(0) == 1 and silent < 50:
      q = [read_input_float_register(0), read_input_float_register(1), read_input_float_register(2), read_input_float_register(3), read_input_float_register(4), read_input_float_register(5)]
      servoj(q, t=0.002, lookahead_time=0.1, gain=300)
      moving = True
    else:
      if moving:
        stopj(4.0)
        moving = False
      end
      sync()
    end
  end
end
"
    )
}

/// Where the robot is and how to talk to it.
#[derive(Debug, Clone)]
pub struct UrConfig {
    /// The controller's address.
    pub host: String,
    /// RTDE port.
    pub rtde_port: u16,
    /// Dashboard port.
    pub dashboard_port: u16,
    /// Secondary interface port.
    pub secondary_port: u16,
    /// Robotiq socket port (`None`: no gripper).
    pub gripper_port: Option<u16>,
    /// RTDE output rate (Hz, up to 500).
    pub frequency: f64,
    /// Rate commands are expected at (Hz): the driver's [`RobotDriver::period`].
    pub command_hz: f64,
    /// Timeout for connecting and every handshake step.
    pub timeout: Duration,
    /// A state older than this is an error (the connection is gone).
    pub stale: Duration,
    /// The gripper's stroke (m): opening 0 … stroke maps to Robotiq position 255 … 0.
    pub stroke: f64,
}

impl Default for UrConfig {
    fn default() -> Self {
        Self {
            host: "127.0.0.1".into(),
            rtde_port: rtde::PORT,
            dashboard_port: 29999,
            secondary_port: 30002,
            gripper_port: Some(63352),
            frequency: 500.0,
            command_hz: 30.0,
            timeout: Duration::from_secs(3),
            stale: Duration::from_millis(100),
            stroke: 0.14,
        }
    }
}

struct Latest {
    state: Option<(Instant, DriverState)>,
    error: Option<String>,
}

/// Counters of the RTDE stream.
#[derive(Debug, Clone, Copy, Default, PartialEq, serde::Serialize)]
pub struct StreamStats {
    /// Data packages received.
    pub packages: u64,
    /// Seconds since the stream started.
    pub seconds: f64,
}

/// The UR10e over RTDE.
pub struct UrDriver {
    config: UrConfig,
    writer: TcpStream,
    input: Recipe,
    latest: Arc<Mutex<Latest>>,
    running: Arc<AtomicBool>,
    reader: Option<JoinHandle<()>>,
    packages: Arc<AtomicU64>,
    started: Instant,
    faults: Arc<Mutex<Vec<String>>>,
    gripper: Option<LineSocket>,
    gripper_pos: Option<u8>,
    /// The opening: measured (`GET POS`) with a gripper, else the last commanded.
    gripper_width: f64,
    /// The gripper stopped on an object (`GET OBJ` 1 or 2).
    gripper_object: bool,
    /// Commands sent (the gripper's registers are read every few).
    commands: u64,
    heartbeat: i32,
    version: [u32; 4],
}

impl std::fmt::Debug for UrDriver {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("UrDriver")
            .field("host", &self.config.host)
            .field("version", &self.version)
            .finish()
    }
}

fn lock<T>(m: &Mutex<T>) -> std::sync::MutexGuard<'_, T> {
    m.lock().unwrap_or_else(|e| e.into_inner())
}

fn connect(host: &str, port: u16, timeout: Duration, what: &str) -> Result<TcpStream, TeleopError> {
    let peer = format!("{what} {host}:{port}");
    let address = (host, port)
        .to_socket_addrs()
        .map_err(|e| TeleopError::Disconnected(format!("{peer}: {e}")))?
        .next()
        .ok_or_else(|| TeleopError::Disconnected(format!("{peer}: no address")))?;
    let stream = TcpStream::connect_timeout(&address, timeout)
        .map_err(|e| TeleopError::Disconnected(format!("{peer}: cannot connect: {e}")))?;
    let _ = stream.set_nodelay(true);
    stream
        .set_read_timeout(Some(timeout))
        .map_err(|e| TeleopError::Disconnected(format!("{peer}: {e}")))?;
    Ok(stream)
}

/// A line-based socket (Dashboard, gripper).
struct LineSocket {
    peer: String,
    writer: TcpStream,
    reader: BufReader<TcpStream>,
}

impl LineSocket {
    fn open(host: &str, port: u16, timeout: Duration, what: &str, greeting: bool) -> Result<Self, TeleopError> {
        let stream = connect(host, port, timeout, what)?;
        let peer = format!("{what} {host}:{port}");
        let writer = stream
            .try_clone()
            .map_err(|e| TeleopError::Disconnected(format!("{peer}: {e}")))?;
        let mut socket = Self {
            peer,
            writer,
            reader: BufReader::new(stream),
        };
        if greeting {
            socket.line()?;
        }
        Ok(socket)
    }

    fn line(&mut self) -> Result<String, TeleopError> {
        let mut line = String::new();
        match self.reader.read_line(&mut line) {
            Ok(0) => Err(TeleopError::Disconnected(format!(
                "{} closed the connection",
                self.peer
            ))),
            Ok(_) => Ok(line.trim().to_owned()),
            Err(e) => Err(TeleopError::Disconnected(format!("{}: {e}", self.peer))),
        }
    }

    fn ask(&mut self, command: &str) -> Result<String, TeleopError> {
        writeln!(self.writer, "{command}").map_err(|e| TeleopError::Disconnected(format!("{}: {e}", self.peer)))?;
        self.line()
    }

    /// A Robotiq register: `GET NAME` answered `NAME value`.
    fn register(&mut self, name: &str) -> Result<u8, TeleopError> {
        let reply = self.ask(&format!("GET {name}"))?;
        reply
            .strip_prefix(name)
            .and_then(|v| v.trim().parse::<u8>().ok())
            .ok_or_else(|| TeleopError::Protocol {
                peer: self.peer.clone(),
                message: format!("'GET {name}' answered '{reply}'"),
            })
    }
}

/// Commands between two reads of the gripper's position and object detection (at 30 Hz: 10 Hz).
const GRIPPER_READ_EVERY: u64 = 3;

/// Reads packets until one of `kind` arrives (text messages on the way are kept as faults).
/// Data packages on the way are skipped, as UR's own RTDE client does: a stream already running
/// (a restart, or a controller that streams before its reply) is not a protocol error.
fn expect(stream: &mut TcpStream, kind: u8, peer: &str, faults: &Mutex<Vec<String>>) -> Result<Vec<u8>, TeleopError> {
    // Skipped packages do not wait forever: the reply is due within the socket's read timeout.
    let wait = stream.read_timeout().ok().flatten().unwrap_or(Duration::from_secs(5));
    let until = Instant::now() + wait;
    loop {
        let (got, payload) = rtde::read_packet(stream, peer)?;
        if got == kind {
            return Ok(payload);
        }
        if got == code::DATA_PACKAGE {
            if Instant::now() > until {
                return Err(TeleopError::Protocol {
                    peer: peer.to_owned(),
                    message: format!("no '{}' reply within {wait:?}, only data packages", kind as char),
                });
            }
            continue;
        }
        if got == code::TEXT_MESSAGE {
            let mut p = Payload::new(&payload, "text message", peer);
            let message = p.short_text().unwrap_or_default();
            lock(faults).push(format!("{peer}: {message}"));
            continue;
        }
        return Err(TeleopError::Protocol {
            peer: peer.to_owned(),
            message: format!("expected a '{}' reply, got packet type {got:#04x}", kind as char),
        });
    }
}

fn setup_reply(payload: &[u8], names: &[&str], what: &'static str, peer: &str) -> Result<Recipe, TeleopError> {
    let mut p = Payload::new(payload, what, peer);
    let id = p.u8()?;
    let text = p.rest_text()?;
    let types: Vec<&str> = text.split(',').collect();
    let missing: Vec<&str> = names
        .iter()
        .zip(types.iter().chain(std::iter::repeat(&"NOT_FOUND")))
        .filter(|(_, t)| DataType::from_name(t).is_none())
        .map(|(n, t)| if *t == "IN_USE" { "in use" } else { n })
        .collect();
    if id == 0 || !missing.is_empty() || types.len() != names.len() {
        return Err(TeleopError::Protocol {
            peer: peer.to_owned(),
            message: format!("{what} refused (recipe {id}): {} — reply '{text}'", missing.join(", ")),
        });
    }
    Ok(Recipe {
        id,
        names: names.iter().map(|s| (*s).to_owned()).collect(),
        types: types.iter().filter_map(|t| DataType::from_name(t)).collect(),
    })
}

fn state_from(values: &[Value], peer: &str) -> Result<DriverState, TeleopError> {
    let bad = |what: &str| TeleopError::Protocol {
        peer: peer.to_owned(),
        message: format!("data package: {what} has the wrong type"),
    };
    let v6 = |i: usize, what: &str| values.get(i).and_then(Value::as_vector6).ok_or_else(|| bad(what));
    let int = |i: usize, what: &str| values.get(i).and_then(Value::as_i64).ok_or_else(|| bad(what));
    let t = values.first().and_then(Value::as_f64).ok_or_else(|| bad("timestamp"))?;
    let tcp = v6(3, "actual_TCP_pose")?;
    Ok(DriverState {
        t,
        q: v6(1, "actual_q")?,
        qd: v6(2, "actual_qd")?,
        tcp: Pose::from_translation_axis_angle(
            Vector3::new(tcp[0], tcp[1], tcp[2]),
            Vector3::new(tcp[3], tcp[4], tcp[5]),
        ),
        gripper_width: 0.0,
        gripper_object: false,
        mode: RobotMode::from_code(int(5, "robot_mode")? as i32),
        safety: SafetyStatus::from_code(int(6, "safety_status")? as i32),
    })
}

impl UrDriver {
    /// Connects: powers the arm on and releases the brakes (Dashboard), negotiates RTDE,
    /// sets up the recipes, starts the stream, sends the servo program, activates the gripper.
    pub fn connect(config: UrConfig) -> Result<Self, TeleopError> {
        let host = config.host.clone();
        let faults = Arc::new(Mutex::new(Vec::new()));
        // Dashboard: power and brakes.
        let mut dashboard = LineSocket::open(&host, config.dashboard_port, config.timeout, "dashboard", true)?;
        let until = Instant::now() + config.timeout;
        let mut mode = dashboard.ask("robotmode")?;
        if mode.contains("POWER_OFF") {
            dashboard.ask("power on")?;
        }
        while !mode.contains("RUNNING") {
            if mode.contains("IDLE") {
                dashboard.ask("brake release")?;
            }
            if Instant::now() > until {
                return Err(TeleopError::Disconnected(format!(
                    "dashboard {host}: the arm did not reach RUNNING ({mode})"
                )));
            }
            std::thread::sleep(Duration::from_millis(20));
            mode = dashboard.ask("robotmode")?;
        }
        let _ = dashboard.ask("quit");
        // RTDE.
        let peer = format!("RTDE {host}:{}", config.rtde_port);
        let mut stream = connect(&host, config.rtde_port, config.timeout, "RTDE")?;
        rtde::write_packet(
            &mut stream,
            code::REQUEST_PROTOCOL_VERSION,
            &rtde::PROTOCOL_VERSION.to_be_bytes(),
            &peer,
        )?;
        let accepted = Payload::new(
            &expect(&mut stream, code::REQUEST_PROTOCOL_VERSION, &peer, &faults)?,
            "protocol version reply",
            &peer,
        )
        .u8()?;
        if accepted != 1 {
            return Err(TeleopError::Protocol {
                peer,
                message: format!(
                    "the controller refused RTDE protocol version {}",
                    rtde::PROTOCOL_VERSION
                ),
            });
        }
        rtde::write_packet(&mut stream, code::GET_URCONTROL_VERSION, &[], &peer)?;
        let reply = expect(&mut stream, code::GET_URCONTROL_VERSION, &peer, &faults)?;
        let mut p = Payload::new(&reply, "URControl version", &peer);
        let version = [p.u32()?, p.u32()?, p.u32()?, p.u32()?];
        let mut body = config.frequency.to_be_bytes().to_vec();
        body.extend(rtde::join(&OUTPUTS));
        rtde::write_packet(&mut stream, code::SETUP_OUTPUTS, &body, &peer)?;
        let output = setup_reply(
            &expect(&mut stream, code::SETUP_OUTPUTS, &peer, &faults)?,
            &OUTPUTS,
            "setup outputs",
            &peer,
        )?;
        rtde::write_packet(&mut stream, code::SETUP_INPUTS, &rtde::join(&INPUTS), &peer)?;
        let input = setup_reply(
            &expect(&mut stream, code::SETUP_INPUTS, &peer, &faults)?,
            &INPUTS,
            "setup inputs",
            &peer,
        )?;
        // Registers hold still before the stream starts: mode 0, targets at the arm.
        rtde::write_packet(&mut stream, code::START, &[], &peer)?;
        let started_ok = Payload::new(&expect(&mut stream, code::START, &peer, &faults)?, "start reply", &peer).u8()?;
        if started_ok != 1 {
            return Err(TeleopError::Protocol {
                peer,
                message: "the controller refused to start the stream".into(),
            });
        }
        let latest = Arc::new(Mutex::new(Latest {
            state: None,
            error: None,
        }));
        let running = Arc::new(AtomicBool::new(true));
        let packages = Arc::new(AtomicU64::new(0));
        let mut reader_stream = stream
            .try_clone()
            .map_err(|e| TeleopError::Disconnected(format!("{peer}: {e}")))?;
        let _ = reader_stream.set_read_timeout(None);
        let (l, r, n, f, pr) = (
            latest.clone(),
            running.clone(),
            packages.clone(),
            faults.clone(),
            peer.clone(),
        );
        let reader = std::thread::spawn(move || {
            while r.load(Ordering::Relaxed) {
                let result = rtde::read_packet(&mut reader_stream, &pr).and_then(|(kind, payload)| match kind {
                    code::DATA_PACKAGE => {
                        let mut p = Payload::new(&payload, "data package", &pr);
                        let id = p.u8()?;
                        if id != output.id {
                            return Err(TeleopError::Protocol {
                                peer: pr.clone(),
                                message: format!("data package of recipe {id}, expected {}", output.id),
                            });
                        }
                        let state = state_from(&p.values(&output.types)?, &pr)?;
                        lock(&l).state = Some((Instant::now(), state));
                        n.fetch_add(1, Ordering::Relaxed);
                        Ok(())
                    }
                    code::TEXT_MESSAGE => {
                        let message = Payload::new(&payload, "text message", &pr).short_text()?;
                        lock(&f).push(format!("{pr}: {message}"));
                        Ok(())
                    }
                    _ => Ok(()),
                });
                if let Err(e) = result {
                    if r.load(Ordering::Relaxed) {
                        lock(&l).error = Some(e.to_string());
                        lock(&f).push(e.to_string());
                    }
                    r.store(false, Ordering::Relaxed);
                    return;
                }
            }
        });
        // The servo program.
        let mut secondary = connect(&host, config.secondary_port, config.timeout, "secondary interface")?;
        secondary.write_all(servo_program().as_bytes()).map_err(|e| {
            TeleopError::Disconnected(format!("secondary interface {host}:{}: {e}", config.secondary_port))
        })?;
        // The gripper.
        let gripper = match config.gripper_port {
            Some(port) => {
                let mut g = LineSocket::open(&host, port, config.timeout, "gripper", false)?;
                for command in ["SET ACT 1", "SET GTO 1", "SET SPE 255", "SET FOR 150"] {
                    let reply = g.ask(command)?;
                    if reply != "ack" {
                        return Err(TeleopError::Protocol {
                            peer: g.peer.clone(),
                            message: format!("'{command}' answered '{reply}'"),
                        });
                    }
                }
                // Activation takes the gripper a few seconds (it opens and closes once): STA 3
                // says it is done.
                let until = Instant::now() + config.timeout.max(Duration::from_secs(5));
                loop {
                    let sta = g.register("STA")?;
                    if sta == 3 {
                        break;
                    }
                    if Instant::now() > until {
                        return Err(TeleopError::Protocol {
                            peer: g.peer.clone(),
                            message: format!("the gripper did not finish activating (STA {sta})"),
                        });
                    }
                    std::thread::sleep(Duration::from_millis(50));
                }
                Some(g)
            }
            None => None,
        };
        let stroke = config.stroke;
        let mut driver = Self {
            config,
            writer: stream,
            input,
            latest,
            running,
            reader: Some(reader),
            packages,
            started: Instant::now(),
            faults,
            gripper,
            gripper_pos: None,
            gripper_width: stroke,
            gripper_object: false,
            commands: 0,
            heartbeat: 0,
            version,
        };
        // Wait for the first state, so that `state()` works at once.
        let until = Instant::now() + driver.config.timeout;
        while lock(&driver.latest).state.is_none() {
            if let Some(e) = lock(&driver.latest).error.clone() {
                return Err(TeleopError::Disconnected(e));
            }
            if Instant::now() > until {
                return Err(TeleopError::Disconnected(format!("{}: no data package arrived", peer)));
            }
            std::thread::sleep(Duration::from_millis(2));
        }
        driver.stop()?;
        Ok(driver)
    }

    /// Connects again with the same settings (after a disconnect).
    pub fn reconnect(&mut self) -> Result<(), TeleopError> {
        let fresh = Self::connect(self.config.clone())?;
        *self = fresh;
        Ok(())
    }

    /// The controller's software version.
    pub fn version(&self) -> [u32; 4] {
        self.version
    }

    /// Packages received since connecting, and over how long.
    pub fn stream_stats(&self) -> StreamStats {
        StreamStats {
            packages: self.packages.load(Ordering::Relaxed),
            seconds: self.started.elapsed().as_secs_f64(),
        }
    }

    fn send(&mut self, mode: i32, q: [f64; 6]) -> Result<(), TeleopError> {
        self.heartbeat = self.heartbeat.wrapping_add(1);
        let mut values = vec![Value::Int32(mode), Value::Int32(self.heartbeat)];
        values.extend(q.iter().map(|v| Value::Double(*v)));
        let peer = format!("RTDE {}:{}", self.config.host, self.config.rtde_port);
        let body = self.input.encode(&values, &peer)?;
        rtde::write_packet(&mut self.writer, code::DATA_PACKAGE, &body, &peer)
    }

    fn set_gripper(&mut self, width: f64) -> Result<(), TeleopError> {
        let pos = ((1.0 - width / self.config.stroke).clamp(0.0, 1.0) * 255.0).round() as u8;
        if self.gripper_pos == Some(pos) {
            return Ok(());
        }
        if let Some(g) = &mut self.gripper {
            let reply = g.ask(&format!("SET POS {pos}"))?;
            if reply != "ack" {
                return Err(TeleopError::Protocol {
                    peer: g.peer.clone(),
                    message: format!("'SET POS {pos}' answered '{reply}'"),
                });
            }
        }
        self.gripper_pos = Some(pos);
        if self.gripper.is_none() {
            self.gripper_width = width.clamp(0.0, self.config.stroke);
        }
        Ok(())
    }

    /// Reads the gripper's position and object detection (`GET POS`, `GET OBJ`).
    fn read_gripper(&mut self) -> Result<(), TeleopError> {
        if let Some(g) = &mut self.gripper {
            let pos = g.register("POS")?;
            let obj = g.register("OBJ")?;
            self.gripper_width = self.config.stroke * (1.0 - f64::from(pos) / 255.0);
            // 1: stopped on an object while opening, 2: while closing.
            self.gripper_object = matches!(obj, 1 | 2);
        }
        Ok(())
    }

    fn shutdown(&mut self) {
        self.running.store(false, Ordering::Relaxed);
        let _ = self.writer.shutdown(std::net::Shutdown::Both);
        if let Some(r) = self.reader.take() {
            let _ = r.join();
        }
    }
}

impl Drop for UrDriver {
    fn drop(&mut self) {
        let _ = self.stop();
        self.shutdown();
    }
}

impl RobotDriver for UrDriver {
    fn name(&self) -> String {
        format!("ur {}", self.config.host)
    }

    fn period(&self) -> f64 {
        1.0 / self.config.command_hz
    }

    fn state(&mut self) -> Result<DriverState, TeleopError> {
        let latest = lock(&self.latest);
        if let Some(e) = &latest.error {
            return Err(TeleopError::Disconnected(e.clone()));
        }
        match &latest.state {
            Some((at, state)) if at.elapsed() <= self.config.stale => {
                let mut s = state.clone();
                s.gripper_width = self.gripper_width;
                s.gripper_object = self.gripper_object;
                Ok(s)
            }
            Some((at, _)) => Err(TeleopError::Disconnected(format!(
                "RTDE {}: no state for {:.0} ms",
                self.config.host,
                at.elapsed().as_secs_f64() * 1e3
            ))),
            None => Err(TeleopError::Disconnected(format!(
                "RTDE {}: no state yet",
                self.config.host
            ))),
        }
    }

    fn command(&mut self, command: &JointCommand) -> Result<(), TeleopError> {
        if let Some(e) = lock(&self.latest).error.clone() {
            return Err(TeleopError::Disconnected(e));
        }
        self.send(1, command.q)?;
        self.set_gripper(command.gripper)?;
        self.commands += 1;
        if self.commands.is_multiple_of(GRIPPER_READ_EVERY) {
            self.read_gripper()?;
        }
        Ok(())
    }

    fn stop(&mut self) -> Result<(), TeleopError> {
        let q = lock(&self.latest).state.as_ref().map(|(_, s)| s.q).unwrap_or([0.0; 6]);
        self.send(0, q)
    }

    fn take_faults(&mut self) -> Vec<String> {
        std::mem::take(&mut *lock(&self.faults))
    }
}
