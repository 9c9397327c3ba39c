//! The control tick: gains and presets, the impedance step, actuation out, safe modes.

use super::*;

impl Engine {
    /// Selects preset `index`: refused while the robot is stopped (e-stop, fault, safe pose
    /// loss) or the presets are locked; otherwise the stiffness starts moving to it on the next
    /// tick at the rate limit.
    pub(super) fn select_preset(
        &mut self,
        t: f64,
        index: usize,
        by_jaw: bool,
        out: &mut Vec<Output>,
    ) -> Result<(), EngineError> {
        if matches!(
            self.mode,
            Mode::EStopped | Mode::Faulted { .. } | Mode::PoseLost { safe: true }
        ) {
            return Err(EngineError::Conflict(
                "the robot is stopped (e-stop, fault or pose loss); resume before switching presets"
                    .into(),
            ));
        }
        if self.presets.locked() {
            return Err(EngineError::Conflict(
                "the presets are locked by the experimenter".into(),
            ));
        }
        let (Some(target), Some(name)) =
            (self.presets.gains(index), self.presets.shared_name(index))
        else {
            return Err(EngineError::Invalid(format!("no preset {index}")));
        };
        self.transition = Some(GainTransition::new(*self.controller.gains(), target));
        self.presets.set_active(Some(index));
        out.push(marker(t, MarkerKind::PresetChanged { name, by_jaw }));
        Ok(())
    }

    /// The gains of the control tick at `t`: one rate-limited step of a running preset
    /// transition, and (optionally) the stiff axis turned along the estimated contact normal.
    pub(super) fn step_gains(&mut self, t: f64, out: &mut Vec<Output>) {
        let dt = 1.0 / self.config.control_rate_hz;
        if let Some(tr) = self.transition.as_mut() {
            let g = tr.advance(dt, self.config.stiffness_rate_n_per_m_per_s);
            if tr.done() {
                self.transition = None;
            }
            self.set_gains(g);
        }
        if !self.config.contact.enabled {
            return;
        }
        let (Some(c), Some(m)) = (self.control, self.measurement) else {
            return;
        };
        let was = self.contact.estimate().in_contact;
        let est = self.contact.update(
            dt,
            &Vec2::new(c.f_n[0], c.f_n[1]),
            &Vec2::new(m.pose_dot[0], m.pose_dot[1]),
        );
        if est.in_contact != was {
            out.push(marker(
                t,
                MarkerKind::Contact {
                    in_contact: est.in_contact,
                    normal_rad: est.normal_rad,
                },
            ));
        }
        let (true, Some(normal), Some(i), false) = (
            self.config.contact.orient_stiffness,
            est.normal_rad,
            self.presets.active(),
            self.presets.locked(),
        ) else {
            return;
        };
        let Some(p) = self.presets.get(i).filter(|p| !p.is_isotropic()) else {
            return;
        };
        // The stiff axis is a line: θ and θ + π are the same stiffness.
        let aimed = self
            .transition
            .map_or(*self.controller.gains(), |tr| *tr.target());
        let k = aimed.kp();
        // Direction of the larger eigenvalue; θ⊥ is across it when k⊥ < k∥.
        let mut theta_now = 0.5 * (2.0 * k[(0, 1)]).atan2(k[(0, 0)] - k[(1, 1)]);
        if p.k_perp_n_per_m < p.k_par_n_per_m {
            theta_now += std::f64::consts::FRAC_PI_2;
        }
        let d = normal - theta_now;
        let d = d.sin().atan2(d.cos());
        let d = if d > std::f64::consts::FRAC_PI_2 {
            d - std::f64::consts::PI
        } else if d < -std::f64::consts::FRAC_PI_2 {
            d + std::f64::consts::PI
        } else {
            d
        };
        if d.abs() > ORIENT_DEADBAND_RAD
            && let Ok(g) = p.gains_at(normal)
        {
            self.transition = Some(GainTransition::new(*self.controller.gains(), g));
        }
    }

    /// Puts `g` in force. The integral action keeps its *force* `Kp·o`, not its shift `o`
    /// (`o ← Kp_new⁻¹ · Kp_old · o`, then bounded again): a shift grown along a compliant axis
    /// (large, at 50 N/m) would otherwise pull six times harder the tick the stiffness there
    /// rises to 300 N/m, yanking a pressed end effector off the cap. Every gain change goes
    /// through here.
    pub(super) fn set_gains(&mut self, g: ImpedanceGains) {
        let before = *self.controller.gains().kp();
        self.controller.set_gains(g);
        let o = self.integral_m;
        if o == Vec2::zeros() || before == *g.kp() {
            return;
        }
        let Some(inv) = g.kp().try_inverse() else {
            return;
        };
        let bound = self.config.integral.max_offset_m;
        self.integral_m = (inv * (before * o)).map(|v| v.clamp(-bound, bound));
    }

    /// Puts `g` in force at once (no transition): any transition in progress is dropped and the
    /// preset bank marks the preset `g` is, if any.
    pub(super) fn set_gains_at_once(&mut self, g: ImpedanceGains) {
        self.set_gains(g);
        self.transition = None;
        self.presets.set_active(self.presets.matching(&g));
    }

