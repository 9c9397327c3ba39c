//! The Dynamixel stack against the protocol-2.0 emulator on a real pseudo-terminal: interop with a
//! third-party master, start-up, mapping, limits, zero calibration, faults and safe stops.
#![allow(clippy::unwrap_used, clippy::expect_used)]

use std::sync::atomic::{AtomicBool, AtomicU32, Ordering};
use std::sync::mpsc::{Receiver, sync_channel};
use std::sync::{Arc, Mutex};
use std::time::{Duration, Instant};

use softbci_hardware::dynamixel::bus::{Bus, BusError};
use softbci_hardware::dynamixel::codec::status_error;
use softbci_hardware::dynamixel::control_table as ct;
use softbci_hardware::dynamixel::emulator::{Emulator, EmulatorConfig};
use softbci_hardware::dynamixel::motors::{StartInfo, calibrate_on_bus, rad_from_ticks};
use softbci_hardware::dynamixel::{
    Calibration, DynamixelConfig, DynamixelMotors, ZeroSource, spawn_dynamixel_on_port,
};
use softbci_hardware::motor::{
    FaultKind, MotorAngles, MotorBus, MotorDriver, MotorDriverConfig, MotorError, MotorEvent,
    MotorState, PHI_MAX_RAD, ServoStatus, StopReason,
};
use softbci_hardware::sink::Sink;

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
    let (emu, port) = emulator();
    let (tx, rx) = sync_channel(64);
    let (driver, info) = spawn_dynamixel_on_port(port, &config(), tx).unwrap();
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

#[test]
fn emulator_speaks_protocol_2_with_a_third_party_master() {
    let (emu, port) = emulator();
    let mut bus = dynamixel2::Bus::with_buffers(port, vec![0; 256], vec![0; 256]).unwrap();
    let ping = bus.ping(21).unwrap();
    assert_eq!(
        (ping.motor_id, ping.data.model, ping.data.firmware),
        (21, 30, 45)
    );
    bus.write_u8(22, ct::OPERATING_MODE, ct::MODE_EXTENDED_POSITION)
        .unwrap();
    assert_eq!(emu.operating_mode(22), Some(4));
    bus.write_u8(24, ct::OPERATING_MODE, ct::MODE_EXTENDED_POSITION)
        .unwrap();
    let read = bus.read_u32(23, ct::PRESENT_POSITION).unwrap();
    assert_eq!(read.data as i32, ZEROS[2]);
    bus.write_u8(21, ct::TORQUE_ENABLE, 1).unwrap();
    bus.write_u8(24, ct::TORQUE_ENABLE, 1).unwrap();
    bus.sync_write_u32(
        ct::GOAL_POSITION,
        &[
            dynamixel2::instructions::SyncWriteData {
                motor_id: 21,
                data: 3000u32,
            },
            dynamixel2::instructions::SyncWriteData {
                motor_id: 24,
                data: (-700i32) as u32,
            },
        ],
    )
    .unwrap();
    // Sync write has no reply; the sync read after it is answered only once it was executed.
    let present = bus.sync_read_u32(&IDS, ct::PRESENT_POSITION).unwrap();
    assert_eq!(emu.goal_position(21), Some(3000));
    assert_eq!(emu.goal_position(24), Some(-700));
    let ticks: Vec<i32> = present.iter().map(|r| r.data as i32).collect();
    assert_eq!(ticks, [3000, ZEROS[1], ZEROS[2], -700]);
    // A negative goal is out of range in (default) position mode 3: refused, goal unchanged.
    bus.write_u8(23, ct::TORQUE_ENABLE, 1).unwrap();
    let err = bus
        .write_u32(23, ct::GOAL_POSITION, (-5i32) as u32)
        .unwrap_err();
    assert!(
        format!("{err:?}").contains("error_number: 4"),
        "data range error (4) expected: {err:?}"
    );
    assert_eq!(emu.goal_position(23), Some(ZEROS[2]));
    // EEPROM is locked while torque is on: the servo answers with an access error.
    let err = bus.write_u8(21, ct::OPERATING_MODE, 3).unwrap_err();
    assert!(
        format!("{err:?}").contains("error_number: 7"),
        "access error (7) expected: {err:?}"
    );
}

