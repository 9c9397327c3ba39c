//! `softbci experiment fit`: fits the label-level participant so that the setpoint experiment's
//! success rate and mean response time land on the paper's (6 of 9, 21.5 s).
//!
//! Two parameters are fitted, the online imagery accuracy `a` and the perceptual tolerance `τ`
//! (the on-axis error that looks like "there" and the off-axis error that triggers a switch;
//! both set to τ). Everything else stays at the training-criteria model. Each candidate is run
//! over the same seeds (common random numbers, so differences between candidates are not seed
//! noise), and scored by `J = ((SR − 2/3)/0.02)² + ((RT − 21.5 s)/0.5 s)²`. A coarse grid picks
//! the start of a Nelder–Mead search; the best point is then checked on held-out seeds.

use std::collections::BTreeMap;
use std::fmt::Write as _;

use anyhow::{Context, bail};
use serde::Serialize;

use super::{ExperimentArgs, PAPER, Speed, Stat, build, parse_seeds, run_seeds};

const SR_SCALE: f64 = 0.02;
const RT_SCALE_SECS: f64 = 0.5;
const ACCURACY_BOUNDS: (f64, f64) = (0.5, 0.99);
const TOLERANCE_BOUNDS_MM: (f64, f64) = (0.2, 10.0);

/// One evaluated candidate.
#[derive(Debug, Clone, Copy, Serialize)]
pub struct Point {
    /// Imagery accuracy.
    pub accuracy: f64,
    /// Perceptual tolerance, mm.
    pub tolerance_mm: f64,
    /// Success rate over seeds.
    pub success_rate: Stat,
    /// Mean response time over seeds, s.
    pub mean_response_time_secs: Option<Stat>,
    /// Objective.
    pub objective: f64,
    /// `grid`, `nelder-mead` or `validation`.
    pub stage: &'static str,
}

/// `fit.json`.
#[derive(Debug, Clone, Serialize)]
pub struct FitReport {
    /// Format tag.
    pub schema: &'static str,
    /// Seeds used for fitting.
    pub seeds: Vec<u64>,
    /// Every evaluation in order.
    pub evaluations: Vec<Point>,
    /// The best candidate on the fitting seeds.
    pub best: Point,
    /// The best candidate on the held-out seeds.
    pub validation: Option<Point>,
    /// Held-out seeds.
    pub validation_seeds: Vec<u64>,
    /// Targets.
    pub target_success_rate: f64,
    /// Target mean response time, s.
    pub target_mean_response_time_secs: f64,
}

fn parse_grid(text: &str, what: &str) -> anyhow::Result<Vec<f64>> {
    let parts: Vec<f64> = text
        .split(':')
        .map(|s| s.trim().parse::<f64>())
        .collect::<Result<_, _>>()
        .with_context(|| format!("{what} {text:?}: use START:END:STEP"))?;
    let [a, b, step] = parts[..] else {
        bail!("{what} {text:?}: use START:END:STEP");
    };
    if !(step > 0.0 && b >= a && ((b - a) / step) < 1000.0) {
        bail!("{what} {text:?}: need STEP > 0 and END ≥ START");
    }
    let n = ((b - a) / step + 1e-9).floor() as usize;
    Ok((0..=n).map(|i| a + step * i as f64).collect())
}

struct Evaluator<'a> {
    args: &'a ExperimentArgs,
    seeds: Vec<u64>,
    jobs: usize,
    cache: BTreeMap<(i64, i64), Point>,
    log: Vec<Point>,
}

