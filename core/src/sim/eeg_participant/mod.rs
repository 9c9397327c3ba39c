//! The real-EEG participant: the simulated participant's intent policy, but the EEG the Engine
//! receives is real recorded EEG of the intended class, spliced from one person's recording.
//!
//! The recording is given already read and derived (this module does no I/O): the three
//! derivations at the decoder's rate and, per recording, the epochs of each class at its
//! annotations ([`PlayRecording`]). [`EegBank`] cuts them into per-class epochs; an
//! [`EegParticipant`] plays them as the intent changes.
//!
//! # The splicing rule
//!
//! - **Epochs.** Each annotated epoch `[onset, onset + duration)` of a class is cut from the
//!   recording, its first `skip_secs` dropped (the recorded person's reaction to the cue: the
//!   ERD develops ≈ 0.5 s after it) and its per-derivation mean removed (DC offsets differ from
//!   epoch to epoch; the decoder's bands start at 8 Hz, so the mean carries nothing it uses, but
//!   a step in it would ring through the filters at every join).
//! - **Streams.** Each class keeps its own cursor through its epochs in recording order, so a
//!   return to a class resumes where it stopped and the whole recording is used before anything
//!   repeats. The first cursor position of each class is drawn from the seed.
//! - **Joins.** When the intent's class changes, or the playing epoch has only the join length
//!   left, the outgoing and incoming EEG are cross-faded over `crossfade_secs` with equal-power
//!   weights (cos/sin: the power of two unrelated signals is kept). Never zeros, never a
//!   restart: the Engine's filters simply run on through the spliced stream. A class change
//!   during a join waits until the join ends (0.1 s by default).
//! - **Reuse.** When a class's cursor has gone through all its epochs it starts a new cycle at a
//!   seeded random epoch and offset (so a reused pass does not line up with the first); the
//!   report counts the cycles and the seconds played per class ([`PlayStats`]).
//! - **Jaw clenches.** If the recording has clench epochs they are played for a clench; if not
//!   (PhysioNet), a clench plays rest EEG with the signal-level participant's synthetic EMG burst
//!   on top, and [`PlayStats::synthetic_emg`] says so.
//!
//! Everything is a pure function of the seed, the bank and the inputs; no allocation per sample.

use std::sync::Arc;

use crate::dsp::{Frame, N_CHANNELS};
use crate::experiment::graz::CueClass;
use crate::rng::Rng;
use crate::sim::participant::{EmgBurst, Intent, IntentPolicy, PolicyConfig, View};

mod bank;
mod jaw;
mod score;
#[cfg(test)]
mod tests;

pub use bank::*;
pub use jaw::*;
pub use score::*;

/// What one class's stream played.
#[derive(Debug, Clone, Copy, PartialEq, Default)]
#[cfg_attr(feature = "serde", derive(serde::Serialize, serde::Deserialize))]
pub struct ClassPlay {
    /// Epochs in the bank.
    pub epochs: usize,
    /// Seconds available (after the skip).
    pub available_secs: f64,
    /// Seconds played.
    pub played_secs: f64,
    /// `played_secs / available_secs`: above 1, material was reused.
    pub reuse_factor: f64,
    /// Times the stream went through all its epochs and started again at a random place.
    pub cycles_restarted: usize,
}

/// What the participant played (for the report).
#[derive(Debug, Clone, Copy, PartialEq, Default)]
#[cfg_attr(feature = "serde", derive(serde::Serialize, serde::Deserialize))]
pub struct PlayStats {
    /// Rest.
    pub rest: ClassPlay,
    /// Imagery.
    pub imagery: ClassPlay,
    /// Clench (real epochs; all zero with synthetic EMG).
    pub clench: ClassPlay,
    /// Clenches were rest EEG with the synthetic EMG burst on top (no clench epochs).
    pub synthetic_emg: bool,
    /// Seconds of clench played with synthetic EMG.
    pub synthetic_emg_secs: f64,
    /// Cross-faded joins (class changes and epoch ends).
    pub joins: usize,
}

/// A position in one class's epochs.
#[derive(Debug, Clone, Copy, PartialEq, Default)]
struct Cursor {
    epoch: usize,
    pos: usize,
    /// Epoch where the present cycle began (a cycle ends on coming back to it).
    cycle_start: usize,
}

/// What a played sample was, for scoring decoded labels against it.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Played {
    /// Real EEG of this class only (a clench with synthetic EMG counts as [`Intent::Clench`]).
    Class(Intent),
    /// A cross-fade between two classes.
    Mixed,
}