#[test]
fn start_up_configures_the_servos_and_reads_zeros() {
    let (emu, rx, driver, info) = started();
    assert_eq!(info.zero_ticks, ZEROS);
    assert_eq!(info.models, [(30, 45); 4]);
    for id in IDS {
        assert_eq!(emu.operating_mode(id), Some(ct::MODE_EXTENDED_POSITION));
        assert_eq!(emu.register(id, ct::RETURN_DELAY_TIME, 1), Some(vec![1]));
        assert_eq!(emu.bus_watchdog(id), Some(5), "100 ms in 20 ms units");
        assert_eq!(emu.torque_enabled(id), Some(true));
    }
    // No jump at torque-on: goals equal the positions at start.
    for (i, id) in IDS.iter().enumerate() {
        assert_eq!(emu.goal_position(*id), Some(ZEROS[i]));
    }
    assert_eq!(driver.shutdown(), StopReason::Shutdown);
    assert!(matches!(wait_stopped(&rx), StopReason::Shutdown));
    for id in IDS {
        assert_eq!(
            emu.torque_enabled(id),
            Some(false),
            "torque off after shutdown"
        );
    }
}

#[test]
fn each_cycle_reports_its_command_tag_and_when_the_goal_write_had_left() {
    let (emu, rx, driver, _) = started();
    let before = Instant::now();
    driver.try_goal_tagged([0.5, 0.25], 12.5).unwrap();
    let s = next_state(&rx);
    let received = Instant::now();
    assert_eq!(s.command_tag_secs, 12.5);
    let written = s.written_at.expect("the write succeeded");
    assert!(before <= written && written <= received, "{s:?}");
    // The servos hold that goal by the time it is reported.
    let tick = |rad: f64| (rad / std::f64::consts::PI * 2048.0).trunc() as i32;
    assert_eq!(emu.goal_position(21), Some(ZEROS[0] + tick(0.25)));
    // An untagged goal reports NaN.
    driver.try_goal([0.5, 0.3]).unwrap();
    assert!(next_state(&rx).command_tag_secs.is_nan());
}

#[test]
fn goals_map_to_the_four_motors_with_handedness_and_read_back() {
    let (emu, rx, driver, _) = started();
    let phi = [0.5, 1.25];
    driver.try_goal(phi).unwrap();
    let s = next_state(&rx);
    assert_eq!(s.phi_goal_rad, phi);
    assert!(!s.clamped);
    let tick = |rad: f64| (rad / std::f64::consts::PI * 2048.0).trunc() as i32;
    // motor21 = +φ₂, motor22 = −φ₂, motor23 = +φ₁, motor24 = −φ₁.
    assert_eq!(emu.goal_position(21), Some(ZEROS[0] + tick(1.25)));
    assert_eq!(emu.goal_position(22), Some(ZEROS[1] + tick(-1.25)));
    assert_eq!(emu.goal_position(23), Some(ZEROS[2] + tick(0.5)));
    assert_eq!(emu.goal_position(24), Some(ZEROS[3] + tick(-0.5)));
    // Present actuation reads back within one tick of quantisation.
    let present = s.phi_present_rad.unwrap();
    let one_tick = std::f64::consts::PI / 2048.0;
    assert!(
        (present[0] - 0.5).abs() < one_tick && (present[1] - 1.25).abs() < one_tick,
        "{present:?}"
    );
    // Tick 0 is a status tick: current, temperature and voltage arrive.
    let status = s.status.unwrap();
    assert_eq!(status.map(|st| st.id), IDS);
    assert!(
        status
            .iter()
            .all(|st| st.temperature_c == 31 && (st.input_voltage_v - 12.0).abs() < 1e-9)
    );
    drop(driver);
    assert_eq!(
        emu.torque_enabled(21),
        Some(false),
        "dropping the handle makes the motors safe"
    );
}

