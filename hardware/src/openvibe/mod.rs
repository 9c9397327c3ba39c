//! OpenViBE TCP Writer client: classifier labels from a lab that keeps OpenViBE for
//! classification (spec `bmi-pipeline.md` §b).
//!
//! **Wire format.** Per connection the writer sends a 32-byte header — format version (u32,
//! big-endian, = 1), sender endianness (u32, big-endian: 1 little, 2 big, 3 little-word, 0
//! unknown), then sampling rate, channel count and samples per chunk (u32 in the sender's order,
//! all 0 for a stimulation stream) and 12 reserved bytes — followed by one 8-byte stimulation
//! code (u64, sender's byte order) per classified window. No length prefix, no timestamp. The
//! [`StreamDecoder`] is a pure, incremental decoder: it accepts any split of the byte stream
//! (partial reads) and never panics (fuzzed in `hardware/fuzz`).
//!
//! **Two classifiers, paired.** One connection per classifier (default 5678 jaw, 5679 imagery),
//! each read by its own named thread, reconnecting with exponential back-off. Both classifiers
//! run on the same EEG windows, so the *n*-th jaw frame and the *n*-th imagery frame since
//! (re)connection belong together and are delivered as one [`LabelPair`]. A frame whose partner
//! has not arrived within `max_lag_ms` is delivered alone as [`UnpairedLabel`]
//! ([`UnpairedReason::PartnerLate`]); its partner, when it comes, is delivered alone too
//! ([`UnpairedReason::PartnerExpired`]) so the pairing never shifts by one. When either
//! connection is re-established, frames still waiting are delivered alone
//! ([`UnpairedReason::Resync`]) and numbering restarts for both streams (a writer sends only
//! stimulations computed after a client connected, so frames from before the other stream's
//! header can have no partner — at start-up too). No frame is ever
//! dropped because the other classifier is late; the consumer decides what an unpaired label
//! means (softbci's engine holds the attractor).

use std::collections::VecDeque;
use std::io::Read;
use std::net::{SocketAddr, TcpStream, ToSocketAddrs};
use std::sync::Arc;
use std::sync::atomic::{AtomicBool, Ordering};
use std::sync::mpsc::{Receiver, RecvTimeoutError, SyncSender, sync_channel};
use std::time::{Duration, Instant};

use serde::Deserialize;

use crate::sink::{Delivery, Sink};
use crate::worker::Workers;

mod codec;
mod pairing;
#[cfg(test)]
mod tests;

pub use codec::*;
pub use pairing::*;

/// `[eeg.openvibe]`: where the two TCP Writer boxes listen.
#[derive(Debug, Clone, PartialEq, Eq, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct OpenVibeConfig {
    /// Host of the OpenViBE PC (default `127.0.0.1`; the original lab used `145.94.230.59`).
    pub host: String,
    /// Jaw classifier TCP Writer port (default 5678).
    pub jaw_port: u16,
    /// Imagery classifier TCP Writer port (default 5679).
    pub imagery_port: u16,
    /// Connect timeout, milliseconds (default 1000).
    pub connect_timeout_ms: u64,
    /// First reconnect delay, milliseconds; doubles per failure (default 100).
    pub backoff_initial_ms: u64,
    /// Longest reconnect delay, milliseconds (default 5000).
    pub backoff_max_ms: u64,
    /// How long a frame waits for its partner before it is delivered alone, milliseconds
    /// (default 500, about 9 label periods).
    pub max_lag_ms: u64,
    /// Frames held per classifier while waiting (default 64).
    pub max_pending: usize,
}

impl Default for OpenVibeConfig {
    fn default() -> Self {
        Self {
            host: "127.0.0.1".into(),
            jaw_port: 5678,
            imagery_port: 5679,
            connect_timeout_ms: 1000,
            backoff_initial_ms: 100,
            backoff_max_ms: 5000,
            max_lag_ms: 500,
            max_pending: 64,
        }
    }
}

enum ReaderMsg {
    Frame(Classifier, u64, Instant),
    Connected(Classifier, SocketAddr, Endianness),
    Disconnected(Classifier, String, u64),
}

/// The running client: two reader threads and a pairing thread. Dropping it stops them.
#[derive(Debug)]
pub struct OpenVibeClient {
    workers: Workers,
}

impl OpenVibeClient {
    /// The reader threads' POSIX handles, e.g. to run them at real-time priority: they are on
    /// the path from the device to the control loop.
    #[cfg(unix)]
    pub fn native_threads(&self) -> Vec<std::os::unix::thread::RawPthread> {
        self.workers.native_threads()
    }

    /// Starts `openvibe-jaw`, `openvibe-imagery` and `openvibe-pair`; events go to `sink`.
    ///
    /// # Errors
    /// A thread could not be spawned.
    pub fn spawn<S: Sink<OpenVibeEvent>>(
        config: &OpenVibeConfig,
        sink: S,
    ) -> std::io::Result<Self> {
        let mut workers = Workers::default();
        let stop = workers.flag();
        let (tx, rx) = sync_channel::<ReaderMsg>(256);
        for (classifier, port, name) in [
            (Classifier::Jaw, config.jaw_port, "openvibe-jaw"),
            (Classifier::Imagery, config.imagery_port, "openvibe-imagery"),
        ] {
            let reader = Reader {
                classifier,
                host: config.host.clone(),
                port,
                connect_timeout: Duration::from_millis(config.connect_timeout_ms.max(1)),
                backoff_initial: Duration::from_millis(config.backoff_initial_ms.max(1)),
                backoff_max: Duration::from_millis(config.backoff_max_ms.max(1)),
                tx: tx.clone(),
                stop: Arc::clone(&stop),
            };
            workers.spawn(name, move || reader.run())?;
        }
        drop(tx);
        let pairer = Pairer::new(Duration::from_millis(config.max_lag_ms), config.max_pending);
        workers.spawn("openvibe-pair", move || pair_loop(pairer, &rx, sink, &stop))?;
        Ok(Self { workers })
    }

