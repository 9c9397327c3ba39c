//! The streaming decoder: the training windows again, any chunking bit for bit, one label per hop,
//! gaps and bad input.

use proptest::prelude::*;
use softbci_core::decode::{
    CueClass, DecodeError, DecoderConfig, IcaRemoval, StreamingDecoder, train, trial_features,
};

use super::{
    FIXTURE, FS, alternating, bits, decode_chunked, imagery_config, on_stream_grid, synthetic,
};

#[test]
fn streaming_matches_the_training_windows() {
    // With cues every 500 samples, the windows of one trial in seven end exactly where the
    // stream emits (trial 6 here); those must agree to the bit.
    let rec = synthetic(3, &alternating(12, CueClass::Rest, CueClass::Imagery));
    let config = DecoderConfig {
        ica: softbci_core::decode::IcaConfig {
            removal: IcaRemoval::Components(vec![1]),
            ..Default::default()
        },
        ..imagery_config()
    };
    let (model, _) = train(std::slice::from_ref(&rec), &config).unwrap();
    let clf = model.imagery.as_ref().unwrap();
    let cleaning = clf.ica.as_ref().map(|i| i.cleaning_matrix());
    let trials = trial_features(&rec, &config, cleaning).unwrap();
    let pairs = on_stream_grid(&model, &rec, &trials, &config.front_end);
    for (end, w, feats) in &pairs {
        let want_t = rec.t0_secs + (*end - 1) as f64 / FS;
        assert!((w.t_last_sample_secs - want_t).abs() < 1e-9);
        let p = w.imagery.unwrap().probability;
        assert_eq!(
            p.to_bits(),
            clf.lda.probability(feats).to_bits(),
            "window ending {end}"
        );
    }
    assert!(
        pairs.len() >= 9,
        "only {} windows fell on the stream's grid",
        pairs.len()
    );
}

proptest! {
    #![proptest_config(ProptestConfig { cases: 24, ..ProptestConfig::default() })]

    #[test]
    fn any_chunking_gives_bit_identical_labels(cuts in proptest::collection::vec(0usize..8000, 0..40)) {
        let (model, rec) = &*FIXTURE;
        let whole = decode_chunked(model, rec, &[]);
        let chunked = decode_chunked(model, rec, &cuts);
        prop_assert_eq!(bits(&whole), bits(&chunked));
    }
}

#[test]
fn one_label_per_hop_after_warmup() {
    let (model, rec) = &*FIXTURE;
    let out = decode_chunked(model, rec, &[]);
    let dec = StreamingDecoder::new(model).unwrap();
    let warm = dec.warmup_samples();
    assert_eq!(out.len(), (rec.samples.len() - warm) / 7 + 1);
    for pair in out.windows(2) {
        let dt = pair[1].t_last_sample_secs - pair[0].t_last_sample_secs;
        assert!((dt - 7.0 / FS).abs() < 1e-9, "{dt}");
    }
    assert!((out[0].t_last_sample_secs - (rec.t0_secs + (warm - 1) as f64 / FS)).abs() < 1e-9);
}

#[test]
fn a_gap_restarts_the_windows() {
    let (model, rec) = &*FIXTURE;
    let mut dec = StreamingDecoder::new(model).unwrap();
    let warm = dec.warmup_samples();
    let mut out = Vec::new();
    dec.push(rec.t0_secs, &rec.samples[..1000], &mut out)
        .unwrap();
    let before = out.len();
    // The next chunk claims to start 2 s later than the sample clock says.
    let t_gap = rec.t0_secs + 1000.0 / FS + 2.0;
    dec.push(t_gap, &rec.samples[1000..1000 + warm - 1], &mut out)
        .unwrap();
    assert_eq!(
        out.len(),
        before,
        "no label until a full window after the gap"
    );
    dec.push(
        t_gap + (warm - 1) as f64 / FS,
        &rec.samples[1000 + warm - 1..1000 + warm],
        &mut out,
    )
    .unwrap();
    assert_eq!(out.len(), before + 1);
    assert!((out[before].t_last_sample_secs - (t_gap + (warm - 1) as f64 / FS)).abs() < 1e-9);
}

#[test]
fn a_nan_chunk_is_rejected_and_changes_nothing() {
    let (model, rec) = &*FIXTURE;
    let clean = decode_chunked(model, rec, &[500]);
    let mut dec = StreamingDecoder::new(model).unwrap();
    let mut out = Vec::new();
    dec.push(rec.t0_secs, &rec.samples[..500], &mut out)
        .unwrap();
    let mut bad = rec.samples[500..600].to_vec();
    bad[17][2] = f64::NAN;
    let err = dec.push(rec.t0_secs + 4.0, &bad, &mut out).unwrap_err();
    assert!(
        matches!(
            err,
            DecodeError::NonFinite {
                sample: 17,
                channel: 2,
                ..
            }
        ),
        "{err}"
    );
    assert!(err.to_string().contains("sample 17"));
    assert!(
        dec.push(f64::NAN, &rec.samples[500..501], &mut out)
            .is_err()
    );
    dec.push(rec.t0_secs + 4.0, &rec.samples[500..], &mut out)
        .unwrap();
    assert_eq!(bits(&out), bits(&clean));
}
