//! Latency statistics without allocation: a fixed-resolution histogram per stage, giving p50,
//! p99 and max at any time.

/// Histogram bin width, s (50 µs).
pub const BIN_SECS: f64 = 50e-6;
/// Number of bins: 0 … 500 ms; slower samples go to the overflow count (their max is kept).
pub const BINS: usize = 10_000;

/// Summary figures of one stage, s.
#[derive(Debug, Clone, Copy, PartialEq, Default)]
#[cfg_attr(feature = "serde", derive(serde::Serialize, serde::Deserialize))]
pub struct LatencySummary {
    /// Samples recorded.
    pub count: u64,
    /// Median, s (bin upper edge; 0 when empty).
    pub p50_secs: f64,
    /// 99th percentile, s (bin upper edge; 0 when empty).
    pub p99_secs: f64,
    /// Largest sample, s (exact).
    pub max_secs: f64,
    /// Mean, s (exact).
    pub mean_secs: f64,
}

/// A latency histogram.
#[derive(Clone)]
pub struct LatencyHistogram {
    bins: Box<[u32; BINS]>,
    overflow: u64,
    count: u64,
    sum_secs: f64,
    max_secs: f64,
}

impl std::fmt::Debug for LatencyHistogram {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("LatencyHistogram")
            .field("summary", &self.summary())
            .finish()
    }
}

impl Default for LatencyHistogram {
    fn default() -> Self {
        Self::new()
    }
}

impl LatencyHistogram {
    /// An empty histogram (allocates its bins once, here).
    pub fn new() -> Self {
        Self {
            bins: Box::new([0; BINS]),
            overflow: 0,
            count: 0,
            sum_secs: 0.0,
            max_secs: 0.0,
        }
    }

    /// Records one sample, s. Negative samples (clock mismatch) count as 0; NaN is ignored.
    pub fn record(&mut self, secs: f64) {
        if secs.is_nan() {
            return;
        }
        let secs = secs.max(0.0);
        let bin = (secs / BIN_SECS) as usize;
        if bin < BINS {
            self.bins[bin] = self.bins[bin].saturating_add(1);
        } else {
            self.overflow += 1;
        }
        self.count += 1;
        self.sum_secs += secs;
        self.max_secs = self.max_secs.max(secs);
    }

    /// Forgets every sample.
    pub fn clear(&mut self) {
        self.bins.fill(0);
        self.overflow = 0;
        self.count = 0;
        self.sum_secs = 0.0;
        self.max_secs = 0.0;
    }

    /// Samples recorded.
    pub fn count(&self) -> u64 {
        self.count
    }

    /// The `q`-quantile (0 ≤ q ≤ 1), s: upper edge of the bin holding it (so never an
    /// underestimate by more than one bin), or the max for the overflow region.
    pub fn quantile(&self, q: f64) -> f64 {
        if self.count == 0 {
            return 0.0;
        }
        let rank = ((q.clamp(0.0, 1.0) * self.count as f64).ceil() as u64).max(1);
        let mut seen = 0u64;
        for (i, n) in self.bins.iter().enumerate() {
            seen += u64::from(*n);
            if seen >= rank {
                return ((i + 1) as f64 * BIN_SECS).min(self.max_secs.max(i as f64 * BIN_SECS));
            }
        }
        self.max_secs
    }

    /// p50, p99, max, mean.
    pub fn summary(&self) -> LatencySummary {
        LatencySummary {
            count: self.count,
            p50_secs: self.quantile(0.5),
            p99_secs: self.quantile(0.99),
            max_secs: self.max_secs,
            mean_secs: if self.count > 0 {
                self.sum_secs / self.count as f64
            } else {
                0.0
            },
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn quantiles_are_within_one_bin_of_the_exact_value() {
        let mut h = LatencyHistogram::new();
        let mut xs: Vec<f64> = (0..10_000)
            .map(|i| (i as f64 * 7.3) % 40.0 * 1e-3)
            .collect();
        for x in &xs {
            h.record(*x);
        }
        xs.sort_by(f64::total_cmp);
        let exact = |q: f64| xs[((q * xs.len() as f64).ceil() as usize).max(1) - 1];
        for q in [0.5, 0.9, 0.99] {
            let got = h.quantile(q);
            assert!(
                got >= exact(q) - 1e-12 && got <= exact(q) + BIN_SECS,
                "q {q}: {got} vs {}",
                exact(q)
            );
        }
        let s = h.summary();
        assert_eq!(s.count, 10_000);
        assert!((s.max_secs - xs[xs.len() - 1]).abs() < 1e-15);
    }

    #[test]
    fn slow_samples_overflow_but_keep_the_max() {
        let mut h = LatencyHistogram::new();
        h.record(0.001);
        h.record(2.0);
        h.record(f64::NAN);
        h.record(-1.0);
        assert_eq!(h.count(), 3);
        assert_eq!(h.summary().max_secs, 2.0);
        assert_eq!(h.quantile(1.0), 2.0);
        h.clear();
        assert_eq!(h.summary(), LatencySummary::default());
    }
}