#[test]
fn goals_outside_zero_to_phi_max_are_clamped_before_writing_and_nan_is_never_written() {
    let (emu, rx, driver, _) = started();
    driver.try_goal([-0.7, 9.0]).unwrap();
    let s = next_state(&rx);
    assert!(s.clamped);
    assert_eq!(s.phi_goal_rad, [0.0, PHI_MAX_RAD]);
    let max_ticks = (PHI_MAX_RAD / std::f64::consts::PI * 2048.0).trunc() as i32;
    assert_eq!(emu.goal_position(21), Some(ZEROS[0] + max_ticks));
    assert_eq!(emu.goal_position(23), Some(ZEROS[2]));
    let before = IDS.map(|id| emu.goal_position(id).unwrap());
    driver.try_goal([f64::NAN, 0.3]).unwrap();
    let s = next_state(&rx);
    assert_eq!(s.consecutive_errors, 1);
    assert!(s.last_error.unwrap().contains("non-finite"));
    assert_eq!(
        IDS.map(|id| emu.goal_position(id).unwrap()),
        before,
        "nothing written for NaN"
    );
    drop(driver);
}

#[test]
fn a_stored_calibration_is_matched_modulo_one_turn_and_checked_against_rest() {
    let dir = std::env::temp_dir().join(format!("softbci-cal-{}", std::process::id()));
    let path = dir.join("dynamixel.toml");
    let (emu, port) = emulator();
    let cfg = DynamixelConfig {
        calibration_file: path.clone(),
        zero: ZeroSource::File,
        ..config()
    };
    let mut bus = Bus::new(port, Duration::from_millis(100));
    let cal = calibrate_on_bus(&mut bus, &cfg).unwrap();
    assert_eq!(cal.zero_ticks, ZEROS);
    assert_eq!(Calibration::load(&path).unwrap(), cal);
    // After a power cycle the counters restart within one turn: shift by −4096 and a little.
    for (i, id) in IDS.iter().enumerate() {
        emu.set_present_position(*id, ZEROS[i] - 4096 + 10);
    }
    let (motors, info) = DynamixelMotors::start(bus, &cfg).unwrap();
    assert_eq!(info.zero_ticks, ZEROS.map(|z| z - 4096));
    for off in info.start_offset_rad {
        assert!((off - rad_from_ticks(0, 10)).abs() < 1e-12);
    }
    drop(motors);
    // Far from rest: refused with the servo named, torque left off.
    let (emu2, port2) = emulator();
    emu2.set_present_position(23, ZEROS[2] + 800);
    let err =
        DynamixelMotors::start(Bus::new(port2, Duration::from_millis(100)), &cfg).unwrap_err();
    assert!(matches!(err, MotorError::NotAtRest { id: 23, .. }), "{err}");
    assert!(IDS.iter().all(|id| emu2.torque_enabled(*id) == Some(false)));
    // A file for other ids is refused.
    Calibration {
        version: 1,
        ids: [1, 2, 3, 4],
        zero_ticks: ZEROS,
    }
    .save(&path)
    .unwrap();
    let (_emu3, port3) = emulator();
    let err =
        DynamixelMotors::start(Bus::new(port3, Duration::from_millis(100)), &cfg).unwrap_err();
    assert!(err.to_string().contains("ids"), "{err}");
    let _ = std::fs::remove_dir_all(dir);
}

#[test]
fn a_missing_servo_fails_start_up_naming_it() {
    let (emu, port) = emulator();
    emu.set_servo_silent(24, true);
    let (tx, _rx) = sync_channel(8);
    let err = spawn_dynamixel_on_port(port, &config(), tx).unwrap_err();
    assert!(
        matches!(err, MotorError::Bus(BusError::Timeout { id: 24, .. })),
        "{err}"
    );
    assert!(IDS.iter().all(|id| emu.torque_enabled(*id) == Some(false)));
}

