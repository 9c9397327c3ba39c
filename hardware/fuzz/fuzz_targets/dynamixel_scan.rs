//! Dynamixel protocol 2.0: scanning arbitrary bytes never panics, always makes progress, and
//! every packet it accepts re-encodes to bytes that scan back to the same packet.
#![no_main]

use libfuzzer_sys::fuzz_target;
use softbci_hardware::dynamixel::codec::{Instruction, Scan, StatusPacket, scan};

fuzz_target!(|data: &[u8]| {
    let mut rest = data;
    loop {
        match scan(rest) {
            Scan::NeedMore { discard } => {
                assert!(discard <= rest.len());
                break;
            }
            Scan::Invalid { consumed, .. } => {
                assert!(consumed >= 1 && consumed <= rest.len());
                rest = &rest[consumed..];
            }
            Scan::Packet { packet, consumed } => {
                assert!(consumed >= 10 && consumed <= rest.len());
                rest = &rest[consumed..];
                let _ = Instruction::from_raw(&packet);
                let _ = StatusPacket::try_from(packet.clone());
                if let Ok(wire) = packet.encode() {
                    match scan(&wire) {
                        Scan::Packet {
                            packet: again,
                            consumed,
                        } => {
                            assert_eq!(again, packet);
                            assert_eq!(consumed, wire.len());
                        }
                        other => panic!("re-encoded packet did not scan: {other:?}"),
                    }
                }
            }
        }
    }
});
