//! Start-up: the servos configured, zeros read, a stored calibration matched and checked, a
//! missing servo named.

use std::sync::mpsc::sync_channel;
use std::time::Duration;

use softbci_hardware::dynamixel::bus::{Bus, BusError};
use softbci_hardware::dynamixel::control_table as ct;
use softbci_hardware::dynamixel::motors::{calibrate_on_bus, rad_from_ticks};
use softbci_hardware::dynamixel::{
    Calibration, DynamixelConfig, DynamixelMotors, ZeroSource, spawn_dynamixel_on_port,
};
use softbci_hardware::motor::{MotorError, StopReason};

use super::{IDS, ZEROS, config, emulator, started, wait_stopped};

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