impl Evaluator<'_> {
    fn clamp(x: [f64; 2]) -> [f64; 2] {
        [
            x[0].clamp(ACCURACY_BOUNDS.0, ACCURACY_BOUNDS.1),
            x[1].clamp(TOLERANCE_BOUNDS_MM.0, TOLERANCE_BOUNDS_MM.1),
        ]
    }

    fn eval_on(&self, x: [f64; 2], seeds: &[u64], stage: &'static str) -> anyhow::Result<Point> {
        let mut a = self.args.clone();
        a.imagery_accuracy = Some(x[0]);
        a.tolerance_mm = Some(x[1]);
        let (cfg, _) = build(&a)?;
        let mut cfg = cfg;
        cfg.trace_every_ticks = 0;
        let results = run_seeds(&cfg, seeds, self.jobs, Speed::Max, &|_, _| {})?;
        let sr = Stat::of(
            results
                .iter()
                .filter_map(|r| r.setpoint.as_ref().map(|s| s.success_rate)),
        )
        .context("no setpoint results")?;
        let rt = Stat::of(
            results
                .iter()
                .filter_map(|r| r.setpoint.as_ref().and_then(|s| s.mean_response_time_secs)),
        );
        let rt_mean = rt.map_or(f64::INFINITY, |s| s.mean);
        let objective = ((sr.mean - PAPER.bci_success_rate) / SR_SCALE).powi(2)
            + ((rt_mean - PAPER.bci_mean_response_time_secs) / RT_SCALE_SECS).powi(2);
        Ok(Point {
            accuracy: x[0],
            tolerance_mm: x[1],
            success_rate: sr,
            mean_response_time_secs: rt,
            objective,
            stage,
        })
    }

    fn eval(&mut self, x: [f64; 2], stage: &'static str) -> anyhow::Result<Point> {
        let x = Self::clamp(x);
        // Candidates closer than 1e-4 in accuracy and 1 µm in tolerance are the same run.
        let key = ((x[0] * 1e4).round() as i64, (x[1] * 1e3).round() as i64);
        if let Some(p) = self.cache.get(&key) {
            return Ok(*p);
        }
        let seeds = self.seeds.clone();
        let p = self.eval_on(x, &seeds, stage)?;
        eprintln!(
            "  [{stage}] accuracy {:.4}, tolerance {:.3} mm: success {:.3}, response {} s, J {:.2}",
            p.accuracy,
            p.tolerance_mm,
            p.success_rate.mean,
            p.mean_response_time_secs
                .map_or("–".into(), |s| format!("{:.2}", s.mean)),
            p.objective
        );
        self.cache.insert(key, p);
        self.log.push(p);
        Ok(p)
    }
}

/// Nelder–Mead in two dimensions (standard coefficients), at most `budget` new evaluations.
fn nelder_mead(
    ev: &mut Evaluator<'_>,
    start: [f64; 2],
    step: [f64; 2],
    budget: usize,
) -> anyhow::Result<()> {
    let f0 = ev.log.len();
    let mut simplex: Vec<([f64; 2], f64)> = Vec::with_capacity(3);
    for x in [
        start,
        [start[0] + step[0], start[1]],
        [start[0], start[1] + step[1]],
    ] {
        let x = Evaluator::clamp(x);
        let p = ev.eval(x, "nelder-mead")?;
        simplex.push((x, p.objective));
    }
    while ev.log.len() - f0 < budget {
        simplex.sort_by(|a, b| a.1.total_cmp(&b.1));
        let (best, worst) = (simplex[0], simplex[2]);
        let c = [
            0.5 * (simplex[0].0[0] + simplex[1].0[0]),
            0.5 * (simplex[0].0[1] + simplex[1].0[1]),
        ];
        let along = |t: f64| {
            Evaluator::clamp([
                c[0] + t * (worst.0[0] - c[0]),
                c[1] + t * (worst.0[1] - c[1]),
            ])
        };
        let xr = along(-1.0);
        let fr = ev.eval(xr, "nelder-mead")?.objective;
        if fr < best.1 {
            let xe = along(-2.0);
            let fe = ev.eval(xe, "nelder-mead")?.objective;
            simplex[2] = if fe < fr { (xe, fe) } else { (xr, fr) };
        } else if fr < simplex[1].1 {
            simplex[2] = (xr, fr);
        } else {
            let xc = if fr < worst.1 {
                along(-0.5)
            } else {
                along(0.5)
            };
            let fc = ev.eval(xc, "nelder-mead")?.objective;
            if fc < worst.1.min(fr) {
                simplex[2] = (xc, fc);
            } else {
                // Shrink toward the best vertex.
                for v in simplex.iter_mut().skip(1) {
                    let x = Evaluator::clamp([
                        best.0[0] + 0.5 * (v.0[0] - best.0[0]),
                        best.0[1] + 0.5 * (v.0[1] - best.0[1]),
                    ]);
                    *v = (x, ev.eval(x, "nelder-mead")?.objective);
                }
            }
        }
        let spread = (simplex[0].0[0] - simplex[2].0[0]).abs() < 5e-4
            && (simplex[0].0[1] - simplex[2].0[1]).abs() < 0.01;
        if spread {
            break;
        }
    }
    Ok(())
}

