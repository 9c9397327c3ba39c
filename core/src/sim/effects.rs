//! A plant that is not the controller's model: [`PlantEffects`] names how the simulated robot
//! differs from the model the controller uses, and [`EffectPlant`] is a [`Plant`] with those
//! effects around it.
//!
//! The effects, each off by default (`None` or neutral), in signal order from the command:
//! 1. [`ServoConfig`]: the servos' position loop (dead time, 4096-tick goal quantisation, dead
//!    band, first-order lag, speed limit);
//! 2. [`BacklashConfig`]: play between servo horn and rod twist (a play operator);
//! 3. [`CreepConfig`]: part of a twist change reaches the rods' strain only slowly (creep);
//! 4. [`ParamMismatch`]: the plant's rods differ from the controller's (stiffness, twist
//!    elongation, rest strains, masses);
//! 5. [`MocapConfig`]: the pose measured at 200 Hz with noise, latency and dropouts.
//!
//! With every effect off, [`EffectPlant::step`] is a single [`Plant::step`] with the command:
//! results are bit-identical to a bare plant, and there is no extra cost.
//!
//! [`track_attractor`] (the impedance controller following an attractor trajectory) and
//! [`replay_actuation`] (the plant driven open loop by a twist trajectory) run such a plant on a
//! virtual clock.

use super::SimError;
use super::mismatch::ParamMismatch;
use super::mocap::{Mocap, MocapConfig, MocapFrame};
use super::plant::{ExternalForce, NoForce, Plant, PlantConfig};
use super::servo::{Backlash, BacklashConfig, Creep, CreepConfig, Servo, ServoConfig};
use crate::control::{ControlInput, ImpedanceController};
use crate::estimate::SavGolDerivative;
use crate::model::{HsaModel, HsaParams, Mat2, ModelNumerics, Pose, Vec2, Vec3};

/// An effect's setting is out of its physical range.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum EffectsError {
    /// `key` (as written in a plant file, `section.field`) is unphysical.
    #[error("plant effect `{key}`: {problem}")]
    Invalid {
        /// The key, `section.field`.
        key: &'static str,
        /// What is wrong with it.
        problem: &'static str,
    },
}

impl From<EffectsError> for SimError {
    fn from(e: EffectsError) -> Self {
        match e {
            EffectsError::Invalid { key, .. } => SimError::BadConfig { field: key },
        }
    }
}

/// How the simulated plant differs from the controller's model (every effect off by default).
#[derive(Debug, Clone, Copy, PartialEq, Default)]
#[cfg_attr(feature = "serde", derive(serde::Serialize, serde::Deserialize))]
#[cfg_attr(feature = "serde", serde(deny_unknown_fields))]
pub struct PlantEffects {
    /// Parameter mismatch of the plant's robot.
    #[cfg_attr(feature = "serde", serde(default))]
    pub mismatch: Option<ParamMismatch>,
    /// Play between servo and rod twist.
    #[cfg_attr(feature = "serde", serde(default))]
    pub backlash: Option<BacklashConfig>,
    /// The servos' position loop.
    #[cfg_attr(feature = "serde", serde(default))]
    pub servo: Option<ServoConfig>,
    /// Delayed strain of the rods under a twist change (creep).
    #[cfg_attr(feature = "serde", serde(default))]
    pub creep: Option<CreepConfig>,
    /// Motion capture (None: the controller sees the exact state).
    #[cfg_attr(feature = "serde", serde(default))]
    pub mocap: Option<MocapConfig>,
    /// How a replay of a logged run calibrates this plant (None: it does not).
    #[cfg_attr(feature = "serde", serde(default))]
    pub calibration: Option<Calibration>,
}

/// Where the plant's rest pose comes from when it replays a logged run.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
#[cfg_attr(feature = "serde", derive(serde::Serialize, serde::Deserialize))]
#[cfg_attr(feature = "serde", serde(rename_all = "snake_case"))]
pub enum RestPose {
    /// The plant's own: its parameters and rest-strain offsets.
    #[default]
    Plant,
    /// The run's first measured pose, taken as its zero ([`PlantEffects::zeroed_at_rest`]), for
    /// a run that began at rest: the rods' rest length differs by about ±1 % from run to run
    /// (σ_a,eq 0.986–1.018 in the 2023 logbook), more than a fit can place once for all runs.
    /// The rest offsets of the file then serve where no pose is measured (the live console).
    Measured,
}

/// How a replay calibrates the plant against the run it replays.
#[derive(Debug, Clone, Copy, PartialEq, Default)]
#[cfg_attr(feature = "serde", derive(serde::Serialize, serde::Deserialize))]
#[cfg_attr(feature = "serde", serde(deny_unknown_fields))]
pub struct Calibration {
    /// The rest pose of a replay.
    #[cfg_attr(feature = "serde", serde(default))]
    pub rest_pose: RestPose,
    /// In an open-loop replay only, the servo's dead time is this instead of its own, s (None:
    /// its own): the delay from a logged command's time stamp to the servo acting on it, which
    /// includes any offset between the logged command and pose clocks. A replay cannot tell the
    /// two apart; a closed loop can, because only a delay inside the loop slows it, and a closed
    /// loop has the servo's own. [`PlantEffects::for_open_loop_replay`] puts it in place.
    #[cfg_attr(feature = "serde", serde(default))]
    pub replay_dead_time_secs: Option<f64>,
    /// Where the nozzle that a logged run pressed was: the centre of its cap at rest, base
    /// frame, m (None: not known, and a replay that presses one uses the ADL task's own). The
    /// BMI study did not record it; `softbci experiment fit-plant` fits it to the ADL run's
    /// contact. It belongs to that run's rig, not to the robot: it changes nothing but where a
    /// replayed run finds its nozzle.
    #[cfg_attr(feature = "serde", serde(default))]
    pub nozzle_centre_m: Option<[f64; 2]>,
}

