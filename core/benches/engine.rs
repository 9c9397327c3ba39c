//! The Engine in the loop: the 540 s setpoint-regulation run (nine paper setpoints × 60 s) of
//! Engine + simulated participant + plant on a virtual clock, and the Engine's per-event costs.
//!
//! Targets (issue 5): the 540 s closed loop with the signal-level participant (synthetic EEG at
//! 125 Hz decoded by both classifiers), the controller at 50 Hz and the plant in under 2 s wall;
//! end-to-end latency in simulation p99 under one control period + 1 ms (21 ms).
//!
//! The decoder is trained once, outside the timed part, on a simulated Graz calibration (20
//! imagery and 10 jaw trials per class, as the console's demo decoder). Each timed run gets a
//! fresh Engine and world (built outside the timed part too) and runs 27 000 `SimWorld::step`s.
//!
//! Besides criterion's wall-clock figures, the closed loops are also timed in CPU time of the
//! benchmark thread (`/proc/thread-self/schedstat`), which is what matters on a shared machine:
//! the `… cpu` entries report it through criterion's custom timing. Before timing, one run of
//! each participant level prints its latency figures (engine time, so load-independent).
//!
//! Run: `cargo bench -p softbci-core --bench engine`.

use std::hint::black_box;
use std::time::Duration;

use criterion::{BatchSize, Criterion, criterion_group, criterion_main};
use softbci_core::bmi::{ImageryClass, LabelPair};
use softbci_core::decode::{self, DecoderConfig, TrainedDecoder};
use softbci_core::dsp::Frame;
use softbci_core::engine::{Command, Engine, EngineConfig, Event, Output, Protocol};
use softbci_core::experiment::graz::{GrazConfig, GrazKind};
use softbci_core::experiment::setpoint::paper_sequence;
use softbci_core::sim::world::{ParticipantLevel, SimWorld, WorldConfig, simulated_calibration};

/// Control period, s (50 Hz).
const DT: f64 = 0.02;
/// 540 s at 50 Hz.
const TICKS: u64 = 27_000;
/// EEG sample period, s.
const EEG_DT: f64 = 1.0 / 125.0;

/// CPU time of this thread so far, ns (None where the kernel does not expose it).
fn thread_cpu_ns() -> Option<u64> {
    let s = std::fs::read_to_string("/proc/thread-self/schedstat").ok()?;
    s.split_whitespace().next()?.parse().ok()
}

/// The decoder of the signal-level runs, trained on a simulated calibration and the EEG it
/// produced (reused by the per-chunk benchmark).
fn calibrate() -> (TrainedDecoder, Vec<Frame>) {
    let mut engine = Engine::new(EngineConfig::default()).expect("default engine");
    let mut world = SimWorld::new(WorldConfig {
        level: ParticipantLevel::Signal,
        seed: 1_000_004,
        ..WorldConfig::default()
    })
    .expect("default world");
    let mut recordings = Vec::new();
    let mut t = 0.0;
    for (kind, trials, seed) in [(GrazKind::Imagery, 20, 11u64), (GrazKind::Jaw, 10, 12)] {
        let config = GrazConfig {
            trials_per_class: trials,
            ..GrazConfig::default()
        };
        let (rec, t_end) =
            simulated_calibration(&mut engine, &mut world, t, DT, kind, config, seed)
                .expect("simulated calibration");
        recordings.push(rec);
        t = t_end;
    }
    let (model, _) = decode::train(&recordings, &DecoderConfig::paper()).expect("training");
    let eeg = recordings.into_iter().flat_map(|r| r.samples).collect();
    (model, eeg)
}

