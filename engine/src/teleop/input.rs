//! Continuous input devices beside the keyboard: a 6-DoF SpaceMouse read from its HID reports
//! (Linux `hidraw`, no driver or daemon needed), and gamepads ([`super::gamepad`]). Each is an
//! [`AnalogInput`], polled once per control period; its twist is added to the keys' and its
//! buttons act as keys.

use std::io::Read;
use std::path::{Path, PathBuf};
use std::sync::{Arc, Mutex};

use serde::{Deserialize, Serialize};

use super::TeleopError;
use super::control::TeleopKey;

/// What a device gave in one control period.
#[derive(Debug, Clone, Default, PartialEq)]
pub struct AnalogSample {
    /// Twist `[vx, vy, vz, wx, wy, wz]`, each in −1..1, in the frame the keys' twist is in.
    pub twist: [f64; 6],
    /// Keys whose button went down since the last poll.
    pub pressed: Vec<TeleopKey>,
    /// Keys whose button came up since the last poll.
    pub released: Vec<TeleopKey>,
    /// Whether the device is still there (false: unplugged or failed; its twist is zero).
    pub alive: bool,
    /// Whether its input is current: the device's reader runs (a puck at rest means "stay"), or
    /// the front end setting a [`SharedTwist`] did so within [`SharedTwist::STALE_S`]. A rig
    /// whose inputs are none of them current gets no fresh command, and its watchdog stops it.
    pub current: bool,
}

/// A continuous input device, polled once per control period.
pub trait AnalogInput: Send {
    /// What the device is (for the operator's display and errors).
    fn name(&self) -> &str;
    /// The device's input now.
    fn poll(&mut self) -> AnalogSample;
}

/// An axis value `v` (full deflection ±1) through a dead zone of `zone`: 0 inside it (and for a
/// value that is not finite), then rescaled so that it starts at 0 and reaches ±1 at full
/// deflection (clipped there).
pub fn past_dead_zone(v: f64, zone: f64) -> f64 {
    if !v.is_finite() || v.abs() < zone {
        return 0.0;
    }
    v.signum() * ((v.abs() - zone) / (1.0 - zone).max(1e-9)).min(1.0)
}

/// How a device's six axes become a twist.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct AxisMapping {
    /// For each twist entry `[vx, vy, vz, wx, wy, wz]`: the device axis (0–5) and its sign.
    pub axes: [(usize, f64); 6],
    /// Device counts at full deflection.
    pub full_scale: f64,
    /// Share of full scale below which an axis reads zero (the puck never rests at exactly 0).
    pub deadzone: f64,
    /// Button (bit) → key.
    pub buttons: Vec<(u32, TeleopKey)>,
}

impl AxisMapping {
    /// A SpaceMouse on the table in front of the operator, who faces along the robot's base
    /// x axis: pushing the puck away moves the TCP along +x, pushing it left along +y, lifting it
    /// along +z, and turning it turns the TCP the same way. The HID axes are 3Dconnexion's
    /// (x right, y towards the operator, z down; rotations about the same axes), so this is one
    /// proper rotation applied to both the translation and the rotation. The left button
    /// toggles the gripper; the right one drives home while held.
    pub fn spacemouse() -> Self {
        Self {
            axes: [(1, -1.0), (0, -1.0), (2, -1.0), (4, -1.0), (3, -1.0), (5, -1.0)],
            full_scale: 350.0,
            deadzone: 0.08,
            buttons: vec![(0, TeleopKey::Gripper), (1, TeleopKey::Home)],
        }
    }

    /// The twist of raw axis values `raw` (device counts).
    pub fn twist(&self, raw: &[f64; 6]) -> [f64; 6] {
        std::array::from_fn(|i| {
            let (axis, sign) = self.axes[i];
            let v = raw.get(axis).copied().unwrap_or(0.0) / self.full_scale.max(1e-9);
            sign * past_dead_zone(v, self.deadzone)
        })
    }