/// The nozzle centres a plant file may give ([`Calibration::nozzle_centre_m`]): within the
/// robot's reach, |x| ≤ 0.1 m and y in [0.05, 0.3] m.
pub const NOZZLE_CENTRE_RANGE_M: ([f64; 2], [f64; 2]) = ([-0.1, 0.05], [0.1, 0.3]);

impl PlantEffects {
    /// True if no effect is on (a [`Calibration`] alone leaves the plant nominal: it acts only
    /// in a replay with a measured pose, and zeroing moves the rest offsets).
    pub fn is_nominal(&self) -> bool {
        self.mismatch.is_none_or(|m| m.is_neutral())
            && self.backlash.is_none()
            && self.servo.is_none()
            && self.creep.is_none()
            && self.mocap.is_none()
    }

    /// Checks every effect's range.
    ///
    /// # Errors
    /// [`EffectsError::Invalid`] naming the first offending key.
    pub fn validate(&self) -> Result<(), EffectsError> {
        let bad =
            |key: &'static str, problem: &'static str| Err(EffectsError::Invalid { key, problem });
        if let Some(m) = &self.mismatch {
            m.validate()?;
        }
        if let Some(b) = &self.backlash
            && b.play_rad
                .iter()
                .any(|w| !(w.is_finite() && (0.0..=1.0).contains(w)))
        {
            return bad("backlash.play_rad", "must be in [0, 1] rad");
        }
        if let Some(s) = &self.servo {
            if !(s.time_constant_secs.is_finite() && (0.0..=10.0).contains(&s.time_constant_secs)) {
                return bad("servo.time_constant_secs", "must be in [0, 10] s");
            }
            if !(s.dead_time_secs.is_finite() && (0.0..=1.0).contains(&s.dead_time_secs)) {
                return bad("servo.dead_time_secs", "must be in [0, 1] s");
            }
            if let Some(v) = s.max_speed_rad_per_s
                && !(v.is_finite() && v > 0.0)
            {
                return bad("servo.max_speed_rad_per_s", "must be positive");
            }
            if let Some(w) = s.stall_twist_rad {
                if !(w.is_finite() && w > 0.0 && w <= 100.0) {
                    return bad("servo.stall_twist_rad", "must be in (0, 100] rad");
                }
                if s.max_speed_rad_per_s.is_none() {
                    return bad(
                        "servo.stall_twist_rad",
                        "needs servo.max_speed_rad_per_s (the no-load speed)",
                    );
                }
            }
            if let Some(n) = s.ticks_per_rev
                && n < 16
            {
                return bad("servo.ticks_per_rev", "must be at least 16");
            }
            if !(s.dead_band_rad.is_finite() && (0.0..=0.5).contains(&s.dead_band_rad)) {
                return bad("servo.dead_band_rad", "must be in [0, 0.5] rad");
            }
            if !(s.step_secs.is_finite() && s.step_secs > 0.0 && s.step_secs <= 0.01) {
                return bad("servo.step_secs", "must be in (0, 0.01] s");
            }
        }
        if let Some(c) = &self.creep {
            if c.fraction
                .iter()
                .any(|f| !(f.is_finite() && (0.0..1.0).contains(f)))
            {
                return bad("creep.fraction", "must be in [0, 1)");
            }
            if !(c.time_constant_secs.is_finite()
                && c.time_constant_secs > 0.0
                && c.time_constant_secs <= 600.0)
            {
                return bad("creep.time_constant_secs", "must be in (0, 600] s");
            }
        }
        if let Some(d) = self.calibration.and_then(|c| c.replay_dead_time_secs)
            && !(d.is_finite() && (0.0..=1.0).contains(&d))
        {
            return bad("calibration.replay_dead_time_secs", "must be in [0, 1] s");
        }
        if let Some(c) = self.calibration.and_then(|c| c.nozzle_centre_m) {
            let (lo, hi) = NOZZLE_CENTRE_RANGE_M;
            if !(0..2).all(|i| c[i].is_finite() && (lo[i]..=hi[i]).contains(&c[i])) {
                return bad(
                    "calibration.nozzle_centre_m",
                    "must be within the robot's reach: |x| <= 0.1 m, y in [0.05, 0.3] m",
                );
            }
        }
        if let Some(m) = &self.mocap {
            m.validate()?;
        }
        Ok(())
    }

    /// The plant's robot parameters for the controller's `nominal` ones.
    pub fn plant_params(&self, nominal: &HsaParams) -> HsaParams {
        match &self.mismatch {
            Some(m) => m.apply(nominal),
            None => nominal.clone(),
        }
    }

    /// These effects as an open-loop replay of a logged run uses them: the servo's dead time
    /// replaced by the calibration's [`Calibration::replay_dead_time_secs`] (an ideal servo with
    /// that dead time if there is none), which is then cleared. Unchanged without one.
    pub fn for_open_loop_replay(&self) -> PlantEffects {
        let mut out = *self;
        if let Some(c) = &mut out.calibration
            && let Some(d) = c.replay_dead_time_secs.take()
        {
            out.servo
                .get_or_insert_with(ServoConfig::default)
                .dead_time_secs = d;
        }
        out
    }

    /// The rest pose a replay asks of these effects ([`RestPose::Plant`] without a calibration).
    pub fn rest_pose(&self) -> RestPose {
        self.calibration.map_or(RestPose::Plant, |c| c.rest_pose)
    }

    /// Makes a replay ask `rest_pose` of these effects; [`RestPose::Plant`] adds no
    /// `[calibration]` where there is none (it is what none asks).
    pub fn set_rest_pose(&mut self, rest_pose: RestPose) {
        match (&mut self.calibration, rest_pose) {
            (Some(c), _) => c.rest_pose = rest_pose,
            (None, RestPose::Plant) => {}
            (None, RestPose::Measured) => {
                self.calibration = Some(Calibration {
                    rest_pose,
                    ..Calibration::default()
                });
            }
        }
    }

