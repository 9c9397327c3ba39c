//! `softbci emulate …` as separate processes: the official ROBOTIS dynamixel-sdk (Python)
//! drives the emulated servos through the printed pty, including bulk read and bulk write; and
//! a dry run of the whole console (`softbci serve` with the emulators' printed configuration)
//! drives the emulated servos from emulated OpenViBE labels with the pose from emulated NatNet.
//! Both end with SIGTERM and a clean exit of every process.

use std::process::Command;
use std::time::{Duration, Instant};

use crate::common::{self, Launch, wait_state};

/// Bulk write then bulk read with dynamixel-sdk 4 (protocol 2.0) on the emulator's pty; prints
/// what it saw as JSON.
const SDK_SCRIPT: &str = r#"
import json, sys
from dynamixel_sdk import (PortHandler, PacketHandler, GroupBulkRead, GroupBulkWrite,
                           COMM_SUCCESS)
port = PortHandler(sys.argv[1])
assert port.openPort(), "open"
assert port.setBaudRate(57600), "baud"
ph = PacketHandler(2.0)
out = {}
model, res, err = ph.ping(port, 21)
out["ping"] = [model, res, err]
bw = GroupBulkWrite(port, ph)
assert bw.addParam(23, 64, 1, [1])           # torque on
assert bw.addParam(22, 64, 2, [1, 1])        # torque on, LED on
out["bulk_write"] = bw.txPacket()
goal = GroupBulkWrite(port, ph)
assert goal.addParam(23, 116, 4, list((3071).to_bytes(4, "little")))
out["goal_write"] = goal.txPacket()
br = GroupBulkRead(port, ph)
assert br.addParam(23, 132, 4)                # present position
assert br.addParam(22, 64, 2)                 # torque enable + LED
assert br.addParam(24, 0, 2)                  # model number
out["bulk_read"] = br.txRxPacket()
out["available"] = [br.isAvailable(23, 132, 4), br.isAvailable(22, 64, 2), br.isAvailable(24, 0, 2)]
out["data"] = [br.getData(23, 132, 4), br.getData(22, 64, 2), br.getData(24, 0, 2)]
out["torque_22"] = ph.read1ByteTxRx(port, 22, 64)[0]
port.closePort()
print(json.dumps(out))
"#;

/// Starts `softbci emulate <args>` and waits for its `# ready` line; returns it with the lines
/// it printed before.
fn emulator(args: &[&str]) -> (common::Server, Vec<String>) {
    let launch = Launch {
        args: args.iter().map(|a| (*a).to_owned()).collect(),
        ..Launch::default()
    };
    common::spawn_command("emulate", launch, Duration::from_secs(10), |lines| {
        lines
            .iter()
            .position(|l| l.starts_with("# ready"))
            .map(|i| lines[..i].to_vec())
    })
}

/// The value of `key = value` among the printed lines.
fn key<'a>(lines: &'a [String], key: &str) -> &'a str {
    lines
        .iter()
        .find_map(|l| l.strip_prefix(key)?.trim_start().strip_prefix('='))
        .map(str::trim)
        .unwrap_or_else(|| panic!("no `{key}` in {lines:?}"))
}

fn stop(name: &str, mut child: common::Server) {
    let t = Instant::now();
    assert!(
        child.terminate(Duration::from_secs(5)),
        "{name} did not exit cleanly on SIGTERM: {:?}",
        child.output.lock().unwrap()
    );
    assert!(
        t.elapsed() < Duration::from_secs(3),
        "{name} took {:?} to stop",
        t.elapsed()
    );
}