    /// Keys pressed and released going from buttons `old` to `new` (bit masks).
    pub fn button_edges(&self, old: u32, new: u32) -> (Vec<TeleopKey>, Vec<TeleopKey>) {
        let mut pressed = Vec::new();
        let mut released = Vec::new();
        for &(bit, key) in &self.buttons {
            let mask = 1u32.checked_shl(bit).unwrap_or(0);
            if new & mask != 0 && old & mask == 0 {
                pressed.push(key);
            }
            if new & mask == 0 && old & mask != 0 {
                released.push(key);
            }
        }
        (pressed, released)
    }
}

/// A twist set from another thread (the app's on-screen pad, dragged with the mouse): a device
/// like the others. A twist older than [`SharedTwist::STALE_S`] reads zero, so a front end that
/// stops updating it (a frozen window) stops the arm.
#[derive(Debug, Clone)]
pub struct SharedTwist {
    name: String,
    latest: Arc<Mutex<([f64; 6], std::time::Instant)>>,
}

impl SharedTwist {
    /// How long a twist holds without being set again (s).
    pub const STALE_S: f64 = 0.1;

    /// A shared twist named `name`, at rest.
    pub fn new(name: &str) -> Self {
        Self {
            name: name.to_owned(),
            latest: Arc::new(Mutex::new(([0.0; 6], std::time::Instant::now()))),
        }
    }

    /// Sets the twist (each entry clipped to −1..1; not finite reads 0).
    pub fn set(&self, twist: [f64; 6]) {
        let clipped = twist.map(|v| if v.is_finite() { v.clamp(-1.0, 1.0) } else { 0.0 });
        *self.latest.lock().unwrap_or_else(std::sync::PoisonError::into_inner) = (clipped, std::time::Instant::now());
    }
}

impl AnalogInput for SharedTwist {
    fn name(&self) -> &str {
        &self.name
    }

    fn poll(&mut self) -> AnalogSample {
        let (twist, at) = *self.latest.lock().unwrap_or_else(std::sync::PoisonError::into_inner);
        let current = at.elapsed().as_secs_f64() <= Self::STALE_S;
        AnalogSample {
            twist: if current { twist } else { [0.0; 6] },
            alive: true,
            current,
            ..AnalogSample::default()
        }
    }
}

/// One HID input report of a 3Dconnexion device.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum SpaceMouseReport {
    /// Report 1 of the older devices: translation x, y, z.
    Translation([i16; 3]),
    /// Report 2 of the older devices: rotation about x, y, z.
    Rotation([i16; 3]),
    /// Report 1 of the newer devices (SpaceMouse Compact, Wireless, …): all six axes.
    Motion([i16; 6]),
    /// Report 3: the buttons, one bit each.
    Buttons(u32),
}

impl SpaceMouseReport {
    /// Parses one report (its first byte is the report id). Reports of other ids (LEDs,
    /// battery) are `Ok(None)`; a motion report of the wrong length is an error naming it.
    pub fn parse(report: &[u8]) -> Result<Option<Self>, String> {
        let Some((&id, data)) = report.split_first() else {
            return Err("an empty report".into());
        };
        let axes = |n: usize| -> Vec<i16> {
            (0..n)
                .map(|i| i16::from_le_bytes([data[2 * i], data[2 * i + 1]]))
                .collect()
        };
        match (id, data.len()) {
            (1, n) if n >= 12 => {
                let a = axes(6);
                Ok(Some(Self::Motion([a[0], a[1], a[2], a[3], a[4], a[5]])))
            }
            (1, n) if n >= 6 => {
                let a = axes(3);
                Ok(Some(Self::Translation([a[0], a[1], a[2]])))
            }
            (2, n) if n >= 6 => {
                let a = axes(3);
                Ok(Some(Self::Rotation([a[0], a[1], a[2]])))
            }
            (1 | 2, n) => Err(format!("report {id} has {n} data bytes; a motion report has 6 or 12")),
            (3, _) => {
                let mut bits = [0u8; 4];
                for (b, d) in bits.iter_mut().zip(data) {
                    *b = *d;
                }
                Ok(Some(Self::Buttons(u32::from_le_bytes(bits))))
            }
            _ => Ok(None),
        }
    }
}