#[test]
fn an_emulator_that_stops_answering_ends_in_a_fault_with_torque_off() {
    let (emu, rx, driver, _) = started();
    driver.try_goal([0.2, 0.2]).unwrap();
    assert_eq!(next_state(&rx).consecutive_errors, 0);
    emu.set_silent(true);
    for expected in 1..=2 {
        driver.try_goal([0.3, 0.3]).unwrap();
        let s = next_state(&rx);
        assert_eq!(s.consecutive_errors, expected);
        assert!(s.last_error.unwrap().contains("did not answer"));
    }
    driver.try_goal([0.3, 0.3]).unwrap();
    let StopReason::Fault(fault) = wait_stopped(&rx) else {
        panic!("expected a fault")
    };
    assert_eq!(fault.kind, FaultKind::BusErrors);
    assert!(!fault.made_safe, "silent servos cannot confirm torque off");
    // The broadcast torque-off still reached them: silence is of replies, not of reception.
    assert!(IDS.iter().all(|id| emu.torque_enabled(*id) == Some(false)));
    assert!(matches!(driver.shutdown(), StopReason::Fault(f) if f.kind == FaultKind::BusErrors));
}

#[test]
fn single_corrupted_replies_are_tolerated_and_persistent_corruption_is_a_fault() {
    let (emu, rx, driver, _) = started();
    emu.set_garbage_prefix(&[0x00, 0xFF, 0xFF, 0x13]);
    driver.try_goal([0.1, 0.1]).unwrap();
    assert_eq!(
        next_state(&rx).consecutive_errors,
        0,
        "line noise before replies is skipped"
    );
    emu.corrupt_next_replies(1);
    driver.try_goal([0.1, 0.1]).unwrap();
    let s = next_state(&rx);
    assert_eq!(s.consecutive_errors, 1);
    assert!(s.last_error.unwrap().contains("CRC"));
    driver.try_goal([0.1, 0.1]).unwrap();
    let s = next_state(&rx);
    assert_eq!(
        (s.consecutive_errors, s.total_errors),
        (0, 1),
        "recovered on the next cycle"
    );
    emu.corrupt_next_replies(usize::MAX);
    for _ in 0..3 {
        let _ = driver.try_goal([0.1, 0.1]);
        std::thread::sleep(Duration::from_millis(30));
    }
    let StopReason::Fault(fault) = wait_stopped(&rx) else {
        panic!("expected a fault")
    };
    assert_eq!(fault.kind, FaultKind::BusErrors);
    assert!(IDS.iter().all(|id| emu.torque_enabled(*id) == Some(false)));
}

#[test]
fn a_hardware_error_is_a_fault_with_the_servo_named() {
    let (emu, port) = emulator();
    let (tx, rx) = sync_channel(64);
    let cfg = DynamixelConfig {
        status_every_ticks: 2,
        ..config()
    };
    let (driver, _) = spawn_dynamixel_on_port(port, &cfg, tx).unwrap();
    driver.try_goal([0.1, 0.1]).unwrap();
    assert!(next_state(&rx).status.is_some());
    emu.set_hardware_error(22, 0x04);
    driver.try_goal([0.1, 0.1]).unwrap();
    let _ = rx.recv_timeout(Duration::from_secs(1));
    driver.try_goal([0.1, 0.1]).unwrap();
    let StopReason::Fault(fault) = wait_stopped(&rx) else {
        panic!("expected a fault")
    };
    assert_eq!(fault.kind, FaultKind::HardwareError);
    assert!(
        fault.message.contains("servo 22") && fault.message.contains("overheating"),
        "{}",
        fault.message
    );
    assert!(IDS.iter().all(|id| emu.torque_enabled(*id) == Some(false)));
}

#[test]
fn estop_and_command_timeout_turn_torque_off() {
    let (emu, rx, driver, _) = started();
    driver.try_goal([0.4, 0.4]).unwrap();
    next_state(&rx);
    driver.estop();
    assert_eq!(wait_stopped(&rx), StopReason::EStop);
    assert!(IDS.iter().all(|id| emu.torque_enabled(*id) == Some(false)));
    assert_eq!(driver.shutdown(), StopReason::EStop);

    let (emu, port) = emulator();
    let (tx, rx) = sync_channel(64);
    let cfg = DynamixelConfig {
        command_timeout_ms: 60,
        ..config()
    };
    let (_driver, _) = spawn_dynamixel_on_port(port, &cfg, tx).unwrap();
    let StopReason::Fault(fault) = wait_stopped(&rx) else {
        panic!("expected a fault")
    };
    assert_eq!(fault.kind, FaultKind::CommandTimeout);
    assert!(fault.made_safe);
    assert!(IDS.iter().all(|id| emu.torque_enabled(*id) == Some(false)));
}

