use super::*;

const FS: f64 = 125.0;

/// A recording of alternating rest (2 Hz sine) and imagery (3 Hz sine) epochs of 4 s, each
/// with its own phase and DC offset, `n` of each; clench epochs (5 Hz) if `clench`.
fn recording(n: usize, clench: bool) -> PlayRecording {
    let mut samples = Vec::new();
    let mut epochs = Vec::new();
    let classes: &[(Intent, f64)] = if clench {
        &[
            (Intent::Rest, 2.0),
            (Intent::Imagery, 3.0),
            (Intent::Clench, 5.0),
        ]
    } else {
        &[(Intent::Rest, 2.0), (Intent::Imagery, 3.0)]
    };
    for i in 0..n {
        for (j, (class, f)) in classes.iter().enumerate() {
            let onset = samples.len() as f64 / FS;
            let phase = 0.7 * (i * 3 + j) as f64;
            let dc = 40.0 * (i + j) as f64;
            for k in 0..(4.0 * FS) as usize {
                let t = k as f64 / FS;
                let v = 10.0 * (std::f64::consts::TAU * f * t + phase).sin();
                samples.push([v + dc, -v + dc, 0.5 * v - dc]);
            }
            epochs.push(PlayEpoch {
                class: *class,
                onset_secs: onset,
                duration_secs: 4.0,
            });
        }
    }
    PlayRecording {
        name: "test.edf".into(),
        samples,
        epochs,
    }
}

fn bank(n: usize, clench: bool) -> Arc<EegBank> {
    Arc::new(EegBank::new(&[recording(n, clench)], SpliceConfig::default()).unwrap())
}

/// Plays `secs` seconds switching the intent every `switch_secs` through `intents`.
fn play(p: &mut EegParticipant, intents: &[Intent], switch_secs: f64, secs: f64) -> Vec<Frame> {
    let n = (secs * FS) as usize;
    let per = (switch_secs * FS) as usize;
    (0..n)
        .map(|k| {
            p.set_intent(intents[(k / per) % intents.len()]);
            p.sample()
        })
        .collect()
}

#[test]
fn epochs_are_cut_after_the_skip_with_their_mean_removed() {
    let b = bank(3, false);
    let cfg = SpliceConfig::default();
    assert_eq!(b.epochs(Intent::Rest).len(), 3);
    assert_eq!(b.epochs(Intent::Imagery).len(), 3);
    assert!(!b.has_clench());
    let len = (4.0 * FS) as usize - (cfg.skip_secs * FS).round() as usize;
    for e in b
        .epochs(Intent::Rest)
        .iter()
        .chain(b.epochs(Intent::Imagery))
    {
        assert_eq!(e.len(), len);
        for c in 0..N_CHANNELS {
            let mean = e.iter().map(|f| f[c]).sum::<f64>() / e.len() as f64;
            assert!(mean.abs() < 1e-9, "mean {mean}");
        }
    }
    let s = b.supply(Intent::Imagery);
    assert_eq!(s.epochs, 3);
    assert!((s.available_secs - 3.0 * len as f64 / FS).abs() < 1e-12);
}

#[test]
fn outside_the_joins_every_sample_is_eeg_of_the_intended_class() {
    let b = bank(4, false);
    let mut p = EegParticipant::new(b.clone(), PolicyConfig::default(), 7);
    // 8 s (1000 samples): all still in the history.
    let intents = [Intent::Rest, Intent::Imagery, Intent::Rest, Intent::Imagery];
    let out = play(&mut p, &intents, 1.3, 8.0);
    let member = |f: &Frame, class: Intent| b.epochs(class).iter().any(|e| e.contains(f));
    let per = (1.3 * FS) as usize;
    let fade = fade_len(b.config());
    let (mut exact, mut in_class) = (0, 0);
    for (k, f) in out.iter().enumerate() {
        let intended = intents[(k / per) % intents.len()];
        let other = if intended == Intent::Rest {
            Intent::Imagery
        } else {
            Intent::Rest
        };
        match p.played_over(k as u64, k as u64) {
            Some(Played::Class(c)) if c != intended => {
                // A class change waits for an epoch-end cross-fade in progress.
                assert!(k % per < fade, "sample {k} plays {c:?}, not {intended:?}");
            }
            Some(Played::Class(_)) => {
                assert!(!member(f, other), "sample {k} is EEG of the other class");
                in_class += 1;
                exact += usize::from(member(f, intended));
            }
            Some(Played::Mixed) => {
                assert!(
                    k >= per && k % per < 2 * fade,
                    "cross-fade at {k} not after a switch"
                )
            }
            None => panic!("sample {k} not in the history"),
        }
    }
    // Only the epoch-end cross-fades (12 samples per 3.5 s epoch) are not exact copies.
    assert!(
        exact as f64 > 0.9 * in_class as f64,
        "{exact} of {in_class}"
    );
    assert!(in_class + 6 * fade >= out.len(), "{in_class}");
}