    /// Where the untwisted plant (the robot `nominal` with these effects' parameters) rests:
    /// its end effector's position at the static equilibrium of φ = 0, m.
    ///
    /// # Errors
    /// The plant's errors.
    pub fn rest_position_m(&self, nominal: &HsaParams) -> Result<Vec2, SimError> {
        let plant = Plant::new(self.plant_params(nominal), PlantConfig::FAST)?;
        Ok(plant.steady_state(&Vec2::zeros())?.pose.position())
    }

    /// These effects with the rest shear and axial strain offsets (both rods alike) moved so
    /// that the untwisted robot rests with its end effector at `rest_m`: the session's zero, as
    /// taken from the first motion-capture frame before any command acts. Newton on the static
    /// equilibrium at φ = 0 (x follows the rest shear, y the rest axial strain, both × l), to
    /// 1e-8 m or 8 iterations; returns the effects and the distance left, m.
    ///
    /// # Errors
    /// Offsets that leave the valid range (|σ| ≤ 0.5, a rest pose far from the robot's), or a
    /// failed static solve.
    pub fn zeroed_at_rest(
        &self,
        nominal: &HsaParams,
        rest_m: Vec2,
    ) -> Result<(PlantEffects, f64), SimError> {
        let mut out = *self;
        let l = nominal.l_m;
        let mut miss = f64::INFINITY;
        for _ in 0..8 {
            let r = rest_m - out.rest_position_m(nominal)?;
            miss = r.norm();
            if miss < 1e-8 {
                break;
            }
            let m = out.mismatch.get_or_insert_with(ParamMismatch::default);
            for j in 0..2 {
                m.sigma_sh_eq_offset[j] += r.x / l;
                m.sigma_a_eq_offset[j] += r.y / l;
            }
            out.validate()?;
        }
        Ok((out, miss))
    }
}

/// A [`Plant`] with the servo, backlash, creep and motion-capture effects around it (the
/// parameter mismatch is in the plant's parameters).
#[derive(Debug, Clone)]
pub struct EffectPlant {
    plant: Plant,
    servo: Option<Servo>,
    backlash: Option<Backlash>,
    creep: Option<Creep>,
    mocap: Option<Mocap>,
    rod_phi_rad: Vec2,
    t_secs: f64,
}

impl EffectPlant {
    /// The robot `nominal` (the controller's parameters) with `effects`, at rest (q = q̇ = 0,
    /// φ = 0) at time 0.
    ///
    /// # Errors
    /// [`SimError::BadConfig`] naming the effect key, or the plant's errors.
    pub fn new(
        nominal: &HsaParams,
        config: PlantConfig,
        effects: &PlantEffects,
    ) -> Result<Self, SimError> {
        effects.validate()?;
        let plant = Plant::new(effects.plant_params(nominal), config)?;
        Ok(Self {
            plant,
            servo: effects.servo.map(|c| Servo::new(c, Vec2::zeros())),
            backlash: effects.backlash.map(|c| Backlash::new(&c, Vec2::zeros())),
            creep: effects.creep.map(|c| Creep::new(&c, Vec2::zeros())),
            mocap: effects.mocap.map(Mocap::new),
            rod_phi_rad: Vec2::zeros(),
            t_secs: 0.0,
        })
    }

    /// The plant inside.
    pub fn plant(&self) -> &Plant {
        &self.plant
    }

    /// The twist the rods have now, rad (after servo and backlash; with creep, the twist their
    /// strain follows).
    pub fn rod_phi_rad(&self) -> Vec2 {
        self.rod_phi_rad
    }

    /// The servo angle now, rad (the command itself without a servo model).
    pub fn servo_phi_rad(&self) -> Option<Vec2> {
        self.servo.as_ref().map(Servo::angle_rad)
    }

    /// Time, s.
    pub fn time_secs(&self) -> f64 {
        self.t_secs
    }

    /// The newest motion-capture frame delivered by now (None without motion capture or
    /// before the first frame arrives).
    pub fn measured(&mut self) -> Option<MocapFrame> {
        let t = self.t_secs;
        self.mocap.as_mut().and_then(|m| m.poll(t))
    }

    /// The motion-capture system, if on.
    pub fn mocap(&self) -> Option<&Mocap> {
        self.mocap.as_ref()
    }

    /// Sends the twist command `phi_cmd_rad` now and advances by `dt_secs`.
    ///
    /// # Errors
    /// As [`Plant::step`]; the state is then unchanged up to the last completed sub-step.
    pub fn step(&mut self, phi_cmd_rad: &Vec2, dt_secs: f64) -> Result<(), SimError> {
        self.step_with_force(phi_cmd_rad, dt_secs, &NoForce)
    }