#[test]
fn the_bus_watchdog_stops_the_servos_when_the_host_goes_silent() {
    let (emu, port) = emulator();
    let cfg = DynamixelConfig {
        bus_watchdog_ms: 60,
        ..config()
    };
    // Start without a driver thread: this host then "crashes" (stops talking, no drop guard).
    let (motors, _) =
        DynamixelMotors::start(Bus::new(port, Duration::from_millis(100)), &cfg).unwrap();
    assert_eq!(emu.bus_watchdog(21), Some(3));
    std::thread::sleep(Duration::from_millis(200));
    for id in IDS {
        assert_eq!(
            emu.bus_watchdog(id),
            Some(-1),
            "watchdog tripped on servo {id}"
        );
    }
    // Goals are refused until the watchdog is cleared (sync write has no reply; the refusal
    // shows in the goal register), and the present position holds.
    let mut motors = motors;
    motors.write_goal_rad(&[0.1; 4]).unwrap();
    // The read is answered only after the write before it was executed.
    assert_eq!(motors.read_present_rad().unwrap(), [0.0; 4]);
    assert_eq!(emu.goal_position(21), Some(ZEROS[0]));
    assert_eq!(emu.present_position(21), Some(ZEROS[0]));
}

#[test]
fn a_refused_write_reports_the_status_error() {
    let (_emu, port) = emulator();
    let mut bus = Bus::new(port, Duration::from_millis(100));
    let err = bus.write(21, ct::HARDWARE_ERROR_STATUS, &[1]).unwrap_err();
    assert!(
        matches!(
            err,
            BusError::Status {
                id: 21,
                number: status_error::ACCESS
            }
        ),
        "{err}"
    );
    let err = bus.read(21, 140, 20).unwrap_err();
    assert!(
        matches!(
            err,
            BusError::Status {
                number: status_error::ACCESS,
                ..
            }
        ),
        "{err}"
    );
}

/// A bus that panics on demand, recording whether it was made safe.
struct PanickingBus {
    panic_on_write: Arc<AtomicBool>,
    safe_calls: Arc<AtomicU32>,
    goals: Arc<Mutex<Vec<MotorAngles>>>,
}

impl MotorBus for PanickingBus {
    fn ids(&self) -> [u8; 4] {
        IDS
    }
    fn write_goal_rad(&mut self, goal_rad: &MotorAngles) -> Result<(), MotorError> {
        assert!(
            !self.panic_on_write.load(Ordering::SeqCst),
            "injected panic"
        );
        self.goals.lock().unwrap().push(*goal_rad);
        Ok(())
    }
    fn read_present_rad(&mut self) -> Result<MotorAngles, MotorError> {
        Ok(*self.goals.lock().unwrap().last().unwrap())
    }
    fn read_status(&mut self) -> Result<[ServoStatus; 4], MotorError> {
        Ok(IDS.map(|id| ServoStatus {
            id,
            current_raw: 0,
            velocity_raw: 0,
            input_voltage_v: 12.0,
            temperature_c: 30,
            hardware_error: 0,
        }))
    }
    fn make_safe(&mut self) -> Result<(), MotorError> {
        self.safe_calls.fetch_add(1, Ordering::SeqCst);
        Ok(())
    }
}

/// A driver on `bus` whose commands stay valid for 5 s.
fn spawn_on(bus: PanickingBus, sink: impl Sink<MotorEvent>) -> MotorDriver {
    let config = MotorDriverConfig {
        command_timeout_ms: 5_000,
        ..MotorDriverConfig::default()
    };
    MotorDriver::spawn(bus, config, sink).unwrap()
}

