//! The task metrics of one run, simulated or recorded: success within the radius, response time,
//! time within, RMSE (setpoint runs) and the spray times (ADL), with the axis and preset
//! switches. `softbci experiment` and the session report (`softbci report`,
//! `GET /api/sessions/{folder}/report`) both build their numbers with [`RunMetrics::new`], so a
//! recorded session and a simulated one are summarised by the same code.
//!
//! Where the per-step metrics come from differs only in the samples: a simulated run has the
//! Engine's own [`SetpointReport`] (every control tick); a recording has its 10 Hz `state`
//! entries, evaluated by [`setpoint_of_trace`] with the same accumulator
//! ([`softbci_core::experiment::setpoint::evaluate`]).

use serde::Serialize;
use softbci_core::experiment::adl::AdlReport;
use softbci_core::experiment::setpoint::{self, SetpointReport, SetpointStep};
use softbci_core::offline::runner::Trace;

/// One run's metrics.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct RunMetrics {
    /// Fraction of setpoint steps reached within the radius.
    pub success_rate: Option<f64>,
    /// Steps reached.
    pub steps_reached: Option<usize>,
    /// Steps in the run.
    pub steps: Option<usize>,
    /// Mean response time over the reached steps, s.
    pub mean_response_time_secs: Option<f64>,
    /// Mean over steps of the time within the radius, s.
    pub mean_time_within_secs: Option<f64>,
    /// RMSE of the distance to the setpoint over all steps, m.
    pub rmse_m: Option<f64>,
    /// ADL: time from the task start to the first spray, s.
    pub time_to_first_spray_secs: Option<f64>,
    /// ADL: total spray time, s.
    pub spray_duration_secs: Option<f64>,
    /// Axis switches by jaw clench.
    pub axis_switches: usize,
    /// Impedance preset switches.
    pub preset_switches: usize,
    /// The setpoint metrics with every step.
    pub setpoint: Option<SetpointReport>,
    /// The ADL metrics.
    pub adl: Option<AdlReport>,
}

impl RunMetrics {
    /// The metrics of a run with these setpoint and ADL reports and this trace (its axis and
    /// preset switches).
    pub fn new(setpoint: Option<&SetpointReport>, adl: Option<&AdlReport>, trace: &Trace) -> Self {
        Self {
            success_rate: setpoint.map(|s| s.success_rate),
            steps_reached: setpoint.map(|s| s.steps.iter().filter(|s| s.success).count()),
            steps: setpoint.map(|s| s.steps.len()),
            mean_response_time_secs: setpoint.and_then(|s| s.mean_response_time_secs),
            mean_time_within_secs: setpoint.map(|s| s.mean_time_within_secs),
            rmse_m: setpoint.map(|s| s.rmse_m),
            time_to_first_spray_secs: adl.and_then(|a| a.time_to_first_spray_secs),
            spray_duration_secs: adl.map(|a| a.spray_duration_secs),
            axis_switches: trace.axis_switches_secs.len(),
            preset_switches: trace.preset_changes.len(),
            setpoint: setpoint.cloned(),
            adl: adl.copied(),
        }
    }
}

/// The setpoint metrics of `steps` over a trace's samples (task-relative time, so the task
/// starts at 0), with success radius `radius_m`.
pub fn setpoint_of_trace(steps: &[SetpointStep], radius_m: f64, trace: &Trace) -> SetpointReport {
    setpoint::evaluate(
        steps.to_vec(),
        radius_m,
        0.0,
        trace.samples.iter().map(|s| (s.t_secs, s.ee_m)),
    )
}

#[cfg(test)]
mod tests {
    use super::*;
    use softbci_core::experiment::setpoint::{SUCCESS_RADIUS_M, paper_sequence};
    use softbci_core::offline::runner::{self, RunConfig, Task};
    use softbci_core::offline::world::ParticipantLevel;

    /// A recording is evaluated on its decimated samples, a simulation by the Engine at every
    /// tick: on the same run the two agree to within the sample period, so the report's
    /// numbers for a recorded session mean what `softbci experiment`'s mean.
    #[test]
    fn a_decimated_trace_evaluates_like_the_engine_every_tick() {
        let steps = paper_sequence(10.0);
        let cfg = RunConfig::new(
            Task::Setpoint {
                steps: steps.clone(),
                privileged: true,
            },
            ParticipantLevel::None,
            0,
        );
        let r = runner::run(&cfg, &mut |_| {}).unwrap();
        let engine = r.setpoint.clone().unwrap();
        let trace = setpoint_of_trace(&steps, SUCCESS_RADIUS_M, &r.trace);
        let period = r.trace.samples[1].t_secs - r.trace.samples[0].t_secs;
        assert!(period > 0.0 && period <= 0.1 + 1e-9, "{period}");
        assert_eq!(trace.steps.len(), 9);
        let mut late = 0;
        for (e, t) in engine.steps.iter().zip(&trace.steps) {
            assert_eq!(e.success, t.success, "step {}", e.index);
            // A sample inside the radius is inside at every tick too (the Engine sees the pose a
            // few ticks late: 50 ms); the samples may miss a brief first graze of the edge, so
            // the trace's entry is never earlier and usually within a period.
            if let (Some(a), Some(b)) = (e.response_time_secs, t.response_time_secs) {
                assert!(b >= a - 0.05, "step {}: {a} vs {b}", e.index);
                late += usize::from(b - a > period + 0.05);
            }
            assert!(
                (e.time_within_secs - t.time_within_secs).abs() <= 2.0 * period,
                "step {}",
                e.index
            );
            // Held for a whole period, the first samples of a fast (privileged) approach weigh
            // more than at every tick: the RMSE of a step comes out up to ~30 % higher.
            assert!(
                t.rmse_m >= e.rmse_m * 0.95 && t.rmse_m <= e.rmse_m * 1.35,
                "step {}: {} vs {}",
                e.index,
                e.rmse_m,
                t.rmse_m
            );
        }
        assert!(late <= 1, "{late} steps entered more than a period late");
        let (a, b) = (
            RunMetrics::new(Some(&engine), None, &r.trace),
            RunMetrics::new(Some(&trace), None, &r.trace),
        );
        assert_eq!(a.steps_reached, b.steps_reached);
        assert!(a.steps_reached.unwrap() >= 8, "{a:?}");
    }
}
