//! The streaming decoder's hot path allocates nothing: pushing EEG chunks through a trained model
//! (both classifiers, ICA cleaning, one or two front ends) and emitting labels into a reserved
//! Vec, counted by an instrumented global allocator. No test harness: no other thread allocates.
#![allow(clippy::unwrap_used, clippy::expect_used)]

use softbci_core::decode::{
    Cue, CueClass, DecodedWindow, DecoderConfig, IcaRemoval, PipelineChoice, StreamingDecoder,
    TrainingRecording, train,
};
use softbci_core::dsp::Band;
use softbci_core::rng::Rng;

#[path = "support/counting.rs"]
mod counting;

fn recording() -> TrainingRecording {
    let mut rng = Rng::seed_from_u64(11);
    let fs = 125.0;
    let labels = [
        CueClass::Rest,
        CueClass::Imagery,
        CueClass::Relax,
        CueClass::Clench,
    ];
    let n = (240.0 * fs) as usize;
    let mut samples = Vec::with_capacity(n);
    let mut cues = Vec::new();
    for i in 0..n {
        let t = i as f64 / fs;
        let k = i / 500;
        if i % 500 == 0 && i >= 500 && i + 1000 < n {
            cues.push(Cue {
                t_secs: t,
                label: labels[k % 4],
            });
        }
        let since = (i % 500) as f64 / fs;
        let erd = labels[k % 4] == CueClass::Imagery && (0.3..2.8).contains(&since);
        let emg = labels[k % 4] == CueClass::Clench && (0.2..2.8).contains(&since);
        let mu = (2.0 * std::f64::consts::PI * 11.0 * t).sin() * if erd { 3.0 } else { 8.0 };
        let mut f = [0.0; 3];
        for (c, v) in f.iter_mut().enumerate() {
            *v = rng.normal() * 3.0
                + mu * (1.0 - 0.2 * c as f64)
                + if emg { rng.normal() * 6.0 } else { 0.0 };
        }
        samples.push(f);
    }
    TrainingRecording {
        name: "alloc".into(),
        t0_secs: 0.0,
        samples,
        cues,
    }
}

fn main() {
    let rec = recording();
    let config = DecoderConfig {
        ica: softbci_core::decode::IcaConfig {
            removal: IcaRemoval::Components(vec![2]),
            ..Default::default()
        },
        pipeline: PipelineChoice::Paper,
        ..DecoderConfig::paper()
    };
    let (shared, _) = train(std::slice::from_ref(&rec), &config).unwrap();
    let mut jaw_cfg = config.clone();
    jaw_cfg.front_end.bands = vec![Band::new(20.0, 40.0)];
    let mut split = shared.clone();
    split.jaw = train(std::slice::from_ref(&rec), &jaw_cfg).unwrap().0.jaw;
    // The Riemannian pipeline: covariance rings, a 3×3 eigen-decomposition per band per label.
    let riemann_cfg = DecoderConfig {
        pipeline: PipelineChoice::Riemann,
        ica: softbci_core::decode::IcaConfig {
            enabled: false,
            ..Default::default()
        },
        ..DecoderConfig::paper()
    };
    let (riemann, _) = train(std::slice::from_ref(&rec), &riemann_cfg).unwrap();
    assert!(riemann.imagery.as_ref().unwrap().tangent.is_some());

    // The instrumentation itself must see an allocation, or a zero below would prove nothing.
    let probe = counting::region();
    let v: Vec<u8> = Vec::with_capacity(64);
    drop(v);
    assert!(
        probe.change().allocations >= 1,
        "allocator instrumentation is not active"
    );

    for (name, model) in [
        ("shared front end", &shared),
        ("two front ends", &split),
        ("riemann", &riemann),
    ] {
        let mut dec = StreamingDecoder::new(model).unwrap();
        // Two front ends with different warm-ups may emit at different samples: room for both.
        let mut out: Vec<DecodedWindow> = Vec::with_capacity(2 * (rec.samples.len() / 7 + 64));
        let region = counting::region();
        for (k, chunk) in rec.samples.chunks(32).enumerate() {
            dec.push(k as f64 * 32.0 / 125.0, chunk, &mut out).unwrap();
        }
        // A gap and a rejected NaN chunk on the way do not allocate either.
        let mut bad = [[0.0; 3]; 4];
        bad[2][1] = f64::NAN;
        assert!(dec.push(5e6, &bad, &mut out).is_err());
        dec.push(5e6, &rec.samples[..400], &mut out).unwrap();
        let stats = region.change();
        assert!(out.len() > 4000, "{name}: only {} labels", out.len());
        assert!(out.iter().all(|w| w.imagery.is_some() || w.jaw.is_some()));
        assert_eq!(
            (stats.allocations, stats.reallocations),
            (0, 0),
            "{name}: the decoder's hot path allocated"
        );
        println!(
            "decode_no_alloc {name}: {} labels, 0 allocations",
            out.len()
        );
    }
}