/// The device's state as its reports leave it.
#[derive(Debug, Clone, Default, PartialEq)]
pub struct SpaceMouseState {
    /// Raw axes: translation x, y, z, rotation x, y, z (counts).
    pub axes: [f64; 6],
    /// Buttons down (bit mask).
    pub buttons: u32,
    /// Reports read.
    pub reports: u64,
}

impl SpaceMouseState {
    /// Applies one report. The device sends reports only when something changes (a released
    /// puck sends zeros), so each axis keeps its last value.
    pub fn apply(&mut self, report: SpaceMouseReport) {
        match report {
            SpaceMouseReport::Translation(t) => {
                for (a, v) in self.axes[..3].iter_mut().zip(t) {
                    *a = f64::from(v);
                }
            }
            SpaceMouseReport::Rotation(r) => {
                for (a, v) in self.axes[3..].iter_mut().zip(r) {
                    *a = f64::from(v);
                }
            }
            SpaceMouseReport::Motion(m) => {
                for (a, v) in self.axes.iter_mut().zip(m) {
                    *a = f64::from(v);
                }
            }
            SpaceMouseReport::Buttons(b) => self.buttons = b,
        }
        self.reports += 1;
    }
}

/// Where HID reports come from: one report per read, as a `hidraw` device file gives them.
pub trait ReportSource: Send + 'static {
    /// Reads one report into `buf`; its length.
    fn read_report(&mut self, buf: &mut [u8]) -> std::io::Result<usize>;
}

impl ReportSource for std::fs::File {
    fn read_report(&mut self, buf: &mut [u8]) -> std::io::Result<usize> {
        self.read(buf)
    }
}

impl ReportSource for std::os::unix::net::UnixDatagram {
    fn read_report(&mut self, buf: &mut [u8]) -> std::io::Result<usize> {
        self.recv(buf)
    }
}

#[derive(Debug, Default)]
struct Shared {
    state: SpaceMouseState,
    error: Option<String>,
}

/// A 3Dconnexion SpaceMouse: a thread reads its reports as they come; [`AnalogInput::poll`]
/// gives the twist of the latest ones.
#[derive(Debug)]
pub struct SpaceMouse {
    name: String,
    mapping: AxisMapping,
    shared: Arc<Mutex<Shared>>,
    buttons_seen: u32,
}

impl SpaceMouse {
    /// Opens the `hidraw` device at `path` (e.g. `/dev/hidraw3`; [`find_spacemice`] lists them).
    pub fn open(path: &Path, mapping: AxisMapping) -> Result<Self, TeleopError> {
        let file = std::fs::File::open(path).map_err(|source| TeleopError::Io {
            path: path.to_owned(),
            source,
        })?;
        Ok(Self::from_source(path.display().to_string(), file, mapping))
    }

    /// Reads reports from `source`, named `name`.
    pub fn from_source(name: String, mut source: impl ReportSource, mapping: AxisMapping) -> Self {
        let shared = Arc::new(Mutex::new(Shared::default()));
        let writer = Arc::downgrade(&shared);
        let thread_name = name.clone();
        // The thread ends when the device fails or when the SpaceMouse is gone (at its next
        // report; a blocking read on a quiet device cannot be interrupted).
        let spawned = std::thread::Builder::new().name("spacemouse".into()).spawn(move || {
            let mut buf = [0u8; 64];
            loop {
                let read = source.read_report(&mut buf);
                let Some(shared) = writer.upgrade() else { return };
                let mut s = shared.lock().unwrap_or_else(std::sync::PoisonError::into_inner);
                match read {
                    Ok(0) => {
                        s.error = Some(format!("{thread_name}: the device closed"));
                        return;
                    }
                    Ok(n) => match SpaceMouseReport::parse(&buf[..n]) {
                        Ok(Some(report)) => s.state.apply(report),
                        Ok(None) => {}
                        Err(e) => {
                            s.error = Some(format!("{thread_name}: {e}"));
                            return;
                        }
                    },
                    Err(e) => {
                        s.error = Some(format!("{thread_name}: {e}"));
                        return;
                    }
                }
            }
        });
        if let Err(e) = spawned {
            shared.lock().unwrap_or_else(std::sync::PoisonError::into_inner).error =
                Some(format!("{name}: cannot start its reader: {e}"));
        }
        Self {
            name,
            mapping,
            shared,
            buttons_seen: 0,
        }
    }

