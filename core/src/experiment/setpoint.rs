//! Setpoint regulation (paper §V, `shared/spec/bmi-pipeline.md` §(c.3)–(c.4)): a sequence of
//! setpoints shown to the participant, one per step, with per-step and overall metrics — success
//! (end effector within the radius of the setpoint at some time in the step), response time (first
//! entry), time spent within the radius, RMSE of the distance.

use crate::rng::Rng;

/// One setpoint step.
#[derive(Debug, Clone, Copy, PartialEq)]
#[cfg_attr(feature = "serde", derive(serde::Serialize, serde::Deserialize))]
pub struct SetpointStep {
    /// Setpoint, robot base frame, m.
    pub p_m: [f64; 2],
    /// Step length, s.
    pub duration_secs: f64,
    /// Actuation whose steady state is this setpoint, rad (when known).
    pub phi_ss_rad: Option<[f64; 2]>,
}

/// The nine setpoints of the original experiments (seed-0 sequence of the original
/// `random_setpoints_node`, `shared/spec/setpoints_seed0.csv`), base frame, m, with their φ_ss.
pub const PAPER_SETPOINTS: [([f64; 2], [f64; 2]); 9] = [
    ([0.018_435_8, 0.154_396_5], [2.598_403, 1.614_810]),
    ([-0.013_359_4, 0.154_482_1], [1.684_993, 2.400_567]),
    ([-0.002_438_4, 0.142_086_5], [0.631_432, 0.780_274]),
    ([-0.010_288_6, 0.158_119_3], [2.112_136, 2.645_215]),
    ([-0.010_786_8, 0.147_962_2], [1.045_683, 1.663_347]),
    ([-0.003_537_6, 0.145_097_4], [0.910_252, 1.119_516]),
    ([0.005_567_4, 0.148_593_1], [1.537_400, 1.219_774]),
    ([-0.033_651_1, 0.145_716_7], [0.651_775, 2.560_116]),
    ([0.026_731_8, 0.146_514_3], [2.251_217, 0.727_252]),
];

/// The paper's sequence: the nine seed-0 setpoints, `duration_secs` each (60 s in the paper).
pub fn paper_sequence(duration_secs: f64) -> Vec<SetpointStep> {
    PAPER_SETPOINTS
        .iter()
        .map(|(p, phi)| SetpointStep {
            p_m: *p,
            duration_secs,
            phi_ss_rad: Some(*phi),
        })
        .collect()
}

/// A seeded random sequence generated the original way: φ ~ U([margin, φ_max − margin]²), rolled
/// out to steady state, end-effector position of that state. `steady_state_ee` maps φ to the
/// steady-state end-effector position (None if it could not be computed; the draw is repeated).
pub fn random_sequence(
    seed: u64,
    steps: usize,
    duration_secs: f64,
    phi_max_rad: f64,
    margin_rad: f64,
    mut steady_state_ee: impl FnMut([f64; 2]) -> Option<[f64; 2]>,
) -> Vec<SetpointStep> {
    let mut rng = Rng::seed_from_u64(seed);
    let mut out = Vec::with_capacity(steps);
    let mut attempts = 0;
    while out.len() < steps && attempts < steps * 20 {
        attempts += 1;
        let phi = [
            rng.uniform_in(margin_rad, phi_max_rad - margin_rad),
            rng.uniform_in(margin_rad, phi_max_rad - margin_rad),
        ];
        if let Some(p_m) = steady_state_ee(phi) {
            out.push(SetpointStep {
                p_m,
                duration_secs,
                phi_ss_rad: Some(phi),
            });
        }
    }
    out
}

/// Metrics of one step.
#[derive(Debug, Clone, Copy, PartialEq)]
#[cfg_attr(feature = "serde", derive(serde::Serialize, serde::Deserialize))]
pub struct StepResult {
    /// Step index from 0.
    pub index: usize,
    /// Setpoint, m.
    pub setpoint_m: [f64; 2],
    /// Whether the end effector came within the success radius.
    pub success: bool,
    /// Time from step start to first entry, s.
    pub response_time_secs: Option<f64>,
    /// Total time within the radius, s.
    pub time_within_secs: f64,
    /// Root-mean-square distance to the setpoint over the step, m.
    pub rmse_m: f64,
    /// Smallest distance reached, m.
    pub min_distance_m: f64,
    /// Distance at the end of the step, m.
    pub final_distance_m: f64,
    /// Time covered by samples, s.
    pub duration_secs: f64,
}

