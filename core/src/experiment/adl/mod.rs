//! The ADL task of the paper (§V-C): pressing the nozzle of a hairspray can with the end
//! effector, reached with the anisotropic stiffness `R(θ⊥) diag(500, 50) R(θ⊥)ᵀ` N/m so the robot
//! is stiff along the pressing direction and compliant across it.
//!
//! [`PushButton`] is the nozzle as a contact model: a flat cap whose pressing direction (the
//! inward surface normal) is at `push_dir_rad` = θ⊥ = 1.31 rad in the base frame, a return spring
//! over the nozzle's travel and a hard stop below it, Hunt–Crossley-style contact damping, and
//! Coulomb friction on the cap (an elasto-plastic anchor, so the end effector can stick while the
//! attractor is misaligned). An end effector that slides off the cap while pressing ends up beside
//! the nozzle, below its top: the nozzle springs back and its side wall keeps the end effector
//! from sliding back under the cap until it has risen above the top again. It implements
//! [`ExternalForce`]: the force on the end effector is mapped to a generalized force through
//! `J_pᵀ` at every right-hand-side evaluation of the plant. The friction anchor and the "beside"
//! flag are the only state; they change between plant steps in [`PushButton::after_step`], so
//! within one step the force is a pure function of `(q, q̇)`.
//!
//! [`AdlMonitor`] turns the sampled contact into the task's metrics ([`AdlReport`]): time to the
//! first spray, total spray time, peak normal force, and how far the attractor and the end effector
//! were off the nozzle axis while it sprayed (the tangential misalignment tolerated).
//!
//! Invariants: no allocation; every quantity is finite for finite inputs; the normal force is
//! never negative (the button pushes, never pulls).

use crate::model::{HsaModel, Pose, Vec2, Vec3};
use crate::sim::plant::ExternalForce;

mod button;
mod monitor;
mod policy;
#[cfg(test)]
mod tests;

pub use button::*;
pub use monitor::*;
pub use policy::*;

/// The paper's stiff direction θ⊥ for the ADL task, rad.
pub const PAPER_PUSH_DIR_RAD: f64 = 1.31;

/// Geometry and mechanics of the push button (hairspray nozzle).
#[derive(Debug, Clone, Copy, PartialEq)]
#[cfg_attr(feature = "serde", derive(serde::Serialize, serde::Deserialize))]
#[cfg_attr(feature = "serde", serde(default, deny_unknown_fields))]
pub struct ButtonConfig {
    /// Centre of the nozzle cap at rest (undepressed), robot base frame, m.
    pub centre_m: [f64; 2],
    /// Pressing direction (inward normal of the cap), from the base x axis, rad.
    pub push_dir_rad: f64,
    /// Half-width of the cap across the pressing direction, m.
    pub cap_half_width_m: f64,
    /// Width of the rounded cap edge over which contact fades out, m.
    pub edge_m: f64,
    /// Return spring of the nozzle over its travel, N/m.
    pub spring_n_per_m: f64,
    /// Nozzle travel down to the hard stop, m.
    pub travel_m: f64,
    /// Stiffness of the hard stop below the travel, N/m.
    pub stop_n_per_m: f64,
    /// Contact damping while penetrating, N·s/m (faded in over the first 0.1 mm).
    pub damping_ns_per_m: f64,
    /// Normal force at which the valve opens ("sprays"), N.
    pub spray_force_n: f64,
    /// Coulomb friction coefficient between end effector and cap.
    pub friction: f64,
    /// Tangential stiffness of the sticking contact (elasto-plastic anchor), N/m.
    pub stick_n_per_m: f64,
}

impl Default for ButtonConfig {
    /// The button used for the ADL experiments; see `docs/results.md` for the reasoning.
    fn default() -> Self {
        Self {
            centre_m: [0.005, 0.150],
            push_dir_rad: PAPER_PUSH_DIR_RAD,
            cap_half_width_m: 0.007,
            edge_m: 0.0005,
            spring_n_per_m: 300.0,
            travel_m: 0.003,
            stop_n_per_m: 5_000.0,
            damping_ns_per_m: 5.0,
            spray_force_n: 0.8,
            friction: 0.5,
            stick_n_per_m: 2_000.0,
        }
    }
}