    /// The device's state now, and its error if it failed.
    pub fn state(&self) -> (SpaceMouseState, Option<String>) {
        let s = self.shared.lock().unwrap_or_else(std::sync::PoisonError::into_inner);
        (s.state.clone(), s.error.clone())
    }
}

impl AnalogInput for SpaceMouse {
    fn name(&self) -> &str {
        &self.name
    }

    fn poll(&mut self) -> AnalogSample {
        let (state, error) = self.state();
        if error.is_some() {
            // Gone: nothing moves, and held buttons are let go.
            let (_, released) = self.mapping.button_edges(self.buttons_seen, 0);
            self.buttons_seen = 0;
            return AnalogSample {
                released,
                ..AnalogSample::default()
            };
        }
        let (pressed, released) = self.mapping.button_edges(self.buttons_seen, state.buttons);
        self.buttons_seen = state.buttons;
        AnalogSample {
            twist: self.mapping.twist(&state.axes),
            pressed,
            released,
            alive: true,
            current: true,
        }
    }
}

/// Whether a USB HID id (`HID_ID` in sysfs: `bus:vendor:product`) is a 3Dconnexion device:
/// vendor 256F, or Logitech's (046D) 3Dconnexion range C6xx.
pub fn is_spacemouse_id(hid_id: &str) -> bool {
    let mut parts = hid_id.trim().split(':');
    let (Some(_bus), Some(vendor), Some(product)) = (parts.next(), parts.next(), parts.next()) else {
        return false;
    };
    let (Ok(vendor), Ok(product)) = (u32::from_str_radix(vendor, 16), u32::from_str_radix(product, 16)) else {
        return false;
    };
    vendor == 0x256F || (vendor == 0x046D && (0xC600..=0xC6FF).contains(&product))
}

/// The 3Dconnexion devices among the `hidraw` devices that `sys_class_hidraw` lists
/// (`/sys/class/hidraw` on Linux), as (device file under `dev`, product name), in name order.
pub fn find_spacemice_in(sys_class_hidraw: &Path, dev: &Path) -> Vec<(PathBuf, String)> {
    let Ok(entries) = std::fs::read_dir(sys_class_hidraw) else {
        return Vec::new();
    };
    let mut found: Vec<(PathBuf, String)> = entries
        .flatten()
        .filter_map(|entry| {
            let uevent = std::fs::read_to_string(entry.path().join("device").join("uevent")).ok()?;
            let field = |key: &str| uevent.lines().find_map(|l| l.strip_prefix(key).map(str::to_owned));
            let id = field("HID_ID=")?;
            is_spacemouse_id(&id).then(|| {
                (
                    dev.join(entry.file_name()),
                    field("HID_NAME=").unwrap_or_else(|| id.clone()),
                )
            })
        })
        .collect();
    found.sort();
    found
}

/// The 3Dconnexion devices plugged in ([`find_spacemice_in`] on `/sys/class/hidraw`, `/dev`).
pub fn find_spacemice() -> Vec<(PathBuf, String)> {
    find_spacemice_in(Path::new("/sys/class/hidraw"), Path::new("/dev"))
}