/// Metrics over a run.
#[derive(Debug, Clone, PartialEq)]
#[cfg_attr(feature = "serde", derive(serde::Serialize, serde::Deserialize))]
pub struct SetpointReport {
    /// Success radius, m.
    pub radius_m: f64,
    /// Per step.
    pub steps: Vec<StepResult>,
    /// Fraction of steps reached.
    pub success_rate: f64,
    /// Mean response time over the successful steps, s (None if none succeeded).
    pub mean_response_time_secs: Option<f64>,
    /// Mean over steps of the time within the radius, s.
    pub mean_time_within_secs: f64,
    /// RMSE over all samples of all steps, m.
    pub rmse_m: f64,
}

#[derive(Debug, Clone, Copy)]
struct Accumulator {
    t_start: f64,
    last_t: Option<f64>,
    first_entry: Option<f64>,
    within_secs: f64,
    sum_sq_dt: f64,
    covered_secs: f64,
    min_d: f64,
    last_d: f64,
}

impl Accumulator {
    fn new(t_start: f64) -> Self {
        Self {
            t_start,
            last_t: None,
            first_entry: None,
            within_secs: 0.0,
            sum_sq_dt: 0.0,
            covered_secs: 0.0,
            min_d: f64::INFINITY,
            last_d: f64::NAN,
        }
    }
}

/// Streaming metric computation over a sequence played from `t0_secs`.
///
/// Samples are weighted by the time to the next sample (zero-order hold), so irregular sampling
/// (mocap at 200 Hz, ticks at 50 Hz) gives the same figures.
#[derive(Debug, Clone)]
pub struct SetpointRun {
    steps: Vec<SetpointStep>,
    radius_m: f64,
    t0_secs: f64,
    /// Start time of each step relative to t0.
    starts: Vec<f64>,
    current: usize,
    acc: Vec<Accumulator>,
}

/// Default success radius, m (2 mm, the paper).
pub const SUCCESS_RADIUS_M: f64 = 0.002;

impl SetpointRun {
    /// Starts `steps` at `t0_secs` with the given success radius.
    pub fn start(steps: Vec<SetpointStep>, radius_m: f64, t0_secs: f64) -> Self {
        let mut starts = Vec::with_capacity(steps.len());
        let mut t = 0.0;
        for s in &steps {
            starts.push(t);
            t += s.duration_secs;
        }
        let acc = starts.iter().map(|s| Accumulator::new(*s)).collect();
        Self {
            steps,
            radius_m,
            t0_secs,
            starts,
            current: 0,
            acc,
        }
    }

    /// The steps.
    pub fn steps(&self) -> &[SetpointStep] {
        &self.steps
    }

    /// Total length, s.
    pub fn duration_secs(&self) -> f64 {
        self.steps.iter().map(|s| s.duration_secs).sum()
    }

    /// Index of the step active at `t_secs`, or None before the start / after the end.
    pub fn step_at(&self, t_secs: f64) -> Option<usize> {
        let rel = t_secs - self.t0_secs;
        if rel < 0.0 || rel >= self.duration_secs() {
            return None;
        }
        self.starts.iter().rposition(|s| *s <= rel)
    }

    /// The step index of the last sample (the one the participant sees).
    pub fn current_step(&self) -> usize {
        self.current
    }

    /// Start time of step `i` on the engine clock, s.
    pub fn step_start_secs(&self, i: usize) -> Option<f64> {
        self.starts.get(i).map(|s| s + self.t0_secs)
    }

    /// Whether `t_secs` is past the end.
    pub fn finished(&self, t_secs: f64) -> bool {
        t_secs - self.t0_secs >= self.duration_secs()
    }