/// Runs the fit and writes `fit.json` and `fit.md` into `--out`.
///
/// # Errors
/// On invalid options, a failed run or an I/O error.
pub fn run(args: &ExperimentArgs) -> anyhow::Result<()> {
    let seeds = parse_seeds(args.seeds.as_deref().unwrap_or("0..20"))?;
    let accs = parse_grid(&args.fit_accuracy, "--fit-accuracy")?;
    let tols = parse_grid(&args.fit_tolerance_mm, "--fit-tolerance-mm")?;
    let jobs = args.jobs.unwrap_or_else(|| {
        std::thread::available_parallelism().map_or(1, std::num::NonZeroUsize::get)
    });
    std::fs::create_dir_all(&args.out)
        .with_context(|| format!("creating {}", args.out.display()))?;
    let mut ev = Evaluator {
        args,
        seeds: seeds.clone(),
        jobs,
        cache: BTreeMap::new(),
        log: Vec::new(),
    };
    eprintln!(
        "fit: {} grid points × {} seeds, then up to {} Nelder–Mead evaluations",
        accs.len() * tols.len(),
        seeds.len(),
        args.fit_evaluations
    );
    for &a in &accs {
        for &t in &tols {
            ev.eval([a, t], "grid")?;
        }
    }
    let best_grid = ev
        .log
        .iter()
        .min_by(|a, b| a.objective.total_cmp(&b.objective))
        .copied()
        .context("empty grid")?;
    let step = [
        accs.get(1).map_or(0.01, |x| (x - accs[0]) * 0.5),
        tols.get(1).map_or(0.25, |x| (x - tols[0]) * 0.5),
    ];
    nelder_mead(
        &mut ev,
        [best_grid.accuracy, best_grid.tolerance_mm],
        step,
        args.fit_evaluations,
    )?;
    let best = ev
        .log
        .iter()
        .min_by(|a, b| a.objective.total_cmp(&b.objective))
        .copied()
        .context("no evaluations")?;
    let validation_seeds = match &args.validate_seeds {
        Some(s) => parse_seeds(s)?,
        None => Vec::new(),
    };
    let validation = if validation_seeds.is_empty() {
        None
    } else {
        Some(ev.eval_on(
            [best.accuracy, best.tolerance_mm],
            &validation_seeds,
            "validation",
        )?)
    };
    let report = FitReport {
        schema: "softbci.experiment.fit.v2",
        seeds,
        evaluations: ev.log.clone(),
        best,
        validation,
        validation_seeds,
        target_success_rate: PAPER.bci_success_rate,
        target_mean_response_time_secs: PAPER.bci_mean_response_time_secs,
    };
    let json = args.out.join("fit.json");
    std::fs::write(&json, serde_json::to_string_pretty(&report)?)
        .with_context(|| format!("writing {}", json.display()))?;
    let md = args.out.join("fit.md");
    std::fs::write(&md, fit_md(&report)).with_context(|| format!("writing {}", md.display()))?;
    println!(
        "best: imagery accuracy {:.4}, perceptual tolerance {:.3} mm → success {:.3} ± {:.3}, \
         response {} s (J {:.2}); wrote {} and {}",
        best.accuracy,
        best.tolerance_mm,
        best.success_rate.mean,
        best.success_rate.sd,
        best.mean_response_time_secs
            .map_or("–".into(), |s| format!("{:.2} ± {:.2}", s.mean, s.sd)),
        best.objective,
        json.display(),
        md.display()
    );
    Ok(())
}

fn fit_md(r: &FitReport) -> String {
    let mut t = String::new();
    let _ = writeln!(t, "# Participant fit ({} seeds)\n", r.seeds.len());
    let _ = writeln!(
        t,
        "Target: success rate {:.3}, mean response time {:.1} s. Objective \
         J = ((SR − target)/{SR_SCALE})² + ((RT − target)/{RT_SCALE_SECS} s)².\n",
        r.target_success_rate, r.target_mean_response_time_secs
    );
    super::summary::table_head(
        &mut t,
        &[
            "stage",
            "accuracy",
            "tolerance [mm]",
            "success rate",
            "response [s]",
            "J",
        ],
    );
    for p in r.evaluations.iter().chain(r.validation.iter()) {
        let _ = writeln!(
            t,
            "| {} | {:.4} | {:.3} | {:.3} ± {:.3} | {} | {:.2} |",
            p.stage,
            p.accuracy,
            p.tolerance_mm,
            p.success_rate.mean,
            p.success_rate.sd,
            p.mean_response_time_secs
                .map_or("–".into(), |s| format!("{:.2} ± {:.2}", s.mean, s.sd)),
            p.objective
        );
    }
    let b = &r.best;
    let _ = writeln!(
        t,
        "\nBest: accuracy {:.4}, tolerance {:.3} mm (J {:.2}).",
        b.accuracy, b.tolerance_mm, b.objective
    );
    t
}

#[cfg(test)]
mod tests {
    #![allow(clippy::unwrap_used)]
    use super::*;

    #[test]
    fn grids_include_both_ends() {
        let g = parse_grid("0.70:0.80:0.02", "g").unwrap();
        assert_eq!(g.len(), 6);
        assert!((g[5] - 0.80).abs() < 1e-12);
        assert!(parse_grid("1:0:0.1", "g").is_err());
        assert!(parse_grid("0:1", "g").is_err());
    }
}
