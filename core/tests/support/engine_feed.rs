//! An Engine fed event by event on its own clock, and the decoder trained on a simulated
//! calibration: shared by the Engine benchmark (`benches/engine.rs`, timing) and the Engine-level
//! allocation test (`tests/engine_no_alloc.rs`, counting), so both measure the same paths.
#![allow(dead_code)] // each includer uses its own part

use std::hint::black_box;

use softbci_core::bmi::{ImageryClass, LabelPair};
use softbci_core::decode::Classifier;
use softbci_core::decode::{self, DecoderConfig, TrainedDecoder};
use softbci_core::dsp::Frame;
use softbci_core::engine::{Command, Engine, EngineConfig, Event, Output, Protocol};
use softbci_core::experiment::graz::GrazConfig;
use softbci_core::offline::world::{
    ParticipantLevel, SimWorld, WorldConfig, simulated_calibration,
};

/// Control period, s (50 Hz).
pub const DT: f64 = 0.02;
/// EEG sample period, s.
pub const EEG_DT: f64 = 1.0 / 125.0;

/// A decoder command (the signal level decodes with it).
pub fn load(engine: &mut Engine, model: &TrainedDecoder, out: &mut Vec<Output>) {
    engine
        .handle(
            0.0,
            Event::Command(Command::LoadDecoder(Box::new(model.clone()))),
            out,
        )
        .expect("decoder loads");
}

/// A default Engine and a default world with `level` and `seed`.
pub fn fresh(level: ParticipantLevel, seed: u64) -> (Engine, SimWorld) {
    let engine = Engine::new(EngineConfig::default()).expect("default engine");
    let world = SimWorld::new(WorldConfig {
        level,
        seed,
        ..WorldConfig::default()
    })
    .expect("default world");
    (engine, world)
}

/// The decoder of the signal-level runs, trained on a simulated calibration and the EEG it
/// produced (`imagery_trials` / `jaw_trials` per class).
pub fn calibrate(imagery_trials: usize, jaw_trials: usize) -> (TrainedDecoder, Vec<Frame>) {
    let (mut engine, mut world) = fresh(ParticipantLevel::Signal, 1_000_004);
    let mut recordings = Vec::new();
    let mut t = 0.0;
    for (kind, trials, seed) in [
        (Classifier::Imagery, imagery_trials, 11u64),
        (Classifier::Jaw, jaw_trials, 12),
    ] {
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
    // The paper's pipeline, as the experiment runner trains it: the signal-level participant's
    // synthetic EEG is the paper's band-power model (with the Riemannian default, its jaw
    // classifier fires now and then on this EEG, and each axis switch is a marker).
    let config = DecoderConfig {
        pipeline: decode::PipelineChoice::Paper,
        ..DecoderConfig::paper()
    };
    let (model, _) = decode::train(&recordings, &config).expect("training");
    let eeg = recordings.into_iter().flat_map(|r| r.samples).collect();
    (model, eeg)
}

/// Loads `model` (if any) and starts free control at t = 0.
pub fn start_free_control(
    engine: &mut Engine,
    model: Option<&TrainedDecoder>,
    out: &mut Vec<Output>,
) {
    if let Some(m) = model {
        load(engine, m, out);
    }
    engine
        .handle(
            0.0,
            Event::Command(Command::Start(Protocol::FreeControl)),
            out,
        )
        .expect("free control starts");
}

/// An Engine running free control with a measured configuration and one tick behind it.
pub fn running_engine(model: Option<&TrainedDecoder>) -> (Engine, [f64; 3]) {
    let (mut engine, mut world) = fresh(ParticipantLevel::None, WorldConfig::default().seed);
    let mut out = Vec::new();
    start_free_control(&mut engine, model, &mut out);
    world
        .step(&mut engine, DT, &mut out, None)
        .expect("one step");
    let q = world.state().q;
    (engine, [q[0], q[1], q[2]])
}

/// External label pairs alternating imagery and rest, so the attractor moves back and forth
/// inside the workspace.
pub fn pair(k: u64) -> LabelPair {
    LabelPair {
        imagery: if k.is_multiple_of(2) {
            ImageryClass::Imagery
        } else {
            ImageryClass::Rest
        },
        imagery_probability: None,
        clench: false,
        jaw_probability: None,
    }
}

/// One stream of events into a running Engine, its own clock kept between calls.
pub struct Feed<'a> {
    /// The Engine.
    pub engine: Engine,
    q: [f64; 3],
    /// Its outputs (cleared by the caller).
    pub out: Vec<Output>,
    eeg: &'a [Frame],
    i: usize,
    t: f64,
    k: u64,
}

impl<'a> Feed<'a> {
    /// A running Engine (with `model` as its decoder), fed from `eeg`.
    pub fn new(model: Option<&TrainedDecoder>, eeg: &'a [Frame]) -> Self {
        let (engine, q) = running_engine(model);
        Self {
            engine,
            q,
            out: Vec::with_capacity(64),
            eeg,
            i: 0,
            t: 2.0 * DT,
            k: 0,
        }
    }

    /// An external label pair, its window ending now (one label period after the last).
    pub fn label(&mut self) {
        self.t += 7.0 * EEG_DT;
        self.k += 1;
        let ev = Event::Labels {
            pair: pair(self.k),
            t_window_end_secs: Some(self.t),
        };
        self.engine
            .handle(self.t, black_box(ev), &mut self.out)
            .expect("labels accepted");
    }

    /// `N` samples of the calibration EEG, arriving with their last sample.
    pub fn eeg<const N: usize>(&mut self) {
        let mut chunk = [[0.0; 3]; N];
        for f in &mut chunk {
            *f = self.eeg[self.i];
            self.i = (self.i + 1) % self.eeg.len();
        }
        let t_first = self.t + EEG_DT;
        self.t += N as f64 * EEG_DT;
        let ev = Event::Eeg {
            t_first_sample_secs: t_first,
            samples: &chunk,
        };
        self.engine
            .handle(self.t, black_box(ev), &mut self.out)
            .expect("EEG accepted");
    }

    /// The measured configuration and the control tick (controller: τ + LM + clip), at the
    /// present time (moved on by `advance_secs` first).
    pub fn tick(&mut self, advance_secs: f64) {
        self.t += advance_secs;
        let meas = Event::Configuration {
            q: self.q,
            q_dot: [0.0; 3],
        };
        self.engine
            .handle(self.t, black_box(meas), &mut self.out)
            .expect("configuration accepted");
        self.engine
            .handle(self.t, Event::Tick, &mut self.out)
            .expect("tick accepted");
    }
}
