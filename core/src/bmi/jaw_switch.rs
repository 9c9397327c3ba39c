//! The jaw-clench axis switch: ≥ `ratio` of the last `window_labels` jaw labels are "clench" →
//! toggle the active axis, then ignore further toggles for `refractory_labels` labels.
//!
//! With the defaults (50, 0.8, 50) this reproduces the original node exactly: its 50-slot history
//! carries a switch flag and blocks toggles while the flag is inside the history, which is the same
//! as a 50-label refractory period counted from the toggle.

use super::Axis;

/// Parameters of the switch rule.
#[derive(Debug, Clone, Copy, PartialEq)]
#[cfg_attr(feature = "serde", derive(serde::Serialize, serde::Deserialize))]
pub struct JawSwitchConfig {
    /// Length of the label history, labels (50 = 2.8 s at 17.86 labels/s).
    pub window_labels: usize,
    /// Fraction of clench labels in a full history that toggles the axis (0.8).
    pub ratio: f64,
    /// Labels after a toggle before the next toggle may happen (50: the toggling label's
    /// successor number 50 is the first that may toggle again, as in the original).
    pub refractory_labels: usize,
}

impl Default for JawSwitchConfig {
    fn default() -> Self {
        Self {
            window_labels: 50,
            ratio: 0.8,
            refractory_labels: 50,
        }
    }
}

/// Largest history the switch supports (labels); keeps the state fixed-size.
pub const MAX_WINDOW_LABELS: usize = 512;

/// What one jaw label did to the switch.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct SwitchStep {
    /// Axis before this label's switch check (what the original publishes for this label).
    pub axis_before: Axis,
    /// Axis after the check (what the attractor motion of this label uses).
    pub axis: Axis,
    /// Whether this label toggled the axis.
    pub toggled: bool,
}

/// Sliding-window jaw-clench detector and the active axis.
#[derive(Debug, Clone)]
#[cfg_attr(feature = "serde", derive(serde::Serialize, serde::Deserialize))]
pub struct JawSwitch {
    config: JawSwitchConfig,
    /// Ring buffer of the last `window_labels` labels (true = clench).
    #[cfg_attr(feature = "serde", serde(skip, default = "empty_ring"))]
    ring: [bool; MAX_WINDOW_LABELS],
    head: usize,
    filled: usize,
    clench_count: usize,
    /// Labels seen since the last toggle (saturating); `None` before any toggle.
    since_toggle: Option<usize>,
    axis: Axis,
}

#[cfg(feature = "serde")]
fn empty_ring() -> [bool; MAX_WINDOW_LABELS] {
    [false; MAX_WINDOW_LABELS]
}

impl JawSwitch {
    /// A switch with an empty history and the axis at x.
    ///
    /// `window_labels` is clamped to `1..=MAX_WINDOW_LABELS` and `ratio` to `[0, 1]`; validate
    /// user input before (the server rejects values out of range).
    pub fn new(mut config: JawSwitchConfig) -> Self {
        config.window_labels = config.window_labels.clamp(1, MAX_WINDOW_LABELS);
        config.ratio = if config.ratio.is_finite() {
            config.ratio.clamp(0.0, 1.0)
        } else {
            0.8
        };
        Self {
            config,
            ring: [false; MAX_WINDOW_LABELS],
            head: 0,
            filled: 0,
            clench_count: 0,
            since_toggle: None,
            axis: Axis::X,
        }
    }

    /// The rule in force.
    pub fn config(&self) -> JawSwitchConfig {
        self.config
    }

    /// The active axis.
    pub fn axis(&self) -> Axis {
        self.axis
    }

    /// Fraction of clench labels in the current history (0 while empty).
    pub fn clench_fraction(&self) -> f64 {
        if self.filled == 0 {
            0.0
        } else {
            self.clench_count as f64 / self.filled as f64
        }
    }

    /// Sets the axis directly (operator command or keyboard space bar); starts the refractory
    /// period like a jaw toggle would.
    pub fn set_axis(&mut self, axis: Axis) {
        if axis != self.axis {
            self.axis = axis;
            self.since_toggle = Some(0);
        }
    }