/// An Engine and world ready for the 540 s setpoint regulation, at t = 0.
fn prepare(level: ParticipantLevel, model: Option<&TrainedDecoder>) -> (Engine, SimWorld) {
    let mut engine = Engine::new(EngineConfig::default()).expect("default engine");
    let world = SimWorld::new(WorldConfig {
        level,
        seed: 1,
        ..WorldConfig::default()
    })
    .expect("default world");
    let mut out = Vec::new();
    if let Some(m) = model {
        engine
            .handle(
                0.0,
                Event::Command(Command::LoadDecoder(Box::new(m.clone()))),
                &mut out,
            )
            .expect("decoder loads");
    }
    let protocol = Protocol::Setpoint {
        steps: paper_sequence(60.0),
        privileged: false,
    };
    engine
        .handle(0.0, Event::Command(Command::Start(protocol)), &mut out)
        .expect("setpoint regulation starts");
    (engine, world)
}

/// The 540 s run: 27 000 world steps on the virtual clock.
fn run(engine: &mut Engine, world: &mut SimWorld, out: &mut Vec<Output>) {
    for k in 1..=TICKS {
        out.clear();
        world
            .step(engine, k as f64 * DT, out, None)
            .expect("the plant stays finite");
    }
}

/// One untimed run per level: the latency figures in engine time, and a check that the run
/// really decoded and moved.
fn report(model: &TrainedDecoder) {
    for (name, level, m) in [
        ("signal", ParticipantLevel::Signal, Some(model)),
        ("label", ParticipantLevel::Label, None),
    ] {
        let (mut engine, mut world) = prepare(level, m);
        let mut out = Vec::with_capacity(64);
        let cpu0 = thread_cpu_ns();
        run(&mut engine, &mut world, &mut out);
        let cpu = cpu0
            .zip(thread_cpu_ns())
            .map(|(a, b)| format!("{:.3} s", (b - a) as f64 * 1e-9))
            .unwrap_or_else(|| "n/a".into());
        let s = engine.snapshot();
        let l = s.latency;
        let ms = |x: f64| x * 1e3;
        println!(
            "engine/{name}: 540 s run, CPU {cpu}; labels {}, moves {}, ticks {}, rejected {}, \
             setpoint success {:.2}",
            s.counters.labels,
            s.counters.moves,
            s.counters.ticks,
            s.counters.rejected,
            s.setpoint_report
                .as_ref()
                .map_or(f64::NAN, |r| r.success_rate),
        );
        for (stage, x) in [
            ("end_to_end", l.end_to_end),
            ("acquisition", l.acquisition),
            ("to_tick", l.to_tick),
        ] {
            println!(
                "engine/{name}: latency {stage}: n {} p50 {:.2} ms p99 {:.2} ms max {:.2} ms \
                 mean {:.2} ms (target p99 <= {:.0} ms end to end)",
                x.count,
                ms(x.p50_secs),
                ms(x.p99_secs),
                ms(x.max_secs),
                ms(x.mean_secs),
                ms(DT + 1e-3),
            );
        }
    }
}

fn closed_loop(c: &mut Criterion, model: &TrainedDecoder) {
    let mut g = c.benchmark_group("engine 540 s closed loop");
    g.sample_size(10);
    g.measurement_time(Duration::from_secs(20));
    g.warm_up_time(Duration::from_secs(2));
    for (name, level, m) in [
        ("signal level", ParticipantLevel::Signal, Some(model)),
        ("label level", ParticipantLevel::Label, None),
    ] {
        g.bench_function(format!("{name} wall"), |b| {
            b.iter_batched(
                || (prepare(level, m), Vec::with_capacity(64)),
                |((mut engine, mut world), mut out)| {
                    run(&mut engine, &mut world, &mut out);
                    black_box(engine.snapshot().attractor_m)
                },
                BatchSize::PerIteration,
            )
        });
        if thread_cpu_ns().is_some() {
            g.bench_function(format!("{name} cpu"), |b| {
                b.iter_custom(|iters| {
                    let mut total_ns = 0;
                    for _ in 0..iters {
                        let (mut engine, mut world) = prepare(level, m);
                        let mut out = Vec::with_capacity(64);
                        let t0 = thread_cpu_ns().unwrap_or(0);
                        run(&mut engine, &mut world, &mut out);
                        total_ns += thread_cpu_ns().unwrap_or(0).saturating_sub(t0);
                        black_box(engine.snapshot().attractor_m);
                    }
                    Duration::from_nanos(total_ns)
                })
            });
        }
    }
    g.finish();
}

