//! The emulator speaks protocol 2.0 to a third-party master: single instructions, bulk read
//! and bulk write.

use std::time::{Duration, Instant};

use softbci_hardware::dynamixel::control_table as ct;

use super::{IDS, ZEROS, emulator};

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
