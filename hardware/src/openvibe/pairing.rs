//! Pairing the jaw and imagery streams frame by frame.

use super::*;

pub use softbci_core::decode::Classifier;

/// One received stimulation.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct Stimulation {
    /// The stimulation code.
    pub code: u64,
    /// When the frame was complete on this host.
    pub received_at: Instant,
    /// Frame number of its classifier since the last (re)synchronisation.
    pub seq: u64,
}

/// A jaw frame and the imagery frame of the same EEG window.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct LabelPair {
    /// Jaw classifier output.
    pub jaw: Stimulation,
    /// Imagery classifier output.
    pub imagery: Stimulation,
}

/// Why a frame is delivered without its partner.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum UnpairedReason {
    /// The partner did not arrive within `max_lag_ms`.
    PartnerLate,
    /// The partner had already been delivered alone (it arrived, or timed out, first).
    PartnerExpired,
    /// A connection was re-established; numbering restarted.
    Resync,
    /// More than `max_pending` frames waited.
    Overflow,
}

/// A frame delivered alone.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct UnpairedLabel {
    /// Its classifier.
    pub classifier: Classifier,
    /// The frame.
    pub stimulation: Stimulation,
    /// Why it has no partner.
    pub reason: UnpairedReason,
}

/// Everything the client reports.
#[derive(Debug, Clone, PartialEq, Eq)]
pub enum OpenVibeEvent {
    /// Two frames of the same window.
    Pair(LabelPair),
    /// A frame without partner.
    Unpaired(UnpairedLabel),
    /// A writer accepted the connection and sent a valid header.
    Connected {
        /// Which stream.
        classifier: Classifier,
        /// The writer.
        addr: SocketAddr,
        /// Its byte order.
        endianness: Endianness,
    },
    /// A connection failed or ended; the client retries after the back-off.
    Disconnected {
        /// Which stream.
        classifier: Classifier,
        /// Why.
        reason: String,
        /// Wait before the next attempt, milliseconds.
        retry_in_ms: u64,
    },
}

/// Pure pairing state machine (see the module docs). Time enters as arguments.
#[derive(Debug, Clone)]
pub struct Pairer {
    max_lag: Duration,
    max_pending: usize,
    next_seq: [u64; 2],
    waiting: [VecDeque<Stimulation>; 2],
}

fn slot(c: Classifier) -> usize {
    match c {
        Classifier::Jaw => 0,
        Classifier::Imagery => 1,
    }
}

const CLASSIFIERS: [Classifier; 2] = [Classifier::Jaw, Classifier::Imagery];

impl Pairer {
    /// A pairer that waits at most `max_lag` for a partner and holds at most `max_pending`
    /// frames per classifier.
    pub fn new(max_lag: Duration, max_pending: usize) -> Self {
        Self {
            max_lag,
            max_pending: max_pending.max(1),
            next_seq: [0; 2],
            waiting: [VecDeque::new(), VecDeque::new()],
        }
    }

    /// Accepts a frame of `classifier` received at `at`; appends what can be delivered.
    pub fn push(
        &mut self,
        classifier: Classifier,
        code: u64,
        at: Instant,
        out: &mut Vec<OpenVibeEvent>,
    ) {
        let me = slot(classifier);
        let other = 1 - me;
        let seq = self.next_seq[me];
        self.next_seq[me] += 1;
        let stim = Stimulation {
            code,
            received_at: at,
            seq,
        };
        if self.waiting[other].front().is_some_and(|s| s.seq == seq) {
            if let Some(partner) = self.waiting[other].pop_front() {
                let (jaw, imagery) = if me == 0 {
                    (stim, partner)
                } else {
                    (partner, stim)
                };
                out.push(OpenVibeEvent::Pair(LabelPair { jaw, imagery }));
            }
        } else if self.next_seq[other] > seq {
            out.push(unpaired(classifier, stim, UnpairedReason::PartnerExpired));
        } else {
            self.waiting[me].push_back(stim);
            while self.waiting[me].len() > self.max_pending {
                if let Some(s) = self.waiting[me].pop_front() {
                    out.push(unpaired(classifier, s, UnpairedReason::Overflow));
                }
            }
        }
    }

    /// Delivers frames that waited longer than `max_lag` at time `now`.
    pub fn expire(&mut self, now: Instant, out: &mut Vec<OpenVibeEvent>) {
        for c in CLASSIFIERS {
            let q = &mut self.waiting[slot(c)];
            while q
                .front()
                .is_some_and(|s| now.duration_since(s.received_at) > self.max_lag)
            {
                if let Some(s) = q.pop_front() {
                    out.push(unpaired(c, s, UnpairedReason::PartnerLate));
                }
            }
        }
    }

    /// A connection was re-established: deliver waiting frames alone, restart numbering.
    pub fn resync(&mut self, out: &mut Vec<OpenVibeEvent>) {
        for c in CLASSIFIERS {
            while let Some(s) = self.waiting[slot(c)].pop_front() {
                out.push(unpaired(c, s, UnpairedReason::Resync));
            }
        }
        self.next_seq = [0; 2];
    }

    /// Frames waiting for a partner, per classifier `[jaw, imagery]`.
    pub fn waiting(&self) -> [usize; 2] {
        [self.waiting[0].len(), self.waiting[1].len()]
    }
}

fn unpaired(
    classifier: Classifier,
    stimulation: Stimulation,
    reason: UnpairedReason,
) -> OpenVibeEvent {
    OpenVibeEvent::Unpaired(UnpairedLabel {
        classifier,
        stimulation,
        reason,
    })
}
