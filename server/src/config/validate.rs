//! Validation: the configuration into [`Settings`] and the device sections into `Sources`.

use super::*;

impl PresetsToml {
    /// The preset-related Engine settings (the rest default).
    fn engine_settings(&self) -> Result<EngineConfig, ConfigError> {
        let mut presets = softbci_core::control::PresetBank::new(self.preset.clone(), &self.cycle)
            .map_err(|e| invalid("presets", e.to_string()))?;
        presets.set_locked(self.locked);
        let sustained_clench = softbci_core::bmi::SustainedClenchConfig {
            enabled: self.clench_enabled,
            window_labels: self.clench_window_labels,
            ratio: self.clench_ratio,
            refractory_labels: self.clench_refractory_labels,
        };
        sustained_clench
            .validate()
            .map_err(|e| invalid("presets.clench", e))?;
        let contact = softbci_core::control::ContactConfig {
            enabled: self.contact,
            orient_stiffness: self.contact_orient,
            min_force_n: positive("presets.contact_min_force_n", self.contact_min_force_n)?,
            release_force_n: 0.5 * self.contact_min_force_n,
            ..softbci_core::control::ContactConfig::default()
        };
        contact
            .validate()
            .map_err(|e| invalid("presets.contact", e))?;
        let rate = positive("presets.rate_n_per_m_per_s", self.rate_n_per_m_per_s)?;
        Ok(EngineConfig {
            presets,
            sustained_clench,
            stiffness_rate_n_per_m_per_s: rate,
            contact,
            ..EngineConfig::default()
        })
    }
}

fn positive(key: &'static str, v: f64) -> Result<f64, ConfigError> {
    if v.is_finite() && v > 0.0 {
        Ok(v)
    } else {
        Err(invalid(
            key,
            format!("must be positive and finite, got {v}"),
        ))
    }
}

fn fraction(key: &'static str, v: f64) -> Result<f64, ConfigError> {
    if v.is_finite() && (0.0..=1.0).contains(&v) {
        Ok(v)
    } else {
        Err(invalid(key, format!("must be in [0, 1], got {v}")))
    }
}

impl Config {
    /// Validates `[sources]` and every device section, selected or not (a typo in a section
    /// that is not in use today is found before the day it is).
    ///
    /// # Errors
    /// [`ConfigError::Invalid`] naming the key.
    pub fn sources(&self) -> Result<crate::sources::Sources, ConfigError> {
        use crate::sources::{EegChoice, PoseChoice, RobotChoice};
        Self::only_sections(&self.robot, "robot", &["dynamixel"])?;
        Self::only_sections(&self.pose, "pose", &["natnet"])?;
        Self::only_sections(&self.eeg, "eeg", &["replay", "lsl", "openvibe"])?;
        let dynamixel = Self::section(&self.robot, "dynamixel", "robot.dynamixel")?;
        let natnet = Self::section(&self.pose, "natnet", "pose.natnet")?;
        let replay: crate::sources::ReplaySourceConfig =
            Self::section(&self.eeg, "replay", "eeg.replay")?;
        let lsl = Self::section(&self.eeg, "lsl", "eeg.lsl")?;
        let openvibe = Self::section(&self.eeg, "openvibe", "eeg.openvibe")?;
        let streams = self
            .outlets
            .lsl_streams
            .clone()
            .try_into()
            .map_err(|e: toml::de::Error| invalid("outlets.lsl_streams", e.to_string()))?;
        let robot = match self.sources.robot {
            RobotSource::Sim => RobotChoice::Sim,
            RobotSource::Dynamixel => RobotChoice::Dynamixel(Box::new(dynamixel)),
        };
        let pose = match self.sources.pose {
            PoseSource::Sim => PoseChoice::Sim,
            PoseSource::NatNet => PoseChoice::NatNet(Box::new(natnet)),
        };
        match (&robot, &pose) {
            (RobotChoice::Sim, PoseChoice::NatNet(_)) => {
                return Err(invalid(
                    "sources.pose",
                    "the simulated robot has no markers: use pose = \"sim\" with robot = \"sim\"",
                ));
            }
            (RobotChoice::Dynamixel(_), PoseChoice::Sim) => {
                return Err(invalid(
                    "sources.pose",
                    "the real robot needs motion capture: use pose = \"natnet\" with robot = \"dynamixel\"",
                ));
            }
            _ => {}
        }
        let eeg = match self.sources.eeg {
            EegSource::Simulated => EegChoice::Simulated,
            EegSource::None => EegChoice::None,
            EegSource::Replay => {
                if replay.file.as_os_str().is_empty() {
                    return Err(invalid("eeg.replay.file", "name the EDF file to replay"));
                }
                EegChoice::Replay(replay)
            }
            EegSource::Lsl => EegChoice::Lsl(Box::new(lsl), self.sources.derivations.clone()),
            EegSource::OpenVibe => EegChoice::OpenVibe(Box::new(openvibe)),
        };
        if !matches!(robot, RobotChoice::Sim) && matches!(eeg, EegChoice::Simulated) {
            return Err(invalid(
                "sources.eeg",
                "the simulated participant drives the simulated robot only; choose lsl, openvibe or replay",
            ));
        }
        let outlets = if self.outlets.lsl {
            let robot_state_hz = positive("outlets.robot_state_hz", self.outlets.robot_state_hz)?;
            if robot_state_hz > 1000.0 {
                return Err(invalid("outlets.robot_state_hz", "at most 1000 Hz"));
            }
            Some(crate::outlets::OutletSettings {
                streams,
                robot_state_hz,
            })
        } else {
            None
        };
        Ok(crate::sources::Sources {
            robot,
            pose,
            eeg,
            outlets,
        })
    }

