//! The Engine driven by the simulated world on a virtual clock: closed-loop behaviour,
//! determinism, latency, holds, safety modes and rejection of bad events.
//!
//! One module per idea (`closed_loop`, `latency`, `safety`, `integral`); the world and command
//! helpers they share are here.

#![allow(clippy::unwrap_used, clippy::expect_used)]

#[path = "engine/closed_loop.rs"]
mod closed_loop;
#[path = "engine/integral.rs"]
mod integral;
#[path = "engine/latency.rs"]
mod latency;
#[path = "engine/safety.rs"]
mod safety;

use softbci_core::engine::{Command, Engine, EngineConfig, Event, Output, Protocol};
use softbci_core::offline::world::{ParticipantLevel, SimWorld, WorldConfig};

const DT: f64 = 0.02;

fn world(level: ParticipantLevel, seed: u64) -> SimWorld {
    SimWorld::new(WorldConfig {
        level,
        seed,
        ..WorldConfig::default()
    })
    .unwrap()
}

/// Runs `n` ticks from tick index `k0`; returns outputs.
fn run(engine: &mut Engine, w: &mut SimWorld, k0: usize, n: usize) -> Vec<Output> {
    let mut out = Vec::new();
    for k in k0..k0 + n {
        w.step(engine, k as f64 * DT, &mut out, None).unwrap();
    }
    out
}

/// A default Engine running free control (toward `goal`, if given) beside a world of `level`.
fn free_control(
    level: ParticipantLevel,
    seed: u64,
    goal: Option<[f64; 2]>,
) -> (Engine, SimWorld, Vec<Output>) {
    let mut e = Engine::new(EngineConfig::default()).unwrap();
    let w = world(level, seed);
    let mut out = Vec::new();
    cmd(&mut e, 0.0, Command::Start(Protocol::FreeControl), &mut out);
    if goal.is_some() {
        cmd(&mut e, 0.0, Command::SetGoal(goal), &mut out);
    }
    (e, w, out)
}

/// Handles an operator command at `t`, which must be accepted.
fn cmd(e: &mut Engine, t: f64, c: Command, out: &mut Vec<Output>) {
    e.handle(t, Event::Command(c), out).unwrap();
}

fn ee(engine: &Engine) -> [f64; 2] {
    let p = engine.snapshot().ee.unwrap();
    [p.x_m, p.y_m]
}

fn dist(a: [f64; 2], b: [f64; 2]) -> f64 {
    ((a[0] - b[0]).powi(2) + (a[1] - b[1]).powi(2)).sqrt()
}
