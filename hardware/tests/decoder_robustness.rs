//! Stable-toolchain counterparts of the `hardware/fuzz` targets: the OpenViBE stream decoder and
//! the NatNet decoding path never panic on arbitrary or mutated bytes, and their outputs keep
//! their invariants. (The Dynamixel codec has its own properties in `dynamixel_codec.rs`.)
#![allow(clippy::unwrap_used, clippy::expect_used)]

use std::time::{Duration, Instant};

use natnet::{PlannedBody, SyntheticServer, Version};
use proptest::prelude::*;
use proptest::test_runner::{Config, RngSeed};
use softbci_hardware::mocap::{MocapEvent, MocapProcessor, NatNetConfig};
use softbci_hardware::openvibe::{Endianness, StreamDecoder, encode_header, encode_stimulation};

fn config() -> Config {
    Config {
        cases: 400,
        rng_seed: RngSeed::Fixed(0x0b5e_55ed),
        ..Config::default()
    }
}

fn valid_datagram(frame: i32, t: f64, x: f32) -> Vec<u8> {
    SyntheticServer::new(Version::V4_1, 1_000_000)
        .datagram(
            frame,
            t,
            &[
                PlannedBody::tracked(3, [0.0, 1.0, 0.0], [0.0, 0.0, 0.0, 1.0]),
                PlannedBody::tracked(4, [x, 0.9, 0.0], [0.0, 0.0, 0.0, 1.0]),
            ],
        )
        .unwrap()
}

fn check_mocap(datagrams: &[Vec<u8>]) -> Result<usize, TestCaseError> {
    let t0 = Instant::now();
    let mut p =
        MocapProcessor::new(&NatNetConfig::default(), Version::V4_1, 1_000_000, t0).unwrap();
    let mut out = Vec::new();
    for (k, dg) in datagrams.iter().enumerate() {
        p.on_datagram(dg, t0 + Duration::from_millis(k as u64), &mut out);
    }
    let mut samples = 0;
    for e in out {
        if let MocapEvent::Sample(s) = e {
            samples += 1;
            prop_assert!(s.t_secs.is_finite());
            prop_assert!(s.pose_in_base.iter().all(|v| v.is_finite()));
            if let Some(v) = s.velocity_in_base {
                prop_assert!(v.iter().all(|x| x.is_finite()));
            }
        }
    }
    Ok(samples)
}

proptest! {
    #![proptest_config(config())]

    #[test]
    fn openvibe_decoder_is_split_invariant_and_never_panics(
        bytes in prop::collection::vec(any::<u8>(), 0..300), split in 1usize..40
    ) {
        let mut whole = StreamDecoder::new();
        let mut a = Vec::new();
        let ra = whole.push(&bytes, &mut a);
        let mut pieces = StreamDecoder::new();
        let mut b = Vec::new();
        let mut rb = Ok(());
        for chunk in bytes.chunks(split) {
            rb = pieces.push(chunk, &mut b);
            if rb.is_err() { break; }
        }
        prop_assert_eq!(ra.is_ok(), rb.is_ok());
        prop_assert_eq!(a, b);
    }

    #[test]
    fn openvibe_valid_streams_decode_exactly(codes in prop::collection::vec(any::<u64>(), 0..50), big in any::<bool>(), split in 1usize..20) {
        let e = if big { Endianness::Big } else { Endianness::Little };
        let mut wire = encode_header(e).to_vec();
        for c in &codes { wire.extend_from_slice(&encode_stimulation(*c, e)); }
        let mut d = StreamDecoder::new();
        let mut out = Vec::new();
        for chunk in wire.chunks(split) { d.push(chunk, &mut out).unwrap(); }
        prop_assert_eq!(out, codes);
    }

    #[test]
    fn natnet_path_survives_random_datagrams(dgs in prop::collection::vec(prop::collection::vec(any::<u8>(), 0..200), 0..10)) {
        check_mocap(&dgs)?;
    }

    #[test]
    fn natnet_path_survives_mutated_frames(
        mutations in prop::collection::vec((any::<prop::sample::Index>(), any::<u8>()), 1..6),
        truncate in any::<prop::sample::Index>(),
    ) {
        let mut dgs: Vec<Vec<u8>> = (0..25).map(|k| valid_datagram(k, 1.0 + f64::from(k) * 0.005, 0.01 * k as f32)).collect();
        let clean = check_mocap(&dgs)?;
        prop_assert_eq!(clean, 25);
        for (i, (at, byte)) in mutations.iter().enumerate() {
            let dg = &mut dgs[(i * 7) % 25];
            let j = at.index(dg.len());
            dg[j] = *byte;
        }
        let last = dgs.len() - 1;
        let keep = truncate.index(dgs[last].len());
        dgs[last].truncate(keep);
        check_mocap(&dgs)?;
    }
}
