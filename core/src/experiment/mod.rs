//! Experiment protocols the Engine runs: the Graz calibration timeline, setpoint regulation (BCI
//! and privileged baseline) and the ADL push-button task, with their metrics.

pub mod graz;
pub mod setpoint;
