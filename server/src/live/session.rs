//! Sessions: what a start request means (protocol, decoder), opening and closing the recorder,
//! and what of every output goes into the recording.

use super::*;

pub(super) struct ActiveSession {
    pub(super) recorder: Option<Recorder>,
    pub(super) kind: SessionKind,
    pub(super) protocol: String,
    pub(super) manifest: Manifest,
    /// The simulated push button of an ADL session with the simulated robot.
    pub(super) button: Option<LiveButton>,
}

impl ControlLoop {
    pub(super) fn load_decoder(
        &mut self,
        t: f64,
        model: Box<TrainedDecoder>,
        source: String,
        cv: (Option<f64>, Option<f64>),
        out: &mut Vec<Output>,
    ) -> Result<(), EngineError> {
        let info = wire::ModelInfo {
            source,
            imagery: model.imagery.is_some(),
            jaw: model.jaw.is_some(),
            imagery_cv_accuracy: cv.0,
            jaw_cv_accuracy: cv.1,
        };
        self.engine
            .handle(t, Event::Command(Command::LoadDecoder(model)), out)?;
        self.model = Some(info);
        Ok(())
    }

    pub(super) fn protocol_for(&self, req: &StartSessionRequest) -> Result<Protocol, SessionError> {
        let seed = req.seed.unwrap_or(1);
        let bad = |m: String| SessionError::Invalid(m);
        let config = GrazConfig {
            trials_per_class: req
                .trials_per_class
                .unwrap_or(self.config.calibration.trials_per_class),
            ..self.config.calibration
        };
        // Checked for every kind (as the OpenAPI document says), like `step_secs` below.
        config.validate().map_err(|e| bad(e.to_string()))?;
        let graz = |kind| -> Result<Protocol, SessionError> {
            Ok(Protocol::Calibration {
                graz: kind,
                config,
                seed,
            })
        };
        let step_secs = req.step_secs.unwrap_or(60.0);
        if !(step_secs.is_finite() && (1.0..=3600.0).contains(&step_secs)) {
            return Err(bad(format!(
                "step_secs must be in [1, 3600], got {step_secs}"
            )));
        }
        // Checked for every kind, like `step_secs`: an invalid value is refused even where
        // it would not be used.
        if let Some(d) = req.duration_secs
            && !(d.is_finite() && d > 0.0)
        {
            return Err(bad(format!("duration_secs must be positive, got {d}")));
        }
        let steps = || -> Result<Vec<_>, SessionError> {
            match req.setpoints.unwrap_or_default() {
                Setpoints::Paper => Ok(paper_sequence(step_secs)),
                Setpoints::Random => {
                    let params = &self.engine.config().params;
                    let model = self.engine.model();
                    let phi_max = params.phi_max_rad[0];
                    Ok(random_sequence(seed, 9, step_secs, phi_max, 0.6, |phi| {
                        softbci_core::sim::steady::solve_static(
                            model,
                            &softbci_core::model::Vec2::from(phi),
                            &softbci_core::sim::steady::StaticOptions::default(),
                        )
                        .ok()
                        .map(|s| [s.pose.x_m, s.pose.y_m])
                    }))
                }
            }
        };
        match req.kind {
            SessionKind::ImageryCalibration => graz(Classifier::Imagery),
            SessionKind::JawCalibration => graz(Classifier::Jaw),
            SessionKind::FreeControl => Ok(Protocol::FreeControl),
            SessionKind::SetpointRegulation => Ok(Protocol::Setpoint {
                steps: steps()?,
                privileged: false,
            }),
            SessionKind::PrivilegedBaseline => Ok(Protocol::Setpoint {
                steps: steps()?,
                privileged: true,
            }),
            SessionKind::AdlTask => {
                let duration_secs = req.duration_secs.unwrap_or(120.0);
                Ok(AdlTask {
                    duration_secs,
                    ..AdlTask::default()
                }
                .protocol())
            }
        }
    }

