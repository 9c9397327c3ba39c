//! The Graz calibration protocol (`shared/spec/bmi-pipeline.md` §(a.6)): a balanced, seeded,
//! shuffled sequence of trials, each a fixation cross, a beep, a cue, an imagery (or clench)
//! period and a random rest. The timeline is computed up front so every cue has an exact time on
//! the EEG clock; [`GrazRun::advance`] releases the markers whose time has come.

use crate::decode::Classifier;
use crate::rng::Rng;

/// The class a trial cues.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash)]
#[cfg_attr(feature = "serde", derive(serde::Serialize, serde::Deserialize))]
#[cfg_attr(feature = "serde", serde(rename_all = "snake_case"))]
pub enum CueClass {
    /// Rest (left arrow). Imagery classifier class 1.
    Rest,
    /// Right-hand imagery (right arrow). Imagery classifier class 2.
    Imagery,
    /// Relax the jaw. Jaw classifier class 1 (`no_clench` in files before this name).
    #[cfg_attr(feature = "serde", serde(alias = "no_clench"))]
    Relax,
    /// Clench the jaw. Jaw classifier class 2.
    Clench,
}

impl CueClass {
    /// Lower-case name (`rest`, `imagery`, `relax`, `clench`), the serde name.
    pub fn name(self) -> &'static str {
        match self {
            Self::Rest => "rest",
            Self::Imagery => "imagery",
            Self::Relax => "relax",
            Self::Clench => "clench",
        }
    }

    /// Parses a class name (`rest`, `imagery`/`mi`, `relax`/`no_clench`/`none`/`eeg`,
    /// `clench`/`jaw`).
    pub fn parse(text: &str) -> Option<Self> {
        match text.trim().to_lowercase().replace('-', "_").as_str() {
            "rest" => Some(Self::Rest),
            "imagery" | "mi" | "right" => Some(Self::Imagery),
            "relax" | "no_clench" | "none" | "noclench" | "eeg" => Some(Self::Relax),
            "clench" | "jaw" | "jaw_clench" => Some(Self::Clench),
            _ => None,
        }
    }

    /// The classifier whose class this is.
    pub fn classifier(self) -> Classifier {
        match self {
            Self::Rest | Self::Imagery => Classifier::Imagery,
            Self::Relax | Self::Clench => Classifier::Jaw,
        }
    }

    /// Whether this is its classifier's positive class (imagery, clench).
    pub fn is_positive(self) -> bool {
        matches!(self, Self::Imagery | Self::Clench)
    }

    /// Annotation text written to recordings (EDF+ TAL) and read back by the trainer.
    pub fn annotation(self) -> &'static str {
        match self {
            CueClass::Rest => "cue/rest",
            CueClass::Imagery => "cue/imagery",
            CueClass::Relax => "cue/relax",
            CueClass::Clench => "cue/clench",
        }
    }

    /// The OpenViBE stimulation a stock scenario would use for this cue.
    pub fn openvibe_stimulation(self) -> u64 {
        match self {
            CueClass::Rest => 0x301,    // OVTK_GDF_Left
            CueClass::Imagery => 0x302, // OVTK_GDF_Right
            CueClass::Relax => 0x410,   // OVTK_GDF_Wake
            CueClass::Clench => 0x306,  // OVTK_GDF_Down
        }
    }

    /// Parses [`CueClass::annotation`] text.
    pub fn from_annotation(text: &str) -> Option<Self> {
        [Self::Rest, Self::Imagery, Self::Relax, Self::Clench]
            .into_iter()
            .find(|c| c.annotation() == text.trim())
    }

    /// The two classes of a run, class 1 first.
    pub fn classes_of(kind: Classifier) -> [CueClass; 2] {
        match kind {
            Classifier::Imagery => [CueClass::Rest, CueClass::Imagery],
            Classifier::Jaw => [CueClass::Relax, CueClass::Clench],
        }
    }
}

/// What happens at a marker.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
#[cfg_attr(feature = "serde", derive(serde::Serialize, serde::Deserialize))]
#[cfg_attr(feature = "serde", serde(tag = "kind", rename_all = "snake_case"))]
pub enum GrazEvent {
    /// The run starts (a lead-in follows).
    RunStart,
    /// Trial `trial` starts: fixation cross on screen.
    Fixation {
        /// Trial index from 0.
        trial: usize,
    },
    /// The beep (WebAudio on the cue page).
    Beep {
        /// Trial index.
        trial: usize,
    },
    /// The cue appears for `cue_secs`.
    Cue {
        /// Trial index.
        trial: usize,
        /// Cued class.
        class: CueClass,
    },
    /// The cue disappears; the participant keeps imagining (or clenching) until the trial ends.
    CueOff {
        /// Trial index.
        trial: usize,
    },
    /// The trial's task period ends; random rest follows.
    TrialEnd {
        /// Trial index.
        trial: usize,
    },
    /// The run is over.
    RunEnd,
}

