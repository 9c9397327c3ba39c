//! Signal quality of the three derivations, updated per sample without allocation: RMS, mains
//! line-noise ratio, EMG level, flat-line and railing detection, and a traffic-light status —
//! what an experimenter checks before and during a session.

use crate::dsp::{BandKind, Frame, N_CHANNELS, SosFilter, butter};

/// Quality thresholds and settings.
#[derive(Debug, Clone, Copy, PartialEq)]
#[cfg_attr(feature = "serde", derive(serde::Serialize, serde::Deserialize))]
#[cfg_attr(feature = "serde", serde(default, deny_unknown_fields))]
pub struct QualityConfig {
    /// Sampling rate, Hz.
    pub fs_hz: f64,
    /// Mains frequency, Hz (50 or 60).
    pub mains_hz: f64,
    /// Averaging time constant, s.
    pub tau_secs: f64,
    /// Below this RMS the channel is flat, µV.
    pub flat_uv: f64,
    /// Beyond this absolute value the amplifier rails, µV.
    pub rail_uv: f64,
    /// Above this mains-to-broadband power ratio the line noise is bad.
    pub line_ratio_bad: f64,
    /// Above this 25–45 Hz RMS the EMG level is high, µV.
    pub emg_high_uv: f64,
}

impl Default for QualityConfig {
    fn default() -> Self {
        Self {
            fs_hz: 125.0,
            mains_hz: 50.0,
            tau_secs: 1.0,
            flat_uv: 0.5,
            rail_uv: 1000.0,
            line_ratio_bad: 0.5,
            emg_high_uv: 10.0,
        }
    }
}

/// Traffic light.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
#[cfg_attr(feature = "serde", derive(serde::Serialize, serde::Deserialize))]
#[cfg_attr(feature = "serde", serde(rename_all = "snake_case"))]
pub enum QualityStatus {
    /// No data yet.
    #[default]
    Unknown,
    /// Usable.
    Good,
    /// Usable with care (line noise or EMG high).
    Warn,
    /// Not usable (flat or railing).
    Bad,
}

/// Quality figures of one derivation.
#[derive(Debug, Clone, Copy, PartialEq, Default)]
#[cfg_attr(feature = "serde", derive(serde::Serialize, serde::Deserialize))]
pub struct ChannelQuality {
    /// RMS above 1 Hz, µV.
    pub rms_uv: f64,
    /// Power at mains ± 2 Hz over power above 1 Hz.
    pub line_ratio: f64,
    /// RMS in 25–45 Hz (muscle activity), µV.
    pub emg_uv: f64,
    /// Flat line (RMS below threshold).
    pub flat: bool,
    /// A sample beyond the rail threshold within the last time constant.
    pub railing: bool,
    /// Traffic light.
    pub status: QualityStatus,
}

/// Errors building the quality monitor.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum QualityError {
    /// A setting is out of range (e.g. mains above Nyquist).
    #[error("invalid signal-quality setting: {0}")]
    Config(String),
}

#[derive(Debug, Clone)]
struct Channel {
    hp: SosFilter,
    line: SosFilter,
    emg: SosFilter,
    p_total: f64,
    p_line: f64,
    p_emg: f64,
    rail_hold: f64,
}

/// Per-sample quality monitor of the three derivations.
#[derive(Debug, Clone)]
pub struct SignalQuality {
    config: QualityConfig,
    channels: Vec<Channel>,
    alpha: f64,
    samples: u64,
}

impl SignalQuality {
    /// A monitor for `config`.
    ///
    /// # Errors
    /// [`QualityError::Config`] when a filter cannot be designed at this rate.
    pub fn new(config: QualityConfig) -> Result<Self, QualityError> {
        let err = |e: crate::dsp::DspError| QualityError::Config(e.to_string());
        if !(config.tau_secs.is_finite() && config.tau_secs > 0.0) {
            return Err(QualityError::Config("tau_secs must be positive".into()));
        }
        let nyq = config.fs_hz / 2.0;
        let line_hi = (config.mains_hz + 2.0).min(nyq * 0.98);
        let emg_hi = 45.0f64.min(nyq * 0.9);
        let mut channels = Vec::with_capacity(N_CHANNELS);
        for _ in 0..N_CHANNELS {
            channels.push(Channel {
                hp: SosFilter::new(
                    butter(2, BandKind::Highpass { cutoff_hz: 1.0 }, config.fs_hz).map_err(err)?,
                ),
                line: SosFilter::new(
                    butter(
                        2,
                        BandKind::Bandpass {
                            lo_hz: config.mains_hz - 2.0,
                            hi_hz: line_hi,
                        },
                        config.fs_hz,
                    )
                    .map_err(err)?,
                ),
                emg: SosFilter::new(
                    butter(
                        2,
                        BandKind::Bandpass {
                            lo_hz: 25.0,
                            hi_hz: emg_hi,
                        },
                        config.fs_hz,
                    )
                    .map_err(err)?,
                ),
                p_total: 0.0,
                p_line: 0.0,
                p_emg: 0.0,
                rail_hold: 0.0,
            });
        }
        Ok(Self {
            alpha: 1.0 - (-1.0 / (config.tau_secs * config.fs_hz)).exp(),
            config,
            channels,
            samples: 0,
        })
    }

