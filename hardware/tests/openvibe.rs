//! The OpenViBE TCP Writer client against fake writers on loopback TCP: partial reads, a
//! big-endian sender, disconnect and reconnect, a garbage header, a lagging classifier.
#![allow(clippy::unwrap_used, clippy::expect_used)]

use std::io::Write;
use std::net::{TcpListener, TcpStream};
use std::sync::mpsc::{Receiver, sync_channel};
use std::sync::{Arc, Barrier};
use std::time::{Duration, Instant};

use softbci_hardware::openvibe::{
    Classifier, Endianness, OpenVibeClient, OpenVibeConfig, OpenVibeEvent, UnpairedReason, codes,
    encode_header, encode_stimulation,
};

fn listeners() -> (TcpListener, TcpListener) {
    (
        TcpListener::bind("127.0.0.1:0").unwrap(),
        TcpListener::bind("127.0.0.1:0").unwrap(),
    )
}

fn config(jaw: &TcpListener, imagery: &TcpListener) -> OpenVibeConfig {
    OpenVibeConfig {
        host: "127.0.0.1".into(),
        jaw_port: jaw.local_addr().unwrap().port(),
        imagery_port: imagery.local_addr().unwrap().port(),
        backoff_initial_ms: 20,
        backoff_max_ms: 100,
        connect_timeout_ms: 500,
        ..OpenVibeConfig::default()
    }
}

fn spawn_writer<F: FnOnce(TcpListener) + Send + 'static>(
    l: TcpListener,
    f: F,
) -> std::thread::JoinHandle<()> {
    std::thread::Builder::new()
        .name("fake-writer".into())
        .spawn(move || f(l))
        .unwrap()
}

/// Like OpenViBE, a writer sends its header on accept and then only stimulations computed after
/// that; the barrier makes both writers start streaming once both clients are connected.
fn accept_with_header(l: &TcpListener, e: Endianness, both: &Barrier) -> TcpStream {
    let (mut s, _) = l.accept().unwrap();
    s.write_all(&encode_header(e)).unwrap();
    both.wait();
    std::thread::sleep(Duration::from_millis(100));
    s
}

/// Writes the header and frames, one byte per write with flushes, to force partial reads.
fn send_slowly(s: &mut TcpStream, bytes: &[u8]) {
    s.set_nodelay(true).unwrap();
    for b in bytes {
        s.write_all(&[*b]).unwrap();
        s.flush().unwrap();
        std::thread::sleep(Duration::from_micros(200));
    }
}

fn stream(e: Endianness, codes: &[u64]) -> Vec<u8> {
    let mut v = encode_header(e).to_vec();
    for c in codes {
        v.extend_from_slice(&encode_stimulation(*c, e));
    }
    v
}

/// Collects events until `done` says so or the deadline passes.
fn collect(
    rx: &Receiver<OpenVibeEvent>,
    done: impl Fn(&[OpenVibeEvent]) -> bool,
) -> Vec<OpenVibeEvent> {
    let deadline = Instant::now() + Duration::from_secs(5);
    let mut events = Vec::new();
    while Instant::now() < deadline && !done(&events) {
        if let Ok(e) = rx.recv_timeout(Duration::from_millis(20)) {
            events.push(e);
        }
    }
    events
}

fn pairs(events: &[OpenVibeEvent]) -> Vec<(u64, u64)> {
    events
        .iter()
        .filter_map(|e| match e {
            OpenVibeEvent::Pair(p) => Some((p.jaw.code, p.imagery.code)),
            _ => None,
        })
        .collect()
}

#[test]
fn partial_reads_and_a_big_endian_sender_pair_one_to_one() {
    let (jl, il) = listeners();
    let cfg = config(&jl, &il);
    let jaw_codes = [
        codes::GDF_WAKE,
        codes::GDF_UP,
        codes::GDF_WAKE,
        codes::GDF_WAKE,
    ];
    let mi_codes = [
        codes::LABEL_01,
        codes::LABEL_02,
        codes::LABEL_02,
        codes::LABEL_01,
    ];
    let both = Arc::new(Barrier::new(2));
    let b = Arc::clone(&both);
    let jw = spawn_writer(jl, move |l| {
        let mut s = accept_with_header(&l, Endianness::Little, &b);
        send_slowly(&mut s, &stream(Endianness::Little, &jaw_codes)[32..]);
        std::thread::sleep(Duration::from_millis(300));
    });
    let iw = spawn_writer(il, move |l| {
        let mut s = accept_with_header(&l, Endianness::Big, &both);
        s.write_all(&stream(Endianness::Big, &mi_codes)[32..])
            .unwrap();
        std::thread::sleep(Duration::from_millis(300));
    });
    let (tx, rx) = sync_channel(256);
    let client = OpenVibeClient::spawn(&cfg, tx).unwrap();
    let events = collect(&rx, |e| pairs(e).len() >= 4);
    assert_eq!(
        pairs(&events),
        jaw_codes.iter().copied().zip(mi_codes).collect::<Vec<_>>()
    );
    let connected: Vec<(Classifier, Endianness)> = events
        .iter()
        .filter_map(|e| match e {
            OpenVibeEvent::Connected {
                classifier,
                endianness,
                ..
            } => Some((*classifier, *endianness)),
            _ => None,
        })
        .collect();
    assert!(connected.contains(&(Classifier::Jaw, Endianness::Little)));
    assert!(connected.contains(&(Classifier::Imagery, Endianness::Big)));
    assert!(
        !events
            .iter()
            .any(|e| matches!(e, OpenVibeEvent::Unpaired(_))),
        "{events:?}"
    );
    client.stop();
    jw.join().unwrap();
    iw.join().unwrap();
}