/// Opens `spec`: a `hidraw` device path, or `auto` for the first 3Dconnexion device found
/// (an error saying none is plugged in, or that its device file cannot be read — `hidraw`
/// files are root's unless a udev rule gives them to the operator).
pub fn open_spacemouse(spec: &str) -> Result<SpaceMouse, TeleopError> {
    let path = if spec == "auto" {
        find_spacemice()
            .into_iter()
            .next()
            .map(|(p, _)| p)
            .ok_or_else(|| TeleopError::Config {
                origin: "--spacemouse auto".into(),
                message: "no 3Dconnexion device among /sys/class/hidraw (is it plugged in?)".into(),
            })?
    } else {
        PathBuf::from(spec)
    };
    SpaceMouse::open(&path, AxisMapping::spacemouse())
}

#[cfg(test)]
mod tests {
    use super::*;

    fn report(id: u8, values: &[i16]) -> Vec<u8> {
        let mut r = vec![id];
        for v in values {
            r.extend_from_slice(&v.to_le_bytes());
        }
        r
    }

    #[test]
    fn reports_of_both_generations_parse() {
        assert_eq!(
            SpaceMouseReport::parse(&report(1, &[10, -20, 350])),
            Ok(Some(SpaceMouseReport::Translation([10, -20, 350])))
        );
        assert_eq!(
            SpaceMouseReport::parse(&report(2, &[-1, 2, -3])),
            Ok(Some(SpaceMouseReport::Rotation([-1, 2, -3])))
        );
        assert_eq!(
            SpaceMouseReport::parse(&report(1, &[1, 2, 3, 4, 5, 6])),
            Ok(Some(SpaceMouseReport::Motion([1, 2, 3, 4, 5, 6])))
        );
        assert_eq!(
            SpaceMouseReport::parse(&[3, 0b101, 0]),
            Ok(Some(SpaceMouseReport::Buttons(0b101)))
        );
        assert_eq!(SpaceMouseReport::parse(&[0x17, 1]), Ok(None));
        let short = SpaceMouseReport::parse(&[1, 0, 0, 0]).unwrap_err();
        assert!(short.contains("report 1 has 3 data bytes"), "{short}");
        assert!(SpaceMouseReport::parse(&[]).is_err());
    }

    #[test]
    fn the_mapping_has_a_deadzone_reaches_full_scale_and_is_a_proper_rotation() {
        let m = AxisMapping::spacemouse();
        // Resting noise reads zero.
        assert_eq!(m.twist(&[20.0, -15.0, 10.0, 5.0, -25.0, 0.0]), [0.0; 6]);
        // Pushed away (device −y) at full scale: +x at full speed, nothing else.
        assert_eq!(
            m.twist(&[0.0, -350.0, 0.0, 0.0, 0.0, 0.0]),
            [1.0, 0.0, 0.0, 0.0, 0.0, 0.0]
        );
        // Past full scale stays at 1; lifting (device −z) is +z.
        assert_eq!(m.twist(&[0.0, 0.0, -500.0, 0.0, 0.0, 0.0])[2], 1.0);
        // Halfway between the deadzone and full scale.
        let half = (0.08 + 0.92 * 0.5) * 350.0;
        assert!((m.twist(&[-half, 0.0, 0.0, 0.0, 0.0, 0.0])[1] - 0.5).abs() < 1e-9);
        // The same proper rotation for translation and rotation, so a twist of the puck turns
        // the TCP the way the puck turned: the mapping matrix has determinant +1 for both.
        for block in [0, 3] {
            let mut a = nalgebra::Matrix3::<f64>::zeros();
            for i in 0..3 {
                let (axis, sign) = m.axes[block + i];
                assert_eq!(axis / 3, block / 3, "twist entry {} reads another block", block + i);
                a[(i, axis % 3)] = sign;
            }
            assert!((a.determinant() - 1.0).abs() < 1e-12, "{a}");
        }
    }

    #[test]
    fn a_shared_twist_holds_briefly_and_is_clipped() {
        let pad = SharedTwist::new("pad");
        let mut reader = pad.clone();
        pad.set([2.0, -0.5, f64::NAN, 0.0, 0.0, 0.25]);
        assert_eq!(reader.poll().twist, [1.0, -0.5, 0.0, 0.0, 0.0, 0.25]);
        std::thread::sleep(std::time::Duration::from_secs_f64(SharedTwist::STALE_S + 0.05));
        let stale = reader.poll();
        assert!(stale.alive && !stale.current);
        assert_eq!(stale.twist, [0.0; 6]);
    }

