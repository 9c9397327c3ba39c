//! Helpers of the fault-injection, security and bad-input tests (`tests/faults_*.rs`,
//! `tests/security.rs`): waiting on the published state, a synthetic OptiTrack feeding the
//! console's NatNet receiver on loopback (the one of `softbci emulate natnet`, re-exported), and
//! consoles wired to the Dynamixel servo emulator. The HTTP client ([`crate::http`]) and the
//! network namespace ([`crate::netns`]) are re-exported for the tests that import them from here.

use std::net::{Ipv4Addr, SocketAddr};
use std::sync::Arc;
use std::time::{Duration, Instant};

use softbci_hardware::dynamixel::DynamixelConfig;
use softbci_hardware::dynamixel::emulator::{Emulator, EmulatorConfig};
use softbci_server::sources::RobotChoice;
use softbci_server::wire::StateFrame;

pub use softbci_server::emulate::natnet::{
    FeedMode, MOCAP_CLOCK_HZ, MocapBodies, MocapFeed, bodies_for, rest_pose,
};

use crate::Console;
pub use crate::http::{Auth, Reply, operator, raw_request, request, state_json};
pub use crate::netns::{NETNS_ENV, in_private_netns};

impl Console {
    /// The latest published state frame.
    pub fn frame(&self) -> Arc<StateFrame> {
        self.state.live.state.borrow().clone()
    }

    /// Waits until the published state satisfies `pred`; panics after `timeout` naming `what`.
    pub async fn wait_for(
        &self,
        timeout: Duration,
        what: &str,
        pred: impl Fn(&StateFrame) -> bool,
    ) -> Arc<StateFrame> {
        let deadline = Instant::now() + timeout;
        loop {
            let f = self.frame();
            if pred(&f) {
                return f;
            }
            assert!(
                Instant::now() < deadline,
                "timed out after {timeout:?} waiting for {what}; state: mode {:?}, holds {:?}, \
                 rejected {}, last rejection {:?}",
                f.mode,
                f.holds,
                f.rejected,
                f.last_rejection
            );
            tokio::time::sleep(Duration::from_millis(10)).await;
        }
    }
}

pub use crate::ports::{free_tcp_port, free_udp_port};

/// A console driving the servo emulator through the real Dynamixel driver, with its pose from
/// a [`MocapFeed`] at rest over NatNet (listen mode on loopback) and `eeg` as the BCI input.
#[derive(Debug)]
pub struct RobotRig {
    /// The emulated servo bus.
    pub emulator: Emulator,
    /// The synthetic OptiTrack.
    pub mocap: MocapFeed,
}

/// Servo settings for the emulator on a loaded CI machine (generous reply timeout).
pub fn emulator_servo_config() -> DynamixelConfig {
    DynamixelConfig {
        reply_timeout_ms: 100,
        ..DynamixelConfig::default()
    }
}

impl Console {
    /// Starts a console on the servo emulator with the mocap feed at rest. `extra` is more TOML
    /// (e.g. `[control] on_pose_loss`); `[sources] eeg` defaults to `none` (keyboard).
    ///
    /// # Panics
    /// If anything cannot start (a test failure).
    pub async fn start_on_emulator(extra: &str) -> (Self, RobotRig) {
        Self::start_on_emulator_with_eeg("none", extra).await
    }

    /// [`Console::start_on_emulator`] with `[sources] eeg = "{eeg}"`.
    ///
    /// # Panics
    /// If anything cannot start (a test failure).
    pub async fn start_on_emulator_with_eeg(eeg: &str, extra: &str) -> (Self, RobotRig) {
        let (emulator, port) = Emulator::spawn(&EmulatorConfig::default()).expect("emulator");
        let mocap_port = free_udp_port();
        let rest = rest_pose();
        let mocap = MocapFeed::start(
            SocketAddr::from((Ipv4Addr::LOCALHOST, mocap_port)),
            bodies_for(rest[0], rest[1]),
        );
        let overlay = format!(
            "[sources]\nrobot = \"dynamixel\"\npose = \"natnet\"\neeg = \"{eeg}\"\n\
             [pose.natnet]\nmode = \"listen\"\nlisten = \"127.0.0.1:{mocap_port}\"\n\
             clock_frequency_hz = {MOCAP_CLOCK_HZ}\n{extra}"
        );
        let port = Arc::new(std::sync::Mutex::new(Some(port)));
        let console = Console::start_with(&overlay, |s| {
            let cfg = match &s.sources.robot {
                RobotChoice::Dynamixel(c) => DynamixelConfig {
                    reply_timeout_ms: 100,
                    ..(**c).clone()
                },
                _ => emulator_servo_config(),
            };
            s.sources.robot = RobotChoice::DynamixelOnPort(Box::new(cfg), port);
        })
        .await;
        (console, RobotRig { emulator, mocap })
    }
}

/// The four servo goal positions, ticks.
pub fn goals(emulator: &Emulator) -> [Option<i32>; 4] {
    [21, 22, 23, 24].map(|id| emulator.goal_position(id))
}

/// Whether every servo has torque on.
pub fn all_torque(emulator: &Emulator, on: bool) -> bool {
    [21u8, 22, 23, 24]
        .iter()
        .all(|&id| emulator.torque_enabled(id) == Some(on))
}
