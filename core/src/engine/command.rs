//! Operator commands: what each [`Command`] changes and when it is refused.

use super::*;

impl Engine {
    pub(super) fn command(
        &mut self,
        t: f64,
        cmd: Command,
        out: &mut Vec<Output>,
    ) -> Result<(), EngineError> {
        match cmd {
            Command::SetGains(g) => {
                self.set_gains_at_once(g);
                self.base_gains = g;
                out.push(marker(t, MarkerKind::GainsChanged));
            }
            Command::UpdatePlanner(patch) => {
                let cfg = patch.apply(self.planner.config());
                self.command(t, Command::SetPlanner(cfg), out)?;
            }
            Command::SetPlanner(cfg) => {
                let ws = &self.workspace;
                self.planner
                    .set_config(cfg)
                    .map_err(|e| EngineError::Invalid(e.to_string()))?;
                if cfg.clamp_to_workspace {
                    let p = self.planner.attractor_m();
                    self.planner.set_attractor(p, |q| ws.clamp(&q));
                }
                out.push(marker(t, MarkerKind::PlannerChanged));
            }
            Command::SetGoal(goal) => {
                if goal.is_some_and(|g| !g.iter().all(|v| v.is_finite())) {
                    return Err(EngineError::NonFinite { what: "goal" });
                }
                if matches!(
                    self.protocol.as_ref().map(|p| &p.running),
                    Some(Running::Setpoint { .. } | Running::Adl { .. })
                ) {
                    return Err(EngineError::Conflict(
                        "the running protocol sets the goal; stop it first".into(),
                    ));
                }
                self.goal_m = goal;
            }
            Command::SetAttractor(p) => {
                if !p.iter().all(|v| v.is_finite()) {
                    return Err(EngineError::NonFinite { what: "attractor" });
                }
                let ws = &self.workspace;
                self.planner
                    .set_attractor(Vector2::from(p), |q| ws.clamp(&q));
            }
            Command::Start(protocol) => self.start(t, protocol, out)?,
            Command::Stop => {
                if self.protocol.is_none() {
                    return Err(EngineError::Conflict("no protocol is running".into()));
                }
                self.end_protocol(t, false, out);
            }
            Command::EStop => {
                self.enter_safe(t, Mode::EStopped, SafeReason::EStop, out);
                out.push(marker(t, MarkerKind::EStop));
            }
            Command::Resume => {
                if !matches!(
                    self.mode,
                    Mode::EStopped | Mode::Faulted { .. } | Mode::PoseLost { safe: true }
                ) {
                    return Err(EngineError::Conflict("nothing to resume from".into()));
                }
                self.safe_emitted = false;
                self.integral_m = Vec2::zeros();
                self.mode = if self.measurement.is_some() {
                    Mode::Running
                } else {
                    Mode::WaitingForRobot
                };
                // Start from where the robot is, so resuming never jumps.
                if let Some(m) = self.measurement {
                    let ws = &self.workspace;
                    self.planner
                        .set_attractor(m.pose.position(), |q| ws.clamp(&q));
                }
                out.push(marker(t, MarkerKind::Resumed));
            }
            Command::Key(key) => {
                if !self.keyboard {
                    return Err(EngineError::Conflict(
                        "keyboard control is not enabled by the operator".into(),
                    ));
                }
                if !matches!(self.mode, Mode::Running) {
                    return Err(EngineError::Conflict(format!(
                        "the robot is not running ({:?})",
                        self.mode
                    )));
                }
                let ws = &self.workspace;
                match key {
                    KeyInput::Positive | KeyInput::Negative => {
                        let sign = if key == KeyInput::Positive { 1.0 } else { -1.0 };
                        if self
                            .planner
                            .nudge(sign, |p| ws.clamp(&p))
                            .no_motion
                            .is_none()
                            && self.pending_len < PENDING
                        {
                            self.pending[self.pending_len] = (f64::NAN, t);
                            self.pending_len += 1;
                        }
                    }
                    KeyInput::SwitchAxis => {
                        let axis = self.planner.axis().toggled();
                        self.planner.set_axis(axis);
                        out.push(marker(
                            t,
                            MarkerKind::AxisChanged {
                                axis,
                                by_jaw: false,
                            },
                        ));
                    }
                }
            }
            Command::SetKeyboard(on) => self.keyboard = on,
            Command::LoadDecoder(model) => {
                let d = StreamingDecoder::new(&model)
                    .map_err(|e| EngineError::Invalid(format!("decoder: {e}")))?;
                self.eeg_period_secs = 1.0 / d.fs_hz();
                self.decoder = Some(d);
                self.decoder_model = Some(model);
                out.push(marker(t, MarkerKind::Decoder { loaded: true }));
            }
            Command::RestartDecoder => {
                if let Some(model) = &self.decoder_model {
                    self.decoder = Some(
                        StreamingDecoder::new(model)
                            .map_err(|e| EngineError::Invalid(format!("decoder: {e}")))?,
                    );
                }
            }
            Command::UnloadDecoder => {
                self.decoder = None;
                self.decoder_model = None;
                out.push(marker(t, MarkerKind::Decoder { loaded: false }));
            }
            Command::SelectPreset(name) => {
                let i = self
                    .presets
                    .index_of(&name)
                    .map_err(|e| EngineError::NotFound(e.to_string()))?;
                self.select_preset(t, i, false, out)?;
            }
            Command::CyclePreset => {
                let i = self.presets.next_in_cycle();
                self.select_preset(t, i, false, out)?;
            }
            Command::SetPresetLock(locked) => {
                if self.presets.locked() != locked {
                    self.presets.set_locked(locked);
                    self.sustained.clear();
                    out.push(marker(t, MarkerKind::PresetLock { locked }));
                }
            }
            Command::SetPresets(bank) => {
                let mut bank = *bank;
                bank.set_locked(self.presets.locked());
                // The active preset stays active only if it still exists with the same gains.
                let target = self
                    .transition
                    .map_or(*self.controller.gains(), |tr| *tr.target());
                bank.set_active(bank.matching(&target));
                self.presets = bank;
                out.push(marker(t, MarkerKind::PresetsEdited));
            }
            Command::SetContact(c) => {
                c.validate().map_err(EngineError::Invalid)?;
                self.config.contact = c;
                self.contact = ContactEstimator::new(c);
            }
        }
        Ok(())
    }
}