impl GrazEvent {
    /// Annotation text for recordings.
    pub fn annotation(&self) -> &'static str {
        match self {
            GrazEvent::RunStart => "run/start",
            GrazEvent::Fixation { .. } => "trial/fixation",
            GrazEvent::Beep { .. } => "trial/beep",
            GrazEvent::Cue { class, .. } => class.annotation(),
            GrazEvent::CueOff { .. } => "trial/cue_off",
            GrazEvent::TrialEnd { .. } => "trial/end",
            GrazEvent::RunEnd => "run/end",
        }
    }
}

/// A marker: an event at an absolute time on the EEG clock.
#[derive(Debug, Clone, Copy, PartialEq)]
#[cfg_attr(feature = "serde", derive(serde::Serialize, serde::Deserialize))]
pub struct GrazMarker {
    /// Time, s (EEG clock).
    pub t_secs: f64,
    /// What happens.
    pub event: GrazEvent,
}

/// Timing and size of a run. Defaults: the paper's protocol (OpenViBE stock timings, 50 trials
/// per class).
#[derive(Debug, Clone, Copy, PartialEq)]
#[cfg_attr(feature = "serde", derive(serde::Serialize, serde::Deserialize))]
#[cfg_attr(feature = "serde", serde(default, deny_unknown_fields))]
pub struct GrazConfig {
    /// Trials per class.
    pub trials_per_class: usize,
    /// Time from run start to the first fixation, s.
    pub lead_in_secs: f64,
    /// Fixation → beep, s (2).
    pub beep_secs: f64,
    /// Fixation → cue, s (3).
    pub cue_secs: f64,
    /// How long the cue stays on screen, s (1.25).
    pub cue_duration_secs: f64,
    /// Fixation → end of the task period, s (8).
    pub trial_secs: f64,
    /// Shortest random rest after a trial, s (1.5).
    pub rest_min_secs: f64,
    /// Longest random rest after a trial, s (3.5).
    pub rest_max_secs: f64,
    /// Time from the last trial's end to the run end, s.
    pub lead_out_secs: f64,
}

impl Default for GrazConfig {
    fn default() -> Self {
        Self {
            trials_per_class: 50,
            lead_in_secs: 5.0,
            beep_secs: 2.0,
            cue_secs: 3.0,
            cue_duration_secs: 1.25,
            trial_secs: 8.0,
            rest_min_secs: 1.5,
            rest_max_secs: 3.5,
            lead_out_secs: 2.0,
        }
    }
}

/// A Graz configuration out of range.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum GrazError {
    /// Fewer than 2 or more than 500 trials per class.
    #[error("trials_per_class must be in 2..=500, got {0}")]
    Trials(usize),
    /// Timings not finite, negative, or not in the order fixation < beep ≤ cue < cue off ≤ end.
    #[error(
        "timings must be finite and ordered 0 <= beep <= cue < cue + cue_duration <= trial, and 0 <= rest_min <= rest_max: {0}"
    )]
    Timing(&'static str),
}

impl GrazConfig {
    /// Checks ranges and the order of the timings.
    ///
    /// # Errors
    /// [`GrazError`] naming the problem.
    pub fn validate(&self) -> Result<(), GrazError> {
        if !(2..=500).contains(&self.trials_per_class) {
            return Err(GrazError::Trials(self.trials_per_class));
        }
        let all = [
            self.lead_in_secs,
            self.beep_secs,
            self.cue_secs,
            self.cue_duration_secs,
            self.trial_secs,
            self.rest_min_secs,
            self.rest_max_secs,
            self.lead_out_secs,
        ];
        if all.iter().any(|v| !v.is_finite() || *v < 0.0) {
            return Err(GrazError::Timing("a timing is negative or not finite"));
        }
        if self.beep_secs > self.cue_secs {
            return Err(GrazError::Timing("beep after cue"));
        }
        if self.cue_duration_secs <= 0.0 || self.cue_secs + self.cue_duration_secs > self.trial_secs
        {
            return Err(GrazError::Timing("cue does not fit in the trial"));
        }
        if self.rest_min_secs > self.rest_max_secs {
            return Err(GrazError::Timing("rest_min > rest_max"));
        }
        Ok(())
    }
}

/// One trial of the schedule.
#[derive(Debug, Clone, Copy, PartialEq)]
#[cfg_attr(feature = "serde", derive(serde::Serialize, serde::Deserialize))]
pub struct Trial {
    /// Cued class.
    pub class: CueClass,
    /// Fixation time relative to the run start, s.
    pub start_secs: f64,
    /// Cue time relative to the run start, s.
    pub cue_secs: f64,
}