    pub(super) fn start_session(
        &mut self,
        t: f64,
        req: StartSessionRequest,
        study: Option<(String, record::StudyRef)>,
    ) -> Result<Manifest, SessionError> {
        if let Some(s) = &self.session {
            return Err(SessionError::Busy(s.manifest.folder.clone()));
        }
        let protocol = self.protocol_for(&req)?;
        let protocol_name = protocol.name().to_owned();
        let model_json = self
            .engine
            .decoder_model()
            .and_then(|m| serde_json::to_string_pretty(m).ok());
        let spec = SessionSpec {
            kind: req.kind,
            note: req.note.clone(),
            settings: serde_json::json!({
                "request": req,
                "config": self.config.settings_json,
                "participant_seed": self.config.world.seed,
                "clock_speed": self.clock_speed,
            }),
            eeg_rate_hz: softbci_core::sim::participant::EEG_RATE_HZ,
            model_json,
            participant: study.as_ref().map(|(p, _)| p.clone()),
            study: study.map(|(_, s)| s),
        };
        let recorder = if self.config.record {
            Some(
                Recorder::start(&self.config.recordings, spec, t)
                    .map_err(|e| SessionError::Record(e.to_string()))?,
            )
        } else {
            None
        };
        let mut out = Vec::new();
        // The recording's first EEG sample is the decoder's first: replays match bit for bit.
        let _ = self
            .engine
            .handle(t, Event::Command(Command::RestartDecoder), &mut out);
        if let Err(e) = self
            .engine
            .handle(t, Event::Command(Command::Start(protocol)), &mut out)
        {
            if let Some(r) = recorder {
                r.close(false);
            }
            return Err(SessionError::Invalid(e.to_string()));
        }
        let folder = recorder.as_ref().map_or_else(String::new, Recorder::name);
        let manifest = recorder
            .as_ref()
            .and_then(|r| Manifest::read(r.folder()).ok())
            .unwrap_or_else(|| placeholder_manifest(&folder, req.kind));
        // The button exists only in the simulated world; on the rig it is the real object.
        let button = (protocol_name == "adl_task" && self.world.is_some())
            .then(|| ButtonTask::new(ButtonConfig::default(), t).map(LiveButton))
            .transpose()
            .map_err(|e| SessionError::Invalid(e.to_string()))?;
        self.session = Some(ActiveSession {
            recorder,
            kind: req.kind,
            protocol: protocol_name,
            manifest: manifest.clone(),
            button,
        });
        // Published and recorded with this tick's outputs.
        self.out.extend(out);
        tracing::info!(folder = %folder, "session started");
        Ok(manifest)
    }

    pub(super) fn close_session(&mut self, t: f64, complete: bool) -> Option<Manifest> {
        let session = self.session.take()?;
        let manifest = match session.recorder {
            Some(mut r) => {
                if let Some(LiveButton(b)) = &session.button {
                    r.send(RecMsg::Line(Entry::AdlReport {
                        t_secs: t,
                        button: *b.button.config(),
                        report: b.monitor.report(),
                    }));
                }
                r.send(RecMsg::Line(Entry::SessionEnd {
                    t_secs: t,
                    complete,
                }));
                r.close(complete)
            }
            None => Some(session.manifest),
        };
        if let Some(m) = &manifest {
            tracing::info!(folder = %m.folder, status = %m.status, "session closed");
        }
        manifest
    }

    pub(super) fn record(&mut self, t: f64, outputs: &[Output]) {
        let Some(session) = self.session.as_mut() else {
            return;
        };
        let mut ended = false;
        if let Some(r) = session.recorder.as_mut() {
            if let (Some((t_first, _)), false) = (self.eeg.first(), self.eeg.is_empty()) {
                r.send(RecMsg::Eeg {
                    t_secs: t,
                    t_first_secs: *t_first,
                    frames: self.eeg.iter().map(|(_, f)| *f).collect(),
                });
            }
            for o in outputs {
                r.send(RecMsg::Line(Entry::from_output(o)));
            }
            if t - self.last_record_snapshot >= 1.0 / RECORD_SNAPSHOT_HZ {
                self.last_record_snapshot = t;
                let s = self.engine.snapshot();
                let adl = session.button.as_ref().map(LiveButton::msg);
                r.send(RecMsg::Line(Entry::state(t, &s, adl)));
            }
        }
        for o in outputs {
            if let Output::Marker(m) = o
                && let MarkerKind::ProtocolEnded { name, .. } = &m.kind
                && *name == session.protocol
            {
                ended = true;
            }
        }
        if ended {
            // The protocol ran to its end (or was stopped): the session is over.
            let m = self.close_session(t, true);
            if let Some(reply) = self.pending_stop.take() {
                let _ = reply.send(m.ok_or(SessionError::NoneRunning));
            }
        }
    }
}

pub(super) fn placeholder_manifest(folder: &str, kind: SessionKind) -> Manifest {
    Manifest {
        format: "softbci-session".into(),
        version: 1,
        folder: folder.into(),
        kind,
        status: crate::wire::SessionStatus::NotRecorded,
        started_utc: record::UtcTime::now().rfc3339(),
        ended_utc: None,
        t0_engine_secs: 0.0,
        duration_secs: 0.0,
        note: None,
        softbci_version: env!("CARGO_PKG_VERSION").into(),
        settings: serde_json::Value::Null,
        eeg: record::EegInfo {
            file: String::new(),
            rate_hz: 0.0,
            derivations: Vec::new(),
            samples: 0,
            range_uv: 0.0,
            resolution_uv: 0.0,
            tail_padding_samples: 0,
        },
        cues: Default::default(),
        dropped_messages: 0,
        padded_samples: 0,
        model_file: None,
        participant: None,
        study: None,
    }
}