    /// Validates into [`Settings`].
    ///
    /// # Errors
    /// [`ConfigError::Invalid`] naming the first bad key.
    pub fn validate(&self) -> Result<Settings, ConfigError> {
        let bind = self.server.bind.parse::<SocketAddr>().map_err(|e| {
            invalid(
                "server.bind",
                format!("`{}` is not an address:port ({e})", self.server.bind),
            )
        })?;
        let token = Some(self.server.token.trim().to_owned()).filter(|t| !t.is_empty());
        let snapshot_hz = positive("server.snapshot_hz", self.server.snapshot_hz)?;
        let origins = crate::http::origin::OriginPolicy::new(&self.server.allowed_origins)
            .map_err(|e| invalid("server.allowed_origins", e.to_string()))?;

        let sources = self.sources()?;
        let mut level = self.sources.participant;
        let eeg_participant = if level == ParticipantLevel::Eeg {
            let e = self.participant.eeg.clone().unwrap_or_default();
            if e.eeg_dir.is_none() || e.eeg_train_runs.is_none() || e.eeg_play_runs.is_none() {
                return Err(invalid(
                    "participant.eeg",
                    "the real-EEG participant needs eeg_dir, eeg_train_runs and eeg_play_runs",
                ));
            }
            Some(e)
        } else {
            None
        };
        if !matches!(sources.eeg, crate::sources::EegChoice::Simulated) {
            // Another source provides EEG or labels: the simulated participant stays silent.
            level = ParticipantLevel::None;
        }

        let c = &self.control;
        let rate_hz = positive("control.rate_hz", c.rate_hz)?;
        if rate_hz > 1000.0 {
            return Err(invalid("control.rate_hz", "at most 1000 Hz"));
        }
        let gains = ImpedanceGains::isotropic(c.kp_n_per_m, c.kd_ns_per_m)
            .map_err(|e| invalid("control.kp_n_per_m", e.to_string()))?;
        let lm_settings = match c.lm {
            LmVariant::Reference => LmSettings::REFERENCE,
            LmVariant::Bounded => LmSettings::TIGHT,
        };

        let p = &self.planner;
        let planner = PlannerConfig {
            step_m: p.step_mm * 1e-3,
            start_m: p.start_m,
            clamp_to_workspace: p.clamp_to_workspace,
            dead_band: p.dead_band,
            jaw: JawSwitchConfig {
                window_labels: p.jaw_window_labels,
                ratio: p.jaw_ratio,
                refractory_labels: p.jaw_refractory_labels,
            },
        };
        planner
            .validate()
            .map_err(|e| invalid("planner", e.to_string()))?;

        let plant = PlantConfig {
            damping_multiplier: positive("sim.damping_multiplier", self.sim.damping_multiplier)?,
            integrator: self.sim.integrator,
            internal_dt_secs: positive("sim.internal_dt_secs", self.sim.internal_dt_secs)?,
            ..PlantConfig::FAST
        };

        let pt = &self.participant;
        let mut label = LabelParticipantConfig {
            imagery: ConfusionModel {
                accuracy: fraction("participant.imagery_accuracy", pt.imagery_accuracy)?,
                error_correlation: fraction(
                    "participant.imagery_error_correlation",
                    pt.imagery_error_correlation,
                )?,
            },
            jaw: ConfusionModel {
                accuracy: fraction("participant.jaw_accuracy", pt.jaw_accuracy)?,
                error_correlation: fraction(
                    "participant.jaw_error_correlation",
                    pt.jaw_error_correlation,
                )?,
            },
            ..LabelParticipantConfig::default()
        };
        label.policy.reaction_secs = pt.reaction_secs.max(0.0);
        let mut signal = SignalConfig::default();
        signal.policy.reaction_secs = label.policy.reaction_secs;

        let engine = EngineConfig {
            control_rate_hz: rate_hz,
            controller: ControllerConfig {
                law: c.law.into(),
                lm: c.lm,
                lm_settings,
                ..ControllerConfig::REFERENCE
            },
            gains,
            planner,
            label_timeout_secs: positive("planner.label_timeout_secs", p.label_timeout_secs)?,
            eeg_timeout_secs: positive("planner.eeg_timeout_secs", p.eeg_timeout_secs)?,
            pose_timeout_secs: positive("control.pose_timeout_secs", c.pose_timeout_secs)?,
            label_max_age_secs: positive("planner.label_max_age_secs", p.label_max_age_secs)?,
            on_pose_loss: c.on_pose_loss,
            integral: IntegralConfig {
                gain_per_s: if c.integral_gain_per_s == 0.0 {
                    0.0
                } else {
                    positive("control.integral_gain_per_s", c.integral_gain_per_s)?
                },
                max_offset_m: positive("control.integral_max_mm", c.integral_max_mm)? * 1e-3,
            },
            ..self.presets.engine_settings()?
        };
        let effects = crate::experiment::track::load_plant(&self.sim.plant)
            .map_err(|e| invalid("sim.plant", format!("{e:#}")))?;
        let world = WorldConfig {
            plant,
            effects,
            level,
            label,
            signal,
            seed: pt.seed,
            ..WorldConfig::default()
        };
        let autostart = match self.session.autostart {
            Autostart::None => None,
            Autostart::FreeControl => Some(crate::wire::StartSessionRequest {
                kind: crate::wire::SessionKind::FreeControl,
                note: Some("started with the console".into()),
                ..Default::default()
            }),
        };
        if !(self.view.half_extent_m.is_finite() && self.view.half_extent_m > 0.0) {
            return Err(invalid("view.half_extent_m", "must be positive"));
        }
        let clock_speed = positive("server.clock_speed", self.server.clock_speed)?;
        if !(0.01..=100.0).contains(&clock_speed) {
            return Err(invalid("server.clock_speed", "must be in [0.01, 100]"));
        }
        if (clock_speed - 1.0).abs() > 1e-12 && !sources.all_simulated() {
            return Err(invalid(
                "server.clock_speed",
                "real devices run in real time: clock_speed must be 1 with hardware sources",
            ));
        }
        let realtime = crate::realtime::RealtimeConfig {
            enabled: self.server.realtime,
            priority: self.server.realtime_priority,
            cpu_affinity: self.server.cpu_affinity.clone(),
        };
        crate::realtime::validate(&realtime).map_err(|e| invalid("server", e))?;
        let step_on_label_secs = if c.step_on_label {
            let ms = c.min_step_interval_ms;
            if !(ms.is_finite() && (0.0..=1000.0).contains(&ms)) {
                return Err(invalid(
                    "control.min_step_interval_ms",
                    format!("must be in [0, 1000], got {ms}"),
                ));
            }
            Some(ms * 1e-3)
        } else {
            None
        };
        let mut world = world;
        // The Engine decodes exactly what the recording stores (see SimWorld).
        world.eeg_edf_physical_uv = Some(crate::record::eeg_physical_uv());
        self.calibration
            .validate()
            .map_err(|e| invalid("calibration", e.to_string()))?;
        crate::study::validate_protocol(&self.study).map_err(|e| invalid("study", e))?;
        Ok(Settings {
            study: self.study.clone(),
            realtime,
            step_on_label_secs,
            calibration: self.calibration,
            sources,
            clock_speed,
            record: self.session.record,
            demo_decoder: self.session.demo_decoder,
            demo_goal_secs: if self.session.demo_goal_secs.is_finite() {
                self.session.demo_goal_secs.max(0.0)
            } else {
                return Err(invalid("session.demo_goal_secs", "must be finite"));
            },
            effective_json: self.effective_json(),
            bind,
            recordings: self.server.recordings.clone(),
            token,
            snapshot_hz,
            engine,
            world,
            autostart,
            view: self.view.clone(),
            origins,
            eeg_participant,
        })
    }
}
