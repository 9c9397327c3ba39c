//! The decoding pipeline end to end on synthetic EEG with a known effect: training, both CV
//! reports, ERD/ERS, the streaming decoder (chunking independence, consistency with training,
//! gaps, bad input) and the versioned model JSON.
//!
//! One module per idea (`training`, `streaming`, `pipelines`); the synthetic EEG and the
//! streaming helpers they share are here.
#![allow(clippy::unwrap_used, clippy::expect_used)]

#[path = "decode_pipeline/pipelines.rs"]
mod pipelines;
#[path = "decode_pipeline/streaming.rs"]
mod streaming;
#[path = "decode_pipeline/training.rs"]
mod training;

use softbci_core::decode::{
    Cue, CueClass, DecodedWindow, DecoderConfig, PipelineChoice, StreamingDecoder, TrainedDecoder,
    TrainingRecording, train,
};
use softbci_core::dsp::FeatureExtractor;
use softbci_core::rng::Rng;

const FS: f64 = 125.0;

/// Synthetic 3-derivation EEG: pink-ish noise plus an 11 Hz rhythm that imagery trials suppress
/// (ERD, ×0.4 on derivation 0, ×0.7 on 2) from 0.3 s to 2.8 s after the cue, and 25–40 Hz EMG
/// bursts during jaw clenches. Cues every 4 s.
fn synthetic(seed: u64, labels: &[CueClass]) -> TrainingRecording {
    let mut rng = Rng::seed_from_u64(seed);
    let cue_every = (4.0 * FS) as usize;
    let lead = (3.0 * FS) as usize;
    let n = lead + cue_every * labels.len() + (3.0 * FS) as usize;
    let mut brown = [0.0f64; 3];
    let mut samples = Vec::with_capacity(n);
    let cue_at = |k: usize| lead + k * cue_every;
    for i in 0..n {
        let t = i as f64 / FS;
        // Which cue (if any) is active and how long ago it started.
        let k = if i >= lead {
            (i - lead) / cue_every
        } else {
            usize::MAX
        };
        let since = if k < labels.len() {
            (i - cue_at(k)) as f64 / FS
        } else {
            -1.0
        };
        let label = labels.get(k).copied();
        let erd = label == Some(CueClass::Imagery) && (0.3..2.8).contains(&since);
        let emg = label == Some(CueClass::Clench) && (0.2..2.8).contains(&since);
        let mu = (2.0 * std::f64::consts::PI * 11.0 * t).sin() * 8.0;
        let gain = if erd {
            [0.4, 1.0, 0.7]
        } else {
            [1.0, 1.0, 1.0]
        };
        let mut frame = [0.0; 3];
        for c in 0..3 {
            brown[c] = 0.98 * brown[c] + rng.normal() * 2.0;
            let mut v = brown[c] + rng.normal() * 2.0 + gain[c] * mu * (1.0 - 0.2 * c as f64);
            if emg {
                v += (2.0 * std::f64::consts::PI * (27.0 + 3.0 * c as f64) * t).sin() * 6.0
                    + rng.normal() * 4.0;
            }
            frame[c] = v + 50.0; // DC offset, as real amplifiers have
        }
        samples.push(frame);
    }
    TrainingRecording {
        name: format!("synthetic-{seed}"),
        t0_secs: 100.0,
        cues: labels
            .iter()
            .enumerate()
            .map(|(k, &label)| Cue {
                t_secs: 100.0 + cue_at(k) as f64 / FS,
                label,
            })
            .collect(),
        samples,
    }
}

fn alternating(n: usize, a: CueClass, b: CueClass) -> Vec<CueClass> {
    (0..n).map(|k| if k % 2 == 0 { a } else { b }).collect()
}

/// The paper pipeline (these tests check its features bit for bit; the Riemannian and
/// automatic pipelines have their own tests at the end).
fn imagery_config() -> DecoderConfig {
    DecoderConfig {
        pipeline: PipelineChoice::Paper,
        ..DecoderConfig::paper()
    }
}

/// Streams `rec` through `model` and pairs every training window that ends on the stream's
/// label grid with the label emitted there: `(window end, label, training features)`.
fn on_stream_grid<'a>(
    model: &TrainedDecoder,
    rec: &TrainingRecording,
    trials: &'a [softbci_core::decode::TrialFeatures],
    front_end: &softbci_core::dsp::FrontEndConfig,
) -> Vec<(usize, DecodedWindow, &'a [f64])> {
    let mut dec = StreamingDecoder::new(model).unwrap();
    let mut out = Vec::new();
    dec.push(rec.t0_secs, &rec.samples, &mut out).unwrap();
    let fx = FeatureExtractor::new(front_end, None).unwrap();
    let (warm, hop) = (fx.warmup_samples(), fx.hop_samples());
    let mut pairs = Vec::new();
    for t in trials {
        for (end, feats) in t.window_ends.iter().zip(&t.windows) {
            if *end >= warm && (end - warm) % hop == 0 {
                pairs.push((*end, out[(end - warm) / hop], feats.as_slice()));
            }
        }
    }
    pairs
}

fn decode_chunked(
    model: &TrainedDecoder,
    rec: &TrainingRecording,
    cuts: &[usize],
) -> Vec<DecodedWindow> {
    let mut dec = StreamingDecoder::new(model).unwrap();
    let mut out = Vec::new();
    let mut start = 0;
    let mut bounds: Vec<usize> = cuts.iter().map(|c| c % rec.samples.len()).collect();
    bounds.push(rec.samples.len());
    bounds.sort_unstable();
    for end in bounds {
        if end <= start {
            continue;
        }
        let t = rec.t0_secs + start as f64 / FS;
        dec.push(t, &rec.samples[start..end], &mut out).unwrap();
        start = end;
    }
    out
}

fn bits(w: &[DecodedWindow]) -> Vec<(u64, u64, bool)> {
    w.iter()
        .map(|w| {
            let o = w.imagery.unwrap();
            (
                w.t_last_sample_secs.to_bits(),
                o.probability.to_bits(),
                o.label.is_positive(),
            )
        })
        .collect()
}

static FIXTURE: std::sync::LazyLock<(TrainedDecoder, TrainingRecording)> =
    std::sync::LazyLock::new(|| {
        let rec = synthetic(4, &alternating(10, CueClass::Rest, CueClass::Imagery));
        let (model, _) = train(std::slice::from_ref(&rec), &imagery_config()).unwrap();
        (model, rec)
    });
