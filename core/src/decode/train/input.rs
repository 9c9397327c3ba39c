//! The trainer's input: cues and continuous calibration recordings, and their checks.

use super::*;

/// One cue event.
#[derive(Debug, Clone, Copy, PartialEq)]
#[cfg_attr(feature = "serde", derive(serde::Serialize, serde::Deserialize))]
pub struct Cue {
    /// Cue onset, s, on the recording's clock (see [`TrainingRecording::t0_secs`]).
    pub t_secs: f64,
    /// What was cued.
    pub label: CueClass,
}

impl Cue {
    /// A cue at sample index `sample` of a recording that starts at t = 0 and runs at `fs_hz`.
    pub fn at_sample(sample: usize, fs_hz: f64, label: CueClass) -> Self {
        Self {
            t_secs: sample as f64 / fs_hz,
            label,
        }
    }
}

/// One continuous calibration recording of the three derivations at the decoder's rate.
#[derive(Debug, Clone, PartialEq)]
pub struct TrainingRecording {
    /// Name used in errors and reports (the file path for recordings read from disk).
    pub name: String,
    /// Time of the first sample, s (cue times are on the same clock).
    pub t0_secs: f64,
    /// The derivations, µV, at the front end's `fs_hz`.
    pub samples: Vec<Frame>,
    /// Cues.
    pub cues: Vec<Cue>,
}

impl TrainingRecording {
    /// Builds a recording from raw channels: derives the bipolar `derivations` from the
    /// named `channels` and resamples from `fs_in_hz` to `fs_out_hz` (zero-phase polyphase,
    /// like `scipy.signal.resample_poly`). The recording starts at t = 0.
    ///
    /// # Errors
    /// [`TrainError::Recording`] naming the recording for a missing channel, unequal channel
    /// lengths, a wrong number of derivations, a NaN/∞ sample or an unsupported rate.
    pub fn from_channels(
        name: &str,
        labels: &[&str],
        channels: &[&[f64]],
        fs_in_hz: f64,
        derivations: &[Derivation],
        fs_out_hz: f64,
        cues: Vec<Cue>,
    ) -> Result<Self, TrainError> {
        let err = |problem: String| TrainError::Recording {
            name: name.to_string(),
            problem,
        };
        if derivations.len() != N_CHANNELS {
            return Err(err(format!(
                "{} derivations given, the decoder needs exactly {N_CHANNELS}",
                derivations.len()
            )));
        }
        if labels.len() != channels.len() {
            return Err(err(format!(
                "{} labels for {} channels",
                labels.len(),
                channels.len()
            )));
        }
        let montage = Montage::resolve(derivations, labels).map_err(|e| err(e.to_string()))?;
        let mut derived = Vec::with_capacity(N_CHANNELS);
        for &(p, m) in montage.pairs() {
            let (a, b) = (channels[p], channels[m]);
            if a.len() != b.len() {
                return Err(err(format!(
                    "channels {:?} and {:?} differ in length ({} vs {})",
                    labels[p],
                    labels[m],
                    a.len(),
                    b.len()
                )));
            }
            for (ch, data) in [(p, a), (m, b)] {
                if let Some(i) = data.iter().position(|v| !v.is_finite()) {
                    return Err(TrainError::NonFinite {
                        recording: name.to_string(),
                        sample: i,
                        channel: labels[ch].trim().to_string(),
                    });
                }
            }
            derived.push(a.iter().zip(b).map(|(u, v)| u - v).collect::<Vec<f64>>());
        }
        let (up, down) = crate::dsp::resample::rational_factors(fs_in_hz, fs_out_hz)
            .map_err(|e| err(e.to_string()))?;
        let resampled: Vec<Vec<f64>> = derived.iter().map(|x| resample_poly(x, up, down)).collect();
        let n = resampled.iter().map(Vec::len).min().unwrap_or(0);
        let samples = (0..n)
            .map(|i| [resampled[0][i], resampled[1][i], resampled[2][i]])
            .collect();
        Ok(Self {
            name: name.to_string(),
            t0_secs: 0.0,
            samples,
            cues,
        })
    }
}

/// Rejects recordings the trainer cannot use: shorter than one window, non-finite samples, cue
/// or start times, or none at all.
pub(super) fn check(
    recordings: &[TrainingRecording],
    config: &DecoderConfig,
) -> Result<(), TrainError> {
    let fe_cfg = &config.front_end;
    let fs = fe_cfg.fs_hz;
    for r in recordings {
        if r.samples.len() < fe_cfg.window_samples() {
            return Err(TrainError::Recording {
                name: r.name.clone(),
                problem: format!(
                    "{} samples is shorter than one {} s window at {fs} Hz",
                    r.samples.len(),
                    fe_cfg.window_secs
                ),
            });
        }
        if let Some((i, f)) = r
            .samples
            .iter()
            .enumerate()
            .find(|(_, f)| f.iter().any(|v| !v.is_finite()))
        {
            let c = f.iter().position(|v| !v.is_finite()).unwrap_or(0);
            return Err(TrainError::NonFinite {
                recording: r.name.clone(),
                sample: i,
                channel: config
                    .derivations
                    .get(c)
                    .cloned()
                    .unwrap_or_else(|| format!("derivation {c}")),
            });
        }
        if let Some(c) = r.cues.iter().find(|c| !c.t_secs.is_finite()) {
            return Err(TrainError::Recording {
                name: r.name.clone(),
                problem: format!("cue {:?} has a non-finite time", c.label),
            });
        }
        if !r.t0_secs.is_finite() {
            return Err(TrainError::Recording {
                name: r.name.clone(),
                problem: "start time is not finite".into(),
            });
        }
    }
    if recordings.is_empty() {
        return Err(TrainError::NoCues {
            recordings: "(no recordings)".into(),
        });
    }
    Ok(())
}