    /// Feeds one jaw label.
    pub fn push(&mut self, clench: bool) -> SwitchStep {
        let n = self.config.window_labels;
        if self.filled == n {
            if self.ring[self.head] {
                self.clench_count -= 1;
            }
        } else {
            self.filled += 1;
        }
        self.ring[self.head] = clench;
        if clench {
            self.clench_count += 1;
        }
        self.head = (self.head + 1) % n;
        if let Some(k) = self.since_toggle.as_mut() {
            *k = k.saturating_add(1);
        }

        let axis_before = self.axis;
        let refractory_over = self
            .since_toggle
            .is_none_or(|k| k >= self.config.refractory_labels);
        let full = self.filled == n;
        // Compare counts, not floats: 40/50 >= 0.8 must hold exactly.
        let needed = (self.config.ratio * n as f64 - 1e-9).ceil().max(0.0) as usize;
        let toggled = full && refractory_over && self.clench_count >= needed;
        if toggled {
            self.axis = self.axis.toggled();
            // The toggling label itself is label 0 of the refractory period.
            self.since_toggle = Some(0);
        }
        SwitchStep {
            axis_before,
            axis: self.axis,
            toggled,
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// Straight port of the original node's history logic (flags inside the 50-slot history),
    /// used as the oracle for the refractory equivalence.
    struct OriginalNode {
        hist: Vec<(bool, bool)>, // (clench, switch flag)
        axis: Axis,
    }

    impl OriginalNode {
        fn push(&mut self, clench: bool) -> bool {
            if self.hist.len() == 50 {
                self.hist.remove(0);
            }
            self.hist.push((clench, false));
            let count = self.hist.iter().filter(|(c, _)| *c).count();
            let flagged = self.hist.iter().any(|(_, f)| *f);
            if self.hist.len() == 50 && count as f64 / 50.0 >= 0.8 && !flagged {
                self.axis = self.axis.toggled();
                if let Some(last) = self.hist.last_mut() {
                    last.1 = true;
                }
                return true;
            }
            false
        }
    }

    #[test]
    fn forty_of_fifty_clench_labels_toggle_and_thirty_nine_do_not() {
        let mut s = JawSwitch::new(JawSwitchConfig::default());
        for _ in 0..11 {
            assert!(!s.push(false).toggled);
        }
        for i in 0..39 {
            let step = s.push(true);
            assert!(!step.toggled, "label {i}");
        }
        // History: 11 relax + 39 clench = 39/50 < 0.8.
        assert_eq!(s.axis(), Axis::X);
        let step = s.push(true); // 10 relax + 40 clench
        assert!(step.toggled);
        assert_eq!(step.axis_before, Axis::X);
        assert_eq!(step.axis, Axis::Y);
    }

    #[test]
    fn a_held_clench_toggles_every_fifty_labels_like_the_original() {
        let mut ours = JawSwitch::new(JawSwitchConfig::default());
        let mut original = OriginalNode {
            hist: Vec::new(),
            axis: Axis::X,
        };
        let mut rng = crate::rng::Rng::seed_from_u64(3);
        let mut toggles = 0;
        for i in 0..5000 {
            // Bursts of clenching and relaxing of random lengths.
            let clench = (i / 60) % 2 == 1 || rng.bernoulli(0.3);
            let a = ours.push(clench).toggled;
            let b = original.push(clench);
            assert_eq!(a, b, "label {i}");
            assert_eq!(ours.axis(), original.axis);
            toggles += usize::from(a);
        }
        assert!(
            toggles > 10,
            "the sequence must exercise the rule ({toggles} toggles)"
        );

        let mut held = JawSwitch::new(JawSwitchConfig::default());
        let at: Vec<usize> = (0..200).filter(|_| held.push(true).toggled).collect();
        // First toggle needs a full history (label index 49), then every 50 labels.
        assert_eq!(at, vec![49, 99, 149, 199]);
    }

    #[test]
    fn refractory_period_is_configurable_separately_from_the_window() {
        let mut s = JawSwitch::new(JawSwitchConfig {
            window_labels: 10,
            ratio: 0.5,
            refractory_labels: 20,
        });
        let at: Vec<usize> = (0..60).filter(|_| s.push(true).toggled).collect();
        assert_eq!(at, vec![9, 29, 49]);
    }
}
