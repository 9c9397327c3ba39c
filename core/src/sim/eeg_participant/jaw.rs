//! The synthetic jaw calibration for a recording without clenches.

use super::*;

/// A jaw calibration for a recording without clenches: the recording's own EEG with the
/// synthetic EMG burst (the one the participant plays on top of rest EEG for a clench) added
/// during clench trials, and `NoClench` / `Clench` cues — so the jaw classifier is trained on
/// exactly the EMG it will see. Trials every `trial_secs`, the class of each drawn from `seed`
/// (balanced), the burst lasting `clench_secs` from the cue.
pub fn synthetic_jaw_calibration(
    rec: &crate::decode::TrainingRecording,
    config: &SpliceConfig,
    trial_secs: f64,
    clench_secs: f64,
    seed: u64,
) -> crate::decode::TrainingRecording {
    use crate::decode::{Cue, CueClass};
    let fs = config.fs_hz;
    let per_trial = ((trial_secs * fs).round() as usize).max(1);
    let burst = (clench_secs * fs).round() as usize;
    let n_trials = rec.samples.len().saturating_sub(per_trial) / per_trial;
    let mut classes: Vec<bool> = (0..n_trials).map(|k| k % 2 == 1).collect();
    let mut rng = Rng::seed_from_u64(seed);
    rng.shuffle(&mut classes);
    let alpha = 1.0 - (-1.0 / (fs * config.emg_tau_secs.max(1e-6))).exp();
    let mut emg = EmgBurst::default();
    let mut samples = rec.samples.clone();
    let mut cues = Vec::with_capacity(n_trials);
    // The first trial starts one trial length in, so every epoch has data before its cue.
    for (k, f) in samples.iter_mut().enumerate() {
        let trial = (k / per_trial).checked_sub(1);
        let clench = trial.is_some_and(|t| t < n_trials && classes[t] && k % per_trial < burst);
        emg.follow(clench, alpha);
        for (c, v) in f.iter_mut().enumerate() {
            *v += emg.channel(c, rng.normal(), config.emg_uv[c]);
        }
    }
    for (t, clench) in classes.iter().enumerate() {
        cues.push(Cue {
            t_secs: rec.t0_secs + ((t + 1) * per_trial) as f64 / fs,
            label: if *clench {
                CueClass::Clench
            } else {
                CueClass::Relax
            },
        });
    }
    crate::decode::TrainingRecording {
        name: format!("{} with synthetic jaw clenches", rec.name),
        t0_secs: rec.t0_secs,
        samples,
        cues,
    }
}
