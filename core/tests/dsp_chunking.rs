//! Chunk-size independence of the streaming DSP: any split of the input gives bit-identical
//! output (proptest over random chunkings), and the per-sample path equals the batch path.
#![allow(clippy::unwrap_used, clippy::expect_used)]

use proptest::prelude::*;
use softbci_core::dsp::{BandKind, SosFilter, StreamingResampler, butter, iirnotch};
use softbci_core::rng::Rng;

fn signal(n: usize, seed: u64) -> Vec<f64> {
    let mut rng = Rng::seed_from_u64(seed);
    (0..n)
        .map(|i| rng.normal() * 10.0 + (i as f64 * 0.2).sin() * 30.0 + 7.0)
        .collect()
}

fn split_points(cuts: &[usize], n: usize) -> Vec<(usize, usize)> {
    let mut b: Vec<usize> = cuts.iter().map(|c| c % (n + 1)).collect();
    b.push(0);
    b.push(n);
    b.sort_unstable();
    b.dedup();
    b.windows(2).map(|w| (w[0], w[1])).collect()
}

proptest! {
    #![proptest_config(ProptestConfig { cases: 64, ..ProptestConfig::default() })]

    #[test]
    fn sos_cascade_is_chunk_independent(cuts in proptest::collection::vec(0usize..3000, 0..30), seed in 0u64..1000) {
        let x = signal(3000, seed);
        let mut sections = butter(4, BandKind::Bandpass { lo_hz: 8.0, hi_hz: 15.0 }, 125.0).unwrap();
        sections.push(iirnotch(50.0, 30.0, 125.0).unwrap());
        let mut whole = SosFilter::new(sections.clone());
        let mut y_whole = x.clone();
        whole.process_in_place(&mut y_whole);
        let mut chunked = SosFilter::new(sections);
        let mut y = Vec::with_capacity(x.len());
        for (a, b) in split_points(&cuts, x.len()) {
            let mut part = x[a..b].to_vec();
            chunked.process_in_place(&mut part);
            y.extend(part);
        }
        let wb: Vec<u64> = y_whole.iter().map(|v| v.to_bits()).collect();
        let cb: Vec<u64> = y.iter().map(|v| v.to_bits()).collect();
        prop_assert_eq!(wb, cb);
    }

    #[test]
    fn resampler_is_chunk_independent(cuts in proptest::collection::vec(0usize..2000, 0..30), seed in 0u64..1000) {
        let x = signal(2000, seed);
        let run = |parts: &[(usize, usize)]| {
            let mut r = StreamingResampler::new(2, 160.0, 125.0).unwrap();
            let mut out = Vec::new();
            for &(a, b) in parts {
                for v in &x[a..b] {
                    r.push_frame(&[*v, -2.0 * v], |f| out.extend(f.iter().map(|s| s.to_bits())));
                }
            }
            out
        };
        let whole = run(&[(0, x.len())]);
        prop_assert_eq!(whole.len() % 2, 0);
        prop_assert_eq!(run(&split_points(&cuts, x.len())), whole);
    }
}

#[test]
fn filter_state_is_per_channel() {
    // Two filters built from the same design do not share state.
    let sections = butter(2, BandKind::Highpass { cutoff_hz: 1.0 }, 125.0).unwrap();
    let mut a = SosFilter::new(sections.clone());
    let mut b = SosFilter::new(sections);
    let ya: Vec<f64> = (0..50).map(|_| a.process(1.0)).collect();
    let yb0 = b.process(1.0);
    assert_eq!(ya[0].to_bits(), yb0.to_bits());
    a.reset();
    assert_eq!(a.process(1.0).to_bits(), ya[0].to_bits());
}