    /// As [`EffectPlant::step`] with an external force on the plant (contact), evaluated at
    /// every right-hand-side evaluation of every sub-step.
    ///
    /// # Errors
    /// As [`EffectPlant::step`].
    pub fn step_with_force<F: ExternalForce>(
        &mut self,
        phi_cmd_rad: &Vec2,
        dt_secs: f64,
        force: &F,
    ) -> Result<(), SimError> {
        if self.servo.is_none() && self.mocap.is_none() && self.creep.is_none() {
            // No sub-stepping needed: one plant step with the (backlashed) command.
            let rod = match &mut self.backlash {
                Some(b) => {
                    if phi_cmd_rad.iter().any(|v| !v.is_finite()) {
                        return Err(SimError::NonFinite { field: "phi" });
                    }
                    b.update(phi_cmd_rad)
                }
                None => *phi_cmd_rad,
            };
            self.plant.step_with_force(&rod, dt_secs, force)?;
            self.rod_phi_rad = rod;
            self.t_secs += dt_secs;
            return Ok(());
        }
        if phi_cmd_rad.iter().any(|v| !v.is_finite()) {
            return Err(SimError::NonFinite { field: "phi" });
        }
        if !(dt_secs.is_finite() && dt_secs > 0.0) {
            return Err(SimError::BadStep { dt_secs });
        }
        if let Some(s) = &mut self.servo {
            s.command(phi_cmd_rad);
        }
        let t0 = self.t_secs;
        let t_end = t0 + dt_secs;
        let servo_h = self.servo.as_ref().map(|s| s.config().step_secs);
        let mut t = t0;
        self.capture_due(t);
        while t < t_end - 1e-12 {
            let mut t1 = t_end;
            if let Some(h) = servo_h {
                t1 = t1.min(t + h);
            }
            if let Some(m) = &self.mocap {
                let tc = m.next_capture_secs();
                if tc > t + 1e-12 {
                    t1 = t1.min(tc);
                }
            }
            let h = t1 - t;
            let servo_phi = match &mut self.servo {
                Some(s) => s.advance(h),
                None => *phi_cmd_rad,
            };
            let rod = match &mut self.backlash {
                Some(b) => b.update(&servo_phi),
                None => servo_phi,
            };
            let rod = match &mut self.creep {
                Some(c) => c.update(&rod, h),
                None => rod,
            };
            // Sub-steps of a millisecond: the Jacobian is refreshed every few of them, not in
            // each (a 540 s run is 540 000 sub-steps).
            self.plant.step_carrying_jacobian(&rod, h, force)?;
            self.rod_phi_rad = rod;
            t = t1;
            self.t_secs = t;
            self.capture_due(t);
        }
        self.t_secs = t_end;
        Ok(())
    }

    fn capture_due(&mut self, t: f64) {
        if let Some(m) = &mut self.mocap {
            while m.next_capture_secs() <= t + 1e-9 {
                m.capture(&self.plant.ee_pose());
            }
        }
    }
}

/// One sample of a tracking or replay run, at a control tick or a row of the twist file.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct TrackSample {
    /// Time, s.
    pub t_secs: f64,
    /// True end-effector pose of the plant.
    pub ee: Pose,
    /// The newest motion-capture pose delivered by then (motion capture on).
    pub measured: Option<Pose>,
    /// Plant configuration q (relative to the plant's rest strain).
    pub q: Vec3,
    /// Twist command in force from this sample on, rad.
    pub phi_cmd_rad: Vec2,
    /// Twist of the rods at this sample (after servo and backlash), rad.
    pub phi_rod_rad: Vec2,
    /// Attractor the controller was given (tracking runs).
    pub attractor_m: Option<Vec2>,
}

fn sample(plant: &mut EffectPlant, phi_cmd_rad: Vec2, attractor_m: Option<Vec2>) -> TrackSample {
    let measured = plant.measured().map(|f| f.pose);
    TrackSample {
        t_secs: plant.time_secs(),
        ee: plant.plant().ee_pose(),
        measured,
        q: plant.plant().state().q,
        phi_cmd_rad,
        phi_rod_rad: plant.rod_phi_rad(),
        attractor_m,
    }
}

/// Drives `plant` open loop: command `phi_rad[k]` is sent at `t_secs[k]` and held until the next
/// row; a sample is taken at every row before its command. `t_secs` must increase strictly.
///
/// # Errors
/// [`SimError::BadStep`] for non-increasing times, or the plant's errors.
pub fn replay_actuation(
    plant: &mut EffectPlant,
    rows: &[(f64, Vec2)],
) -> Result<Vec<TrackSample>, SimError> {
    let mut out = Vec::with_capacity(rows.len());
    let Some(&(t_first, _)) = rows.first() else {
        return Ok(out);
    };
    // The plant's clock starts at the first row.
    let offset = t_first - plant.time_secs();
    for (k, &(t, phi)) in rows.iter().enumerate() {
        let mut s = sample(plant, phi, None);
        s.t_secs += offset;
        out.push(s);
        if let Some(&(t_next, _)) = rows.get(k + 1) {
            plant.step(&phi, t_next - t)?;
        }
    }
    Ok(out)
}

/// The impedance controller (its own model, `controller`) drives `plant` towards
/// `attractor_m(t)` for `duration_secs` at `control_rate_hz`; a sample per tick.
///
/// What the controller sees: without motion capture, the exact state mapped into its own model
/// (the strain is physical, so `q_ctrl = q_plant + ξ_eq,plant − ξ_eq,ctrl`, `q̇` the same, the
/// pose the true one); with motion capture, the newest delivered pose, `q` by the inverse
/// kinematics of the controller's parameters and `q̇` by the paper's causal Savitzky–Golay
/// derivative (20 samples, order 3) over the delivered frames (zero until the window fills; rest
/// before the first frame). The inverse kinematics is exact, as the Engine's for a live pose: the
/// controller's own ε-snapped numerics (ε = 0.1 added to the bending angle) would put a bent
/// robot's κ off by 1.7 1/m.
///
/// # Errors
/// The controller's or the plant's errors.
pub fn track_attractor(
    plant: &mut EffectPlant,
    controller: &ImpedanceController,
    attractor_m: &dyn Fn(f64) -> Vec2,
    duration_secs: f64,
    control_rate_hz: f64,
) -> Result<Vec<TrackSample>, SimError> {
    track_attractor_in(
        plant,
        controller,
        attractor_m,
        duration_secs,
        control_rate_hz,
        Vec2::zeros(),
        &mut NoForce,
    )
}

/// Something the end effector can touch: its force acts on the plant during each step (as an
/// [`ExternalForce`]), and its own state (a friction anchor, a nozzle that sprang back) moves
/// after the step, from the plant's state there (read only by environments that have state).
pub trait Environment: ExternalForce {
    /// Advances the environment's state after a plant step.
    fn after_step(&mut self, plant: &Plant);
}

impl Environment for NoForce {
    fn after_step(&mut self, _: &Plant) {}
}

/// An environment that may be absent: none is [`NoForce`].
#[derive(Debug, Clone, Copy)]
pub struct Optional<E>(pub Option<E>);

