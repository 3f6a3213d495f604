//! A gamepad as a teleop input ([`super::input::AnalogInput`]), through gilrs (evdev and udev
//! on Linux: `libudev-dev` to build, which `scripts/setup.sh` installs).
//!
//! Layout (any pad gilrs maps to the standard layout; names as on an Xbox pad):
//!
//! | input | does |
//! |---|---|
//! | left stick | forward/back (+x/−x), left/right (+y/−y) |
//! | right trigger / left trigger | up (+z) / down (−z) |
//! | right stick | yaw (left/right), pitch (up/down) |
//! | d-pad left / right | roll − / + (held) |
//! | A (south) | open / close the gripper |
//! | B (east) | e-stop |
//! | X (west) | base / tool frame |
//! | Y (north) | home (held) |
//! | RB / LB | faster / slower |
//! | Start / Back | start now or next episode / end the episode early |

use std::sync::{Arc, Mutex};
use std::time::Duration;

use super::TeleopError;
use super::control::TeleopKey;
use super::input::{AnalogInput, AnalogSample, past_dead_zone};

/// A pad's buttons, in gilrs' standard layout.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash)]
pub enum PadButton {
    /// A.
    South,
    /// B.
    East,
    /// Y.
    North,
    /// X.
    West,
    /// LB.
    LeftBumper,
    /// RB.
    RightBumper,
    /// Back.
    Select,
    /// Start.
    Start,
    /// D-pad left.
    DPadLeft,
    /// D-pad right.
    DPadRight,
}

impl PadButton {
    /// All of them.
    pub const ALL: [PadButton; 10] = [
        Self::South,
        Self::East,
        Self::North,
        Self::West,
        Self::LeftBumper,
        Self::RightBumper,
        Self::Select,
        Self::Start,
        Self::DPadLeft,
        Self::DPadRight,
    ];

    /// The key it stands for.
    pub fn key(self) -> TeleopKey {
        match self {
            Self::South => TeleopKey::Gripper,
            Self::East => TeleopKey::EStop,
            Self::North => TeleopKey::Home,
            Self::West => TeleopKey::Frame,
            Self::LeftBumper => TeleopKey::Slower,
            Self::RightBumper => TeleopKey::Faster,
            Self::Select => TeleopKey::EndEarly,
            Self::Start => TeleopKey::Next,
            Self::DPadLeft => TeleopKey::RollMinus,
            Self::DPadRight => TeleopKey::RollPlus,
        }
    }

    fn bit(self) -> u32 {
        1 << (self as u32)
    }

    fn gilrs(self) -> gilrs::Button {
        match self {
            Self::South => gilrs::Button::South,
            Self::East => gilrs::Button::East,
            Self::North => gilrs::Button::North,
            Self::West => gilrs::Button::West,
            Self::LeftBumper => gilrs::Button::LeftTrigger,
            Self::RightBumper => gilrs::Button::RightTrigger,
            Self::Select => gilrs::Button::Select,
            Self::Start => gilrs::Button::Start,
            Self::DPadLeft => gilrs::Button::DPadLeft,
            Self::DPadRight => gilrs::Button::DPadRight,
        }
    }
}

/// A pad's state: sticks in −1..1 (up and right positive, as gilrs gives them), triggers in
/// 0..1, buttons as bits of [`PadButton`].
#[derive(Debug, Clone, Copy, Default, PartialEq)]
pub struct PadState {
    /// Left stick x, y.
    pub left: [f64; 2],
    /// Right stick x, y.
    pub right: [f64; 2],
    /// Left and right analog triggers.
    pub triggers: [f64; 2],
    /// Buttons down.
    pub buttons: u32,
}

impl PadState {
    /// Whether `button` is down.
    pub fn is_down(&self, button: PadButton) -> bool {
        self.buttons & button.bit() != 0
    }
}

/// Sticks' dead zone (share of full deflection): a released stick rests a little off centre.
pub const DEADZONE: f64 = 0.12;

/// Past the dead zone, squared (sign kept) for fine control near the centre.
fn shaped(v: f64) -> f64 {
    let m = past_dead_zone(v, DEADZONE);
    m * m.abs()
}

/// The twist of a pad's state (the d-pad's roll comes as held keys, not here).
pub fn pad_twist(s: &PadState) -> [f64; 6] {
    [
        shaped(s.left[1]),
        -shaped(s.left[0]),
        shaped(s.triggers[1]) - shaped(s.triggers[0]),
        0.0,
        shaped(s.right[1]),
        -shaped(s.right[0]),
    ]
}

/// Keys pressed and released going from `old` to `new`.
pub fn pad_edges(old: &PadState, new: &PadState) -> (Vec<TeleopKey>, Vec<TeleopKey>) {
    let mut pressed = Vec::new();
    let mut released = Vec::new();
    for b in PadButton::ALL {
        match (old.is_down(b), new.is_down(b)) {
            (false, true) => pressed.push(b.key()),
            (true, false) => released.push(b.key()),
            _ => {}
        }
    }
    (pressed, released)
}

#[derive(Debug, Default)]
struct Shared {
    state: PadState,
    error: Option<String>,
}

/// The first gamepad gilrs finds, read on its own thread.
#[derive(Debug)]
pub struct Gamepad {
    name: String,
    shared: Arc<Mutex<Shared>>,
    seen: PadState,
}

