//! Decoder cost: per label (one 7-sample hop through the front end and both classifiers) and a
//! whole recording replayed through the streaming decoder.
//!
//! Targets (issue 4): < 10 µs per label with both classifiers; replay ≥ 10⁴× real time
//! (125 s of EEG in < 12.5 ms). Run: `cargo bench -p softbci-core --bench decode`.

use std::hint::black_box;

use criterion::{Criterion, Throughput, criterion_group, criterion_main};
use softbci_core::decode::{
    Cue, CueClass, DecodedWindow, DecoderConfig, PipelineChoice, StreamingDecoder, TrainedDecoder,
    TrainingRecording, train,
};
use softbci_core::dsp::{Band, FeatureExtractor, Frame, FrontEndConfig};
use softbci_core::rng::Rng;

const FS: f64 = 125.0;

/// 3-derivation synthetic EEG with imagery ERD and jaw EMG after alternating cues.
fn recording(seed: u64, secs: f64) -> TrainingRecording {
    let mut rng = Rng::seed_from_u64(seed);
    let n = (secs * FS) as usize;
    let labels = [
        CueClass::Rest,
        CueClass::Imagery,
        CueClass::Relax,
        CueClass::Clench,
    ];
    let mut cues = Vec::new();
    let mut samples = Vec::with_capacity(n);
    let mut brown = [0.0f64; 3];
    for i in 0..n {
        let t = i as f64 / FS;
        let k = (t / 4.0) as usize;
        let since = t - 4.0 * k as f64;
        let label = labels[k % 4];
        if since == 0.0 && t > 1.0 && t + 4.0 < secs {
            cues.push(Cue { t_secs: t, label });
        }
        let erd = label == CueClass::Imagery && (0.3..2.8).contains(&since);
        let emg = label == CueClass::Clench && (0.2..2.8).contains(&since);
        let mu = (2.0 * std::f64::consts::PI * 11.0 * t).sin() * 8.0;
        let mut f = [0.0; 3];
        for c in 0..3 {
            brown[c] = 0.98 * brown[c] + rng.normal() * 2.0;
            f[c] =
                brown[c] + rng.normal() * 2.0 + if erd && c == 0 { 0.4 } else { 1.0 } * mu + 40.0;
            if emg {
                f[c] += rng.normal() * 6.0;
            }
        }
        samples.push(f);
    }
    TrainingRecording {
        name: format!("bench-{seed}"),
        t0_secs: 0.0,
        samples,
        cues,
    }
}

fn model(config: &DecoderConfig) -> TrainedDecoder {
    train(&[recording(1, 400.0)], config)
        .expect("training the benchmark model")
        .0
}

fn bench(c: &mut Criterion) {
    let mut config = DecoderConfig::paper();
    config.pipeline = PipelineChoice::Paper;
    let shared = model(&config);
    let mut shrink_cfg = config.clone();
    shrink_cfg.pipeline = PipelineChoice::Shrinkage;
    let shrinkage = model(&shrink_cfg);
    let mut riemann_cfg = config.clone();
    riemann_cfg.pipeline = PipelineChoice::Riemann;
    riemann_cfg.ica.enabled = false;
    let riemann = model(&riemann_cfg);
    // Jaw on another front end (different bands): the worst case, two front ends.
    let mut jaw_cfg = config.clone();
    jaw_cfg.front_end.bands = vec![Band::new(20.0, 40.0), Band::new(40.0, 55.0)];
    let mut split = shared.clone();
    split.jaw = model(&jaw_cfg).jaw;
    let eeg = recording(2, 125.0);

    let mut g = c.benchmark_group("decode");
    for (name, m) in [
        ("label_both_classifiers_shared_front_end", &shared),
        ("label_both_classifiers_two_front_ends", &split),
        ("label_both_classifiers_shrinkage_7_bands", &shrinkage),
        ("label_both_classifiers_riemann_4_bands", &riemann),
    ] {
        let mut dec = StreamingDecoder::new(m).expect("decoder");
        let mut t = 0.0;
        // Past the warm-up, so every 7-sample push yields exactly one label.
        let warm = dec.warmup_samples();
        dec.push_with(t, &eeg.samples[..warm - 1], |_| {})
            .expect("warm-up");
        t += (warm - 1) as f64 / FS;
        let mut i = warm - 1;
        g.throughput(Throughput::Elements(1));
        g.bench_function(name, |b| {
            b.iter(|| {
                if i + 7 > eeg.samples.len() {
                    i = warm - 1;
                    dec.restart_windows();
                    dec.push_with(t, &eeg.samples[..warm - 1], |_| {})
                        .expect("rewarm");
                    t += 100.0;
                }
                let mut got = None;
                dec.push_with(t, &eeg.samples[i..i + 7], |w: DecodedWindow| got = Some(w))
                    .expect("push");
                t += 7.0 / FS;
                i += 7;
                black_box(got)
            });
        });
    }
    // 125 s of EEG in 32-sample blocks (the OpenViBE acquisition default) through a fresh decoder.
    g.throughput(Throughput::Elements(eeg.samples.len() as u64));
    for (name, m) in [
        ("replay_125s_both_classifiers", &shared),
        ("replay_125s_both_classifiers_riemann", &riemann),
    ] {
        g.bench_function(name, |b| {
            let mut out = Vec::with_capacity(4096);
            b.iter(|| {
                let mut dec = StreamingDecoder::new(m).expect("decoder");
                out.clear();
                for (k, chunk) in eeg.samples.chunks(32).enumerate() {
                    dec.push(k as f64 * 32.0 / FS, chunk, &mut out)
                        .expect("push");
                }
                black_box(out.len())
            });
        });
    }
    let mut fx = FeatureExtractor::new(&FrontEndConfig::default(), None).expect("front end");
    let mut k = 0usize;
    g.throughput(Throughput::Elements(1));
    g.bench_function("front_end_per_sample", |b| {
        b.iter(|| {
            let f: &Frame = &eeg.samples[k % eeg.samples.len()];
            fx.push(black_box(f));
            k += 1;
        });
    });
    let lda = shared.imagery.as_ref().expect("imagery").lda.clone();
    let x = [1.0, 2.0, 3.0, 1.5, 2.5, 0.5];
    g.bench_function("lda_predict", |b| {
        b.iter(|| black_box(lda.predict(black_box(&x))))
    });
    g.finish();
}

criterion_group!(benches, bench);
criterion_main!(benches);