impl<E: ExternalForce> ExternalForce for Optional<E> {
    fn generalized_force(&self, model: &HsaModel, q: &Vec3, q_dot: &Vec3) -> Vec3 {
        self.0
            .as_ref()
            .map_or_else(Vec3::zeros, |e| e.generalized_force(model, q, q_dot))
    }
}

impl<E: Environment> Environment for Optional<E> {
    fn after_step(&mut self, plant: &Plant) {
        if let Some(e) = &mut self.0 {
            e.after_step(plant);
        }
    }
}

/// [`track_attractor`] for a plant that is not at rest (as after [`settle_at`]), with the
/// controller's last twist command `phi0_rad` (its warm start), and the end effector in
/// `environment` (a push button, say; [`NoForce`] or an empty [`Optional`] for none): the plant
/// steps with its force, and the environment moves on after each control interval. The attractor
/// is read at the run's own time `k / control_rate_hz` from 0; sample times are the plant's
/// clock.
///
/// # Errors
/// The controller's or the plant's errors.
pub fn track_attractor_in<E: Environment>(
    plant: &mut EffectPlant,
    controller: &ImpedanceController,
    attractor_m: &dyn Fn(f64) -> Vec2,
    duration_secs: f64,
    control_rate_hz: f64,
    phi0_rad: Vec2,
    environment: &mut E,
) -> Result<Vec<TrackSample>, SimError> {
    if !(control_rate_hz.is_finite() && control_rate_hz > 0.0) {
        return Err(SimError::BadConfig {
            field: "control_rate_hz",
        });
    }
    let dt = 1.0 / control_rate_hz;
    let n = (duration_secs / dt).floor() as usize;
    let ctrl_model = controller.model();
    let ik_model = HsaModel::new(ctrl_model.params().clone(), ModelNumerics::EXACT)?;
    let xi_shift = plant.plant().model().xi_eq() - ctrl_model.xi_eq();
    let mut savgol =
        SavGolDerivative::<3>::paper().map_err(|_| SimError::BadConfig { field: "savgol" })?;
    let mut last_frame_t = f64::NEG_INFINITY;
    let mut q_dot_meas = Vec3::zeros();
    let mut phi = phi0_rad;
    let mut out = Vec::with_capacity(n + 1);
    for k in 0..=n {
        let t = k as f64 * dt;
        let p_des = attractor_m(t);
        let frame = plant.measured();
        let (q, q_dot, x_ee, x_ee_dot) = match (plant.mocap().is_some(), frame) {
            (false, _) => {
                let st = *plant.plant().state();
                let q = st.q + xi_shift;
                let x = plant.plant().ee_pose().to_vector();
                (q, st.q_dot, x, plant.plant().ee_velocity())
            }
            (true, None) => {
                let q = Vec3::zeros();
                (
                    q,
                    Vec3::zeros(),
                    ik_model.fk_ee(&q).to_vector(),
                    Vec3::zeros(),
                )
            }
            (true, Some(f)) => {
                let q = ik_model.ik_ee(&f.pose)?;
                if f.t_capture_secs > last_frame_t {
                    last_frame_t = f.t_capture_secs;
                    if let Ok(Some(d)) = savgol.push(f.t_capture_secs, &q) {
                        q_dot_meas = d;
                    }
                }
                let v = ik_model.ee_velocity(&q, &q_dot_meas);
                (q, q_dot_meas, f.pose.to_vector(), v)
            }
        };
        let control = controller.step(&ControlInput {
            q,
            q_dot,
            x_ee,
            x_ee_dot,
            phi_rad: phi,
            p_des_m: p_des,
        })?;
        phi = control.phi_cmd_rad;
        out.push(sample(plant, phi, Some(p_des)));
        if k < n {
            plant.step_with_force(&phi, dt, &*environment)?;
            environment.after_step(plant.plant());
        }
    }
    Ok(out)
}

/// The twist at which `plant`'s robot (its parameters, not its servo or play) rests with the end
/// effector nearest `position_m`, within `[0, φ_max]`: a projected Gauss–Newton on the static
/// equilibrium (finite-difference Jacobian, at most 30 iterations); returns the twist and the
/// remaining distance, m.
///
/// # Errors
/// A static solve that fails.
pub fn twist_for_position(plant: &EffectPlant, position_m: Vec2) -> Result<(Vec2, f64), SimError> {
    let p = plant.plant();
    let hi = Vec2::from(p.model().params().phi_max_rad);
    let at = |phi: &Vec2| -> Result<Vec2, SimError> { Ok(p.steady_state(phi)?.pose.position()) };
    let mut phi = hi * 0.5;
    let mut here = at(&phi)?;
    let mut r = position_m - here;
    for _ in 0..30 {
        let h = 1e-4;
        let mut j = Mat2::zeros();
        for c in 0..2 {
            let mut d = phi;
            d[c] += h;
            j.set_column(c, &((at(&d)? - here) / h));
        }
        // Levenberg-damped step, then projected onto the box.
        let a = j.transpose() * j + Mat2::identity() * 1e-9;
        let Some(step) = a.try_inverse().map(|ai| ai * j.transpose() * r) else {
            break;
        };
        let next = (phi + step).zip_map(&hi, |v, m| v.clamp(0.0, m));
        let there = at(&next)?;
        let r_next = position_m - there;
        if r_next.norm() >= r.norm() - 1e-12 {
            break;
        }
        phi = next;
        here = there;
        r = r_next;
        if r.norm() < 1e-7 {
            break;
        }
    }
    Ok((phi, r.norm()))
}

