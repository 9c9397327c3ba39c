//! Per setpoint step: the simulated and the real robot's final error, closest approach and
//! settling time, for a `track --attractor` run that followed a file's `setpoint_x/y` (the
//! privileged run).

use serde::Serialize;
use softbci_core::experiment::setpoint::SUCCESS_RADIUS_M;
use softbci_core::sim::effects::TrackSample;

use super::super::robot_data::{LongCurves, Polyline, interpolate};

/// How long before a step ends its final error is taken, s (as in `docs/results.md` §8).
pub const FINAL_BEFORE_END_SECS: f64 = 0.5;

/// A step has settled once the end effector stays this close to where it is at the step's final
/// time, m.
pub const SETTLE_WITHIN_M: f64 = 1e-3;

/// One setpoint step.
#[derive(Debug, Clone, Copy, PartialEq, Serialize)]
pub struct StepComparison {
    /// Step number, from 1.
    pub step: usize,
    /// Start of the step, s.
    pub t_start_secs: f64,
    /// End of the step, s.
    pub t_end_secs: f64,
    /// The setpoint, mm.
    pub setpoint_mm: [f64; 2],
    /// Simulated distance to the setpoint [`FINAL_BEFORE_END_SECS`] before the step ends, mm.
    pub sim_final_mm: f64,
    /// The real robot's, from the file's end effector (None without one), mm.
    pub real_final_mm: Option<f64>,
    /// Simulated closest approach to the setpoint during the step, mm.
    pub sim_closest_mm: f64,
    /// The real robot's (the measured end effector at the trace's times), mm.
    pub real_closest_mm: Option<f64>,
    /// How long after the step's start the simulated end effector came to stay within
    /// [`SETTLE_WITHIN_M`] of its position at the final time (the first sample after the last one
    /// farther; 0 if none was), s: how fast the robot got where it stopped, whether or not that
    /// is the setpoint.
    pub sim_settle_secs: f64,
    /// The real robot's, at the trace's times, s.
    pub real_settle_secs: Option<f64>,
}

/// The steps of a setpoint run and what they add up to.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct StepsReport {
    /// The reach tolerance, mm (the paper's 2 mm).
    pub tolerance_mm: f64,
    /// Each step.
    pub steps: Vec<StepComparison>,
    /// Steps the simulated robot came within the tolerance of (the paper's "reached").
    pub sim_reached: usize,
    /// Steps the real robot came within the tolerance of.
    pub real_reached: Option<usize>,
    /// Steps that end with the simulated robot within the tolerance.
    pub sim_final_within: usize,
    /// Steps that end with the real robot within the tolerance.
    pub real_final_within: Option<usize>,
    /// Mean over the steps of |sim final − real final|, mm.
    pub mean_abs_final_difference_mm: Option<f64>,
    /// Median over the steps of the simulated settling time, s.
    pub median_sim_settle_secs: f64,
    /// Median over the steps of the real robot's settling time, s.
    pub median_real_settle_secs: Option<f64>,
}

/// How long after `start` the points `p` (at the times `t`, up to the final time) came to stay
/// within [`SETTLE_WITHIN_M`] of the last of them (None if a point is missing or there are none).
fn settle_secs(start: f64, t: &[f64], p: &[Option<[f64; 2]>]) -> Option<f64> {
    let last = (*p.last()?)?;
    let far = |q: [f64; 2]| (q[0] - last[0]).hypot(q[1] - last[1]) > SETTLE_WITHIN_M;
    let mut settled = t.first().copied()?;
    for (k, q) in p.iter().enumerate() {
        if far((*q)?) {
            settled = t.get(k + 1).copied().unwrap_or(t[k]);
        }
    }
    Some(settled - start)
}

/// The median of `v` (NaN for none).
fn median(mut v: Vec<f64>) -> f64 {
    if v.is_empty() {
        return f64::NAN;
    }
    v.sort_by(f64::total_cmp);
    let n = v.len();
    if n % 2 == 1 {
        v[n / 2]
    } else {
        0.5 * (v[n / 2 - 1] + v[n / 2])
    }
}

/// The times of a piecewise-constant curve's vertical edges (two vertices at one time with
/// different values).
fn edges(curve: &Polyline) -> impl Iterator<Item = f64> + '_ {
    curve
        .windows(2)
        .filter(|w| w[0].0 == w[1].0 && w[0].1 != w[1].1)
        .map(|w| w[0].0)
}