#[test]
fn joins_are_cross_faded_without_steps_or_zeros() {
    // 10 µV sines: the largest sample-to-sample change inside an epoch is 2π·3·10/125 ≈ 1.5
    // µV; joining two unrelated epochs without a fade jumps by up to 20 µV (plus the
    // offsets, ≥ 40 µV apart, without the mean removal).
    let b = bank(4, false);
    let mut p = EegParticipant::new(b, PolicyConfig::default(), 3);
    let out = play(&mut p, &[Intent::Rest, Intent::Imagery], 0.9, 120.0);
    let mut max_step: f64 = 0.0;
    for w in out.windows(2) {
        for (a, b) in w[0].iter().zip(&w[1]) {
            max_step = max_step.max((b - a).abs());
        }
    }
    // Equal-power fade over 12 samples between two 10 µV signals: ≤ 1.5 + 20 · sin(π/26).
    assert!(
        max_step < 1.6 + 20.0 * (std::f64::consts::PI / 26.0).sin(),
        "{max_step}"
    );
    let zeros = out
        .windows(3)
        .filter(|w| w.iter().all(|f| f.iter().all(|v| *v == 0.0)))
        .count();
    assert_eq!(zeros, 0, "runs of zero samples");
    // One class change every 0.9 s, plus the epoch ends.
    assert!(p.stats().joins >= 133, "{}", p.stats().joins);
}

#[test]
fn a_task_longer_than_the_recording_reuses_it_and_counts_the_reuse() {
    let b = bank(2, false);
    let avail = b.supply(Intent::Imagery).available_secs;
    let mut p = EegParticipant::new(b, PolicyConfig::default(), 11);
    let out = play(&mut p, &[Intent::Imagery], 1.0, 40.0);
    assert_eq!(out.len(), 5000);
    let s = p.stats();
    // Every sample but the join ones is counted for imagery; rest has not played.
    assert!(
        (s.imagery.played_secs - 40.0).abs() < 1e-9,
        "{:?}",
        s.imagery
    );
    assert_eq!(s.rest.played_secs, 0.0);
    assert!((s.imagery.reuse_factor - 40.0 / avail).abs() < 1e-9);
    // 40 s of 7 s: at least four full cycles through both epochs.
    assert!(s.imagery.cycles_restarted >= 4, "{:?}", s.imagery);
    assert!(!s.synthetic_emg || s.synthetic_emg_secs == 0.0);
}

#[test]
fn the_stream_is_a_function_of_the_seed() {
    let b = bank(3, false);
    let intents = [Intent::Rest, Intent::Imagery, Intent::Clench];
    let run = |seed| {
        let mut p = EegParticipant::new(b.clone(), PolicyConfig::default(), seed);
        play(&mut p, &intents, 0.7, 30.0)
    };
    assert_eq!(run(5), run(5));
    assert_ne!(run(5), run(6));
}

fn hf_power(x: &[Frame]) -> f64 {
    // Mean square of the first difference: ≈ 0 for the slow sines, large for the EMG.
    x.windows(2)
        .map(|w| (w[1][0] - w[0][0]).powi(2))
        .sum::<f64>()
        / x.len() as f64
}

#[test]
fn clenches_are_synthetic_emg_on_rest_without_clench_epochs_and_real_with_them() {
    let b = bank(3, false);
    let mut p = EegParticipant::new(b, PolicyConfig::default(), 1);
    let rest = play(&mut p, &[Intent::Rest], 1.0, 5.0);
    let clench = play(&mut p, &[Intent::Clench], 1.0, 5.0);
    // EMG 25 µV RMS first-differenced: ≈ 2 · 25² / 2 = 625 µV²; the sines ≤ 2.3 µV².
    assert!(hf_power(&clench[60..]) > 100.0 * hf_power(&rest[60..]));
    let s = p.stats();
    assert!(s.synthetic_emg);
    assert!((s.synthetic_emg_secs - 5.0).abs() < 1e-9);
    assert_eq!(
        p.played_over(p.samples() - 250, p.samples() - 1),
        Some(Played::Class(Intent::Clench))
    );

    let b = bank(3, true);
    assert!(b.has_clench());
    let mut p = EegParticipant::new(b.clone(), PolicyConfig::default(), 1);
    let clench = play(&mut p, &[Intent::Clench], 1.0, 5.0);
    assert!(hf_power(&clench[60..]) < 10.0, "no EMG added");
    let members = clench[20..]
        .iter()
        .filter(|f| b.epochs(Intent::Clench).iter().any(|e| e.contains(f)))
        .count();
    assert!(
        members as f64 > 0.9 * (clench.len() - 20) as f64,
        "{members}"
    );
    assert!(!p.stats().synthetic_emg);
}