    #[test]
    fn buttons_give_presses_and_releases() {
        let m = AxisMapping::spacemouse();
        assert_eq!(m.button_edges(0, 0b01), (vec![TeleopKey::Gripper], vec![]));
        assert_eq!(
            m.button_edges(0b01, 0b10),
            (vec![TeleopKey::Home], vec![TeleopKey::Gripper])
        );
        assert_eq!(m.button_edges(0b10, 0b10), (vec![], vec![]));
    }

    #[test]
    fn a_device_streams_reports_and_its_loss_stops_the_input() {
        let (device, reader) = std::os::unix::net::UnixDatagram::pair().unwrap();
        let mut mouse = SpaceMouse::from_source("test puck".into(), reader, AxisMapping::spacemouse());
        let wait_for = |mouse: &SpaceMouse, n: u64| {
            for _ in 0..200 {
                if mouse.state().0.reports >= n {
                    return;
                }
                std::thread::sleep(std::time::Duration::from_millis(5));
            }
            panic!("the reader did not take {n} reports");
        };
        device.send(&report(1, &[0, -350, 0])).unwrap();
        device.send(&report(2, &[0, 0, 175])).unwrap();
        device.send(&[3, 1, 0]).unwrap();
        wait_for(&mouse, 3);
        let s = mouse.poll();
        assert!(s.alive);
        assert_eq!(s.twist[0], 1.0);
        assert!(s.twist[5] < -0.4, "{:?}", s.twist);
        assert_eq!(s.pressed, vec![TeleopKey::Gripper]);
        // A released puck sends zeros; the held button stays held (no second press).
        device.send(&report(1, &[0, 0, 0])).unwrap();
        device.send(&report(2, &[0, 0, 0])).unwrap();
        wait_for(&mouse, 5);
        let s = mouse.poll();
        assert_eq!((s.twist, s.pressed.len()), ([0.0; 6], 0));
        // A malformed report ends the device with an error naming it; the input stops and the
        // held button is let go.
        device.send(&[1, 9]).unwrap();
        for _ in 0..200 {
            if mouse.state().1.is_some() {
                break;
            }
            std::thread::sleep(std::time::Duration::from_millis(5));
        }
        let error = mouse.state().1.unwrap();
        assert!(error.starts_with("test puck: report 1 has 1 data bytes"), "{error}");
        let s = mouse.poll();
        assert!(!s.alive);
        assert_eq!(s.released, vec![TeleopKey::Gripper]);
    }

    #[test]
    fn discovery_finds_3dconnexion_devices_by_their_hid_id() {
        let root = tempfile::tempdir().unwrap();
        let sys = root.path().join("sys");
        for (name, id, product) in [
            ("hidraw0", "0003:0000046D:0000C52B", "Logitech receiver"),
            ("hidraw2", "0003:0000256F:0000C635", "3Dconnexion SpaceMouse Compact"),
            ("hidraw1", "0003:0000046D:0000C626", "3Dconnexion SpaceNavigator"),
        ] {
            let d = sys.join(name).join("device");
            std::fs::create_dir_all(&d).unwrap();
            std::fs::write(
                d.join("uevent"),
                format!("DRIVER=hid-generic\nHID_ID={id}\nHID_NAME={product}\n"),
            )
            .unwrap();
        }
        let found = find_spacemice_in(&sys, Path::new("/dev"));
        assert_eq!(
            found,
            vec![
                (PathBuf::from("/dev/hidraw1"), "3Dconnexion SpaceNavigator".to_owned()),
                (
                    PathBuf::from("/dev/hidraw2"),
                    "3Dconnexion SpaceMouse Compact".to_owned()
                ),
            ]
        );
        assert!(find_spacemice_in(&root.path().join("none"), Path::new("/dev")).is_empty());
        assert!(!is_spacemouse_id("garbage"));
    }
}
