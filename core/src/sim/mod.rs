//! Simulation below the Engine (nothing here drives one; the drivers are in [`crate::offline`]):
//! the robot plant, steady states, the operational workspace, a closed-loop runner of the
//! controller alone, the simulated participants (synthetic and real recorded EEG), and the effects that
//! make a plant differ from the controller's model ([`effects`]: servo, backlash, creep, parameter
//! mismatch, motion capture).
//!
//! Numerics: the plant defaults to the exact model ([`crate::model::ModelNumerics::EXACT`]) and
//! the fast Rosenbrock integrator; [`plant::PlantConfig::REFERENCE_ROS_SIM`] reproduces the
//! original's ROS simulation (reference numerics, Dopri5 at 6e-5 s, damping ×30). Steady states
//! and the workspace use the exact model (smooth through κ = 0, where the original's ε-snap has
//! no static solution for symmetric actuation).

pub mod closed_loop;
pub mod eeg_participant;
pub mod effects;
pub mod mismatch;
pub mod mocap;
pub mod participant;
pub mod plant;
pub mod servo;
pub mod steady;
pub mod workspace;

use crate::model::ModelError;

/// Errors of the simulator.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum SimError {
    /// An input or the state contained NaN or infinity.
    #[error("non-finite value in simulator `{field}`")]
    NonFinite {
        /// Which value.
        field: &'static str,
    },
    /// A duration or step was not a positive finite number.
    #[error("step or duration must be positive and finite, got {dt_secs} s")]
    BadStep {
        /// The rejected value.
        dt_secs: f64,
    },
    /// An option is out of range.
    #[error("invalid simulator option `{field}`")]
    BadConfig {
        /// Name of the option.
        field: &'static str,
    },
    /// A linear system of the integrator or solver could not be solved.
    #[error("singular {what}")]
    Singular {
        /// Which matrix.
        what: &'static str,
    },
    /// The static equilibrium solve did not converge.
    #[error(
        "steady-state solve did not converge (residual {residual:.3e} after {iterations} iterations)"
    )]
    NoConvergence {
        /// Max-abs residual at the last iterate.
        residual: f64,
        /// Iterations performed.
        iterations: u32,
    },
    /// The controller refused a tick inside a closed-loop run.
    #[error(transparent)]
    Control(#[from] crate::control::ControlError),
    /// The robot model failed.
    #[error(transparent)]
    Model(#[from] ModelError),
}