/// An Engine running free control with a measured configuration and one tick behind it.
fn running_engine(model: Option<&TrainedDecoder>) -> (Engine, [f64; 3]) {
    let mut engine = Engine::new(EngineConfig::default()).expect("default engine");
    let mut world = SimWorld::new(WorldConfig {
        level: ParticipantLevel::None,
        ..WorldConfig::default()
    })
    .expect("default world");
    let mut out = Vec::new();
    if let Some(m) = model {
        engine
            .handle(
                0.0,
                Event::Command(Command::LoadDecoder(Box::new(m.clone()))),
                &mut out,
            )
            .expect("decoder loads");
    }
    engine
        .handle(
            0.0,
            Event::Command(Command::Start(Protocol::FreeControl)),
            &mut out,
        )
        .expect("free control starts");
    world
        .step(&mut engine, DT, &mut out, None)
        .expect("one step");
    let q = world.state().q;
    (engine, [q[0], q[1], q[2]])
}

fn per_event(c: &mut Criterion, model: &TrainedDecoder, eeg: &[Frame]) {
    let mut g = c.benchmark_group("engine event");

    // A label pair from an external classifier (OpenViBE), every 56 ms; alternating imagery
    // and rest so the attractor moves back and forth inside the workspace.
    let (mut engine, _) = running_engine(None);
    let mut out = Vec::with_capacity(64);
    let mut t = 2.0 * DT;
    let mut k = 0u64;
    g.bench_function("label pair (external)", |b| {
        b.iter(|| {
            out.clear();
            t += 7.0 * EEG_DT;
            k += 1;
            let pair = LabelPair {
                imagery: if k % 2 == 0 {
                    ImageryClass::Imagery
                } else {
                    ImageryClass::Rest
                },
                imagery_probability: None,
                clench: false,
                jaw_probability: None,
            };
            let ev = Event::Labels {
                pair,
                t_window_end_secs: Some(t),
            };
            engine.handle(t, black_box(ev), &mut out).expect("accepted");
        })
    });

    // A 3-sample EEG chunk through both classifiers (3/7 of a label on average), on the
    // calibration's EEG.
    let (mut engine, _) = running_engine(Some(model));
    let mut t_first = 2.0 * DT;
    let mut i = 0usize;
    let mut chunk = [[0.0; 3]; 3];
    g.bench_function("EEG chunk of 3 samples (both classifiers)", |b| {
        b.iter(|| {
            out.clear();
            for f in &mut chunk {
                *f = eeg[i];
                i = (i + 1) % eeg.len();
            }
            let t = t_first + 2.0 * EEG_DT;
            let ev = Event::Eeg {
                t_first_sample_secs: t_first,
                samples: &chunk,
            };
            engine.handle(t, black_box(ev), &mut out).expect("accepted");
            t_first += 3.0 * EEG_DT;
        })
    });

    // The measured configuration and the control tick (controller: τ + LM + clip), at 50 Hz.
    let (mut engine, q) = running_engine(None);
    let mut t = DT;
    g.bench_function("configuration + control tick", |b| {
        b.iter(|| {
            out.clear();
            t += DT;
            let meas = Event::Configuration { q, q_dot: [0.0; 3] };
            engine.handle(t, black_box(meas), &mut out).expect("pose");
            engine.handle(t, Event::Tick, &mut out).expect("tick");
        })
    });

    // What the server takes every snapshot (20 ms): the Engine's state snapshot.
    g.bench_function("snapshot", |b| b.iter(|| black_box(engine.snapshot())));
    g.finish();
}

fn bench(c: &mut Criterion) {
    let (model, eeg) = calibrate();
    report(&model);
    closed_loop(c, &model);
    per_event(c, &model, &eeg);
}

criterion_group!(benches, bench);
criterion_main!(benches);
