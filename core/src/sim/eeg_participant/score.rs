//! Decoded labels scored against the EEG that was played in their windows.

use super::*;

/// Counts of decoded labels scored against the EEG that was played in their windows.
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct LabelScore {
    /// Imagery labels whose window was rest EEG only: [said rest, said imagery].
    pub imagery_on_rest: [usize; 2],
    /// Imagery labels whose window was imagery EEG only: [said rest, said imagery].
    pub imagery_on_imagery: [usize; 2],
    /// Jaw labels whose window had no clench: [said no clench, said clench].
    pub jaw_on_relax: [usize; 2],
    /// Jaw labels whose window was clench only: [said no clench, said clench].
    pub jaw_on_clench: [usize; 2],
    /// Labels whose window held a cross-fade between classes (or both clench and no clench).
    pub mixed: usize,
    /// Error of the previous scored imagery label, if the chain is unbroken (no label between
    /// them was left unscored).
    prev_error: Option<bool>,
    /// Consecutive pairs of scored imagery labels: [pairs, previous wrong, this wrong, both].
    pairs: [usize; 4],
    /// Imagery errors and runs of consecutive imagery errors.
    error_runs: [usize; 2],
}

/// Accuracy of the labels decoded during the task (pseudo-online: the decoder ran causally on
/// the spliced stream; truth is the class played over each label's whole window).
#[derive(Debug, Clone, Copy, PartialEq)]
#[cfg_attr(feature = "serde", derive(serde::Serialize, serde::Deserialize))]
pub struct OnlineAccuracy {
    /// Imagery labels scored (windows of rest or imagery EEG only).
    pub imagery_labels: usize,
    /// Their accuracy.
    pub imagery_accuracy: Option<f64>,
    /// Their balanced accuracy (mean of the rest and imagery recalls).
    pub imagery_balanced_accuracy: Option<f64>,
    /// Jaw labels scored (windows entirely with or entirely without a clench).
    pub jaw_labels: usize,
    /// Their balanced accuracy.
    pub jaw_balanced_accuracy: Option<f64>,
    /// Labels not scored: their window spanned a class change.
    pub mixed_windows: usize,
    /// Lag-1 correlation of the imagery error indicator over consecutive scored labels (0 for
    /// independent errors; the label-level participant's `error_correlation`).
    pub imagery_error_correlation: Option<f64>,
    /// Mean length of a run of consecutive wrong imagery labels (1 / (1 − ε) for independent
    /// errors at error rate ε).
    pub imagery_mean_error_run_labels: Option<f64>,
}

impl LabelScore {
    /// Scores one decoded label against what was played over its window.
    pub fn add(&mut self, played: Played, imagery: bool, clench: bool) {
        match played {
            Played::Mixed => {
                self.mixed += 1;
                self.prev_error = None;
            }
            Played::Class(class) => {
                match class {
                    Intent::Rest => self.imagery_on_rest[usize::from(imagery)] += 1,
                    Intent::Imagery => self.imagery_on_imagery[usize::from(imagery)] += 1,
                    Intent::Clench => {}
                }
                if class == Intent::Clench {
                    self.prev_error = None;
                } else {
                    let error = imagery != (class == Intent::Imagery);
                    if let Some(prev) = self.prev_error {
                        self.pairs[0] += 1;
                        self.pairs[1] += usize::from(prev);
                        self.pairs[2] += usize::from(error);
                        self.pairs[3] += usize::from(prev && error);
                    }
                    if error {
                        self.error_runs[0] += 1;
                        self.error_runs[1] += usize::from(self.prev_error != Some(true));
                    }
                    self.prev_error = Some(error);
                }
                if class == Intent::Clench {
                    self.jaw_on_clench[usize::from(clench)] += 1;
                } else {
                    self.jaw_on_relax[usize::from(clench)] += 1;
                }
            }
        }
    }

    /// The accuracies.
    pub fn accuracy(&self) -> OnlineAccuracy {
        let recall = |c: [usize; 2], right: usize| {
            let n = c[0] + c[1];
            (n > 0).then(|| c[right] as f64 / n as f64)
        };
        let balanced = |a: Option<f64>, b: Option<f64>| a.zip(b).map(|(a, b)| 0.5 * (a + b));
        let n_img = self.imagery_on_rest.iter().sum::<usize>()
            + self.imagery_on_imagery.iter().sum::<usize>();
        let n_jaw =
            self.jaw_on_relax.iter().sum::<usize>() + self.jaw_on_clench.iter().sum::<usize>();
        OnlineAccuracy {
            imagery_labels: n_img,
            imagery_accuracy: (n_img > 0).then(|| {
                (self.imagery_on_rest[0] + self.imagery_on_imagery[1]) as f64 / n_img as f64
            }),
            imagery_balanced_accuracy: balanced(
                recall(self.imagery_on_rest, 0),
                recall(self.imagery_on_imagery, 1),
            ),
            jaw_labels: n_jaw,
            jaw_balanced_accuracy: balanced(
                recall(self.jaw_on_relax, 0),
                recall(self.jaw_on_clench, 1),
            ),
            mixed_windows: self.mixed,
            imagery_error_correlation: {
                let [n, a, b, ab] = self.pairs.map(|v| v as f64);
                let (pa, pb) = (a / n.max(1.0), b / n.max(1.0));
                let var = pa * (1.0 - pa) * pb * (1.0 - pb);
                (n > 0.0 && var > 0.0).then(|| (ab / n - pa * pb) / var.sqrt())
            },
            imagery_mean_error_run_labels: (self.error_runs[1] > 0)
                .then(|| self.error_runs[0] as f64 / self.error_runs[1] as f64),
        }
    }
}
