use super::*;

#[test]
fn header_and_frames_decode_in_both_byte_orders_across_any_split() {
    for e in [Endianness::Little, Endianness::Big] {
        let mut wire = encode_header(e).to_vec();
        for code in [codes::GDF_WAKE, codes::GDF_UP, 0x0102_0304_0506_0708] {
            wire.extend_from_slice(&encode_stimulation(code, e));
        }
        for split in [1, 3, 7, 8, 31, 32, 33, 100] {
            let mut d = StreamDecoder::new();
            let mut out = Vec::new();
            for chunk in wire.chunks(split) {
                d.push(chunk, &mut out).unwrap();
            }
            assert_eq!(
                out,
                [codes::GDF_WAKE, codes::GDF_UP, 0x0102_0304_0506_0708],
                "{e:?} split {split}"
            );
            assert_eq!(d.header().unwrap().endianness, e);
        }
    }
}

#[test]
fn bad_headers_are_refused_with_a_reason() {
    let mut h = encode_header(Endianness::Little);
    h[3] = 2;
    assert_eq!(parse_header(&h), Err(OpenVibeError::Version(2)));
    let mut h = encode_header(Endianness::Little);
    h[7] = 0;
    assert_eq!(parse_header(&h), Err(OpenVibeError::Endianness(0)));
    let mut h = encode_header(Endianness::Little);
    h[8] = 128;
    assert!(matches!(
        parse_header(&h),
        Err(OpenVibeError::NotStimulations {
            sampling_hz: 128,
            ..
        })
    ));
}

#[test]
fn low_byte_semantics_match_the_original() {
    assert_eq!(jaw_clench(codes::GDF_UP), Some(true));
    assert_eq!(jaw_clench(codes::GDF_WAKE), Some(false));
    assert_eq!(jaw_clench(0), None);
    assert_eq!(imagery_sign(codes::LABEL_01), Some(-1));
    assert_eq!(imagery_sign(codes::GDF_RIGHT), Some(1));
    assert_eq!(imagery_sign(codes::GDF_UP), None);
}

fn t0() -> Instant {
    Instant::now()
}

#[test]
fn frames_pair_one_to_one_whichever_classifier_comes_first() {
    let mut p = Pairer::new(Duration::from_millis(500), 8);
    let mut out = Vec::new();
    let t = t0();
    p.push(Classifier::Jaw, 16, t, &mut out);
    p.push(Classifier::Jaw, 12, t, &mut out);
    assert!(out.is_empty());
    p.push(Classifier::Imagery, 1, t, &mut out);
    p.push(Classifier::Imagery, 2, t, &mut out);
    p.push(Classifier::Imagery, 1, t, &mut out);
    p.push(Classifier::Jaw, 16, t, &mut out);
    let pairs: Vec<(u64, u64)> = out
        .iter()
        .map(|e| match e {
            OpenVibeEvent::Pair(lp) => (lp.jaw.code, lp.imagery.code),
            other => panic!("{other:?}"),
        })
        .collect();
    assert_eq!(pairs, [(16, 1), (12, 2), (16, 1)]);
    assert_eq!(p.waiting(), [0, 0]);
}

#[test]
fn a_late_partner_expires_both_frames_alone_without_shifting_the_pairing() {
    let mut p = Pairer::new(Duration::from_millis(100), 8);
    let mut out = Vec::new();
    let t = t0();
    p.push(Classifier::Jaw, 16, t, &mut out);
    p.expire(t + Duration::from_millis(150), &mut out);
    assert!(matches!(
        out.as_slice(),
        [OpenVibeEvent::Unpaired(UnpairedLabel {
            classifier: Classifier::Jaw,
            reason: UnpairedReason::PartnerLate,
            ..
        })]
    ));
    out.clear();
    // The imagery frame of that window arrives late: alone too, then pairing continues.
    p.push(Classifier::Imagery, 1, t, &mut out);
    p.push(Classifier::Jaw, 12, t, &mut out);
    p.push(Classifier::Imagery, 2, t, &mut out);
    assert!(matches!(
        out[0],
        OpenVibeEvent::Unpaired(UnpairedLabel {
            reason: UnpairedReason::PartnerExpired,
            ..
        })
    ));
    assert!(matches!(
        out[1],
        OpenVibeEvent::Pair(LabelPair {
            jaw: Stimulation {
                code: 12,
                seq: 1,
                ..
            },
            imagery: Stimulation {
                code: 2,
                seq: 1,
                ..
            }
        })
    ));
    assert_eq!(out.len(), 2);
}

#[test]
fn overflow_and_resync_deliver_waiting_frames() {
    let mut p = Pairer::new(Duration::from_secs(10), 2);
    let mut out = Vec::new();
    let t = t0();
    for code in [1, 2, 3] {
        p.push(Classifier::Imagery, code, t, &mut out);
    }
    assert!(matches!(
        out.as_slice(),
        [OpenVibeEvent::Unpaired(UnpairedLabel {
            reason: UnpairedReason::Overflow,
            stimulation: Stimulation { code: 1, .. },
            ..
        })]
    ));
    out.clear();
    p.resync(&mut out);
    assert_eq!(out.len(), 2);
    out.clear();
    p.push(Classifier::Jaw, 16, t, &mut out);
    p.push(Classifier::Imagery, 2, t, &mut out);
    assert!(matches!(out.as_slice(), [OpenVibeEvent::Pair(_)]));
}