#[test]
fn the_history_says_what_a_window_held() {
    let b = bank(3, false);
    let mut p = EegParticipant::new(b, PolicyConfig::default(), 2);
    play(&mut p, &[Intent::Rest], 2.0, 2.0);
    play(&mut p, &[Intent::Imagery], 2.0, 2.0);
    let n = p.samples();
    assert_eq!(n, 500);
    assert_eq!(p.played_over(20, 240), Some(Played::Class(Intent::Rest)));
    assert_eq!(p.played_over(240, 300), Some(Played::Mixed));
    assert_eq!(
        p.played_over(270, 499),
        Some(Played::Class(Intent::Imagery))
    );
    assert_eq!(p.played_over(0, 500), None, "not yet played");
}

#[test]
fn label_scores_are_counted_per_class() {
    let mut s = LabelScore::default();
    for _ in 0..8 {
        s.add(Played::Class(Intent::Rest), false, false);
    }
    for _ in 0..2 {
        s.add(Played::Class(Intent::Rest), true, false);
    }
    for _ in 0..3 {
        s.add(Played::Class(Intent::Imagery), true, false);
    }
    s.add(Played::Class(Intent::Imagery), false, true);
    s.add(Played::Class(Intent::Clench), true, true);
    s.add(Played::Mixed, true, true);
    let a = s.accuracy();
    assert_eq!(a.imagery_labels, 14);
    assert!((a.imagery_accuracy.unwrap() - 11.0 / 14.0).abs() < 1e-12);
    assert!((a.imagery_balanced_accuracy.unwrap() - 0.5 * (0.8 + 0.75)).abs() < 1e-12);
    // Jaw: 13 of 14 without clench said no clench; 1 of 1 clench said clench.
    assert_eq!(a.jaw_labels, 15);
    assert!((a.jaw_balanced_accuracy.unwrap() - 0.5 * (13.0 / 14.0 + 1.0)).abs() < 1e-12);
    assert_eq!(a.mixed_windows, 1);
}

#[test]
fn error_bursts_show_in_the_lag_one_correlation_and_run_length() {
    // Alternating right/wrong: correlation −1, runs of one. Blocks of four: positive, four.
    let mut alt = LabelScore::default();
    let mut blocks = LabelScore::default();
    for k in 0..400 {
        alt.add(Played::Class(Intent::Imagery), k % 2 == 0, false);
        blocks.add(Played::Class(Intent::Imagery), (k / 4) % 2 == 0, false);
    }
    let (a, b) = (alt.accuracy(), blocks.accuracy());
    assert!((a.imagery_error_correlation.unwrap() + 1.0).abs() < 1e-9);
    assert!((a.imagery_mean_error_run_labels.unwrap() - 1.0).abs() < 1e-12);
    // Blocks of 4: P(err | err) = 3/4, so ρ = (3/4 − 1/2) / (1/2) = 0.5 up to the ends.
    assert!((b.imagery_error_correlation.unwrap() - 0.5).abs() < 0.01);
    assert!((b.imagery_mean_error_run_labels.unwrap() - 4.0).abs() < 1e-12);
    // A mixed window breaks the chain: no pair spans it.
    let mut s = LabelScore::default();
    s.add(Played::Class(Intent::Rest), true, false);
    s.add(Played::Mixed, true, false);
    s.add(Played::Class(Intent::Rest), true, false);
    assert_eq!(s.accuracy().imagery_error_correlation, None);
}

#[test]
fn bad_recordings_are_refused_with_their_name() {
    let cfg = SpliceConfig::default();
    let mut r = recording(2, false);
    r.epochs.retain(|e| e.class != Intent::Imagery);
    let e = EegBank::new(&[r], cfg).unwrap_err();
    assert!(
        e.to_string().contains("test.edf") && e.to_string().contains("imagery"),
        "{e}"
    );

    let mut r = recording(2, false);
    r.epochs.clear();
    let e = EegBank::new(&[r], cfg).unwrap_err();
    assert!(matches!(e, EegBankError::NoEpochs { .. }), "{e}");
    assert!(e.to_string().contains("test.edf"), "{e}");

    let mut r = recording(2, false);
    r.samples[17][1] = f64::NAN;
    let e = EegBank::new(&[r], cfg).unwrap_err();
    assert!(e.to_string().contains("sample 17"), "{e}");

    let mut r = recording(2, false);
    r.epochs[0].onset_secs = -1.0;
    assert!(EegBank::new(&[r], cfg).is_err());

    let bad = SpliceConfig {
        crossfade_secs: 0.0,
        ..cfg
    };
    assert!(EegBank::new(&[recording(2, false)], bad).is_err());
}
