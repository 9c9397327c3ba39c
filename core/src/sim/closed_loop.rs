//! Controller + plant at a fixed control rate, as the original's
//! `simulate_closed_loop_system`: at each tick t_k the controller sees the exact state
//! (`χ_ee = FK(q)`, `χ̇_ee = J(q) q̇`, φ = the previous command), and the plant integrates over
//! `[t_k, t_k + Δt]` with the new command held.

use super::SimError;
use super::plant::{ExternalForce, NoForce, Plant};
use crate::control::{ControlInput, ControlOutput, ImpedanceController};
use crate::model::{Vec2, Vec3};

/// One control tick of a closed-loop run: the state the controller saw and what it did.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct LoopSample {
    /// Time of the tick, s.
    pub t_secs: f64,
    /// Configuration at the tick.
    pub q: Vec3,
    /// Velocity at the tick.
    pub q_dot: Vec3,
    /// End-effector pose at the tick (x, y, θ).
    pub x_ee: Vec3,
    /// End-effector velocity at the tick.
    pub x_ee_dot: Vec3,
    /// The controller's output (its `phi_cmd_rad` is held until the next tick).
    pub control: ControlOutput,
}

/// A closed loop of an impedance controller and a plant.
#[derive(Debug, Clone)]
pub struct ClosedLoop {
    controller: ImpedanceController,
    plant: Plant,
    phi: Vec2,
    t_secs: f64,
}

impl ClosedLoop {
    /// A loop starting from the plant's current state with actuation `phi0`.
    pub fn new(controller: ImpedanceController, plant: Plant, phi0: Vec2) -> Self {
        Self {
            controller,
            plant,
            phi: phi0,
            t_secs: 0.0,
        }
    }

    /// The plant.
    pub fn plant(&self) -> &Plant {
        &self.plant
    }

    /// The controller (mutable: gains may change between ticks).
    pub fn controller_mut(&mut self) -> &mut ImpedanceController {
        &mut self.controller
    }

    /// The actuation currently applied.
    pub fn phi(&self) -> Vec2 {
        self.phi
    }

    /// Runs one control tick towards `p_des_m` and advances the plant by `control_dt_secs`.
    ///
    /// # Errors
    ///
    /// [`SimError::Control`] if the controller refuses the tick, or a plant error.
    pub fn tick(&mut self, p_des_m: &Vec2, control_dt_secs: f64) -> Result<LoopSample, SimError> {
        self.tick_with_force(p_des_m, control_dt_secs, &NoForce)
    }

    /// As [`ClosedLoop::tick`], with an external force on the plant.
    ///
    /// # Errors
    ///
    /// As [`ClosedLoop::tick`].
    pub fn tick_with_force<F: ExternalForce>(
        &mut self,
        p_des_m: &Vec2,
        control_dt_secs: f64,
        force: &F,
    ) -> Result<LoopSample, SimError> {
        let state = *self.plant.state();
        let model = self.plant.model();
        let x_ee = model.fk_ee(&state.q).to_vector();
        let x_ee_dot = model.ee_velocity(&state.q, &state.q_dot);
        let control = self.controller.step(&ControlInput {
            q: state.q,
            q_dot: state.q_dot,
            x_ee,
            x_ee_dot,
            phi_rad: self.phi,
            p_des_m: *p_des_m,
        })?;
        let sample = LoopSample {
            t_secs: self.t_secs,
            q: state.q,
            q_dot: state.q_dot,
            x_ee,
            x_ee_dot,
            control,
        };
        self.phi = control.phi_cmd_rad;
        self.plant
            .step_with_force(&control.phi_cmd_rad, control_dt_secs, force)?;
        self.t_secs += control_dt_secs;
        Ok(sample)
    }
}