    pub(super) fn tick(&mut self, t: f64, out: &mut Vec<Output>) {
        self.counters.ticks += 1;
        self.last_tick_t = Some(t);
        self.advance_protocol(t, out);
        self.update_holds(t, out);
        match self.mode {
            Mode::EStopped | Mode::Faulted { .. } | Mode::WaitingForRobot => return,
            Mode::PoseLost { safe: true } => return,
            _ => {}
        }
        if self.holds.no_pose {
            match self.config.on_pose_loss {
                PoseLossPolicy::Hold => {
                    self.mode = Mode::PoseLost { safe: false };
                    self.emit_actuation(t, out);
                }
                PoseLossPolicy::MakeSafe => {
                    self.enter_safe(t, Mode::PoseLost { safe: true }, SafeReason::PoseLost, out);
                }
            }
            return;
        }
        let Some(m) = self.measurement else {
            return;
        };
        let p_des = match &self.protocol {
            Some(ActiveProtocol {
                running:
                    Running::Setpoint {
                        privileged: true, ..
                    },
                ..
            }) => self
                .goal_m
                .map_or(self.planner.attractor_m(), Vector2::from),
            _ => self.planner.attractor_m(),
        };
        self.step_gains(t, out);
        let p_des = self.with_integral(p_des, &m);
        let phi_now = self.phi_present.map_or(self.phi_cmd, Vec2::from);
        let input = ControlInput {
            q: m.q,
            q_dot: m.q_dot,
            x_ee: m.pose.to_vector(),
            x_ee_dot: m.pose_dot,
            phi_rad: phi_now,
            p_des_m: p_des,
        };
        match self.controller.step(&input) {
            Ok(o) => {
                self.phi_cmd = o.phi_cmd_rad;
                self.phi_unsat = o.phi_unsat_rad;
                self.control = Some(ControlSummary::from_output(&o));
            }
            Err(e) => {
                // Kept without formatting: the tick does not allocate.
                self.counters.control_failures += 1;
                self.last_control_error = Some((t, e));
            }
        }
        self.emit_actuation(t, out);
    }

    pub(super) fn emit_actuation(&mut self, t: f64, out: &mut Vec<Output>) {
        out.push(Output::Actuation {
            t_secs: t,
            phi_rad: [self.phi_cmd[0], self.phi_cmd[1]],
        });
        self.counters.actuations += 1;
        for k in 0..self.pending_len {
            let (t_end, t_arrival) = self.pending[k];
            self.lat_tick.record(t - t_arrival);
            if t_end.is_finite() {
                self.lat_acq.record(t_arrival - t_end);
            }
            if self.in_flight_len == PENDING {
                // Nobody acknowledges writes (or far too late): keep the newest.
                self.in_flight.copy_within(1.., 0);
                self.in_flight_len -= 1;
            }
            self.in_flight[self.in_flight_len] = (t_end, t);
            self.in_flight_len += 1;
        }
        self.pending_len = 0;
    }

    /// The command of `t_command` (and every earlier one) is on the robot.
    pub(super) fn on_written(&mut self, t_command: f64, t_written: f64) {
        let mut kept = 0;
        for k in 0..self.in_flight_len {
            let (t_end, t_tick) = self.in_flight[k];
            if t_tick <= t_command {
                self.lat_servo.record(t_written - t_tick);
                if t_end.is_finite() {
                    self.lat_e2e.record(t_written - t_end);
                }
            } else {
                self.in_flight[kept] = self.in_flight[k];
                kept += 1;
            }
        }
        self.in_flight_len = kept;
    }

    /// Whether a label has moved the attractor since the last actuation command, so a control
    /// tick now would act on it (a driver may run one at once instead of waiting for the next
    /// period). False while the robot is safe or waiting.
    pub fn control_step_due(&self) -> bool {
        self.pending_len > 0 && matches!(self.mode, Mode::Running)
    }

    /// `p_des` shifted by the integral action (see [`IntegralConfig`]), updated for this tick.
    fn with_integral(&mut self, p_des: Vec2, m: &Measurement) -> Vec2 {
        let c = self.config.integral;
        if c.gain_per_s == 0.0 {
            return p_des;
        }
        if self.config.contact.enabled && self.contact.estimate().in_contact {
            self.integral_m = Vec2::zeros();
            return p_des;
        }
        let dt = 1.0 / self.config.control_rate_hz;
        let error = p_des - m.pose.position();
        self.integral_m = (self.integral_m + error * (c.gain_per_s * dt))
            .map(|v| v.clamp(-c.max_offset_m, c.max_offset_m));
        p_des + self.integral_m
    }

    pub(super) fn enter_safe(
        &mut self,
        t: f64,
        mode: Mode,
        reason: SafeReason,
        out: &mut Vec<Output>,
    ) {
        let already_safe = matches!(
            self.mode,
            Mode::EStopped | Mode::Faulted { .. } | Mode::PoseLost { safe: true }
        );
        self.mode = mode;
        self.pending_len = 0;
        self.in_flight_len = 0;
        self.integral_m = Vec2::zeros();
        if !already_safe || !self.safe_emitted {
            self.safe_emitted = true;
            out.push(Output::MakeSafe { t_secs: t, reason });
        }
    }
}
