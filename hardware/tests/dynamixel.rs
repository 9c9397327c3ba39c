//! The Dynamixel stack against the protocol-2.0 emulator on a real pseudo-terminal: interop with a
//! third-party master, start-up, mapping, limits, zero calibration, faults and safe stops.
//!
//! One module per idea (`protocol`, `startup`, `goals`, `faults`, `driver_thread`); the emulator
//! and driver set-ups they share are here.
#![allow(clippy::unwrap_used, clippy::expect_used)]

#[path = "dynamixel/driver_thread.rs"]
mod driver_thread;
#[path = "dynamixel/faults.rs"]
mod faults;
#[path = "dynamixel/goals.rs"]
mod goals;
#[path = "dynamixel/protocol.rs"]
mod protocol;
#[path = "dynamixel/startup.rs"]
mod startup;

use std::sync::mpsc::{Receiver, sync_channel};
use std::time::{Duration, Instant};

use softbci_hardware::dynamixel::emulator::{Emulator, EmulatorConfig};
use softbci_hardware::dynamixel::motors::StartInfo;
use softbci_hardware::dynamixel::{DynamixelConfig, spawn_dynamixel_on_port};
use softbci_hardware::motor::{MotorDriver, MotorEvent, MotorState, StopReason};

const IDS: [u8; 4] = [21, 22, 23, 24];
const ZEROS: [i32; 4] = [2000, 2100, 1900, 2048];

fn emulator() -> (Emulator, serial2::SerialPort) {
    Emulator::spawn(&EmulatorConfig {
        initial_position_ticks: ZEROS.to_vec(),
        ..EmulatorConfig::default()
    })
    .unwrap()
}

fn config() -> DynamixelConfig {
    DynamixelConfig {
        command_timeout_ms: 2_000,
        // The real bus answers within a millisecond; the emulator thread on a loaded 2-core CI
        // machine can be scheduled late, so the tests allow more.
        reply_timeout_ms: 100,
        ..DynamixelConfig::default()
    }
}

/// The emulated bus with a driver started on it at [`config`].
fn started() -> (Emulator, Receiver<MotorEvent>, MotorDriver, StartInfo) {
    started_with(&config())
}

/// The emulated bus with a driver started on it at `cfg`.
fn started_with(cfg: &DynamixelConfig) -> (Emulator, Receiver<MotorEvent>, MotorDriver, StartInfo) {
    let (emu, port) = emulator();
    let (tx, rx) = sync_channel(64);
    let (driver, info) = spawn_dynamixel_on_port(port, cfg, tx).unwrap();
    (emu, rx, driver, info)
}

fn next_state(rx: &Receiver<MotorEvent>) -> MotorState {
    match rx.recv_timeout(Duration::from_secs(2)).expect("an event") {
        MotorEvent::State(s) => s,
        other => panic!("expected a state, got {other:?}"),
    }
}

fn wait_stopped(rx: &Receiver<MotorEvent>) -> StopReason {
    let deadline = Instant::now() + Duration::from_secs(3);
    while Instant::now() < deadline {
        if let Ok(MotorEvent::Stopped(r)) = rx.recv_timeout(Duration::from_millis(100)) {
            return r;
        }
    }
    panic!("driver did not stop");
}