/// The full timeline of a run, relative to its start.
#[derive(Debug, Clone, PartialEq)]
#[cfg_attr(feature = "serde", derive(serde::Serialize, serde::Deserialize))]
pub struct GrazSchedule {
    /// Which run.
    pub kind: Classifier,
    /// Settings used.
    pub config: GrazConfig,
    /// Seed of the order and rests.
    pub seed: u64,
    /// Trials in order.
    pub trials: Vec<Trial>,
    /// Every marker, times relative to the run start, sorted.
    pub markers: Vec<GrazMarker>,
    /// Run length, s.
    pub duration_secs: f64,
}

impl GrazSchedule {
    /// Builds the balanced shuffled sequence and its timeline.
    ///
    /// # Errors
    /// [`GrazError`] if the configuration is out of range.
    pub fn new(kind: Classifier, config: GrazConfig, seed: u64) -> Result<Self, GrazError> {
        config.validate()?;
        let mut rng = Rng::seed_from_u64(seed);
        let [a, b] = CueClass::classes_of(kind);
        let mut classes: Vec<CueClass> =
            (0..config.trials_per_class).flat_map(|_| [a, b]).collect();
        rng.shuffle(&mut classes);
        let mut trials = Vec::with_capacity(classes.len());
        let mut markers = vec![GrazMarker {
            t_secs: 0.0,
            event: GrazEvent::RunStart,
        }];
        let mut t = config.lead_in_secs;
        for (i, class) in classes.into_iter().enumerate() {
            let cue = t + config.cue_secs;
            trials.push(Trial {
                class,
                start_secs: t,
                cue_secs: cue,
            });
            let at = |dt: f64, event| GrazMarker {
                t_secs: t + dt,
                event,
            };
            markers.push(at(0.0, GrazEvent::Fixation { trial: i }));
            markers.push(at(config.beep_secs, GrazEvent::Beep { trial: i }));
            markers.push(at(config.cue_secs, GrazEvent::Cue { trial: i, class }));
            markers.push(at(
                config.cue_secs + config.cue_duration_secs,
                GrazEvent::CueOff { trial: i },
            ));
            markers.push(at(config.trial_secs, GrazEvent::TrialEnd { trial: i }));
            t += config.trial_secs + rng.uniform_in(config.rest_min_secs, config.rest_max_secs);
        }
        let duration_secs = t + config.lead_out_secs;
        markers.push(GrazMarker {
            t_secs: duration_secs,
            event: GrazEvent::RunEnd,
        });
        // Zero-length gaps (beep == cue) keep their listed order: the sort is stable.
        markers.sort_by(|x, y| x.t_secs.total_cmp(&y.t_secs));
        Ok(Self {
            kind,
            config,
            seed,
            trials,
            markers,
            duration_secs,
        })
    }
}

/// A schedule being played against the EEG clock.
#[derive(Debug, Clone)]
pub struct GrazRun {
    schedule: GrazSchedule,
    t0_secs: f64,
    next: usize,
}

impl GrazRun {
    /// Starts `schedule` at `t0_secs` (EEG clock).
    pub fn start(schedule: GrazSchedule, t0_secs: f64) -> Self {
        Self {
            schedule,
            t0_secs,
            next: 0,
        }
    }

    /// The schedule.
    pub fn schedule(&self) -> &GrazSchedule {
        &self.schedule
    }

    /// Start time on the EEG clock, s.
    pub fn t0_secs(&self) -> f64 {
        self.t0_secs
    }

