//! Goals: each cycle's report, the mapping to the four motors, and the limits applied before
//! writing.

use std::time::Instant;

use softbci_hardware::motor::PHI_MAX_RAD;

use super::{IDS, ZEROS, next_state, started};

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
