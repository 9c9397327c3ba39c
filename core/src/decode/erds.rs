//! Event-related (de)synchronisation (ERD/ERS, Pfurtscheller): band power over the trial relative
//! to a pre-cue baseline, per class, derivation and band (the paper's Fig. 3).
//!
//! `ERD%(t) = (A(t) − R) / R · 100`, where `A(t)` is the band power (squared band-pass output)
//! averaged over trials and smoothed with a centred moving average, and `R` is the mean of the
//! trial-averaged power over the baseline interval. Negative values are desynchronisation (ERD),
//! positive ones synchronisation (ERS). The task figure uses unsmoothed means over the task
//! interval: `(P_task − R)/R · 100`.
//!
//! **Invariant:** a curve exists only when the baseline power is positive and finite.

/// Intervals of the ERD/ERS analysis, seconds relative to the cue.
#[derive(Debug, Clone, PartialEq)]
#[cfg_attr(feature = "serde", derive(serde::Serialize, serde::Deserialize))]
#[cfg_attr(feature = "serde", serde(deny_unknown_fields))]
pub struct ErdsConfig {
    /// Start of the curve, s.
    pub span_start_secs: f64,
    /// End of the curve, s.
    pub span_end_secs: f64,
    /// Start of the reference interval, s.
    pub baseline_start_secs: f64,
    /// End of the reference interval, s.
    pub baseline_end_secs: f64,
    /// Start of the interval summarised as one number, s.
    pub task_start_secs: f64,
    /// End of that interval, s.
    pub task_end_secs: f64,
    /// Width of the centred moving average, s.
    pub smoothing_secs: f64,
}

impl Default for ErdsConfig {
    fn default() -> Self {
        Self {
            span_start_secs: -1.0,
            span_end_secs: 4.0,
            baseline_start_secs: -1.0,
            baseline_end_secs: 0.0,
            task_start_secs: 0.5,
            task_end_secs: 2.5,
            smoothing_secs: 0.25,
        }
    }
}

/// One ERD/ERS time course.
#[derive(Debug, Clone, PartialEq)]
#[cfg_attr(feature = "serde", derive(serde::Serialize, serde::Deserialize))]
pub struct ErdsSeries {
    /// Trials averaged.
    pub n_trials: usize,
    /// Time of each point relative to the cue, s.
    pub t_secs: Vec<f64>,
    /// ERD/ERS at each point, percent of the baseline power.
    pub percent: Vec<f64>,
    /// `(mean power over the task interval − R) / R · 100`.
    pub task_percent: f64,
    /// Baseline power `R`, µV².
    pub baseline_power: f64,
}

/// Index range (into a trace starting at `cfg.span_start_secs`) of `[a, b)` seconds.
fn range(a: f64, b: f64, start: f64, fs: f64, len: usize) -> std::ops::Range<usize> {
    let lo = ((a - start) * fs).round().max(0.0) as usize;
    let hi = ((b - start) * fs).round().max(0.0) as usize;
    lo.min(len)..hi.min(len)
}

/// Number of samples of a trace covering the span of `cfg` at `fs_hz`.
pub fn span_samples(cfg: &ErdsConfig, fs_hz: f64) -> usize {
    ((cfg.span_end_secs - cfg.span_start_secs) * fs_hz)
        .round()
        .max(0.0) as usize
}

/// ERD/ERS of equally long per-trial power traces (each starts at `cfg.span_start_secs`).
///
/// Returns `None` without trials or when the baseline power is not positive.
pub fn erds(traces: &[&[f64]], fs_hz: f64, cfg: &ErdsConfig) -> Option<ErdsSeries> {
    let len = traces.iter().map(|t| t.len()).min()?;
    if len == 0 {
        return None;
    }
    let n = traces.len() as f64;
    let mut avg = vec![0.0; len];
    for t in traces {
        for (a, v) in avg.iter_mut().zip(t.iter()) {
            *a += v / n;
        }
    }
    let mean_over = |r: std::ops::Range<usize>| -> Option<f64> {
        let s = avg.get(r.clone())?;
        if s.is_empty() {
            None
        } else {
            Some(s.iter().sum::<f64>() / s.len() as f64)
        }
    };
    let start = cfg.span_start_secs;
    let r = mean_over(range(
        cfg.baseline_start_secs,
        cfg.baseline_end_secs,
        start,
        fs_hz,
        len,
    ))?;
    if !(r.is_finite() && r > 0.0) {
        return None;
    }
    let task = mean_over(range(
        cfg.task_start_secs,
        cfg.task_end_secs,
        start,
        fs_hz,
        len,
    ))?;
    let half = ((cfg.smoothing_secs * fs_hz) / 2.0).round().max(0.0) as usize;
    let percent = (0..len)
        .map(|i| {
            let lo = i.saturating_sub(half);
            let hi = (i + half + 1).min(len);
            let a = avg[lo..hi].iter().sum::<f64>() / (hi - lo) as f64;
            (a - r) / r * 100.0
        })
        .collect();
    Some(ErdsSeries {
        n_trials: traces.len(),
        t_secs: (0..len).map(|i| start + i as f64 / fs_hz).collect(),
        percent,
        task_percent: (task - r) / r * 100.0,
        baseline_power: r,
    })
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn halved_power_is_minus_fifty_percent() {
        let fs = 100.0;
        let cfg = ErdsConfig::default();
        let n = span_samples(&cfg, fs);
        assert_eq!(n, 500);
        // Power 4 before the cue, 2 after it.
        let trace: Vec<f64> = (0..n)
            .map(|i| {
                if (i as f64) / fs + cfg.span_start_secs < 0.0 {
                    4.0
                } else {
                    2.0
                }
            })
            .collect();
        let s = erds(&[&trace, &trace], fs, &cfg).unwrap();
        assert_eq!(s.n_trials, 2);
        assert!((s.task_percent + 50.0).abs() < 1e-12);
        assert!((s.baseline_power - 4.0).abs() < 1e-12);
        assert!((s.percent[n - 1] + 50.0).abs() < 1e-12);
        assert!(s.percent[0].abs() < 1e-12);
        assert!((s.t_secs[100] - 0.0).abs() < 1e-12);
    }

    #[test]
    fn no_baseline_power_is_none() {
        let cfg = ErdsConfig::default();
        let zeros = vec![0.0; 500];
        assert!(erds(&[&zeros], 100.0, &cfg).is_none());
        assert!(erds(&[], 100.0, &cfg).is_none());
    }
}