const HISTORY: usize = 1024;
const NO_SAMPLE: u8 = u8::MAX;
const MIXED: u8 = 3;

/// The real-EEG participant (see the module docs).
#[derive(Debug, Clone)]
pub struct EegParticipant {
    bank: Arc<EegBank>,
    policy: IntentPolicy,
    rng: Rng,
    emg_rng: Rng,
    emg: EmgBurst,
    emg_alpha: f64,
    fade: usize,
    cursors: [Cursor; 3],
    cycles: [usize; 3],
    played: [usize; 3],
    emg_samples: usize,
    joins: usize,
    /// The class being played (its cursor is the incoming side during a join).
    active: usize,
    /// The outgoing side of a join in progress, and how far it is.
    outgoing: Option<(usize, Cursor, usize)>,
    intent: Intent,
    /// What each of the last [`HISTORY`] samples was (ring, by sample number).
    history: [u8; HISTORY],
    n: u64,
}

impl EegParticipant {
    /// A participant playing from `bank` with the intent `policy`, its decisions and offsets
    /// drawn from `seed`.
    pub fn new(bank: Arc<EegBank>, policy: PolicyConfig, seed: u64) -> Self {
        let mut root = Rng::seed_from_u64(seed);
        // Stream 1 for the policy, as the other participants, so the same seed decides alike.
        let policy = IntentPolicy::new(policy, root.fork(1));
        let mut rng = root.fork(5);
        let emg_rng = root.fork(6);
        let mut cursors = [Cursor::default(); 3];
        for (k, c) in cursors.iter_mut().enumerate() {
            *c = random_cursor(&bank.classes[k], &mut rng);
        }
        let s = &bank.config;
        let emg_alpha = 1.0 - (-1.0 / (s.fs_hz * s.emg_tau_secs.max(1e-6))).exp();
        Self {
            fade: fade_len(s),
            bank,
            policy,
            rng,
            emg_rng,
            emg: EmgBurst::default(),
            emg_alpha,
            cursors,
            cycles: [0; 3],
            played: [0; 3],
            emg_samples: 0,
            joins: 0,
            active: 0,
            outgoing: None,
            intent: Intent::Rest,
            history: [NO_SAMPLE; HISTORY],
            n: 0,
        }
    }

    /// The bank played from.
    pub fn bank(&self) -> &Arc<EegBank> {
        &self.bank
    }

    /// The intent of the last decision.
    pub fn intent(&self) -> Intent {
        self.intent
    }

    /// Decides the intent from the view (or a calibration cue) at `t_secs`; call once per
    /// control tick, then draw samples with [`EegParticipant::sample`].
    pub fn observe(&mut self, t_secs: f64, view: View, cue: Option<CueClass>) -> Intent {
        self.intent = self.policy.observe(t_secs, view, cue);
        self.intent
    }

    /// Forces the intent (e.g. a scripted calibration).
    pub fn set_intent(&mut self, intent: Intent) {
        self.intent = intent;
    }

    /// The class whose EEG plays for `intent`.
    fn class_for(&self, intent: Intent) -> usize {
        match intent {
            Intent::Clench if !self.bank.has_clench() => 0,
            i => class_index(i),
        }
    }

    /// Next sample of the three derivations, µV.
    pub fn sample(&mut self) -> Frame {
        let want = self.class_for(self.intent);
        if self.outgoing.is_none() {
            let c = self.cursors[self.active];
            let len = self.bank.classes[self.active][c.epoch].len();
            if want != self.active {
                // Class change: the old class fades out from where it is and resumes there later.
                self.outgoing = Some((self.active, c, 0));
                self.active = want;
                self.ensure_room(want);
                self.joins += 1;
            } else if c.pos + self.fade >= len {
                // Epoch end: its tail fades into the next epoch of the same class.
                self.outgoing = Some((self.active, c, 0));
                self.advance_epoch(self.active);
                self.joins += 1;
            }
        }
        let incoming = self.take(self.active);
        let mut out = incoming;
        let mut mixed = false;
        if let Some((class, mut cur, k)) = self.outgoing {
            let epoch = &self.bank.classes[class][cur.epoch];
            let old = epoch[cur.pos.min(epoch.len() - 1)];
            cur.pos += 1;
            let theta = std::f64::consts::FRAC_PI_2 * (k + 1) as f64 / (self.fade + 1) as f64;
            let (w_out, w_in) = (theta.cos(), theta.sin());
            for (o, (a, b)) in out.iter_mut().zip(old.iter().zip(incoming.iter())) {
                *o = w_out * a + w_in * b;
            }
            mixed = class != self.active;
            if k + 1 >= self.fade {
                if class != self.active {
                    self.cursors[class] = cur;
                }
                self.outgoing = None;
            } else {
                self.outgoing = Some((class, cur, k + 1));
            }
        }
        // Synthetic EMG on top when clenching without clench epochs.
        let synthetic = !self.bank.has_clench();
        if synthetic {
            self.emg
                .follow(self.intent == Intent::Clench, self.emg_alpha);
            let uv = self.bank.config.emg_uv;
            for (c, o) in out.iter_mut().enumerate() {
                *o += self.emg.channel(c, self.emg_rng.normal(), uv[c]);
            }
            if self.intent == Intent::Clench {
                self.emg_samples += 1;
            }
        }
        let code = if mixed {
            MIXED
        } else if synthetic && self.intent == Intent::Clench {
            2
        } else {
            self.active as u8
        };
        self.history[(self.n % HISTORY as u64) as usize] = code;
        self.n += 1;
        out
    }