#[test]
fn a_panic_in_the_driver_thread_still_makes_the_bus_safe() {
    let panic_on_write = Arc::new(AtomicBool::new(false));
    let safe_calls = Arc::new(AtomicU32::new(0));
    let bus = PanickingBus {
        panic_on_write: Arc::clone(&panic_on_write),
        safe_calls: Arc::clone(&safe_calls),
        goals: Arc::new(Mutex::new(Vec::new())),
    };
    let (tx, rx) = sync_channel(16);
    let driver = spawn_on(bus, tx);
    driver.try_goal([0.3, 0.6]).unwrap();
    let s = next_state(&rx);
    assert_eq!(s.motor_present_rad.unwrap(), [0.6, -0.6, 0.3, -0.3]);
    panic_on_write.store(true, Ordering::SeqCst);
    driver.try_goal([0.3, 0.6]).unwrap();
    let StopReason::Fault(fault) = wait_stopped(&rx) else {
        panic!("expected a fault")
    };
    assert_eq!(fault.kind, FaultKind::Panic);
    assert!(fault.made_safe);
    assert_eq!(safe_calls.load(Ordering::SeqCst), 1);
    assert!(matches!(driver.shutdown(), StopReason::Fault(f) if f.kind == FaultKind::Panic));
}

#[test]
fn the_driver_acts_on_the_newest_goal_when_commands_queue_up() {
    let safe_calls = Arc::new(AtomicU32::new(0));
    let goals = Arc::new(Mutex::new(Vec::new()));
    let bus = PanickingBus {
        panic_on_write: Arc::new(AtomicBool::new(false)),
        safe_calls: Arc::clone(&safe_calls),
        goals: Arc::clone(&goals),
    };
    // Hold the first cycle back by filling the queue before the thread reads it: a sink that
    // blocks the first delivery until all goals are queued.
    let gate = Arc::new(std::sync::Barrier::new(2));
    let gate_in_sink = Arc::clone(&gate);
    let mut first = true;
    let sink = softbci_hardware::sink::FnSink(move |_e: MotorEvent| {
        if first {
            first = false;
            gate_in_sink.wait();
        }
        softbci_hardware::sink::Delivery::Delivered
    });
    let driver = spawn_on(bus, sink);
    driver.try_goal([0.1, 0.1]).unwrap();
    std::thread::sleep(Duration::from_millis(50));
    driver.try_goal([0.2, 0.2]).unwrap();
    driver.try_goal([0.3, 0.3]).unwrap();
    gate.wait();
    std::thread::sleep(Duration::from_millis(50));
    let written = goals.lock().unwrap().clone();
    assert_eq!(written.len(), 2, "{written:?}");
    assert_eq!(written[1], [0.3, -0.3, 0.3, -0.3]);
    assert_eq!(driver.shutdown(), StopReason::Shutdown);
    assert_eq!(safe_calls.load(Ordering::SeqCst), 1);
}

#[test]
fn the_stop_event_reaches_a_busy_sink() {
    let (emu, port) = emulator();
    // Room for one event only, and nobody reading yet.
    let (tx, rx) = sync_channel(1);
    let (driver, _) = spawn_dynamixel_on_port(port, &config(), tx).unwrap();
    driver.try_goal([0.2, 0.2]).unwrap();
    std::thread::sleep(Duration::from_millis(50));
    driver.estop();
    std::thread::sleep(Duration::from_millis(30));
    assert!(matches!(
        rx.recv_timeout(Duration::from_secs(1)).unwrap(),
        MotorEvent::State(_)
    ));
    assert_eq!(
        rx.recv_timeout(Duration::from_secs(1)).unwrap(),
        MotorEvent::Stopped(StopReason::EStop),
        "the final event is retried, not dropped"
    );
    assert!(IDS.iter().all(|id| emu.torque_enabled(*id) == Some(false)));
}

