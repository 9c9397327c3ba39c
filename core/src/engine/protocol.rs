//! Protocols the Engine runs (calibration, setpoint regulation, ADL, free control): starting,
//! advancing and ending them.

use super::*;

/// A protocol the Engine can run.
#[derive(Debug, Clone, PartialEq)]
#[cfg_attr(feature = "serde", derive(serde::Serialize, serde::Deserialize))]
#[cfg_attr(feature = "serde", serde(tag = "kind", rename_all = "snake_case"))]
pub enum Protocol {
    /// Brain (or keyboard) control of the attractor with no protocol around it.
    FreeControl,
    /// A Graz calibration run; the attractor does not move.
    Calibration {
        /// Imagery or jaw.
        graz: Classifier,
        /// Timing and trial count.
        config: GrazConfig,
        /// Seed of the trial order.
        seed: u64,
    },
    /// Setpoint regulation: the participant moves the attractor to each setpoint
    /// (`privileged`: the controller tracks the setpoint directly, no BMI).
    Setpoint {
        /// The sequence.
        steps: Vec<SetpointStep>,
        /// Privileged baseline.
        privileged: bool,
    },
    /// The ADL push-button task: reach the button with the given (anisotropic) gains.
    Adl {
        /// Where the button is, base frame, m (shown as the goal).
        target_m: [f64; 2],
        /// Gains during the task (restored afterwards).
        gains: ImpedanceGains,
        /// Time limit, s.
        duration_secs: f64,
    },
}

impl Protocol {
    /// Short name for markers and reports.
    pub fn name(&self) -> &'static str {
        match self {
            Protocol::FreeControl => "free_control",
            Protocol::Calibration {
                graz: Classifier::Imagery,
                ..
            } => "imagery_calibration",
            Protocol::Calibration {
                graz: Classifier::Jaw,
                ..
            } => "jaw_calibration",
            Protocol::Setpoint {
                privileged: false, ..
            } => "setpoint_regulation",
            Protocol::Setpoint {
                privileged: true, ..
            } => "privileged_baseline",
            Protocol::Adl { .. } => "adl_task",
        }
    }
}

impl Engine {
    pub(super) fn start(
        &mut self,
        t: f64,
        protocol: Protocol,
        out: &mut Vec<Output>,
    ) -> Result<(), EngineError> {
        if let Some(p) = &self.protocol {
            return Err(EngineError::Conflict(format!(
                "{} is running; stop it before starting {}",
                p.spec_name,
                protocol.name()
            )));
        }
        let name = protocol.name();
        let running = match protocol {
            Protocol::FreeControl => Running::Free,
            Protocol::Calibration { graz, config, seed } => {
                let schedule = GrazSchedule::new(graz, config, seed)
                    .map_err(|e| EngineError::Invalid(e.to_string()))?;
                Running::Calibration(GrazRun::start(schedule, t))
            }
            Protocol::Setpoint { steps, privileged } => {
                if steps.is_empty() {
                    return Err(EngineError::Invalid(
                        "a setpoint sequence needs steps".into(),
                    ));
                }
                if steps.iter().any(|s| {
                    !(s.p_m.iter().all(|v| v.is_finite())
                        && s.duration_secs.is_finite()
                        && s.duration_secs > 0.0)
                }) {
                    return Err(EngineError::Invalid(
                        "setpoints must be finite with positive durations".into(),
                    ));
                }
                Running::Setpoint {
                    run: SetpointRun::start(steps, self.config.success_radius_m, t),
                    privileged,
                }
            }
            Protocol::Adl {
                target_m,
                gains,
                duration_secs,
            } => {
                if !(target_m.iter().all(|v| v.is_finite())
                    && duration_secs.is_finite()
                    && duration_secs > 0.0)
                {
                    return Err(EngineError::Invalid(
                        "ADL target must be finite and the duration positive".into(),
                    ));
                }
                let restore = self
                    .transition
                    .map_or(*self.controller.gains(), |tr| *tr.target());
                self.set_gains_at_once(gains);
                self.goal_m = Some(target_m);
                Running::Adl {
                    restore,
                    until_secs: t + duration_secs,
                }
            }
        };
        self.finished_setpoint = None;
        self.integral_m = Vec2::zeros();
        self.protocol = Some(ActiveProtocol {
            spec_name: name,
            started_secs: t,
            running,
            last_graz: None,
            last_step: None,
        });
        out.push(marker(
            t,
            MarkerKind::ProtocolStarted {
                name: name.to_string(),
            },
        ));
        // Markers due at the start time (run start, first step) go out now.
        self.advance_protocol(t, out);
        Ok(())
    }

