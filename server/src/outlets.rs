//! LSL outlets of the live console: classifier labels, timeline markers (cues, protocol events)
//! and robot state, published so that LabRecorder (or any LSL client) records them beside the
//! EEG, as OpenViBE's and ROS's bridges do.
//!
//! Invariants: publishing never blocks the control loop (liblsl-style outlets buffer and
//! return) and a failed push is counted, never fatal. Times are on the LSL clock: with the
//! engine clock at real time (`clock_speed = 1`) each item carries its engine time mapped by the
//! offset measured at start (a cue is stamped with its EEG-clock time, a label with its arrival,
//! the robot state with its tick); with a sped-up simulated clock that mapping is meaningless,
//! so items are stamped when published.

use std::time::Instant;

use softbci_core::bmi::ImageryClass;
use softbci_core::engine::{Engine, LabelSource, Output};
use softbci_hardware::lsl::{LslOutletConfig, LslOutlets, RobotStateSample, lsl_clock};

use crate::sources::SourceError;
use crate::wire;

/// `[outlets]` validated: which streams to publish and how often.
#[derive(Debug, Clone, PartialEq)]
pub struct OutletSettings {
    /// Stream names and source ids.
    pub streams: LslOutletConfig,
    /// Robot-state samples per second of engine time.
    pub robot_state_hz: f64,
}

/// The running outlets.
pub struct Publisher {
    outlets: LslOutlets,
    /// `lsl_clock − engine time`, when the engine clock runs at real time.
    lsl_from_engine_secs: Option<f64>,
    robot_period_secs: f64,
    next_robot_secs: f64,
    /// Pushes that failed (counted, not fatal).
    pub errors: u64,
}

impl std::fmt::Debug for Publisher {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("Publisher")
            .field("outlets", &self.outlets)
            .field("errors", &self.errors)
            .finish_non_exhaustive()
    }
}

/// One label pair as the marker text of the label stream: compact JSON, e.g.
/// `{"imagery":true,"p_imagery":0.81,"clench":false,"p_jaw":0.07,"source":"decoder"}`
/// (probabilities are `null` when the classifier reports none, as OpenViBE's labels).
pub fn label_text(pair: &softbci_core::bmi::LabelPair, source: LabelSource) -> String {
    serde_json::json!({
        "imagery": matches!(pair.imagery, ImageryClass::Imagery),
        "p_imagery": pair.imagery_probability,
        "clench": pair.clench,
        "p_jaw": pair.jaw_probability,
        "source": match source {
            LabelSource::Decoder => "decoder",
            LabelSource::External => "external",
        },
    })
    .to_string()
}

impl Publisher {
    /// Opens the three outlets. `origin` and `clock_speed` describe the engine clock.
    ///
    /// # Errors
    /// [`SourceError::Lsl`] if an outlet cannot be created.
    pub fn open(
        settings: &OutletSettings,
        origin: Instant,
        clock_speed: f64,
    ) -> Result<Self, SourceError> {
        let outlets = LslOutlets::open(&settings.streams)
            .map_err(|e| SourceError::Lsl(format!("opening the outlets: {e}")))?;
        let real_time = (clock_speed - 1.0).abs() < 1e-12;
        let lsl_from_engine_secs = real_time.then(|| lsl_clock() - origin.elapsed().as_secs_f64());
        tracing::info!(?outlets, "LSL outlets published");
        Ok(Self {
            outlets,
            lsl_from_engine_secs,
            robot_period_secs: 1.0 / settings.robot_state_hz,
            next_robot_secs: f64::NEG_INFINITY,
            errors: 0,
        })
    }

    fn stamp(&self, t_engine_secs: f64) -> Option<f64> {
        self.lsl_from_engine_secs.map(|o| t_engine_secs + o)
    }

    /// Publishes this tick's labels and markers, and the robot state when it is due.
    pub fn publish(&mut self, t_secs: f64, outputs: &[Output], engine: &Engine) {
        for o in outputs {
            let r = match o {
                Output::Labels {
                    t_secs,
                    pair,
                    source,
                    ..
                } => self
                    .outlets
                    .push_label(&label_text(pair, *source), self.stamp(*t_secs)),
                Output::Marker(m) => self
                    .outlets
                    .push_cue(&wire::MarkerMsg::from(m).text, self.stamp(m.t_secs)),
                Output::Actuation { .. } | Output::MakeSafe { .. } => Ok(()),
            };
            if r.is_err() {
                self.errors += 1;
            }
        }
        if t_secs >= self.next_robot_secs {
            // On time: keep the phase; fell behind (or first sample): restart from now.
            self.next_robot_secs = if t_secs - self.next_robot_secs < self.robot_period_secs {
                self.next_robot_secs + self.robot_period_secs
            } else {
                t_secs + self.robot_period_secs
            };
            let s = engine.snapshot();
            let nan = f64::NAN;
            let sample = RobotStateSample {
                ee_pose: s.ee.map_or([nan; 3], |p| [p.x_m, p.y_m, p.theta_rad]),
                attractor_m: s.attractor_m,
                phi_rad: s.phi_cmd_rad,
            };
            if self
                .outlets
                .push_robot_state(&sample, self.stamp(t_secs))
                .is_err()
            {
                self.errors += 1;
            }
        }
    }
}