/// Brings `plant` from rest to rest at the twist `phi_rad`, holding the command for `secs`
/// (through its servo, play and dead time, in 20 ms steps): the start of a logged run that did
/// not begin at rest. A creep's slow twist is set to `phi_rad` first, as after a long hold
/// there, whatever `secs` is against its time constant.
///
/// # Errors
/// The plant's errors.
pub fn settle_at(plant: &mut EffectPlant, phi_rad: &Vec2, secs: f64) -> Result<(), SimError> {
    if let Some(c) = &mut plant.creep {
        c.hold_at(*phi_rad);
    }
    let dt = 0.02;
    let n = (secs / dt).ceil() as usize;
    for _ in 0..n {
        plant.step(phi_rad, dt)?;
    }
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::control::ImpedanceGains;

    fn nominal() -> HsaParams {
        HsaParams::fpu_without_end_effector()
    }

    #[test]
    fn with_every_effect_off_the_plant_is_bit_identical_to_a_bare_plant() {
        let mut bare = Plant::new(nominal(), PlantConfig::FAST).unwrap();
        let mut fx =
            EffectPlant::new(&nominal(), PlantConfig::FAST, &PlantEffects::default()).unwrap();
        for k in 0..50 {
            let phi = Vec2::new(0.05 * f64::from(k), 3.0 - 0.04 * f64::from(k));
            bare.step(&phi, 0.02).unwrap();
            fx.step(&phi, 0.02).unwrap();
        }
        assert_eq!(bare.state(), fx.plant().state());
    }

    #[test]
    fn tracking_on_the_nominal_plant_is_the_closed_loop_of_the_controller_and_its_model() {
        let ctrl = ImpedanceController::new(
            nominal(),
            ImpedanceGains::paper_bci(),
            crate::control::ControllerConfig::REFERENCE,
        )
        .unwrap();
        let target = |t: f64| Vec2::new(if t < 1.0 { 0.0 } else { 0.01 }, 0.12);
        let mut p =
            EffectPlant::new(&nominal(), PlantConfig::FAST, &PlantEffects::default()).unwrap();
        let tracked = track_attractor(&mut p, &ctrl, &target, 2.0, 50.0).unwrap();
        let plant = Plant::new(nominal(), PlantConfig::FAST).unwrap();
        let mut cl = super::super::closed_loop::ClosedLoop::new(ctrl, plant, Vec2::zeros());
        for s in &tracked[..tracked.len() - 1] {
            let l = cl.tick(&target(s.t_secs), 0.02).unwrap();
            assert_eq!(l.control.phi_cmd_rad, s.phi_cmd_rad, "t = {}", s.t_secs);
        }
        assert_eq!(cl.plant().state(), p.plant().state());
        let x = p.plant().ee_pose().x_m;
        assert!(x > 0.005, "did not move towards the target: x = {x}");
    }

    #[test]
    fn servo_lag_delays_the_plant_and_backlash_leaves_a_twist_offset() {
        let effects = PlantEffects {
            servo: Some(ServoConfig {
                time_constant_secs: 0.05,
                ..ServoConfig::default()
            }),
            backlash: Some(BacklashConfig {
                play_rad: [0.2, 0.2],
            }),
            ..PlantEffects::default()
        };
        let mut p = EffectPlant::new(&nominal(), PlantConfig::FAST, &effects).unwrap();
        p.step(&Vec2::repeat(2.0), 0.05).unwrap();
        let servo = p.servo_phi_rad().unwrap();
        // After one time constant: 63 % of the way (±1 % for the 1 ms discretisation).
        assert!(
            (servo[0] / 2.0 - (1.0 - (-1.0f64).exp())).abs() < 0.01,
            "{servo}"
        );
        assert!((p.rod_phi_rad()[0] - (servo[0] - 0.1)).abs() < 1e-12);
        p.step(&Vec2::repeat(2.0), 1.0).unwrap();
        assert!((p.rod_phi_rad()[0] - 1.9).abs() < 1e-6);
    }

    #[test]
    fn backlash_alone_changes_the_static_pose_by_the_model_equilibrium_of_the_offset_twist() {
        let effects = PlantEffects {
            backlash: Some(BacklashConfig {
                play_rad: [0.3, 0.3],
            }),
            ..PlantEffects::default()
        };
        let mut p = EffectPlant::new(&nominal(), PlantConfig::FAST, &effects).unwrap();
        for _ in 0..150 {
            p.step(&Vec2::new(2.0, 1.0), 0.02).unwrap();
        }
        let expected = p.plant().steady_state(&Vec2::new(1.85, 0.85)).unwrap();
        let got = p.plant().ee_pose();
        assert!(
            (got.x_m - expected.pose.x_m).abs() < 2e-5,
            "{got:?} {expected:?}"
        );
        assert!((got.y_m - expected.pose.y_m).abs() < 2e-5);
    }

    #[test]
    fn tracking_with_motion_capture_is_deterministic_for_a_seed() {
        let effects = PlantEffects {
            mocap: Some(MocapConfig {
                noise_sd_m: 1e-4,
                latency_secs: 0.01,
                dropout_probability: 0.05,
                seed: 3,
                ..MocapConfig::default()
            }),
            ..PlantEffects::default()
        };
        let ctrl = ImpedanceController::new(
            nominal(),
            ImpedanceGains::paper_bci(),
            crate::control::ControllerConfig::REFERENCE,
        )
        .unwrap();
        let target = |_: f64| Vec2::new(0.005, 0.112);
        let run = || {
            let mut p = EffectPlant::new(&nominal(), PlantConfig::FAST, &effects).unwrap();
            track_attractor(&mut p, &ctrl, &target, 3.0, 50.0).unwrap()
        };
        let a = run();
        assert_eq!(a, run());
        assert_eq!(a.len(), 151);
        let last = a.last().unwrap();
        assert!(last.ee.x_m.is_finite() && last.measured.is_some());
    }

    #[test]
    fn noise_free_motion_capture_settles_where_the_exact_state_does_on_a_bent_robot() {
        // The pose → q inverse must be exact: with the controller's ε = 0.1 bending snap the
        // same loop settled 10–17 mm to the side of a bent setpoint.
        let ctrl = ImpedanceController::new(
            nominal(),
            ImpedanceGains::paper_bci(),
            crate::control::ControllerConfig::REFERENCE,
        )
        .unwrap();
        let target = |_: f64| Vec2::new(0.015, 0.122);
        let settle = |effects: &PlantEffects| {
            let mut p = EffectPlant::new(&nominal(), PlantConfig::FAST, effects).unwrap();
            let run = track_attractor(&mut p, &ctrl, &target, 4.0, 50.0).unwrap();
            run.last().unwrap().ee
        };
        let exact = settle(&PlantEffects::default());
        let captured = settle(&PlantEffects {
            mocap: Some(MocapConfig::default()),
            ..PlantEffects::default()
        });
        assert!(exact.x_m > 0.01, "the setpoint bends the robot: {exact:?}");
        let d = (exact.x_m - captured.x_m).hypot(exact.y_m - captured.y_m);
        assert!(d < 5e-5, "{d} m apart: {exact:?} vs {captured:?}");
    }

    #[test]
    fn the_twist_for_a_reachable_position_is_found_and_the_servo_settles_the_plant_there() {
        let effects = PlantEffects {
            servo: Some(ServoConfig {
                dead_time_secs: 0.15,
                max_speed_rad_per_s: Some(6.0),
                ..ServoConfig::default()
            }),
            mismatch: Some(ParamMismatch {
                stiffness_scale: [0.9; 2],
                sigma_sh_eq_offset: [-0.02; 2],
                ..ParamMismatch::default()
            }),
            ..PlantEffects::default()
        };
        let mut p = EffectPlant::new(&nominal(), PlantConfig::FAST, &effects).unwrap();
        let truth = Vec2::new(2.2, 0.9);
        let goal = p.plant().steady_state(&truth).unwrap().pose.position();
        let (phi, miss) = twist_for_position(&p, goal).unwrap();
        assert!(
            (phi - truth).abs().max() < 1e-4 && miss < 1e-6,
            "{phi} {miss}"
        );
        settle_at(&mut p, &phi, 5.0).unwrap();
        let at = p.plant().ee_pose().position();
        assert!((at - goal).norm() < 2e-5, "{at} vs {goal}");
        // A point above the untwisted robot is out of reach: the box keeps φ = 0, the miss is
        // the distance from the rest pose.
        let rest = p
            .plant()
            .steady_state(&Vec2::zeros())
            .unwrap()
            .pose
            .position();
        let (phi, miss) = twist_for_position(&p, rest - Vec2::new(0.0, 0.01)).unwrap();
        assert!(phi.abs().max() < 1e-3, "{phi}");
        assert!((miss - 0.01).abs() < 1e-3, "{miss}");
    }

    #[test]
    fn zeroing_at_a_measured_rest_pose_moves_the_rest_strains_until_the_robot_rests_there() {
        let effects = PlantEffects {
            mismatch: Some(ParamMismatch {
                stiffness_scale: [0.8; 2],
                sigma_sh_eq_offset: [-0.02; 2],
                ..ParamMismatch::default()
            }),
            ..PlantEffects::default()
        };
        let rest = |e: &PlantEffects| {
            Plant::new(e.plant_params(&nominal()), PlantConfig::FAST)
                .unwrap()
                .steady_state(&Vec2::zeros())
                .unwrap()
                .pose
                .position()
        };
        let before = rest(&effects);
        // 0.6 mm to the right, 1 mm further down: a longer rod pair than the file says.
        let goal = before + Vec2::new(0.0006, 0.001);
        let (zeroed, miss) = effects.zeroed_at_rest(&nominal(), goal).unwrap();
        assert!(
            miss < 1e-8 && (rest(&zeroed) - goal).norm() < 1e-8,
            "{miss}"
        );
        let m = zeroed.mismatch.unwrap();
        assert!(m.sigma_a_eq_offset[0] > 0.0 && m.sigma_a_eq_offset[0] == m.sigma_a_eq_offset[1]);
        assert!(
            m.sigma_sh_eq_offset[0] > -0.02,
            "{:?}",
            m.sigma_sh_eq_offset
        );
        assert_eq!(m.stiffness_scale, [0.8; 2], "nothing else moves");
        // A nominal plant gets a mismatch section holding only the offsets.
        let (z, _) = PlantEffects::default()
            .zeroed_at_rest(&nominal(), goal)
            .unwrap();
        assert!(z.mismatch.is_some() && z.servo.is_none());
        // A rest pose no offset in range can reach is refused, naming the key.
        assert!(
            PlantEffects::default()
                .zeroed_at_rest(&nominal(), goal + Vec2::new(0.0, 0.05))
                .is_err()
        );
    }

    #[test]
    fn plant_file_values_out_of_range_name_the_key() {
        let e = PlantEffects {
            servo: Some(ServoConfig {
                step_secs: 0.0,
                ..ServoConfig::default()
            }),
            ..PlantEffects::default()
        };
        assert_eq!(
            e.validate(),
            Err(EffectsError::Invalid {
                key: "servo.step_secs",
                problem: "must be in (0, 0.01] s"
            })
        );
        let e = PlantEffects {
            backlash: Some(BacklashConfig {
                play_rad: [-0.1, 0.0],
            }),
            ..PlantEffects::default()
        };
        assert!(
            e.validate()
                .unwrap_err()
                .to_string()
                .contains("backlash.play_rad")
        );
        let creep = |fraction: f64, time_constant_secs: f64| PlantEffects {
            creep: Some(CreepConfig {
                fraction: [0.1, fraction],
                time_constant_secs,
            }),
            ..PlantEffects::default()
        };
        for (e, key) in [
            (creep(1.0, 1.0), "creep.fraction"),
            (creep(-0.1, 1.0), "creep.fraction"),
            (creep(f64::NAN, 1.0), "creep.fraction"),
            (creep(0.2, 0.0), "creep.time_constant_secs"),
            (creep(0.2, 601.0), "creep.time_constant_secs"),
        ] {
            assert!(
                matches!(e.validate(), Err(EffectsError::Invalid { key: k, .. }) if k == key),
                "{e:?}"
            );
        }
        assert!(creep(0.0, 600.0).validate().is_ok() && !creep(0.0, 1.0).is_nominal());
    }

    #[test]
    fn a_replay_dead_time_acts_in_an_open_loop_replay_only() {
        let servo = ServoConfig {
            dead_time_secs: 0.05,
            ..ServoConfig::default()
        };
        let with = |servo: Option<ServoConfig>, replay: Option<f64>| PlantEffects {
            servo,
            calibration: Some(Calibration {
                rest_pose: RestPose::Measured,
                replay_dead_time_secs: replay,
                nozzle_centre_m: None,
            }),
            ..PlantEffects::default()
        };
        let r = with(Some(servo), Some(0.17)).for_open_loop_replay();
        assert_eq!(r.servo.unwrap().dead_time_secs, 0.17);
        assert_eq!(r.calibration.unwrap().replay_dead_time_secs, None);
        assert_eq!(r.calibration.unwrap().rest_pose, RestPose::Measured);
        // Without a servo, an ideal one with that dead time.
        let r = with(None, Some(0.1)).for_open_loop_replay();
        assert_eq!(
            r.servo.unwrap(),
            ServoConfig {
                dead_time_secs: 0.1,
                ..ServoConfig::default()
            }
        );
        // None, no change; a calibration alone is still nominal.
        let e = with(Some(servo), None);
        assert_eq!(e.for_open_loop_replay(), e);
        assert!(with(None, Some(0.1)).is_nominal());
        // The replay is the plant with that dead time, step for step.
        let run = |e: &PlantEffects| {
            let mut p = EffectPlant::new(&nominal(), PlantConfig::FAST, e).unwrap();
            for k in 0..30 {
                p.step(&Vec2::new(0.1 * f64::from(k), 1.0), 0.02).unwrap();
            }
            *p.plant().state()
        };
        let direct = PlantEffects {
            servo: Some(ServoConfig {
                dead_time_secs: 0.17,
                ..servo
            }),
            ..PlantEffects::default()
        };
        assert_eq!(
            run(&with(Some(servo), Some(0.17)).for_open_loop_replay()),
            run(&direct)
        );
        assert_ne!(run(&with(Some(servo), Some(0.17))), run(&direct));
        assert!(matches!(
            with(None, Some(-0.1)).validate(),
            Err(EffectsError::Invalid {
                key: "calibration.replay_dead_time_secs",
                ..
            })
        ));
    }

    #[test]
    fn a_nozzle_centre_must_be_within_reach_and_leaves_the_plant_nominal() {
        let with = |c: [f64; 2]| PlantEffects {
            calibration: Some(Calibration {
                nozzle_centre_m: Some(c),
                ..Calibration::default()
            }),
            ..PlantEffects::default()
        };
        for ok in [[0.005, 0.146], [-0.1, 0.05], [0.1, 0.3]] {
            assert!(with(ok).validate().is_ok(), "{ok:?}");
            assert!(with(ok).is_nominal(), "{ok:?}");
            assert_eq!(with(ok).for_open_loop_replay(), with(ok));
        }
        for bad in [
            [f64::NAN, 0.146],
            [0.005, f64::INFINITY],
            [0.11, 0.146],
            [-0.11, 0.146],
            [0.0, 0.049],
            [0.0, 0.31],
        ] {
            assert!(
                matches!(
                    with(bad).validate(),
                    Err(EffectsError::Invalid {
                        key: "calibration.nozzle_centre_m",
                        ..
                    })
                ),
                "{bad:?}"
            );
        }
    }

    #[test]
    fn creep_slows_the_approach_to_a_twisted_pose_but_not_the_pose_itself() {
        let with = |fraction: f64| PlantEffects {
            creep: Some(CreepConfig {
                fraction: [fraction; 2],
                time_constant_secs: 1.0,
            }),
            ..PlantEffects::default()
        };
        let phi = Vec2::new(2.5, 1.5);
        let y_after = |e: &PlantEffects, secs: f64| {
            let mut p = EffectPlant::new(&nominal(), PlantConfig::FAST, e).unwrap();
            for _ in 0..(secs / 0.02).round() as usize {
                p.step(&phi, 0.02).unwrap();
            }
            (p.plant().ee_pose().position(), p.rod_phi_rad())
        };
        let rest = Plant::new(nominal(), PlantConfig::FAST)
            .unwrap()
            .steady_state(&Vec2::zeros())
            .unwrap()
            .pose
            .position();
        let target = Plant::new(nominal(), PlantConfig::FAST)
            .unwrap()
            .steady_state(&phi)
            .unwrap()
            .pose
            .position();
        // One time constant after the step the rods' twist is 1 − f e^−1 of the command
        // (to the 20 ms steps' exactness), and the robot has come less far than without creep.
        let (p_creep, rod) = y_after(&with(0.3), 1.0);
        let expect = phi * (1.0 - 0.3 * (-1.0f64).exp());
        assert!((rod - expect).norm() < 1e-9, "{rod} vs {expect}");
        let (p_none, _) = y_after(&PlantEffects::default(), 1.0);
        let gone = |p: Vec2| (p - rest).dot(&(target - rest)) / (target - rest).norm_squared();
        assert!(
            gone(p_none) > 0.99 && gone(p_creep) < 0.93 && gone(p_creep) > 0.85,
            "share of the way: without {} with {}",
            gone(p_none),
            gone(p_creep)
        );
        // Held for 20 time constants the pose is the model's (1e-6 m, 2e-9 of the creep left).
        let (p_long, _) = y_after(&with(0.3), 20.0);
        assert!((p_long - target).norm() < 1e-6, "{p_long} vs {target}");
        // settle_at treats the start as a long hold: the rods then have the twist itself.
        let mut p = EffectPlant::new(&nominal(), PlantConfig::FAST, &with(0.3)).unwrap();
        settle_at(&mut p, &phi, 2.0).unwrap();
        assert!((p.rod_phi_rad() - phi).norm() < 1e-12);
        assert!((p.plant().ee_pose().position() - target).norm() < 1e-5);
    }
}
