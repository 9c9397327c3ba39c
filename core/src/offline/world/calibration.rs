//! The simulated Graz calibration on a virtual clock.

use super::*;

/// Runs a Graz calibration with the simulated participant on a virtual clock (as fast as the
/// CPU allows) and returns it as a training recording: the EEG the participant produced and the
/// cues the Engine showed. The Engine must be idle; it is left idle.
///
/// # Errors
/// [`SimError::BadConfig`] if the world is not signal-level or the Engine refuses the run.
pub fn simulated_calibration(
    engine: &mut Engine,
    world: &mut SimWorld,
    t0_secs: f64,
    dt_secs: f64,
    graz: crate::decode::Classifier,
    config: crate::experiment::graz::GrazConfig,
    seed: u64,
) -> Result<(crate::decode::TrainingRecording, f64), SimError> {
    use crate::decode::{Cue, TrainingRecording};
    use crate::engine::{Command, MarkerKind};
    use crate::experiment::graz::GrazEvent;
    if world.config.level != ParticipantLevel::Signal {
        return Err(SimError::BadConfig { field: "level" });
    }
    let mut out = Vec::new();
    engine
        .handle(
            t0_secs,
            Event::Command(Command::Start(crate::engine::Protocol::Calibration {
                graz,
                config,
                seed,
            })),
            &mut out,
        )
        .map_err(|_| SimError::BadConfig { field: "engine" })?;
    let mut eeg = Vec::new();
    let mut k = 1u64;
    let mut t = t0_secs;
    while engine.protocol_running() {
        t = t0_secs + k as f64 * dt_secs;
        world.step(engine, t, &mut out, Some(&mut eeg))?;
        k += 1;
    }
    let cues = out
        .iter()
        .filter_map(|o| match o {
            Output::Marker(m) => match m.kind {
                MarkerKind::Graz {
                    event: GrazEvent::Cue { class, .. },
                } => Some(Cue {
                    t_secs: m.t_secs,
                    label: class,
                }),
                _ => None,
            },
            _ => None,
        })
        .collect();
    let t_first = eeg.first().map_or(t0_secs, |(t, _)| *t);
    Ok((
        TrainingRecording {
            name: format!("simulated {graz:?} calibration (seed {seed})"),
            t0_secs: t_first,
            samples: eeg.into_iter().map(|(_, f)| f).collect(),
            cues,
        },
        t,
    ))
}