#[test]
fn a_garbage_header_is_refused_and_the_client_reconnects_after_disconnects() {
    let (jl, il) = listeners();
    let cfg = config(&jl, &il);
    let jw = spawn_writer(jl, |l| {
        // 1st connection: garbage header. 2nd: two frames then close. 3rd: two more frames.
        let (mut s, _) = l.accept().unwrap();
        s.write_all(&[0xAB; 40]).unwrap();
        drop(s);
        let (mut s, _) = l.accept().unwrap();
        s.write_all(&stream(
            Endianness::Little,
            &[codes::GDF_WAKE, codes::GDF_UP],
        ))
        .unwrap();
        std::thread::sleep(Duration::from_millis(150));
        drop(s);
        let (mut s, _) = l.accept().unwrap();
        s.write_all(&stream(
            Endianness::Little,
            &[codes::GDF_UP, codes::GDF_WAKE],
        ))
        .unwrap();
        std::thread::sleep(Duration::from_millis(500));
    });
    let iw = spawn_writer(il, |l| {
        let (mut s, _) = l.accept().unwrap();
        s.write_all(&encode_header(Endianness::Little)).unwrap();
        // One imagery frame per jaw frame, paced so both jaw sessions find partners.
        for code in [1u64, 2, 2, 1] {
            std::thread::sleep(Duration::from_millis(120));
            s.write_all(&encode_stimulation(code, Endianness::Little))
                .unwrap();
        }
        std::thread::sleep(Duration::from_millis(800));
    });
    let (tx, rx) = sync_channel(256);
    let client = OpenVibeClient::spawn(&cfg, tx).unwrap();
    let events = collect(&rx, |e| {
        e.iter()
            .filter(|x| {
                matches!(
                    x,
                    OpenVibeEvent::Connected {
                        classifier: Classifier::Jaw,
                        ..
                    }
                )
            })
            .count()
            >= 2
            && 2 * pairs(e).len()
                + e.iter()
                    .filter(|x| matches!(x, OpenVibeEvent::Unpaired(_)))
                    .count()
                >= 8
    });
    let bad_header = events.iter().any(|e| matches!(e, OpenVibeEvent::Disconnected { classifier: Classifier::Jaw, reason, .. } if reason.contains("bad header")));
    assert!(bad_header, "{events:?}");
    let closed = events.iter().any(|e| matches!(e, OpenVibeEvent::Disconnected { classifier: Classifier::Jaw, reason, .. } if reason.contains("closed")));
    assert!(closed, "{events:?}");
    let jaw_connects = events
        .iter()
        .filter(|e| {
            matches!(
                e,
                OpenVibeEvent::Connected {
                    classifier: Classifier::Jaw,
                    ..
                }
            )
        })
        .count();
    assert_eq!(jaw_connects, 2);
    // Every frame is delivered exactly once, paired or alone.
    let jaw_frames: Vec<u64> = events
        .iter()
        .filter_map(|e| match e {
            OpenVibeEvent::Pair(p) => Some(p.jaw.code),
            OpenVibeEvent::Unpaired(u) if u.classifier == Classifier::Jaw => {
                Some(u.stimulation.code)
            }
            _ => None,
        })
        .collect();
    assert_eq!(jaw_frames.len(), 4, "{events:?}");
    assert!(!pairs(&events).is_empty());
    client.stop();
    jw.join().unwrap();
    iw.join().unwrap();
}

#[test]
fn a_lagging_classifier_never_drops_the_other_ones_frames() {
    let (jl, il) = listeners();
    let cfg = OpenVibeConfig {
        max_lag_ms: 80,
        ..config(&jl, &il)
    };
    let both = Arc::new(Barrier::new(2));
    let b = Arc::clone(&both);
    let jw = spawn_writer(jl, move |l| {
        let mut s = accept_with_header(&l, Endianness::Little, &b);
        s.write_all(&stream(Endianness::Little, &[codes::GDF_WAKE, codes::GDF_UP])[32..])
            .unwrap();
        std::thread::sleep(Duration::from_millis(600));
        s.write_all(&encode_stimulation(codes::GDF_WAKE, Endianness::Little))
            .unwrap();
        std::thread::sleep(Duration::from_millis(300));
    });
    let iw = spawn_writer(il, move |l| {
        let mut s = accept_with_header(&l, Endianness::Little, &both);
        // Frames of the first two windows arrive 300 ms late, the third in time.
        std::thread::sleep(Duration::from_millis(300));
        s.write_all(&stream(Endianness::Little, &[1, 2])[32..])
            .unwrap();
        std::thread::sleep(Duration::from_millis(320));
        s.write_all(&encode_stimulation(2, Endianness::Little))
            .unwrap();
        std::thread::sleep(Duration::from_millis(300));
    });
    let (tx, rx) = sync_channel(256);
    let client = OpenVibeClient::spawn(&cfg, tx).unwrap();
    let events = collect(&rx, |e| !pairs(e).is_empty());
    let unpaired: Vec<(Classifier, UnpairedReason)> = events
        .iter()
        .filter_map(|e| match e {
            OpenVibeEvent::Unpaired(u) => Some((u.classifier, u.reason)),
            _ => None,
        })
        .collect();
    assert_eq!(
        unpaired,
        [
            (Classifier::Jaw, UnpairedReason::PartnerLate),
            (Classifier::Jaw, UnpairedReason::PartnerLate),
            (Classifier::Imagery, UnpairedReason::PartnerExpired),
            (Classifier::Imagery, UnpairedReason::PartnerExpired),
        ],
        "{events:?}"
    );
    assert_eq!(
        pairs(&events),
        [(codes::GDF_WAKE, 2)],
        "the third window still pairs"
    );
    client.stop();
    jw.join().unwrap();
    iw.join().unwrap();
}