#[test]
fn emulate_dynamixel_answers_the_official_sdk_bulk_read_and_bulk_write_on_its_pty() {
    let (em, lines) = emulator(&["dynamixel"]);
    let pty = key(&lines, "robot.dynamixel.port")
        .trim_matches('"')
        .to_owned();
    assert!(pty.starts_with("/dev/pts/"), "a pty path: {pty}");
    let out = Command::new(common::python())
        .args(["-c", SDK_SCRIPT, &pty])
        .output()
        .expect("run python3 (needs dynamixel-sdk: scripts/requirements-test.txt)");
    let stderr = String::from_utf8_lossy(&out.stderr);
    assert!(
        out.status.success(),
        "dynamixel-sdk script failed:\n{stderr}"
    );
    let v: serde_json::Value = serde_json::from_slice(&out.stdout).unwrap();
    // Ping: model 30, COMM_SUCCESS (0), no error.
    assert_eq!(v["ping"], serde_json::json!([30, 0, 0]), "{v}");
    assert_eq!(v["bulk_write"], 0, "{v}");
    assert_eq!(v["goal_write"], 0, "{v}");
    // One status packet per listed id, each with its own block.
    assert_eq!(v["bulk_read"], 0, "bulk read got every status packet: {v}");
    assert_eq!(v["available"], serde_json::json!([true, true, true]), "{v}");
    // 23 went to the goal (torque on: present follows); 22 torque on (bulk-written) and LED 1;
    // 24 model number 30.
    assert_eq!(v["data"], serde_json::json!([3071, 0x0101, 30]), "{v}");
    assert_eq!(v["torque_22"], 1, "{v}");
    stop("softbci emulate dynamixel", em);
}

#[test]
fn a_dry_run_console_drives_emulated_servos_from_emulated_openvibe_labels_with_natnet_pose() {
    // The console binds this port after the emulator was told it: from below the ephemeral
    // range, where no other socket is handed it in between.
    let mocap_port = crate::ports::free_udp_port().to_string();
    let (dxl, dxl_keys) = emulator(&["dynamixel"]);
    let (mocap, mocap_keys) = emulator(&["natnet", "--port", &mocap_port]);
    let (ov, ov_keys) = emulator(&["openvibe", "--port", "0", "--pattern", "iiiiir"]);
    assert_eq!(
        key(&ov_keys, "eeg.openvibe.host"),
        "\"127.0.0.1\"",
        "loopback by default"
    );
    // What the emulators printed, concatenated, is the dry run's configuration (as
    // docs/hardware.md says); the test only adds a generous servo reply timeout for a loaded
    // machine.
    let dir = common::temp_dir("dry-run");
    let config = dir.join("dry-run.toml");
    let mut text = [dxl_keys, mocap_keys, ov_keys].concat().join("\n");
    text.push_str("\nrobot.dynamixel.reply_timeout_ms = 100\n");
    std::fs::write(&config, &text).unwrap();
    let launch = Launch {
        args: common::serve_args(&config, &dir),
        ..Launch::default()
    };
    let console = common::spawn(launch, Duration::from_secs(20));
    let t = Duration::from_secs(15);
    // The pose arrives: the robot runs on the measured pose, no `no_pose` hold.
    let first = wait_state(
        console.addr,
        t,
        "the mocap pose and the servo read-back",
        |s| {
            s["mode"]["kind"] == "running"
                && !s["robot"].is_null()
                && !s["phi_present_rad"].is_null()
        },
    );
    // Labels arrive and move the attractor (five imagery windows for one rest: it drifts one
    // way; a balanced pattern's swing was too small to turn the servos by 0.01 rad).
    let moved = wait_state(console.addr, t, "labels to move the attractor", |s| {
        s["labels"].as_u64().unwrap_or(0) >= 12 && s["attractor_m"] != first["attractor_m"]
    });
    assert!(
        moved["imagery"].is_object(),
        "the imagery label is shown: {moved}"
    );
    // ... and the servos follow: the present actuation read back from the emulated bus moves.
    let phi0 = first["phi_present_rad"].clone();
    let phi = |s: &serde_json::Value, i: usize| s["phi_present_rad"][i].as_f64().unwrap();
    let turned = wait_state(console.addr, t, "the servos to turn", |s| {
        (0..2).any(|i| (phi(s, i) - phi0[i].as_f64().unwrap()).abs() > 0.01)
    });
    assert!(
        turned["holds"].as_array().unwrap().is_empty(),
        "no hold while every emulator runs: {turned}"
    );
    let mut console = console;
    assert!(
        console.terminate(Duration::from_secs(10)),
        "the console exits cleanly on SIGTERM"
    );
    stop("softbci emulate openvibe", ov);
    stop("softbci emulate natnet", mocap);
    stop("softbci emulate dynamixel", dxl);
}
