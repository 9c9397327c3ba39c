//! The Engine's hot paths allocate nothing, asserted (not printed): an external label pair, a
//! configuration + control tick, a 7-sample EEG chunk decoded into a label, EEG → label → tick,
//! and a whole free-control `SimWorld::step` with the signal-level participant (EEG synthesis,
//! decoding, controller, 20 ms of plant). Each is counted by an instrumented global allocator
//! over 10 000 events after 2 000 warm-up events; this binary has no test harness, so no other
//! thread allocates meanwhile. (The one 12-byte allocation of `Engine::snapshot`, the protocol
//! name, is off the hot path: the server takes a snapshot per published frame.)
#![allow(clippy::unwrap_used, clippy::expect_used)]

#[path = "support/engine_feed.rs"]
mod engine_feed;

use engine_feed::{DT, Feed, calibrate, fresh, start_free_control};
use softbci_core::offline::world::ParticipantLevel;

#[path = "support/counting.rs"]
mod counting;

/// Allocations and reallocations of `f` over 10 000 calls after 2 000 warm-up calls.
fn count(mut f: impl FnMut()) -> (usize, usize) {
    for _ in 0..2_000 {
        f();
    }
    let region = counting::region();
    for _ in 0..10_000 {
        f();
    }
    let s = region.change();
    (s.allocations, s.reallocations)
}

fn main() {
    // Any trained decoder exercises the same code: a small calibration keeps the test short.
    let (model, eeg) = calibrate(10, 5);

    // The instrumentation itself must see an allocation, or a zero below would prove nothing.
    let probe = count(|| drop(std::hint::black_box(vec![1u8; 16])));
    assert!(
        probe.0 >= 10_000,
        "allocator instrumentation is not active: {probe:?}"
    );

    let mut results = Vec::new();
    let mut a = Feed::new(None, &eeg);
    results.push((
        "external label pair",
        count(|| {
            a.out.clear();
            a.label();
        }),
    ));
    let mut b = Feed::new(None, &eeg);
    results.push((
        "configuration + control tick",
        count(|| {
            b.out.clear();
            b.tick(DT);
        }),
    ));
    let mut c = Feed::new(Some(&model), &eeg);
    results.push((
        "EEG chunk of 7 samples (one label)",
        count(|| {
            c.out.clear();
            c.eeg::<7>();
        }),
    ));
    let mut d = Feed::new(Some(&model), &eeg);
    results.push((
        "EEG 7 samples → label → tick (actuation)",
        count(|| {
            d.out.clear();
            d.eeg::<7>();
            d.tick(0.0);
        }),
    ));
    // A labelled step must have happened, or the decoding paths were not exercised.
    assert!(
        c.engine.snapshot().counters.labels >= 10_000,
        "no labels decoded"
    );
    assert!(
        d.engine.snapshot().counters.actuations >= 10_000,
        "no actuation"
    );

    let (mut engine, mut world) = fresh(ParticipantLevel::Signal, 1);
    let mut out = Vec::with_capacity(64);
    start_free_control(&mut engine, Some(&model), &mut out);
    let mut k = 0u64;
    results.push((
        "world step, free control, signal level",
        count(|| {
            out.clear();
            k += 1;
            world
                .step(&mut engine, k as f64 * DT, &mut out, None)
                .expect("the plant stays finite");
        }),
    ));
    assert!(
        engine.snapshot().counters.labels > 0,
        "the world step decoded no label"
    );

    for (name, (allocs, reallocs)) in &results {
        println!(
            "engine_no_alloc: {name:<44} {allocs} allocations, {reallocs} reallocations per 10 000"
        );
    }
    let failed: Vec<_> = results.iter().filter(|(_, s)| *s != (0, 0)).collect();
    assert!(failed.is_empty(), "hot paths allocated: {failed:?}");
}
