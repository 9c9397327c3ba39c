//! The simulated world around an [`Engine`]: the robot plant and the simulated participant,
//! advanced on whatever clock the driver has — a virtual clock in `softbci experiment` and the
//! tests (as fast as the CPU allows), the wall clock in the live console.
//!
//! One [`SimWorld::step`] at engine time `t` does what the real rig does in one control period:
//! the plant integrates up to `t` under the command in force, the participant looks at the
//! projection (the Engine's [`ParticipantView`]) and produces the EEG samples (signal level) or
//! classifier labels (label level) due by `t`, the configuration measured at `t` goes in, and the
//! control tick at `t` produces the command for the next interval, which the plant takes over at
//! once (reported to the Engine as [`Event::ActuationWritten`]). Deterministic for a seed.
//!
//! A driver that acts on a label as soon as it is decoded splits the step:
//! [`SimWorld::advance_with_force`] up to the instant the participant's next input is due
//! ([`SimWorld::next_input_secs`]), a tick only when [`Engine::control_step_due`], and
//! [`SimWorld::hand_off`] of its command.

use crate::dsp::Frame;
use crate::engine::{Engine, EngineError, Event, Output, ParticipantView};
use crate::estimate::SavGolDerivative;
use crate::experiment::graz::CueClass;
use crate::model::{HsaParams, Vec2, Vec3};
use crate::sim::SimError;
use crate::sim::eeg_participant::{EegBank, EegParticipant};
use crate::sim::effects::{EffectPlant, PlantEffects};
use crate::sim::participant::{
    EEG_RATE_HZ, Intent, LabelParticipant, LabelParticipantConfig, SignalConfig, SignalParticipant,
    View,
};
use crate::sim::plant::{ExternalForce, NoForce, Plant, PlantConfig, PlantState};

mod calibration;
mod step;

pub use calibration::*;

/// Which simulated participant.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
#[cfg_attr(feature = "serde", derive(serde::Serialize, serde::Deserialize))]
#[cfg_attr(feature = "serde", serde(rename_all = "snake_case"))]
pub enum ParticipantLevel {
    /// Nobody: no EEG and no labels (keyboard or privileged runs).
    None,
    /// Classifier labels with the configured confusion (as if from OpenViBE).
    #[default]
    Label,
    /// Synthetic EEG decoded by the Engine's own decoder.
    Signal,
    /// Real recorded EEG of the intended class ([`WorldConfig::eeg`]), decoded by the Engine's
    /// own decoder.
    Eeg,
}

/// Settings of the simulated world.
#[derive(Debug, Clone, PartialEq)]
pub struct WorldConfig {
    /// Robot parameters of the plant (may differ from the controller's model).
    pub params: HsaParams,
    /// Plant integrator and damping.
    pub plant: PlantConfig,
    /// How the plant differs from the controller's model (servo, backlash, creep, parameter mismatch on
    /// top of `params`, motion capture; `docs/plant.md`). Every effect off by default: the plant
    /// is then one [`Plant::step`] per interval and the Engine measures its exact configuration.
    pub effects: PlantEffects,
    /// Which participant.
    pub level: ParticipantLevel,
    /// Label-level participant.
    pub label: LabelParticipantConfig,
    /// Signal-level participant (its policy is also the real-EEG participant's).
    pub signal: SignalConfig,
    /// The recorded EEG the real-EEG participant plays.
    pub eeg: Option<std::sync::Arc<EegBank>>,
    /// Seed of the participant.
    pub seed: u64,
    /// Label period of the label-level participant, s (7 samples at 125 Hz).
    pub label_period_secs: f64,
    /// Reaction time to a calibration cue, s.
    pub cue_reaction_secs: f64,
    /// Quantize the synthetic EEG as a 16-bit EDF signal with these physical limits (minimum,
    /// maximum), µV, as its header stores them (None: keep full precision). The live console sets
    /// them to the recorder's so the Engine decodes exactly the values the recording stores, and
    /// a replay of the recording reproduces the live labels bit for bit.
    pub eeg_edf_physical_uv: Option<(f64, f64)>,
}

