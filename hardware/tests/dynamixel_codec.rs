//! Property tests for the protocol-2.0 codec: stuffing round trips, encode/scan round trips,
//! robustness to arbitrary bytes and detection of corruption.
#![allow(clippy::unwrap_used, clippy::expect_used)]

use proptest::prelude::*;
use proptest::test_runner::{Config, RngSeed};
use softbci_hardware::dynamixel::codec::{
    Instruction, RawPacket, Scan, scan, stuff_into, unstuff_into,
};

fn config() -> Config {
    Config {
        cases: 512,
        rng_seed: RngSeed::Fixed(0x5eed_d7a1),
        ..Config::default()
    }
}

/// Bytes biased towards the header pattern so stuffing is exercised often.
fn tricky_bytes(max: usize) -> impl Strategy<Value = Vec<u8>> {
    prop::collection::vec(
        prop_oneof![Just(0xFFu8), Just(0xFD), Just(0x00), any::<u8>()],
        0..max,
    )
}

fn packet() -> impl Strategy<Value = RawPacket> {
    (any::<u8>(), any::<u8>(), tricky_bytes(200)).prop_map(|(id, instruction, params)| RawPacket {
        id,
        instruction,
        params,
    })
}

proptest! {
    #![proptest_config(config())]

    #[test]
    fn unstuffing_inverts_stuffing(data in tricky_bytes(300)) {
        let mut stuffed = Vec::new();
        stuff_into(&data, &mut stuffed);
        // A stuffed body never contains a header.
        prop_assert!(!stuffed.windows(4).any(|w| w == [0xFF, 0xFF, 0xFD, 0x00]));
        let mut back = Vec::new();
        unstuff_into(&stuffed, &mut back);
        prop_assert_eq!(back, data);
    }

    #[test]
    fn every_packet_survives_encode_then_scan(p in packet(), garbage in prop::collection::vec(any::<u8>(), 0..20)) {
        let wire = p.encode().unwrap();
        // Garbage before the packet that ends without a header prefix is skipped.
        let mut buf = garbage.clone();
        buf.extend_from_slice(&wire);
        let mut rest: &[u8] = &buf;
        let found = loop {
            match scan(rest) {
                Scan::Packet { packet, consumed } => {
                    if packet == p && consumed == rest.len() { break true; }
                    rest = &rest[consumed..];
                }
                Scan::Invalid { consumed, .. } => rest = &rest[consumed..],
                Scan::NeedMore { discard } => {
                    if discard == 0 { break false; }
                    rest = &rest[discard..];
                }
            }
        };
        prop_assert!(found);
    }

    #[test]
    fn scan_never_panics_and_always_makes_progress(bytes in prop::collection::vec(any::<u8>(), 0..400)) {
        let mut rest: &[u8] = &bytes;
        let mut steps = 0;
        loop {
            steps += 1;
            prop_assert!(steps <= bytes.len() + 2);
            match scan(rest) {
                Scan::Packet { consumed, .. } | Scan::Invalid { consumed, .. } => {
                    prop_assert!(consumed >= 1 && consumed <= rest.len());
                    rest = &rest[consumed..];
                }
                Scan::NeedMore { discard } => {
                    prop_assert!(discard <= rest.len());
                    break;
                }
            }
        }
    }

    #[test]
    fn a_single_corrupted_byte_is_never_accepted_as_the_same_packet(
        p in packet(), index in any::<prop::sample::Index>(), flip in 1u8..=255
    ) {
        let mut wire = p.encode().unwrap();
        let i = index.index(wire.len());
        wire[i] ^= flip;
        match scan(&wire) {
            // CRC-16 detects every error burst up to 16 bits; a corrupted length field moves the
            // CRC, which then matches only by chance (2⁻¹⁶; the seed is fixed).
            Scan::Packet { packet, .. } => prop_assert!(false, "corrupted byte {} accepted: {:?}", i, packet),
            Scan::Invalid { .. } | Scan::NeedMore { .. } => {}
        }
    }

    #[test]
    fn instructions_round_trip(address in any::<u16>(), ids in prop::collection::vec(any::<u8>(), 1..8), value in any::<i32>()) {
        let entries: Vec<(u8, Vec<u8>)> = ids.iter().map(|&id| (id, value.to_le_bytes().to_vec())).collect();
        for ins in [
            Instruction::Ping,
            Instruction::Read { address, length: 4 },
            Instruction::Write { address, data: value.to_le_bytes().to_vec() },
            Instruction::SyncRead { address, length: 4, ids: ids.clone() },
            Instruction::SyncWrite { address, length: 4, entries: entries.clone() },
        ] {
            let Scan::Packet { packet, .. } = scan(&ins.to_raw(0xFE).encode().unwrap()) else {
                return Err(TestCaseError::fail("no packet"));
            };
            prop_assert_eq!(Instruction::from_raw(&packet).unwrap(), ins);
        }
    }
}