/// Sends one instruction packet (parameters as the manual lays them out) and collects the
/// status packets that arrive within `wait`.
fn exchange(
    port: &mut serial2::SerialPort,
    instruction: u8,
    params: &[u8],
    wait: Duration,
) -> Vec<softbci_hardware::dynamixel::codec::RawPacket> {
    use softbci_hardware::dynamixel::codec::{BROADCAST_ID, RawPacket, Scan, scan};
    let packet = RawPacket {
        id: BROADCAST_ID,
        instruction,
        params: params.to_vec(),
    };
    port.write_all(&packet.encode().unwrap()).unwrap();
    port.set_read_timeout(Duration::from_millis(20)).unwrap();
    let (mut rx, mut buf, mut out) = (Vec::new(), [0u8; 256], Vec::new());
    let deadline = Instant::now() + wait;
    while Instant::now() < deadline {
        if let Ok(n) = port.read(&mut buf) {
            rx.extend_from_slice(&buf[..n]);
        }
        while let Scan::Packet { packet, consumed } = scan(&rx) {
            rx.drain(..consumed);
            out.push(packet);
        }
    }
    out
}

#[test]
fn bulk_read_answers_each_listed_servo_in_order_and_bulk_write_applies_each_block_silently() {
    use softbci_hardware::dynamixel::codec::op;
    let (emu, mut port) = emulator();
    // Bulk write (0x93): id 23 torque on (64, 1 byte); id 21 LED (65) and id 24 return delay
    // (9) — a block of its own for each servo, laid out [id, addr lo, addr hi, len lo, len hi,
    // data…]. A broadcast: no status packet.
    let write = [
        23, 64, 0, 1, 0, 1, //
        21, 65, 0, 1, 0, 1, //
        24, 9, 0, 1, 0, 17,
    ];
    let replies = exchange(
        &mut port,
        op::BULK_WRITE,
        &write,
        Duration::from_millis(150),
    );
    assert!(replies.is_empty(), "bulk write must not reply: {replies:?}");
    assert_eq!(emu.torque_enabled(23), Some(true));
    assert_eq!(
        emu.torque_enabled(21),
        Some(false),
        "only id 23's block sets torque"
    );
    assert_eq!(emu.register(21, ct::LED, 1), Some(vec![1]));
    assert_eq!(emu.register(24, ct::RETURN_DELAY_TIME, 1), Some(vec![17]));
    // A goal for the torqued servo in a second bulk write, 4 bytes little-endian.
    let goal = 3071i32.to_le_bytes();
    let write = [23, 116, 0, 4, 0, goal[0], goal[1], goal[2], goal[3]];
    assert!(
        exchange(
            &mut port,
            op::BULK_WRITE,
            &write,
            Duration::from_millis(150)
        )
        .is_empty()
    );
    assert_eq!(emu.goal_position(23), Some(3071));
    assert_eq!(emu.present_position(23), Some(3071));

    // Bulk read (0x92): [id, addr lo, addr hi, len lo, len hi] per servo; each answers with
    // its own block, in the listed order (24 before 23), an absent id (9) not at all.
    let read = [
        24, 9, 0, 1, 0, // return delay, 1 byte
        9, 0, 0, 2, 0, // nobody
        23, 132, 0, 4, 0, // present position, 4 bytes
        21, 0, 0, 3, 0, // model number + firmware... (0..3)
    ];
    let replies = exchange(&mut port, op::BULK_READ, &read, Duration::from_millis(200));
    let got: Vec<(u8, u8, u8, Vec<u8>)> = replies
        .iter()
        .map(|p| (p.id, p.instruction, p.params[0], p.params[1..].to_vec()))
        .collect();
    // Status packets: instruction 0x55, error byte 0, then the data.
    assert_eq!(
        got,
        [
            (24, op::STATUS, 0, vec![17]),
            (23, op::STATUS, 0, 3071i32.to_le_bytes().to_vec()),
            (21, op::STATUS, 0, vec![30, 0, 0]),
        ]
    );
    // A block past the control table is refused in that servo's own status (access error 7).
    let read = [22, 140, 0, 20, 0];
    let replies = exchange(&mut port, op::BULK_READ, &read, Duration::from_millis(150));
    assert_eq!(replies.len(), 1, "{replies:?}");
    assert_eq!((replies[0].id, replies[0].params.clone()), (22, vec![7]));
}