    /// Feeds one frame (µV). Non-finite values are treated as railing.
    pub fn push(&mut self, frame: &Frame) {
        let a = self.alpha;
        let decay = 1.0 / (self.config.tau_secs * self.config.fs_hz);
        for (ch, &x) in self.channels.iter_mut().zip(frame) {
            if !x.is_finite() {
                ch.rail_hold = 1.0;
                continue;
            }
            let hp = ch.hp.process(x);
            let line = ch.line.process(x);
            let emg = ch.emg.process(x);
            ch.p_total += a * (hp * hp - ch.p_total);
            ch.p_line += a * (line * line - ch.p_line);
            ch.p_emg += a * (emg * emg - ch.p_emg);
            if x.abs() > self.config.rail_uv {
                ch.rail_hold = 1.0;
            } else {
                ch.rail_hold = (ch.rail_hold - decay).max(0.0);
            }
        }
        self.samples += 1;
    }

    /// Samples seen.
    pub fn samples(&self) -> u64 {
        self.samples
    }

    /// Current figures per derivation.
    pub fn report(&self) -> [ChannelQuality; N_CHANNELS] {
        let mut out = [ChannelQuality::default(); N_CHANNELS];
        // Until one time constant of data has been seen the averages are not meaningful.
        let warm = self.samples as f64 >= self.config.tau_secs * self.config.fs_hz;
        for (o, ch) in out.iter_mut().zip(&self.channels) {
            let rms = ch.p_total.max(0.0).sqrt();
            o.rms_uv = rms;
            o.line_ratio = if ch.p_total > 0.0 {
                ch.p_line / ch.p_total
            } else {
                0.0
            };
            o.emg_uv = ch.p_emg.max(0.0).sqrt();
            o.flat = warm && rms < self.config.flat_uv;
            o.railing = ch.rail_hold > 0.0;
            o.status = if !warm {
                QualityStatus::Unknown
            } else if o.flat || o.railing {
                QualityStatus::Bad
            } else if o.line_ratio > self.config.line_ratio_bad
                || o.emg_uv > self.config.emg_high_uv
            {
                QualityStatus::Warn
            } else {
                QualityStatus::Good
            };
        }
        out
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::rng::Rng;

    fn run(f: impl Fn(usize, &mut Rng) -> Frame) -> [ChannelQuality; 3] {
        let mut q = SignalQuality::new(QualityConfig::default()).unwrap();
        let mut rng = Rng::seed_from_u64(1);
        for i in 0..1000 {
            let frame = f(i, &mut rng);
            q.push(&frame);
        }
        q.report()
    }

    #[test]
    fn clean_eeg_is_good_and_its_rms_is_measured() {
        let r = run(|_, rng| {
            [
                10.0 * rng.normal(),
                10.0 * rng.normal(),
                10.0 * rng.normal(),
            ]
        });
        for c in r {
            assert_eq!(c.status, QualityStatus::Good, "{c:?}");
            // White noise σ = 10 µV: the 1 Hz high-pass keeps ≈ 99 % of the power.
            assert!((c.rms_uv - 10.0).abs() < 1.5, "{c:?}");
            // 4 Hz of 62.5 Hz bandwidth: ratio ≈ 0.06.
            assert!(c.line_ratio < 0.15, "{c:?}");
        }
    }

    #[test]
    fn mains_flat_railing_and_emg_are_flagged() {
        let r = run(|i, rng| {
            let t = i as f64 / 125.0;
            [
                2.0 * rng.normal() + 30.0 * (std::f64::consts::TAU * 50.0 * t).sin(),
                0.0,
                if i.is_multiple_of(100) {
                    5000.0
                } else {
                    5.0 * rng.normal()
                },
            ]
        });
        assert!(r[0].line_ratio > 0.8, "{:?}", r[0]);
        assert_eq!(r[0].status, QualityStatus::Warn);
        assert!(r[1].flat && r[1].status == QualityStatus::Bad, "{:?}", r[1]);
        assert!(
            r[2].railing && r[2].status == QualityStatus::Bad,
            "{:?}",
            r[2]
        );

        let emg = run(|_, rng| {
            let w = rng.normal();
            [40.0 * w, 5.0 * rng.normal(), 5.0 * rng.normal()]
        });
        assert!(
            emg[0].emg_uv > 10.0 && emg[0].status == QualityStatus::Warn,
            "{:?}",
            emg[0]
        );
        assert!(emg[1].emg_uv < 5.0, "{:?}", emg[1]);
    }

    #[test]
    fn no_status_before_one_time_constant() {
        let mut q = SignalQuality::new(QualityConfig::default()).unwrap();
        q.push(&[1.0, 1.0, 1.0]);
        assert!(
            q.report()
                .iter()
                .all(|c| c.status == QualityStatus::Unknown)
        );
    }
}