    /// Markers whose time is ≤ `t_secs` and not yet released, with absolute times.
    pub fn advance(&mut self, t_secs: f64) -> impl Iterator<Item = GrazMarker> + '_ {
        let t0 = self.t0_secs;
        let start = self.next;
        let rel = t_secs - t0;
        let mut end = start;
        while end < self.schedule.markers.len() && self.schedule.markers[end].t_secs <= rel {
            end += 1;
        }
        self.next = end;
        self.schedule.markers[start..end]
            .iter()
            .map(move |m| GrazMarker {
                t_secs: m.t_secs + t0,
                event: m.event,
            })
    }

    /// Whether every marker has been released.
    pub fn finished(&self) -> bool {
        self.next >= self.schedule.markers.len()
    }

    /// Index of the trial in progress (last fixation released), if any.
    pub fn current_trial(&self) -> Option<usize> {
        self.schedule.markers[..self.next]
            .iter()
            .rev()
            .find_map(|m| match m.event {
                GrazEvent::Fixation { trial } => Some(trial),
                _ => None,
            })
    }

    /// Trials completed (task period over).
    pub fn trials_done(&self) -> usize {
        self.schedule.markers[..self.next]
            .iter()
            .filter(|m| matches!(m.event, GrazEvent::TrialEnd { .. }))
            .count()
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_sequence_is_balanced_seeded_and_shuffled() {
        let s = GrazSchedule::new(Classifier::Imagery, GrazConfig::default(), 7).unwrap();
        assert_eq!(s.trials.len(), 100);
        let n_imagery = s
            .trials
            .iter()
            .filter(|t| t.class == CueClass::Imagery)
            .count();
        assert_eq!(n_imagery, 50);
        let again = GrazSchedule::new(Classifier::Imagery, GrazConfig::default(), 7).unwrap();
        assert_eq!(s, again);
        let other = GrazSchedule::new(Classifier::Imagery, GrazConfig::default(), 8).unwrap();
        assert_ne!(
            s.trials.iter().map(|t| t.class).collect::<Vec<_>>(),
            other.trials.iter().map(|t| t.class).collect::<Vec<_>>()
        );
        // Not simply alternating or blocked: count class changes (expected ~50 for 100 trials).
        let changes = s
            .trials
            .windows(2)
            .filter(|w| w[0].class != w[1].class)
            .count();
        assert!((30..70).contains(&changes), "{changes} class changes");
    }

    #[test]
    fn trial_timing_follows_the_graz_protocol() {
        let cfg = GrazConfig::default();
        let s = GrazSchedule::new(Classifier::Jaw, cfg, 1).unwrap();
        assert!(
            s.trials
                .iter()
                .all(|t| matches!(t.class, CueClass::Relax | CueClass::Clench))
        );
        let first = s.trials[0];
        assert_eq!(first.start_secs, 5.0);
        assert_eq!(first.cue_secs, 8.0);
        for pair in s.trials.windows(2) {
            let gap = pair[1].start_secs - pair[0].start_secs - cfg.trial_secs;
            assert!((1.5..=3.5).contains(&gap), "rest {gap}");
        }
        let cue_marker = s
            .markers
            .iter()
            .find(|m| matches!(m.event, GrazEvent::Cue { trial: 0, .. }))
            .unwrap();
        assert_eq!(cue_marker.t_secs, 8.0);
        let off = s
            .markers
            .iter()
            .find(|m| matches!(m.event, GrazEvent::CueOff { trial: 0 }))
            .unwrap();
        assert!((off.t_secs - 9.25).abs() < 1e-12);
        assert!(s.markers.windows(2).all(|w| w[0].t_secs <= w[1].t_secs));
        assert_eq!(s.markers.len(), 2 + 5 * 100);
    }

    #[test]
    fn advance_releases_each_marker_once_at_its_time() {
        let cfg = GrazConfig {
            trials_per_class: 2,
            ..GrazConfig::default()
        };
        let s = GrazSchedule::new(Classifier::Imagery, cfg, 3).unwrap();
        let total = s.markers.len();
        let end = s.duration_secs;
        let mut run = GrazRun::start(s, 100.0);
        let mut seen = Vec::new();
        let mut t = 100.0;
        while t <= 100.0 + end + 0.1 {
            for m in run.advance(t) {
                assert!(m.t_secs <= t + 1e-12 && m.t_secs > t - 0.05 - 1e-12);
                seen.push(m);
            }
            t += 0.05;
        }
        assert_eq!(seen.len(), total);
        assert!(run.finished());
        assert_eq!(run.trials_done(), 4);
        assert_eq!(seen[0].event, GrazEvent::RunStart);
        assert_eq!(seen[0].t_secs, 100.0);
    }

    #[test]
    fn bad_configs_are_rejected() {
        let bad = [
            GrazConfig {
                trials_per_class: 1,
                ..GrazConfig::default()
            },
            GrazConfig {
                beep_secs: 4.0,
                ..GrazConfig::default()
            },
            GrazConfig {
                trial_secs: 3.5,
                ..GrazConfig::default()
            },
            GrazConfig {
                rest_min_secs: 4.0,
                ..GrazConfig::default()
            },
            GrazConfig {
                lead_in_secs: f64::NAN,
                ..GrazConfig::default()
            },
        ];
        for cfg in bad {
            assert!(
                GrazSchedule::new(Classifier::Imagery, cfg, 0).is_err(),
                "{cfg:?}"
            );
        }
    }

    #[test]
    fn annotations_round_trip() {
        for c in [
            CueClass::Rest,
            CueClass::Imagery,
            CueClass::Relax,
            CueClass::Clench,
        ] {
            assert_eq!(CueClass::from_annotation(c.annotation()), Some(c));
        }
        assert_eq!(CueClass::from_annotation("cue/other"), None);
    }
}