impl Default for WorldConfig {
    fn default() -> Self {
        Self {
            params: HsaParams::fpu_with_end_effector(),
            plant: PlantConfig::FAST,
            effects: PlantEffects::default(),
            level: ParticipantLevel::Label,
            label: LabelParticipantConfig::default(),
            signal: SignalConfig::default(),
            eeg: None,
            seed: 0,
            label_period_secs: 7.0 / 125.0,
            cue_reaction_secs: 0.3,
            eeg_edf_physical_uv: None,
        }
    }
}

enum Participant {
    None,
    Label(Box<LabelParticipant>),
    Signal(Box<SignalParticipant>),
    Eeg(Box<EegParticipant>),
}

/// A participant that produces EEG sample by sample.
trait EegSource {
    fn set_intent(&mut self, intent: Intent);
    fn sample(&mut self) -> Frame;
}

impl EegSource for SignalParticipant {
    fn set_intent(&mut self, intent: Intent) {
        SignalParticipant::set_intent(self, intent);
    }
    fn sample(&mut self) -> Frame {
        SignalParticipant::sample(self)
    }
}

impl EegSource for EegParticipant {
    fn set_intent(&mut self, intent: Intent) {
        EegParticipant::set_intent(self, intent);
    }
    fn sample(&mut self) -> Frame {
        EegParticipant::sample(self)
    }
}

/// The parts of one [`SimWorld::step`] the EEG streaming needs.
struct EegStep<'a> {
    engine: &'a mut Engine,
    t_secs: f64,
    out: &'a mut Vec<Output>,
    eeg_out: Option<&'a mut Vec<(f64, Frame)>>,
    info: &'a mut StepInfo,
    /// A calibration runs: the participant follows the cue screen sample by sample.
    calibrating: bool,
    /// A task cue is shown.
    shown: bool,
}

/// What the world emitted in one step (for recorders and traces).
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct StepInfo {
    /// EEG samples produced.
    pub eeg_samples: usize,
    /// Label pairs produced.
    pub labels: usize,
    /// Events the Engine rejected.
    pub rejected: usize,
}

/// How the Engine learns the plant's configuration.
enum Sensing {
    /// The exact state; the rest-strain shift between plant and controller model, once known.
    Exact { xi_shift: Option<Vec3> },
    /// Motion capture: poses with a Savitzky–Golay velocity, as from OptiTrack.
    Mocap {
        savgol: Box<SavGolDerivative<3>>,
        last_capture_secs: f64,
        velocity: Vec3,
    },
}

/// The plant and participant around an Engine.
pub struct SimWorld {
    config: WorldConfig,
    plant: EffectPlant,
    /// What the Engine is told the plant's configuration is (see [`SimWorld::measure`]).
    sensing: Sensing,
    participant: Participant,
    phi: Vec2,
    torque_on: bool,
    t_plant: f64,
    next_sample_t: f64,
    next_label_t: f64,
    eeg: Vec<Frame>,
    cue_seen: Option<(CueClass, f64)>,
    last_error: Option<EngineError>,
    intent_override: Option<Intent>,
}

impl std::fmt::Debug for SimWorld {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("SimWorld")
            .field("t_plant", &self.t_plant)
            .field("phi", &self.phi)
            .field("torque_on", &self.torque_on)
            .finish_non_exhaustive()
    }
}