/// The per-step comparison of a trace that followed `curves`' setpoints (None if the file's
/// controller followed an attractor or nothing, [`LongCurves::target`], or the trace is empty).
/// Steps run from one vertical edge of either setpoint curve to the next, the first from the
/// trace's start, the last to its end.
pub fn compare_steps(curves: &LongCurves, samples: &[TrackSample]) -> Option<StepsReport> {
    let ("setpoint", sx, sy) = curves.target().ok()? else {
        return None;
    };
    let (first, last) = (samples.first()?.t_secs, samples.last()?.t_secs);
    let mut bounds: Vec<f64> = edges(sx)
        .chain(edges(sy))
        .filter(|t| *t > first && *t < last)
        .collect();
    bounds.sort_by(f64::total_cmp);
    bounds.dedup_by(|a, b| (*a - *b).abs() < 1e-6);
    bounds.insert(0, first);
    bounds.push(last);
    let real_at = |t: f64| curves.end_effector_at(t);
    let dist_mm = |p: [f64; 2], sp: [f64; 2]| (p[0] - sp[0]).hypot(p[1] - sp[1]) * 1e3;
    let mut steps = Vec::new();
    for (k, w) in bounds.windows(2).enumerate() {
        let (a, b) = (w[0], w[1]);
        let mid = 0.5 * (a + b);
        let sp = [interpolate(sx, mid), interpolate(sy, mid)];
        let inside: Vec<&TrackSample> = samples
            .iter()
            .filter(|s| s.t_secs >= a && s.t_secs < b)
            .collect();
        if inside.is_empty() {
            continue;
        }
        let t_final = (b - FINAL_BEFORE_END_SECS).max(a);
        let k_final = inside
            .iter()
            .rposition(|s| s.t_secs <= t_final)
            .unwrap_or(0);
        let times: Vec<f64> = inside.iter().map(|s| s.t_secs).collect();
        let sim: Vec<Option<[f64; 2]>> =
            inside.iter().map(|s| Some([s.ee.x_m, s.ee.y_m])).collect();
        let real: Vec<Option<[f64; 2]>> = times.iter().map(|&t| real_at(t)).collect();
        // Final distance, closest approach and settling time of one robot's path.
        let describe = |path: &[Option<[f64; 2]>]| {
            (
                path[k_final].map(|p| dist_mm(p, sp)),
                path.iter()
                    .flatten()
                    .map(|&p| dist_mm(p, sp))
                    .min_by(f64::total_cmp),
                settle_secs(a, &times[..=k_final], &path[..=k_final]),
            )
        };
        let (sim_final, sim_closest, sim_settle) = describe(&sim);
        let (real_final_mm, real_closest_mm, real_settle_secs) = describe(&real);
        steps.push(StepComparison {
            step: k + 1,
            t_start_secs: a,
            t_end_secs: b,
            setpoint_mm: [sp[0] * 1e3, sp[1] * 1e3],
            sim_final_mm: sim_final.unwrap_or(f64::NAN),
            real_final_mm,
            sim_closest_mm: sim_closest.unwrap_or(f64::NAN),
            real_closest_mm,
            sim_settle_secs: sim_settle.unwrap_or(f64::NAN),
            real_settle_secs,
        });
    }
    let tol = SUCCESS_RADIUS_M * 1e3;
    let count = |f: &dyn Fn(&StepComparison) -> Option<f64>| -> Option<usize> {
        steps
            .iter()
            .map(|s| f(s).map(|d| usize::from(d <= tol)))
            .sum()
    };
    let diffs: Option<Vec<f64>> = steps
        .iter()
        .map(|s| s.real_final_mm.map(|r| (s.sim_final_mm - r).abs()))
        .collect();
    let real_settle: Option<Vec<f64>> = steps.iter().map(|s| s.real_settle_secs).collect();
    Some(StepsReport {
        median_sim_settle_secs: median(steps.iter().map(|s| s.sim_settle_secs).collect()),
        median_real_settle_secs: real_settle.filter(|v| !v.is_empty()).map(median),
        tolerance_mm: tol,
        sim_reached: count(&|s| Some(s.sim_closest_mm)).unwrap_or(0),
        real_reached: count(&|s| s.real_closest_mm),
        sim_final_within: count(&|s| Some(s.sim_final_mm)).unwrap_or(0),
        real_final_within: count(&|s| s.real_final_mm),
        mean_abs_final_difference_mm: diffs
            .filter(|d| !d.is_empty())
            .map(|d| d.iter().sum::<f64>() / d.len() as f64),
        steps,
    })
}

/// The steps as a text table, one line a step and a line of totals.
pub fn steps_table(r: &StepsReport) -> String {
    let opt = |v: Option<f64>| v.map_or_else(|| "–".to_string(), |v| format!("{v:.1}"));
    let mut out = String::from(
        "step  setpoint [mm]      final sim / real [mm]   closest sim / real [mm]   settled sim / real [s]\n",
    );
    for s in &r.steps {
        out += &format!(
            "{:>4}  ({:6.1}, {:6.1})   {:>6.1} / {:<6}          {:>6.1} / {:<6}            {:>5.1} / {:<6}\n",
            s.step,
            s.setpoint_mm[0],
            s.setpoint_mm[1],
            s.sim_final_mm,
            opt(s.real_final_mm),
            s.sim_closest_mm,
            opt(s.real_closest_mm),
            s.sim_settle_secs,
            opt(s.real_settle_secs)
        );
    }
    let n = |v: Option<usize>| v.map_or_else(|| "–".to_string(), |v| v.to_string());
    out += &format!(
        "within {:.0} mm: reached sim {} / real {}, at the end sim {} / real {} of {}; mean |final sim − real| {} mm\n",
        r.tolerance_mm,
        r.sim_reached,
        n(r.real_reached),
        r.sim_final_within,
        n(r.real_final_within),
        r.steps.len(),
        opt(r.mean_abs_final_difference_mm)
    );
    out += &format!(
        "settled within {:.0} mm of where the step ends: median sim {:.1} s / real {} s\n",
        SETTLE_WITHIN_M * 1e3,
        r.median_sim_settle_secs,
        opt(r.median_real_settle_secs)
    );
    out
}

