//! Turning validated [`Settings`] into a running pipeline.

use softbci_core::decode::Classifier;
use softbci_core::decode::{self, DecoderConfig, TrainedDecoder};
use softbci_core::engine::Engine;
use softbci_core::experiment::graz::GrazConfig;
use softbci_core::offline::world::{ParticipantLevel, SimWorld, simulated_calibration};
use tokio_util::sync::CancellationToken;

use crate::config::Settings;
use crate::live::{self, LiveConfig, LiveError, LiveHandle};

/// Trials per class of the demo calibration.
const DEMO_TRIALS_IMAGERY: usize = 20;
const DEMO_TRIALS_JAW: usize = 10;

/// Trains a decoder on a simulated calibration (imagery and jaw runs) of the configured
/// participant, on a virtual clock. Used so a fresh simulated console can be steered at once;
/// the dashboard's calibration replaces it with a properly trained model.
///
/// # Errors
/// [`LiveError`] if the simulation or the training fails.
pub fn demo_decoder(settings: &Settings) -> Result<TrainedDecoder, LiveError> {
    let mut engine = Engine::new(settings.engine.clone())?;
    let mut world_cfg = settings.world.clone();
    world_cfg.level = ParticipantLevel::Signal;
    // A different seed from the live participant: the demo model is not trained on the very
    // signal it will decode.
    world_cfg.seed = settings.world.seed.wrapping_add(1_000_003);
    let mut world = SimWorld::new(world_cfg)?;
    let dt = 1.0 / settings.engine.control_rate_hz;
    let mut recordings = Vec::new();
    let mut t = 0.0;
    for (kind, trials, seed) in [
        (Classifier::Imagery, DEMO_TRIALS_IMAGERY, 11u64),
        (Classifier::Jaw, DEMO_TRIALS_JAW, 12),
    ] {
        let config = GrazConfig {
            trials_per_class: trials,
            ..GrazConfig::default()
        };
        let (rec, t_end) =
            simulated_calibration(&mut engine, &mut world, t, dt, kind, config, seed)?;
        recordings.push(rec);
        t = t_end;
    }
    // The simulated participant's EEG is the paper's model (band power changes): its pipeline.
    let config = DecoderConfig {
        pipeline: softbci_core::decode::PipelineChoice::Paper,
        ..DecoderConfig::paper()
    };
    let (model, _report) = decode::train(&recordings, &config)
        .map_err(|e| LiveError::Invalid(format!("training the demo decoder: {e}")))?;
    Ok(model)
}

/// Starts the control loop for `settings`.
///
/// # Errors
/// [`LiveError`] if a part cannot start.
pub fn start(
    settings: &Settings,
    shutdown: CancellationToken,
) -> Result<(LiveHandle, std::thread::JoinHandle<()>), LiveError> {
    let mut world = settings.world.clone();
    let decoder = if let Some(args) = settings
        .eeg_participant
        .as_ref()
        .filter(|_| world.level == ParticipantLevel::Eeg)
    {
        tracing::info!("real-EEG participant: training on the recording's training runs");
        let source = args
            .prepare(|m| tracing::info!("{m}"))
            .map_err(|e| LiveError::Invalid(format!("real-EEG participant: {e:#}")))?;
        world.eeg = Some(source.bank);
        Some((
            source.trained.decoder.clone(),
            "real EEG training runs".to_owned(),
        ))
    } else if settings.world.level == ParticipantLevel::Signal && settings.demo_decoder {
        tracing::info!("training a demo decoder on a simulated calibration");
        Some((demo_decoder(settings)?, "demo".to_owned()))
    } else {
        None
    };
    live::spawn(
        LiveConfig {
            engine: settings.engine.clone(),
            world,
            snapshot_hz: settings.snapshot_hz,
            autostart: settings.autostart.clone(),
            view: settings.view.clone(),
            decoder,
            clock_speed: settings.clock_speed,
            recordings: settings.recordings.clone(),
            record: settings.record,
            settings_json: settings.effective_json.clone(),
            sources: settings.sources.clone(),
            calibration: settings.calibration,
            demo_goal_secs: settings.demo_goal_secs,
            realtime: settings.realtime.clone(),
            step_on_label_secs: settings.step_on_label_secs,
        },
        shutdown,
    )
}