    /// Records the end-effector position at `t_secs`. Returns the step active at that time.
    pub fn record(&mut self, t_secs: f64, ee_m: [f64; 2]) -> Option<usize> {
        let i = self.step_at(t_secs)?;
        // Close the previous step's last interval at its end.
        if i != self.current {
            let end = self.starts[i] + self.t0_secs;
            let prev = self.current;
            self.close_interval(prev, end);
            self.current = i;
        }
        let sp = self.steps[i].p_m;
        let d = ((ee_m[0] - sp[0]).powi(2) + (ee_m[1] - sp[1]).powi(2)).sqrt();
        self.close_interval(i, t_secs);
        let radius = self.radius_m;
        let acc = &mut self.acc[i];
        if d <= radius && acc.first_entry.is_none() {
            acc.first_entry = Some(t_secs - self.t0_secs - acc.t_start);
        }
        acc.min_d = acc.min_d.min(d);
        acc.last_d = d;
        acc.last_t = Some(t_secs);
        Some(i)
    }

    fn close_interval(&mut self, i: usize, t_secs: f64) {
        let radius = self.radius_m;
        let acc = &mut self.acc[i];
        if let Some(last) = acc.last_t {
            let dt = (t_secs - last).max(0.0);
            acc.covered_secs += dt;
            acc.sum_sq_dt += acc.last_d * acc.last_d * dt;
            if acc.last_d <= radius {
                acc.within_secs += dt;
            }
            acc.last_t = Some(t_secs);
        }
    }

    /// Metrics so far (steps not reached yet are reported as unsuccessful with no samples).
    pub fn report(&self) -> SetpointReport {
        let mut steps = Vec::with_capacity(self.steps.len());
        let (mut total_sq, mut total_t) = (0.0, 0.0);
        for (i, (step, acc)) in self.steps.iter().zip(&self.acc).enumerate() {
            total_sq += acc.sum_sq_dt;
            total_t += acc.covered_secs;
            let rmse = if acc.covered_secs > 0.0 {
                (acc.sum_sq_dt / acc.covered_secs).sqrt()
            } else if acc.last_d.is_finite() {
                acc.last_d
            } else {
                f64::NAN
            };
            steps.push(StepResult {
                index: i,
                setpoint_m: step.p_m,
                success: acc.first_entry.is_some(),
                response_time_secs: acc.first_entry,
                time_within_secs: acc.within_secs,
                rmse_m: rmse,
                min_distance_m: acc.min_d,
                final_distance_m: acc.last_d,
                duration_secs: acc.covered_secs,
            });
        }
        let n = steps.len().max(1) as f64;
        let successes: Vec<f64> = steps.iter().filter_map(|s| s.response_time_secs).collect();
        SetpointReport {
            radius_m: self.radius_m,
            success_rate: successes.len() as f64 / n,
            mean_response_time_secs: (!successes.is_empty())
                .then(|| successes.iter().sum::<f64>() / successes.len() as f64),
            mean_time_within_secs: steps.iter().map(|s| s.time_within_secs).sum::<f64>() / n,
            rmse_m: if total_t > 0.0 {
                (total_sq / total_t).sqrt()
            } else {
                f64::NAN
            },
            steps,
        }
    }
}

/// The metrics of `steps` played from `t0_secs` over end-effector samples `(t, ee)` in time
/// order: [`SetpointRun`] fed sample by sample, closed at the end of the last step (or at the
/// last sample if the samples stop earlier, e.g. a recording cut short). The Engine feeds the
/// same accumulator live; a recording or a simulated trace is evaluated with this.
pub fn evaluate(
    steps: Vec<SetpointStep>,
    radius_m: f64,
    t0_secs: f64,
    samples: impl IntoIterator<Item = (f64, [f64; 2])>,
) -> SetpointReport {
    let mut run = SetpointRun::start(steps, radius_m, t0_secs);
    for (t, ee) in samples {
        run.record(t, ee);
    }
    run.report()
}

#[cfg(test)]
mod tests {
    use super::*;

    fn two_steps() -> Vec<SetpointStep> {
        vec![
            SetpointStep {
                p_m: [0.0, 0.15],
                duration_secs: 10.0,
                phi_ss_rad: None,
            },
            SetpointStep {
                p_m: [0.01, 0.15],
                duration_secs: 10.0,
                phi_ss_rad: None,
            },
        ]
    }

