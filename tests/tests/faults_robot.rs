//! Motion-capture dropouts and servo faults on the real drivers: the console runs the Dynamixel
//! driver on the servo emulator's pty and reads the pose over NatNet (listen mode) from a
//! synthetic OptiTrack on loopback. Each fault must end in the stated safe mode, be visible in
//! `/api/state`, never panic the loop, and recover where the design allows.

use std::time::{Duration, Instant};

use softbci_core::engine::HoldKind;
use softbci_e2e::Console;
use softbci_e2e::reliability::{FeedMode, all_torque, goals, operator, state_json};
use softbci_server::wire::{ModeMsg, StateFrame};

const T: Duration = Duration::from_secs(10);

fn running(f: &StateFrame) -> bool {
    matches!(f.mode, ModeMsg::Running)
}

fn faulted(f: &StateFrame) -> bool {
    matches!(f.mode, ModeMsg::Faulted { .. })
}

/// Waits for the robot to run on the mocap pose and moves the attractor with the keyboard, so
/// the servos hold a non-trivial command.
async fn drive(rig: &Console) {
    rig.wait_for(T, "the first pose", running).await;
    let r = operator(rig.addr, "PUT", "/api/keyboard", r#"{"enabled":true}"#).await;
    assert_eq!(r.status, 200, "{}", r.body);
    let before = rig.frame().attractor_m;
    for _ in 0..5 {
        let r = operator(rig.addr, "POST", "/api/key", r#"{"key":"positive"}"#).await;
        assert_eq!(r.status, 200, "{}", r.body);
    }
    let f = rig
        .wait_for(T, "the attractor to move", |f| f.attractor_m != before)
        .await;
    assert!(
        f.phi_present_rad.is_some(),
        "servo read-back reaches the state"
    );
    // Let a few commands reach the bus.
    tokio::time::sleep(Duration::from_millis(200)).await;
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn a_mocap_dropout_holds_the_last_command_and_control_resumes() {
    let (rig, bench) = Console::start_on_emulator("").await;
    drive(&rig).await;
    assert!(goals(&bench.emulator).iter().all(Option::is_some));
    assert!(all_torque(&bench.emulator, true));

    for dropout in [FeedMode::Silent, FeedMode::PlatformLost] {
        let attractor = rig.frame().attractor_m;
        let t_drop = Instant::now();
        bench.mocap.set(dropout);
        let f = rig
            .wait_for(T, "pose lost", |f| {
                matches!(f.mode, ModeMsg::PoseLost { safe: false })
            })
            .await;
        let detected = t_drop.elapsed();
        assert!(f.holds.contains(&HoldKind::NoPose), "{:?}", f.holds);
        // The dashboard reads the same through the REST API.
        let s = state_json(rig.addr).await;
        assert_eq!(s["mode"]["kind"], "pose_lost", "{s}");
        assert_eq!(s["mode"]["safe"], false);
        // Holding: the servos keep the last command, torque on; the keyboard cannot move the
        // attractor of a robot nobody sees.
        tokio::time::sleep(Duration::from_millis(100)).await;
        let held = goals(&bench.emulator);
        tokio::time::sleep(Duration::from_millis(300)).await;
        assert_eq!(
            goals(&bench.emulator),
            held,
            "{dropout:?}: last command held"
        );
        assert!(all_torque(&bench.emulator, true));
        let key = operator(rig.addr, "POST", "/api/key", r#"{"key":"positive"}"#).await;
        assert_eq!(key.status, 409, "{}", key.body);
        assert!(key.error_message().is_some());
        assert_eq!(rig.frame().attractor_m, attractor);

        bench.mocap.set(FeedMode::Tracked);
        let f = rig.wait_for(T, "pose back", running).await;
        assert!(!f.holds.contains(&HoldKind::NoPose));
        let key = operator(rig.addr, "POST", "/api/key", r#"{"key":"negative"}"#).await;
        assert_eq!(key.status, 200, "{}", key.body);
        eprintln!("mocap {dropout:?}: pose loss detected after {detected:?}");
    }
    assert!(all_torque(&bench.emulator, true));
    rig.stop().await;
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn a_mocap_dropout_with_make_safe_turns_the_torque_off_and_waits_for_the_operator() {
    let (rig, bench) =
        Console::start_on_emulator("[control]\non_pose_loss = \"make_safe\"\n").await;
    drive(&rig).await;
    assert!(all_torque(&bench.emulator, true));
    bench.mocap.set(FeedMode::Silent);
    rig.wait_for(T, "a safe stop", |f| {
        matches!(f.mode, ModeMsg::PoseLost { safe: true }) || faulted(f)
    })
    .await;
    let deadline = Instant::now() + T;
    while !all_torque(&bench.emulator, false) {
        assert!(Instant::now() < deadline, "torque still on");
        tokio::time::sleep(Duration::from_millis(10)).await;
    }
    // Pose back: nothing restarts by itself.
    bench.mocap.set(FeedMode::Tracked);
    tokio::time::sleep(Duration::from_millis(500)).await;
    let f = rig.frame();
    assert!(!running(&f), "{:?}", f.mode);
    assert!(all_torque(&bench.emulator, false));
    let s = state_json(rig.addr).await;
    let kind = s["mode"]["kind"].as_str().unwrap().to_owned();
    assert!(kind == "pose_lost" || kind == "faulted", "{s}");
    rig.stop().await;
}

/// One servo fault, injected after the robot runs: the loop must end faulted with a message
/// naming the fault, the servos must really be torque-off, and the loop must not panic.
async fn servo_fault(
    name: &str,
    inject: impl FnOnce(&softbci_hardware::dynamixel::emulator::Emulator),
    expect_in_message: &[&str],
) {
    let (rig, bench) = Console::start_on_emulator("").await;
    drive(&rig).await;
    let t0 = Instant::now();
    inject(&bench.emulator);
    let f = rig.wait_for(T, name, faulted).await;
    let detected = t0.elapsed();
    let ModeMsg::Faulted { source, message } = &f.mode else {
        unreachable!()
    };
    assert_eq!(*source, softbci_core::engine::FaultSource::Servos);
    for word in expect_in_message {
        assert!(message.contains(word), "{name}: {message:?} lacks {word:?}");
    }
    let s = state_json(rig.addr).await;
    assert_eq!(s["mode"]["kind"], "faulted");
    assert_eq!(s["mode"]["message"].as_str().unwrap(), message);
    let deadline = Instant::now() + T;
    while !all_torque(&bench.emulator, false) {
        assert!(Instant::now() < deadline, "{name}: torque still on");
        tokio::time::sleep(Duration::from_millis(10)).await;
    }
    // Faulted means no actuation: the goals stay where they were left.
    let left = goals(&bench.emulator);
    let key = operator(rig.addr, "POST", "/api/key", r#"{"key":"positive"}"#).await;
    assert_eq!(key.status, 409, "{name}: {}", key.body);
    tokio::time::sleep(Duration::from_millis(200)).await;
    assert_eq!(goals(&bench.emulator), left);
    assert!(faulted(&rig.frame()));
    eprintln!("servo fault {name}: detected after {detected:?}: {message}");
    rig.stop().await;
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn servos_that_stop_answering_fault_the_console_with_torque_off() {
    servo_fault(
        "silent bus",
        |e| e.set_silent(true),
        &["BusErrors", "could not confirm torque off"],
    )
    .await;
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn corrupted_replies_fault_the_console_only_when_they_persist() {
    // One corrupted reply is a transient: the driver retries and the robot keeps running.
    let (rig, bench) = Console::start_on_emulator("").await;
    drive(&rig).await;
    bench.emulator.corrupt_next_replies(1);
    tokio::time::sleep(Duration::from_millis(500)).await;
    assert!(running(&rig.frame()), "{:?}", rig.frame().mode);
    assert!(all_torque(&bench.emulator, true));
    rig.stop().await;
    // A corrupted stream is a fault.
    servo_fault(
        "corrupted replies",
        |e| e.corrupt_next_replies(1000),
        &["BusErrors"],
    )
    .await;
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn a_servo_hardware_error_faults_the_console_naming_the_servo() {
    servo_fault(
        "hardware error",
        |e| e.set_hardware_error(23, 0x04),
        &["HardwareError", "23", "(torque off)"],
    )
    .await;
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn resume_after_a_servo_fault_restarts_the_driver_once_the_servos_answer() {
    let (rig, bench) = Console::start_on_emulator("").await;
    drive(&rig).await;
    // Untwisted so far (the static pose is the rest pose): the goals are the zero positions.
    assert_eq!(rig.frame().phi_cmd_rad, [0.0, 0.0]);
    let zero_goals = goals(&bench.emulator).map(Option::unwrap);
    // Pull the attractor 10 mm off the (static) measured pose so the motors hold a twist.
    for _ in 0..50 {
        let r = operator(rig.addr, "POST", "/api/key", r#"{"key":"positive"}"#).await;
        assert_eq!(r.status, 200, "{}", r.body);
    }
    let f = rig
        .wait_for(T, "a twist on the motors", |f| {
            f.phi_present_rad
                .is_some_and(|p| p.iter().any(|x| x.abs() > 0.05))
        })
        .await;
    tokio::time::sleep(Duration::from_millis(200)).await;
    let phi_before = rig
        .frame()
        .phi_present_rad
        .unwrap_or(f.phi_present_rad.unwrap());
    bench.emulator.set_silent(true);
    rig.wait_for(T, "the servo fault", faulted).await;
    // Still silent: the resume is refused with the reason, and the console stays faulted.
    let r = operator(rig.addr, "POST", "/api/resume", "").await;
    assert_eq!(r.status, 409, "{}", r.body);
    let msg = r.error_message().unwrap_or_default();
    assert!(msg.contains("cannot resume"), "{msg}");
    assert!(faulted(&rig.frame()));
    // The servos answer again: resume restarts the driver and control goes on.
    bench.emulator.set_silent(false);
    let r = operator(rig.addr, "POST", "/api/resume", "").await;
    assert_eq!(r.status, 200, "{}", r.body);
    rig.wait_for(T, "running again", running).await;
    let deadline = Instant::now() + T;
    while !all_torque(&bench.emulator, true) {
        assert!(Instant::now() < deadline, "torque not back on");
        tokio::time::sleep(Duration::from_millis(10)).await;
    }
    // The restarted driver kept the zero of the first start. Resume restarts the attractor at
    // the end effector, so φ = 0 is commanded again: its goals are the first start's zero
    // positions, not the twisted positions the motors were left at (a re-zeroed driver would
    // write those, ≈ 100 ticks away for the 0.16 rad twist).
    assert!(phi_before.iter().any(|p| p.abs() > 0.05), "{phi_before:?}");
    rig.wait_for(T, "φ = 0 commanded", |f| f.phi_cmd_rad == [0.0, 0.0])
        .await;
    tokio::time::sleep(Duration::from_millis(200)).await;
    let after = goals(&bench.emulator).map(Option::unwrap);
    for (a, z) in after.iter().zip(zero_goals.iter()) {
        assert!((a - z).abs() <= 2, "goals {after:?} vs zero {zero_goals:?}");
    }
    // And the operator can drive again.
    let key = operator(rig.addr, "POST", "/api/key", r#"{"key":"positive"}"#).await;
    assert_eq!(key.status, 200, "{}", key.body);
    rig.stop().await;
}