#[cfg(test)]
mod tests {
    use softbci_core::model::{Pose, Vec2, Vec3};

    use super::*;

    fn sample(t: f64, x: f64, y: f64) -> TrackSample {
        TrackSample {
            t_secs: t,
            ee: Pose {
                x_m: x,
                y_m: y,
                theta_rad: 0.0,
            },
            measured: None,
            q: Vec3::zeros(),
            phi_cmd_rad: Vec2::zeros(),
            phi_rod_rad: Vec2::zeros(),
            attractor_m: None,
        }
    }

    #[test]
    fn steps_run_between_the_setpoint_edges_with_final_and_closest_distances() {
        // Setpoint (0, 150) mm for 10 s, then (10, 150) mm for 10 s; the real robot passes
        // 1 mm from the first and ends 3 mm short of it, then ends 1 mm from the second.
        let text = "curve,t_s,value_mm\n\
            setpoint_x,0,0\nsetpoint_x,10,0\nsetpoint_x,10,10\nsetpoint_x,20,10\n\
            setpoint_y,0,150\nsetpoint_y,20,150\n\
            endeffector_x,0,5\nendeffector_x,5,1\nendeffector_x,9.5,3\nendeffector_x,19.5,9\n\
            endeffector_y,0,150\nendeffector_y,20,150\n";
        let curves = LongCurves::parse(text).unwrap();
        // The simulated robot: 2 mm off the first setpoint throughout, on the second from 12 s.
        let samples: Vec<TrackSample> = (0..=400)
            .map(|k| {
                let t = f64::from(k) * 0.05;
                let x = if t < 10.0 {
                    0.002
                } else if t < 12.0 {
                    0.005
                } else {
                    0.010
                };
                sample(t, x, 0.150)
            })
            .collect();
        let r = compare_steps(&curves, &samples).unwrap();
        assert_eq!(r.steps.len(), 2);
        let (a, b) = (r.steps[0], r.steps[1]);
        assert_eq!(
            (a.t_start_secs, a.t_end_secs, b.t_end_secs),
            (0.0, 10.0, 20.0)
        );
        assert!((a.setpoint_mm[0] - 0.0).abs() < 1e-9 && (b.setpoint_mm[0] - 10.0).abs() < 1e-9);
        let close = |v: f64, w: f64| (v - w).abs() < 1e-6;
        assert!(
            close(a.sim_final_mm, 2.0) && close(a.real_final_mm.unwrap(), 3.0),
            "{a:?}"
        );
        assert!(
            close(a.real_closest_mm.unwrap(), 1.0) && close(a.sim_closest_mm, 2.0),
            "{a:?}"
        );
        assert!(
            close(b.sim_final_mm, 0.0) && close(b.real_final_mm.unwrap(), 1.0),
            "{b:?}"
        );
        // 2 mm counts as within (the paper's tolerance, inclusive).
        assert_eq!((r.sim_reached, r.real_reached), (2, Some(2)));
        assert_eq!((r.sim_final_within, r.real_final_within), (2, Some(1)));
        assert!(close(r.mean_abs_final_difference_mm.unwrap(), 1.0));
        // Settling, to where each step ends (at 9.5 s and 19.5 s), on the 0.05 s samples: the
        // simulated robot never moves in the first step (0) and is 5 mm off its end until 12 s
        // (2 s); the real one is more than 1 mm from its first end (3 mm) until x = 2 mm at
        // 7.25 s, and from its second (9 mm) until x = 8 mm at 17.83 s, sampled at 17.85 s.
        assert!(
            close(a.sim_settle_secs, 0.0) && close(b.sim_settle_secs, 2.0),
            "{a:?} {b:?}"
        );
        assert!(
            close(a.real_settle_secs.unwrap(), 7.25) && close(b.real_settle_secs.unwrap(), 7.85),
            "{a:?} {b:?}"
        );
        assert!(close(r.median_sim_settle_secs, 1.0));
        assert!(close(r.median_real_settle_secs.unwrap(), 7.55));
        let table = steps_table(&r);
        let line = format!(
            "median sim 1.0 s / real {:.1} s",
            r.median_real_settle_secs.unwrap()
        );
        assert!(
            table.contains(&line) && table.contains("2.0 / 7.9"),
            "{table}"
        );
        // A file without setpoints has no steps.
        let none = LongCurves::parse("curve,t_s,value_mm\nattractor_x,0,1\nattractor_y,0,2\n");
        assert!(compare_steps(&none.unwrap(), &samples).is_none());
    }
}
