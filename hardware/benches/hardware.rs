//! Per-message costs of the device adapters: Dynamixel codec and one bus cycle over the emulator
//! pty, OpenViBE stream decoding, and the NatNet pose path (decode, frame maps, Savitzky–Golay).
#![allow(clippy::unwrap_used, clippy::expect_used, missing_docs)]

use std::hint::black_box;
use std::time::{Duration, Instant};

use criterion::{Criterion, criterion_group, criterion_main};
use natnet::{PlannedBody, SyntheticServer, Version};
use softbci_hardware::dynamixel::bus::Bus;
use softbci_hardware::dynamixel::codec::{BROADCAST_ID, Instruction, StatusPacket, scan};
use softbci_hardware::dynamixel::emulator::{Emulator, EmulatorConfig};
use softbci_hardware::dynamixel::{DynamixelConfig, DynamixelMotors};
use softbci_hardware::mocap::{MocapProcessor, NatNetConfig};
use softbci_hardware::motor::{MotorBus, motors_from_phi};
use softbci_hardware::openvibe::{Endianness, StreamDecoder, encode_header, encode_stimulation};

fn dynamixel(c: &mut Criterion) {
    let goals = Instruction::SyncWrite {
        address: 116,
        length: 4,
        entries: [21u8, 22, 23, 24]
            .iter()
            .map(|&id| (id, (-12345i32).to_le_bytes().to_vec()))
            .collect(),
    };
    let mut out = Vec::with_capacity(64);
    c.bench_function("dynamixel/encode sync write (4 servos)", |b| {
        b.iter(|| {
            out.clear();
            black_box(&goals)
                .to_raw(BROADCAST_ID)
                .encode_into(&mut out)
                .unwrap();
            black_box(out.len())
        })
    });
    let mut replies = Vec::new();
    for id in [21u8, 22, 23, 24] {
        StatusPacket {
            id,
            error: 0,
            params: 2048i32.to_le_bytes().to_vec(),
        }
        .to_raw()
        .encode_into(&mut replies)
        .unwrap();
    }
    c.bench_function("dynamixel/scan 4 status replies", |b| {
        b.iter(|| {
            let mut rest: &[u8] = black_box(&replies);
            let mut n = 0;
            while let softbci_hardware::dynamixel::codec::Scan::Packet { consumed, .. } = scan(rest)
            {
                rest = &rest[consumed..];
                n += 1;
            }
            n
        })
    });
    let (_emu, port) = Emulator::spawn(&EmulatorConfig::default()).unwrap();
    let cfg = DynamixelConfig {
        reply_timeout_ms: 100,
        ..DynamixelConfig::default()
    };
    let (mut motors, _) =
        DynamixelMotors::start(Bus::new(port, Duration::from_millis(100)), &cfg).unwrap();
    let goal = motors_from_phi([0.3, 0.6]);
    c.bench_function(
        "dynamixel/bus cycle over emulator pty (sync write + sync read)",
        |b| {
            b.iter(|| {
                motors.write_goal_rad(&goal).unwrap();
                black_box(motors.read_present_rad().unwrap())
            })
        },
    );
    let _ = motors.make_safe();
}

fn openvibe(c: &mut Criterion) {
    let mut wire = encode_header(Endianness::Little).to_vec();
    for k in 0..1000u64 {
        wire.extend_from_slice(&encode_stimulation(0x300 + k % 16, Endianness::Little));
    }
    let mut codes = Vec::with_capacity(1000);
    c.bench_function("openvibe/decode header + 1000 frames", |b| {
        b.iter(|| {
            codes.clear();
            let mut d = StreamDecoder::new();
            d.push(black_box(&wire), &mut codes).unwrap();
            codes.len()
        })
    });
}

fn natnet(c: &mut Criterion) {
    let server = SyntheticServer::new(Version::V4_1, 1_000_000);
    let datagrams: Vec<Vec<u8>> = (0..64)
        .map(|k| {
            let t = f64::from(k) * 0.005;
            server
                .datagram(
                    k,
                    t,
                    &[
                        PlannedBody::tracked(3, [0.1, 1.2, -0.3], [0.0, 0.0, 0.0, 1.0]),
                        PlannedBody::tracked(
                            4,
                            [0.1 + 0.001 * k as f32, 1.08, -0.28],
                            [0.0, 0.0, 0.0, 1.0],
                        ),
                    ],
                )
                .unwrap()
        })
        .collect();
    let t0 = Instant::now();
    let mut p = MocapProcessor::new(&NatNetConfig::default(), Version::V4_1, 0, t0).unwrap();
    let mut out = Vec::with_capacity(4);
    let mut k = 0usize;
    c.bench_function("natnet/datagram to base-frame pose + SG velocity", |b| {
        b.iter(|| {
            out.clear();
            // Timestamps keep increasing: reuse the datagrams with a fresh processor per lap.
            if k.is_multiple_of(datagrams.len()) {
                p = MocapProcessor::new(&NatNetConfig::default(), Version::V4_1, 0, t0).unwrap();
            }
            p.on_datagram(black_box(&datagrams[k % datagrams.len()]), t0, &mut out);
            k += 1;
            out.len()
        })
    });
}

criterion_group!(benches, dynamixel, openvibe, natnet);
criterion_main!(benches);
