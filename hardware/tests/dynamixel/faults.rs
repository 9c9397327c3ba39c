//! Faults and safe stops on the bus: silence, corruption, hardware errors, the e-stop and command
//! timeout, the bus watchdog, refused writes.

use std::time::Duration;

use softbci_hardware::dynamixel::bus::{Bus, BusError};
use softbci_hardware::dynamixel::codec::status_error;
use softbci_hardware::dynamixel::control_table as ct;
use softbci_hardware::dynamixel::{DynamixelConfig, DynamixelMotors};
use softbci_hardware::motor::{FaultKind, MotorBus, StopReason};

use super::{IDS, ZEROS, config, emulator, next_state, started, started_with, wait_stopped};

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
    let (emu, rx, driver, _) = started_with(&DynamixelConfig {
        status_every_ticks: 2,
        ..config()
    });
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

    let (emu, rx, _driver, _) = started_with(&DynamixelConfig {
        command_timeout_ms: 60,
        ..config()
    });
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