impl Gamepad {
    /// Opens the first connected gamepad; an error says when there is none (or when the
    /// platform gives no access to input devices, e.g. no `/dev/input` in a container).
    pub fn open() -> Result<Self, TeleopError> {
        let (ready_tx, ready_rx) = std::sync::mpsc::channel::<Result<String, String>>();
        let shared = Arc::new(Mutex::new(Shared::default()));
        let writer = Arc::downgrade(&shared);
        std::thread::Builder::new()
            .name("gamepad".into())
            .spawn(move || {
                let mut gilrs = match gilrs::Gilrs::new() {
                    Ok(g) => g,
                    Err(e) => {
                        let _ = ready_tx.send(Err(format!("gamepads unavailable: {e}")));
                        return;
                    }
                };
                let Some((id, name)) = gilrs
                    .gamepads()
                    .next()
                    .map(|(id, pad)| (id, format!("{} ({})", pad.name(), pad.os_name())))
                else {
                    let _ = ready_tx.send(Err("no gamepad connected".into()));
                    return;
                };
                let _ = ready_tx.send(Ok(name.clone()));
                loop {
                    let event = gilrs.next_event_blocking(Some(Duration::from_millis(100)));
                    let Some(shared) = writer.upgrade() else { return };
                    let mut s = shared.lock().unwrap_or_else(std::sync::PoisonError::into_inner);
                    if let Some(event) = event
                        && event.id == id
                        && event.event == gilrs::EventType::Disconnected
                    {
                        s.error = Some(format!("{name}: disconnected"));
                        return;
                    }
                    let pad = gilrs.gamepad(id);
                    let axis = |a: gilrs::Axis| f64::from(pad.value(a));
                    let trigger = |b: gilrs::Button| pad.button_data(b).map_or(0.0, |d| f64::from(d.value()));
                    s.state = PadState {
                        left: [axis(gilrs::Axis::LeftStickX), axis(gilrs::Axis::LeftStickY)],
                        right: [axis(gilrs::Axis::RightStickX), axis(gilrs::Axis::RightStickY)],
                        triggers: [
                            trigger(gilrs::Button::LeftTrigger2),
                            trigger(gilrs::Button::RightTrigger2),
                        ],
                        buttons: PadButton::ALL
                            .into_iter()
                            .filter(|b| pad.is_pressed(b.gilrs()))
                            .fold(0, |bits, b| bits | b.bit()),
                    };
                }
            })
            .map_err(|e| TeleopError::Disconnected(format!("gamepad: cannot start its reader: {e}")))?;
        let name = ready_rx
            .recv_timeout(Duration::from_secs(5))
            .map_err(|_| TeleopError::Disconnected("gamepad: no answer from gilrs".into()))?
            .map_err(|e| TeleopError::Config {
                origin: "--gamepad".into(),
                message: e,
            })?;
        Ok(Self {
            name,
            shared,
            seen: PadState::default(),
        })
    }
}

impl AnalogInput for Gamepad {
    fn name(&self) -> &str {
        &self.name
    }

    fn poll(&mut self) -> AnalogSample {
        let (state, error) = {
            let s = self.shared.lock().unwrap_or_else(std::sync::PoisonError::into_inner);
            (s.state, s.error.clone())
        };
        let state = if error.is_some() { PadState::default() } else { state };
        let (pressed, released) = pad_edges(&self.seen, &state);
        self.seen = state;
        AnalogSample {
            twist: pad_twist(&state),
            pressed,
            released,
            alive: error.is_none(),
            current: error.is_none(),
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn sticks_and_triggers_make_a_twist_with_a_dead_zone() {
        let rest = PadState {
            left: [0.05, -0.1],
            right: [0.11, 0.0],
            ..PadState::default()
        };
        assert_eq!(pad_twist(&rest), [0.0; 6]);
        let pushed = PadState {
            left: [-1.0, 1.0],
            right: [1.0, -1.0],
            triggers: [0.0, 1.0],
            ..PadState::default()
        };
        // Stick up and left: forward and left; right trigger: up; right stick right and down:
        // yaw right (−) and pitch down (−).
        assert_eq!(pad_twist(&pushed), [1.0, 1.0, 1.0, 0.0, -1.0, -1.0]);
        // Squared past the dead zone: half way gives a quarter.
        let half = PadState {
            left: [0.0, DEADZONE + 0.5 * (1.0 - DEADZONE)],
            ..PadState::default()
        };
        assert!((pad_twist(&half)[0] - 0.25).abs() < 1e-12);
        let nan = PadState {
            left: [f64::NAN, f64::INFINITY],
            ..PadState::default()
        };
        assert_eq!(pad_twist(&nan)[..2], [0.0, 0.0]);
    }

    #[test]
    fn buttons_map_to_keys_on_their_edges() {
        let mut a = PadState::default();
        let mut b = a;
        b.buttons = PadButton::South.bit() | PadButton::DPadRight.bit();
        assert_eq!(
            pad_edges(&a, &b),
            (vec![TeleopKey::Gripper, TeleopKey::RollPlus], vec![])
        );
        a = b;
        b.buttons = PadButton::East.bit();
        assert_eq!(
            pad_edges(&a, &b),
            (vec![TeleopKey::EStop], vec![TeleopKey::Gripper, TeleopKey::RollPlus])
        );
        // Every button has its own key.
        let keys: std::collections::HashSet<TeleopKey> = PadButton::ALL.into_iter().map(PadButton::key).collect();
        assert_eq!(keys.len(), PadButton::ALL.len());
    }
}