    /// The next sample of `class`'s stream, counted as played.
    fn take(&mut self, class: usize) -> Frame {
        let c = &mut self.cursors[class];
        let epoch = &self.bank.classes[class][c.epoch];
        let f = epoch[c.pos.min(epoch.len() - 1)];
        c.pos += 1;
        self.played[class] += 1;
        f
    }

    /// Moves `class`'s cursor to the start of its next epoch (a new cycle at a random place
    /// when all were played).
    fn advance_epoch(&mut self, class: usize) {
        let epochs = &self.bank.classes[class];
        let c = self.cursors[class];
        let next = (c.epoch + 1) % epochs.len();
        self.cursors[class] = if next == c.cycle_start {
            self.cycles[class] += 1;
            random_cursor(epochs, &mut self.rng)
        } else {
            Cursor {
                epoch: next,
                pos: 0,
                cycle_start: c.cycle_start,
            }
        };
    }

    /// A class about to play must have room for a join before its epoch ends.
    fn ensure_room(&mut self, class: usize) {
        let c = self.cursors[class];
        if c.pos + 2 * self.fade >= self.bank.classes[class][c.epoch].len() {
            self.advance_epoch(class);
        }
    }

    /// Number of samples produced so far.
    pub fn samples(&self) -> u64 {
        self.n
    }

    /// What samples `first ..= last` (by number, from 0) were: one class, a mix, or `None`
    /// when a sample is not in the history (too old or not yet played).
    pub fn played_over(&self, first: u64, last: u64) -> Option<Played> {
        if last < first || last >= self.n || self.n - first > HISTORY as u64 {
            return None;
        }
        let code = |k: u64| self.history[(k % HISTORY as u64) as usize];
        let c0 = code(first);
        let mut mixed = c0 == MIXED;
        for k in first + 1..=last {
            let c = code(k);
            mixed |= c != c0;
        }
        Some(if mixed {
            Played::Mixed
        } else {
            Played::Class(match c0 {
                0 => Intent::Rest,
                1 => Intent::Imagery,
                _ => Intent::Clench,
            })
        })
    }

    /// What was played so far.
    pub fn stats(&self) -> PlayStats {
        let fs = self.bank.config.fs_hz;
        let class = |k: usize| {
            let s = self
                .bank
                .supply([Intent::Rest, Intent::Imagery, Intent::Clench][k]);
            let played_secs = self.played[k] as f64 / fs;
            ClassPlay {
                epochs: s.epochs,
                available_secs: s.available_secs,
                played_secs,
                reuse_factor: if s.available_secs > 0.0 {
                    played_secs / s.available_secs
                } else {
                    0.0
                },
                cycles_restarted: self.cycles[k],
            }
        };
        PlayStats {
            rest: class(0),
            imagery: class(1),
            clench: class(2),
            synthetic_emg: !self.bank.has_clench(),
            synthetic_emg_secs: self.emg_samples as f64 / fs,
            joins: self.joins,
        }
    }
}

/// A seeded random place in `epochs`, with room for a join before the epoch ends.
fn random_cursor(epochs: &[Vec<Frame>], rng: &mut Rng) -> Cursor {
    if epochs.is_empty() {
        return Cursor::default();
    }
    let epoch = rng.below(epochs.len() as u64) as usize;
    // The first half of the epoch, so most of it is still to play.
    let pos = rng.below((epochs[epoch].len() / 2).max(1) as u64) as usize;
    Cursor {
        epoch,
        pos,
        cycle_start: epoch,
    }
}