/// Depth below the fully depressed nozzle, along the pressing direction, at which the simulated
/// participant aims the attractor, m (the goal shown during the task).
pub const DEFAULT_PRESS_DEPTH_M: f64 = 0.006;

/// The goal of the default ADL task (the default button pressed [`DEFAULT_PRESS_DEPTH_M`] past
/// its hard stop), base frame, m: the target the live console shows for the ADL protocol.
pub fn default_goal_m() -> [f64; 2] {
    ButtonConfig::default().goal_m(DEFAULT_PRESS_DEPTH_M)
}

/// An invalid button setting.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum AdlError {
    /// A field is not finite or out of its range.
    #[error("button `{field}` must be {expected}, got {value}")]
    Invalid {
        /// Which field.
        field: &'static str,
        /// What it must be.
        expected: &'static str,
        /// The value given.
        value: f64,
    },
}

impl ButtonConfig {
    /// Checks every field.
    ///
    /// # Errors
    /// [`AdlError::Invalid`] naming the first bad field.
    pub fn validate(&self) -> Result<(), AdlError> {
        let bad = |field, expected, value| {
            Err(AdlError::Invalid {
                field,
                expected,
                value,
            })
        };
        for (field, v) in [
            ("centre_m[0]", self.centre_m[0]),
            ("centre_m[1]", self.centre_m[1]),
            ("push_dir_rad", self.push_dir_rad),
        ] {
            if !v.is_finite() {
                return bad(field, "finite", v);
            }
        }
        for (field, v) in [
            ("cap_half_width_m", self.cap_half_width_m),
            ("edge_m", self.edge_m),
            ("spring_n_per_m", self.spring_n_per_m),
            ("travel_m", self.travel_m),
            ("stop_n_per_m", self.stop_n_per_m),
            ("spray_force_n", self.spray_force_n),
            ("stick_n_per_m", self.stick_n_per_m),
        ] {
            if !(v.is_finite() && v > 0.0) {
                return bad(field, "positive and finite", v);
            }
        }
        for (field, v) in [
            ("damping_ns_per_m", self.damping_ns_per_m),
            ("friction", self.friction),
        ] {
            if !(v.is_finite() && v >= 0.0) {
                return bad(field, "non-negative and finite", v);
            }
        }
        Ok(())
    }

    /// Unit pressing direction `n` (into the button).
    pub fn normal(&self) -> Vec2 {
        let (s, c) = self.push_dir_rad.sin_cos();
        Vec2::new(c, s)
    }

    /// Unit tangent `t = R(90°) n` along the cap.
    pub fn tangent(&self) -> Vec2 {
        let n = self.normal();
        Vec2::new(-n[1], n[0])
    }

    /// The goal shown to the participant: `depth_m` past the hard stop along the pressing
    /// direction, on the nozzle axis, m.
    pub fn goal_m(&self, depth_m: f64) -> [f64; 2] {
        let g = Vec2::from(self.centre_m) + self.normal() * (self.travel_m + depth_m);
        [g[0], g[1]]
    }

    /// Normal force of the nozzle spring and hard stop at penetration `delta_m` (≥ 0), N.
    pub fn elastic_force_n(&self, delta_m: f64) -> f64 {
        if delta_m <= 0.0 {
            0.0
        } else if delta_m <= self.travel_m {
            self.spring_n_per_m * delta_m
        } else {
            self.spring_n_per_m * self.travel_m + self.stop_n_per_m * (delta_m - self.travel_m)
        }
    }

    /// Where a point is relative to the nozzle: penetration along `n` and offset along `t`, m.
    pub fn local(&self, p_m: &Vec2) -> (f64, f64) {
        let d = p_m - Vec2::from(self.centre_m);
        (d.dot(&self.normal()), d.dot(&self.tangent()))
    }

    /// Contact weight of the cap at tangential offset `s_m`: 1 on the cap, fading to 0 over the
    /// rounded edge (C¹, so the integrator sees no force step).
    fn cap_weight(&self, s_m: f64) -> f64 {
        let a = s_m.abs();
        if a <= self.cap_half_width_m {
            1.0
        } else if a >= self.cap_half_width_m + self.edge_m {
            0.0
        } else {
            let u = (a - self.cap_half_width_m) / self.edge_m;
            1.0 - u * u * (3.0 - 2.0 * u)
        }
    }
}