    #[test]
    fn a_straight_approach_gives_the_expected_metrics() {
        // Step 0: approach (0, 0.15) at 1 mm/s from 5 mm away -> enters 2 mm at t = 3 s, stays.
        // Step 1: stays 10 mm away -> failure.
        let mut run = SetpointRun::start(two_steps(), SUCCESS_RADIUS_M, 50.0);
        let dt = 0.01;
        for k in 0..2000 {
            let t = k as f64 * dt;
            let ee = if t < 10.0 {
                let d = (0.005 - 0.001 * t).max(0.0);
                [0.0, 0.15 + d]
            } else {
                [0.0, 0.15]
            };
            run.record(50.0 + t, ee);
        }
        let r = run.report();
        assert_eq!(r.steps.len(), 2);
        let s0 = r.steps[0];
        assert!(s0.success);
        assert!(
            (s0.response_time_secs.unwrap() - 3.0).abs() < 0.011,
            "{s0:?}"
        );
        assert!((s0.time_within_secs - 7.0).abs() < 0.02, "{s0:?}");
        // RMSE: d(t) = 5-t mm for t<5, 0 after: sqrt(∫0^5 (5-t)² dt / 10) mm = sqrt(125/30) mm.
        assert!(
            (s0.rmse_m - (125.0f64 / 30.0).sqrt() * 1e-3).abs() < 2e-5,
            "{s0:?}"
        );
        let s1 = r.steps[1];
        assert!(!s1.success);
        assert!((s1.min_distance_m - 0.01).abs() < 1e-12);
        assert!((r.success_rate - 0.5).abs() < 1e-12);
        assert!((r.mean_response_time_secs.unwrap() - 3.0).abs() < 0.011);
    }

    #[test]
    fn irregular_sampling_gives_the_same_time_within() {
        let mut a = SetpointRun::start(two_steps(), SUCCESS_RADIUS_M, 0.0);
        let mut b = SetpointRun::start(two_steps(), SUCCESS_RADIUS_M, 0.0);
        let ee = |t: f64| if t < 4.0 { [0.0, 0.16] } else { [0.0, 0.1505] };
        let mut t = 0.0;
        while t < 10.0 {
            a.record(t, ee(t));
            t += 0.005;
        }
        let mut t = 0.0;
        let mut k = 0u32;
        while t < 10.0 {
            b.record(t, ee(t));
            k += 1;
            t += if k.is_multiple_of(2) { 0.02 } else { 0.003 };
        }
        let (ra, rb) = (a.report().steps[0], b.report().steps[0]);
        assert!((ra.time_within_secs - 6.0).abs() < 0.03, "{ra:?}");
        assert!((rb.time_within_secs - 6.0).abs() < 0.03, "{rb:?}");
    }

    #[test]
    fn the_paper_sequence_has_nine_steps_and_steps_switch_on_time() {
        let seq = paper_sequence(60.0);
        assert_eq!(seq.len(), 9);
        let run = SetpointRun::start(seq, SUCCESS_RADIUS_M, 10.0);
        assert_eq!(run.step_at(9.9), None);
        assert_eq!(run.step_at(10.0), Some(0));
        assert_eq!(run.step_at(69.99), Some(0));
        assert_eq!(run.step_at(70.0), Some(1));
        assert_eq!(run.step_at(10.0 + 540.0), None);
        assert!(run.finished(550.0));
    }

    #[test]
    fn random_sequences_are_seeded_and_skip_failed_rollouts() {
        let mut calls = 0u32;
        let f = |phi: [f64; 2]| {
            calls += 1;
            (!calls.is_multiple_of(3)).then_some([phi[0] * 1e-3, phi[1] * 1e-3])
        };
        let a = random_sequence(5, 9, 60.0, 3.49, 0.6, f);
        assert_eq!(a.len(), 9);
        let b = random_sequence(5, 9, 60.0, 3.49, 0.6, |p| Some([p[0] * 1e-3, p[1] * 1e-3]));
        assert!(a.iter().all(|s| {
            s.phi_ss_rad
                .unwrap()
                .iter()
                .all(|p| (0.6..2.89).contains(p))
        }));
        assert_eq!(a[0], b[0]);
        assert_ne!(a[2], b[2]);
    }
}
