//! Experiment protocols the Engine runs: the Graz calibration timeline, setpoint regulation (BCI
//! and privileged baseline) and the ADL push-button task, with their metrics, and the offline
//! driver that runs them in simulation.

pub mod adl;
pub mod graz;
pub mod runner;
pub mod setpoint;