impl SimWorld {
    /// A world at rest at time 0.
    ///
    /// # Errors
    /// [`SimError`] if the plant settings are invalid.
    pub fn new(config: WorldConfig) -> Result<Self, SimError> {
        let plant = EffectPlant::new(&config.params, config.plant, &config.effects)?;
        let sensing = if config.effects.mocap.is_some() {
            let savgol = SavGolDerivative::<3>::paper()
                .map_err(|_| SimError::BadConfig { field: "savgol" })?;
            Sensing::Mocap {
                savgol: Box::new(savgol),
                last_capture_secs: f64::NEG_INFINITY,
                velocity: Vec3::zeros(),
            }
        } else {
            Sensing::Exact { xi_shift: None }
        };
        let participant = match config.level {
            ParticipantLevel::None => Participant::None,
            ParticipantLevel::Label => {
                Participant::Label(Box::new(LabelParticipant::new(config.label, config.seed)))
            }
            ParticipantLevel::Signal => {
                Participant::Signal(Box::new(SignalParticipant::new(config.signal, config.seed)))
            }
            ParticipantLevel::Eeg => {
                let bank = config
                    .eeg
                    .clone()
                    .ok_or(SimError::BadConfig { field: "eeg" })?;
                if (bank.config().fs_hz - EEG_RATE_HZ).abs() > 1e-9 {
                    return Err(SimError::BadConfig { field: "eeg.fs_hz" });
                }
                Participant::Eeg(Box::new(EegParticipant::new(
                    bank,
                    config.signal.policy,
                    config.seed,
                )))
            }
        };
        if !(config.label_period_secs.is_finite() && config.label_period_secs > 0.0) {
            return Err(SimError::BadConfig {
                field: "label_period_secs",
            });
        }
        Ok(Self {
            plant,
            sensing,
            participant,
            phi: Vec2::zeros(),
            torque_on: true,
            t_plant: 0.0,
            next_sample_t: 0.0,
            next_label_t: config.label_period_secs,
            eeg: Vec::with_capacity(64),
            cue_seen: None,
            last_error: None,
            intent_override: None,
            config,
        })
    }

    /// Overrides what the simulated participant does (outside calibration cues) until cleared:
    /// a task-level policy on top of the goal-directed one (e.g. the ADL task's sustained
    /// clench that asks for a stiffness preset).
    pub fn set_intent_override(&mut self, intent: Option<Intent>) {
        self.intent_override = intent;
    }

    /// The settings.
    pub fn config(&self) -> &WorldConfig {
        &self.config
    }

    /// The plant.
    pub fn plant(&self) -> &Plant {
        self.plant.plant()
    }

    /// The plant with its effects (servo, backlash, creep, motion capture).
    pub fn effect_plant(&self) -> &EffectPlant {
        &self.plant
    }

    /// Plant state.
    pub fn state(&self) -> &PlantState {
        self.plant.plant().state()
    }

    /// The actuation applied to the plant now, rad (zero while torque is off).
    pub fn applied_phi(&self) -> Vec2 {
        if self.torque_on {
            self.phi
        } else {
            Vec2::zeros()
        }
    }

    /// The real-EEG participant, if that is the level.
    pub fn eeg_participant(&self) -> Option<&EegParticipant> {
        match &self.participant {
            Participant::Eeg(p) => Some(p),
            _ => None,
        }
    }

    /// What the real-EEG participant played between the samples at `t_first_secs` and
    /// `t_last_secs` (engine time; sample `k` is at `k / EEG_RATE_HZ`), if it is the level and
    /// those samples are still in its history.
    pub fn eeg_played_over(
        &self,
        t_first_secs: f64,
        t_last_secs: f64,
    ) -> Option<crate::sim::eeg_participant::Played> {
        let p = self.eeg_participant()?;
        let k = |t: f64| (t * EEG_RATE_HZ).round();
        let (a, b) = (k(t_first_secs), k(t_last_secs));
        (a >= 0.0 && b >= a).then(|| p.played_over(a as u64, b as u64))?
    }

    /// The last event the Engine rejected in [`SimWorld::step`], if any.
    pub fn last_error(&self) -> Option<&EngineError> {
        self.last_error.as_ref()
    }
}

/// The value a 16-bit EDF signal with physical limits `pmin`..`pmax` stores for `x_uv`: the
/// nearest of its 65536 levels, clipped to the range (the same arithmetic as the EDF reader's
/// digital → physical map, so writing and reading back gives exactly this value).
pub fn quantize_edf_uv(x_uv: f64, pmin: f64, pmax: f64) -> f64 {
    let (dmin, dmax) = (f64::from(i16::MIN), f64::from(i16::MAX));
    let x = if x_uv.is_nan() { 0.0 } else { x_uv };
    let d = ((x - pmin) * ((dmax - dmin) / (pmax - pmin)) + dmin)
        .round()
        .clamp(dmin, dmax);
    (d - dmin) * (pmax - pmin) / (dmax - dmin) + pmin
}

fn vec3(v: &Vec3) -> [f64; 3] {
    [v[0], v[1], v[2]]
}