    /// Stops every thread and waits for them (bounded by the read and connect timeouts);
    /// dropping the handle does the same.
    pub fn stop(mut self) {
        self.workers.stop();
    }
}

fn pair_loop<S: Sink<OpenVibeEvent>>(
    mut pairer: Pairer,
    rx: &Receiver<ReaderMsg>,
    mut sink: S,
    stop: &AtomicBool,
) {
    let mut out = Vec::new();
    while !stop.load(Ordering::SeqCst) {
        match rx.recv_timeout(Duration::from_millis(10)) {
            Ok(ReaderMsg::Frame(c, code, at)) => pairer.push(c, code, at, &mut out),
            Ok(ReaderMsg::Connected(classifier, addr, endianness)) => {
                pairer.resync(&mut out);
                out.push(OpenVibeEvent::Connected {
                    classifier,
                    addr,
                    endianness,
                });
            }
            Ok(ReaderMsg::Disconnected(classifier, reason, retry_in_ms)) => {
                out.push(OpenVibeEvent::Disconnected {
                    classifier,
                    reason,
                    retry_in_ms,
                });
            }
            Err(RecvTimeoutError::Timeout) => {}
            Err(RecvTimeoutError::Disconnected) => return,
        }
        pairer.expire(Instant::now(), &mut out);
        for e in out.drain(..) {
            if sink.deliver(e) == Delivery::Closed {
                return;
            }
        }
    }
}

struct Reader {
    classifier: Classifier,
    host: String,
    port: u16,
    connect_timeout: Duration,
    backoff_initial: Duration,
    backoff_max: Duration,
    tx: SyncSender<ReaderMsg>,
    stop: Arc<AtomicBool>,
}

impl Reader {
    fn run(self) {
        let mut backoff = self.backoff_initial;
        while !self.stop.load(Ordering::SeqCst) {
            let (reason, had_header) = self.session();
            if self.stop.load(Ordering::SeqCst) {
                return;
            }
            if had_header {
                backoff = self.backoff_initial;
            }
            let msg = ReaderMsg::Disconnected(self.classifier, reason, backoff.as_millis() as u64);
            if self.tx.send(msg).is_err() {
                return;
            }
            self.sleep(backoff);
            backoff = (backoff * 2).min(self.backoff_max);
        }
    }

    fn sleep(&self, total: Duration) {
        let end = Instant::now() + total;
        while !self.stop.load(Ordering::SeqCst) {
            let now = Instant::now();
            if now >= end {
                return;
            }
            std::thread::sleep((end - now).min(Duration::from_millis(20)));
        }
    }

    /// One connection; returns why it ended and whether a valid header was received.
    fn session(&self) -> (String, bool) {
        let addrs: Vec<SocketAddr> = match (self.host.as_str(), self.port).to_socket_addrs() {
            Ok(a) => a.collect(),
            Err(e) => {
                return (
                    format!("cannot resolve {}:{}: {e}", self.host, self.port),
                    false,
                );
            }
        };
        let Some(addr) = addrs.first().copied() else {
            return (
                format!("{}:{} resolves to no address", self.host, self.port),
                false,
            );
        };
        let mut stream = match TcpStream::connect_timeout(&addr, self.connect_timeout) {
            Ok(s) => s,
            Err(e) => return (format!("connect {addr}: {e}"), false),
        };
        // Short read timeouts keep the stop flag responsive; partial frames survive them.
        if let Err(e) = stream.set_read_timeout(Some(Duration::from_millis(50))) {
            return (format!("configure {addr}: {e}"), false);
        }
        let _ = stream.set_nodelay(true);
        let mut decoder = StreamDecoder::new();
        let mut codes = Vec::new();
        let mut buf = [0u8; 1024];
        let mut had_header = false;
        while !self.stop.load(Ordering::SeqCst) {
            let n = match stream.read(&mut buf) {
                Ok(0) => return ("writer closed the connection".into(), had_header),
                Ok(n) => n,
                Err(e)
                    if matches!(
                        e.kind(),
                        std::io::ErrorKind::WouldBlock
                            | std::io::ErrorKind::TimedOut
                            | std::io::ErrorKind::Interrupted
                    ) =>
                {
                    continue;
                }
                Err(e) => return (format!("read {addr}: {e}"), had_header),
            };
            if let Err(e) = decoder.push(&buf[..n], &mut codes) {
                return (format!("bad header from {addr}: {e}"), had_header);
            }
            if let (false, Some(h)) = (had_header, decoder.header()) {
                had_header = true;
                if self
                    .tx
                    .send(ReaderMsg::Connected(self.classifier, addr, h.endianness))
                    .is_err()
                {
                    return ("client stopped".into(), true);
                }
            }
            let at = Instant::now();
            for code in codes.drain(..) {
                if self
                    .tx
                    .send(ReaderMsg::Frame(self.classifier, code, at))
                    .is_err()
                {
                    return ("client stopped".into(), true);
                }
            }
        }
        ("client stopped".into(), had_header)
    }
}