    pub(super) fn advance_protocol(&mut self, t: f64, out: &mut Vec<Output>) {
        let Some(p) = self.protocol.as_mut() else {
            return;
        };
        let mut finished = false;
        match &mut p.running {
            Running::Free => {}
            Running::Calibration(run) => {
                for m in run.advance(t) {
                    p.last_graz = Some(m.event);
                    out.push(Output::Marker(Marker {
                        t_secs: m.t_secs,
                        kind: MarkerKind::Graz { event: m.event },
                    }));
                }
                finished = run.finished();
            }
            Running::Setpoint { run, privileged } => {
                if let Some(i) = run.step_at(t)
                    && p.last_step != Some(i)
                {
                    p.last_step = Some(i);
                    let sp = run.steps()[i].p_m;
                    self.goal_m = Some(sp);
                    if *privileged {
                        self.planner.set_attractor(Vector2::from(sp), |q| q);
                    }
                    out.push(Output::Marker(Marker {
                        t_secs: run.step_start_secs(i).unwrap_or(t),
                        kind: MarkerKind::StepStarted {
                            index: i,
                            setpoint_m: sp,
                        },
                    }));
                }
                finished = run.finished(t);
            }
            Running::Adl { until_secs, .. } => finished = t >= *until_secs,
        }
        if finished {
            self.end_protocol(t, true, out);
        }
    }

    pub(super) fn end_protocol(&mut self, t: f64, completed: bool, out: &mut Vec<Output>) {
        let Some(p) = self.protocol.take() else {
            return;
        };
        if let Running::Adl { restore, .. } = &p.running {
            self.set_gains_at_once(*restore);
        }
        if let Running::Setpoint { run, .. } = &p.running {
            self.finished_setpoint = Some(run.report());
        }
        self.goal_m = None;
        out.push(Output::Marker(Marker {
            t_secs: t,
            kind: MarkerKind::ProtocolEnded {
                name: p.spec_name.to_string(),
                completed,
            },
        }));
    }

    pub(super) fn protocol_status(&self, p: &ActiveProtocol) -> ProtocolStatus {
        let t = self.last_t;
        let mut st = ProtocolStatus {
            name: p.spec_name.to_string(),
            started_secs: p.started_secs,
            index: 0,
            total: 1,
            cue: None,
            graz_event: p.last_graz,
            in_step_secs: t - p.started_secs,
            duration_secs: 0.0,
        };
        match &p.running {
            Running::Free => {}
            Running::Calibration(run) => {
                let s = run.schedule();
                st.total = s.trials.len();
                st.duration_secs = s.duration_secs;
                st.index = run.current_trial().unwrap_or(0);
                st.cue = match p.last_graz {
                    Some(GrazEvent::Cue { class, .. }) => Some(class),
                    _ => None,
                };
                if let Some(tr) = run.current_trial().and_then(|i| s.trials.get(i)) {
                    st.in_step_secs = t - (run.t0_secs() + tr.start_secs);
                }
            }
            Running::Setpoint { run, .. } => {
                st.total = run.steps().len();
                st.duration_secs = run.duration_secs();
                if let Some(i) = p.last_step {
                    st.index = i;
                    st.in_step_secs = t - run.step_start_secs(i).unwrap_or(p.started_secs);
                }
            }
            Running::Adl { until_secs, .. } => {
                st.duration_secs = until_secs - p.started_secs;
            }
        }
        st
    }

    /// During a calibration run: the class whose task period (cue onset to trial end) contains
    /// `t_secs`, and its cue onset — what a participant watching a perfectly timed cue screen
    /// would be doing at that instant. Simulated participants use it per EEG sample so their
    /// timing does not depend on the control tick.
    pub fn calibration_task_at(
        &self,
        t_secs: f64,
    ) -> Option<(crate::experiment::graz::CueClass, f64)> {
        let Some(ActiveProtocol {
            running: Running::Calibration(run),
            ..
        }) = self.protocol.as_ref()
        else {
            return None;
        };
        let s = run.schedule();
        let rel = t_secs - run.t0_secs();
        let i = s.trials.partition_point(|tr| tr.cue_secs <= rel);
        let tr = s.trials.get(i.checked_sub(1)?)?;
        (rel < tr.start_secs + s.config.trial_secs)
            .then_some((tr.class, run.t0_secs() + tr.cue_secs))
    }
}
