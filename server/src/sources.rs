//! The live inputs and outputs besides the simulator: the servo bus, motion capture, an LSL EEG
//! inlet, the OpenViBE label stream and recorded-EEG replay. Each device runs on its own named
//! thread (in `softbci-hardware`) and reports into one bounded queue; the control loop drains
//! the queue every tick and turns the reports into Engine events, and turns the Engine's
//! actuation and make-safe outputs into servo commands.
//!
//! Clocks: every event is put on the Engine clock (seconds since the loop's origin). Device
//! timestamps are converted once: LSL sample times through the offset between the LSL clock and
//! the loop's origin, mocap frames by their arrival instant, an OpenViBE label pair by the
//! arrival of its first stimulation (the TCP Writer's raw stream carries no time, so that is
//! its window end as far as latency goes), a servo command by the instant its bus write had
//! left (reported to the Engine as `Event::ActuationWritten`).
//!
//! The loop waits on the device queue ([`Devices::wait_until`]) rather than sleeping, so a
//! report is handled when it arrives, not at the next control period.

use std::path::PathBuf;
use std::sync::mpsc::{Receiver, RecvTimeoutError, SyncSender, sync_channel};
use std::time::Instant;

use serde::Deserialize;
use softbci_core::bmi::{ImageryClass, LabelPair};
use softbci_core::dsp::{Derivation, Frame, Montage, StreamingResampler};
use softbci_core::engine::{Engine, Event, FaultSource, Output};
use softbci_core::model::Pose;
use softbci_hardware::dynamixel::{DynamixelConfig, spawn_dynamixel};
use softbci_hardware::mocap::{MocapEvent, NatNetConfig, NatNetReceiver};
use softbci_hardware::motor::{MotorDriver, MotorEvent, StopReason};
use softbci_hardware::openvibe::{
    OpenVibeClient, OpenVibeConfig, OpenVibeEvent, imagery_sign, jaw_clench,
};
use softbci_hardware::sink::FnSink;

mod devices;
mod eeg;

pub use devices::*;

/// Rate the decoder runs at, Hz.
pub const DECODER_RATE_HZ: f64 = 125.0;

/// `[eeg.replay]`: stream a recording as if it were live.
#[derive(Debug, Clone, PartialEq, Deserialize, serde::Serialize)]
#[serde(deny_unknown_fields, default)]
pub struct ReplaySourceConfig {
    /// EDF/EDF+ file: a softbci session's `eeg.edf`, or any recording with the derivations'
    /// electrodes (e.g. PhysioNet `S001R04.edf`).
    pub file: PathBuf,
    /// Bipolar derivations, for recordings of single electrodes.
    pub derivations: Vec<String>,
    /// Start again at the end.
    pub loop_playback: bool,
}

impl Default for ReplaySourceConfig {
    fn default() -> Self {
        Self {
            file: PathBuf::new(),
            derivations: ["FC3-CP3", "FCz-CPz", "FC4-CP4"].map(String::from).to_vec(),
            loop_playback: true,
        }
    }
}

/// An already open serial port, handed over once (the servo emulator's pty in dry runs and
/// tests).
pub type SharedPort = std::sync::Arc<std::sync::Mutex<Option<serial2::SerialPort>>>;

/// Which robot.
#[derive(Debug, Clone)]
pub enum RobotChoice {
    /// The simulated plant.
    Sim,
    /// The Dynamixel servos.
    Dynamixel(Box<DynamixelConfig>),
    /// The Dynamixel driver on an already open port (e.g. `dynamixel::emulator::Emulator`).
    DynamixelOnPort(Box<DynamixelConfig>, SharedPort),
}

/// Where the pose comes from.
#[derive(Debug, Clone)]
pub enum PoseChoice {
    /// The simulated plant's exact state.
    Sim,
    /// OptiTrack over NatNet.
    NatNet(Box<NatNetConfig>),
}

/// Where EEG (or labels) come from.
#[derive(Debug, Clone)]
pub enum EegChoice {
    /// The simulated participant (label or signal level).
    Simulated,
    /// A recording streamed in real time.
    Replay(ReplaySourceConfig),
    /// An LSL EEG stream, and the derivations to take from it.
    Lsl(Box<softbci_hardware::lsl::LslInletConfig>, Vec<String>),
    /// OpenViBE's two classifier label streams (no EEG).
    OpenVibe(Box<OpenVibeConfig>),
    /// Nothing (keyboard or privileged runs).
    None,
}

/// Validated source selection.
#[derive(Debug, Clone)]
pub struct Sources {
    /// Robot.
    pub robot: RobotChoice,
    /// Pose.
    pub pose: PoseChoice,
    /// EEG.
    pub eeg: EegChoice,
    /// LSL outlets (labels, markers, robot state), if published.
    pub outlets: Option<crate::outlets::OutletSettings>,
}

impl Sources {
    /// Whether everything is simulated (the clock may then be sped up).
    pub fn all_simulated(&self) -> bool {
        matches!(self.robot, RobotChoice::Sim)
            && matches!(self.pose, PoseChoice::Sim)
            && matches!(
                self.eeg,
                EegChoice::Simulated | EegChoice::None | EegChoice::Replay(_)
            )
    }
}

/// Why a device could not start.
#[derive(Debug, thiserror::Error)]
pub enum SourceError {
    /// The servos.
    #[error("servos: {0}")]
    Motors(String),
    /// Motion capture.
    #[error("motion capture: {0}")]
    Mocap(String),
    /// LSL.
    #[error("LSL EEG: {0}")]
    Lsl(String),
    /// OpenViBE.
    #[error("OpenViBE: {0}")]
    OpenVibe(String),
    /// The replay file.
    #[error("replay: {0}")]
    Replay(String),
}
