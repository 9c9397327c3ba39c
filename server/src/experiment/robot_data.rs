//! Readers of the real robot's trajectories in `shared/data/robot/` (see its READMEs).
//!
//! * Long format `curve,t_s,value_mm` ([`LongCurves`]): one row per polyline vertex of a curve
//!   digitised from a plot. The curves a controller follows (`attractor_*`, `setpoint_*`) must
//!   be in time order (rows with equal `t_s` are the vertical edge of a step); the measured
//!   `endeffector_*` curves are sorted stably by time on reading, as the data README says
//!   (matplotlib's path simplification leaves a few vertices out of order).
//! * Tidy format ([`TidyRun`], `iser-2023/*_tidy.csv`): one row per grid time with the twist
//!   command `phi_goal_{1,2}_rad` and the measured platform pose `ee_{x,y}_mm` (empty = not
//!   measured); `t_s` must increase strictly.
//!
//! Values are converted to SI (m) on reading. Every error names the file's line (1-based, the
//! header is line 1) and what is wrong with it.

use std::collections::BTreeMap;
use std::path::Path;

use anyhow::{Context, anyhow, bail};

/// Curves the long format may hold.
pub const KNOWN_CURVES: [&str; 6] = [
    "attractor_x",
    "attractor_y",
    "setpoint_x",
    "setpoint_y",
    "endeffector_x",
    "endeffector_y",
];

/// A digitised curve: `(t_s, value_m)` vertices in time order.
pub type Polyline = [(f64, f64)];

/// A long-format file: each curve as `(t_s, value_m)` vertices in time order.
#[derive(Debug, Clone, PartialEq, Default)]
pub struct LongCurves {
    /// Curves by name.
    pub curves: BTreeMap<String, Vec<(f64, f64)>>,
}

fn number(field: &str, line: usize, what: &str) -> anyhow::Result<f64> {
    let v: f64 = field
        .trim()
        .parse()
        .map_err(|_| anyhow!("line {line}: {what} `{field}` is not a number"))?;
    if !v.is_finite() {
        bail!("line {line}: {what} `{field}` is not finite");
    }
    Ok(v)
}

impl LongCurves {
    /// Parses the text of a long-format file.
    ///
    /// # Errors
    /// A wrong header, a row without three fields, an unknown curve, a non-finite number, or a
    /// followed curve whose time goes back — naming the line.
    pub fn parse(text: &str) -> anyhow::Result<Self> {
        let mut lines = text.lines().enumerate();
        match lines.next() {
            Some((_, h)) if h.trim() == "curve,t_s,value_mm" => {}
            Some((_, h)) => bail!("line 1: header `{h}` is not `curve,t_s,value_mm`"),
            None => bail!("the file is empty"),
        }
        let mut curves: BTreeMap<String, Vec<(f64, f64)>> = BTreeMap::new();
        for (i, row) in lines {
            let line = i + 1;
            if row.trim().is_empty() {
                continue;
            }
            let fields: Vec<&str> = row.split(',').collect();
            let [name, t, v] = fields[..] else {
                bail!("line {line}: expected 3 fields, found {}", fields.len());
            };
            let name = name.trim();
            if !KNOWN_CURVES.contains(&name) {
                bail!(
                    "line {line}: unknown curve `{name}` (known: {})",
                    KNOWN_CURVES.join(", ")
                );
            }
            let t = number(t, line, "t_s")?;
            let v = number(v, line, "value_mm")? * 1e-3;
            let c = curves.entry(name.to_string()).or_default();
            if !name.starts_with("endeffector")
                && let Some(&(t_prev, _)) = c.last()
                && t < t_prev
            {
                bail!("line {line}: `{name}` goes back in time ({t} s after {t_prev} s)");
            }
            c.push((t, v));
        }
        for (name, c) in &mut curves {
            if name.starts_with("endeffector") {
                // Stable: equal times keep file order.
                c.sort_by(|a, b| a.0.total_cmp(&b.0));
            }
        }
        Ok(Self { curves })
    }

    /// Reads a long-format file.
    ///
    /// # Errors
    /// As [`LongCurves::parse`], with the file name, or an I/O error.
    pub fn read(path: &Path) -> anyhow::Result<Self> {
        let text =
            std::fs::read_to_string(path).with_context(|| format!("reading {}", path.display()))?;
        Self::parse(&text).with_context(|| format!("{}", path.display()))
    }

    /// A curve by name.
    pub fn curve(&self, name: &str) -> Option<&Polyline> {
        self.curves.get(name).map(Vec::as_slice)
    }

    /// The first vertex of `endeffector_x` and of `endeffector_y` (mm as m, base frame), if
    /// the file has both: where the measured end effector was when the file starts.
    pub fn first_end_effector(&self) -> Option<[f64; 2]> {
        let first = |name: &str| self.curve(name).and_then(|c| c.first()).map(|v| v.1);
        Some([first("endeffector_x")?, first("endeffector_y")?])
    }

    /// The measured end effector at `t` (`endeffector_x/y` interpolated; mm as m), if the file
    /// has both curves.
    pub fn end_effector_at(&self, t: f64) -> Option<[f64; 2]> {
        match (self.curve("endeffector_x"), self.curve("endeffector_y")) {
            (Some(x), Some(y)) if !x.is_empty() && !y.is_empty() => {
                Some([interpolate(x, t), interpolate(y, t)])
            }
            _ => None,
        }
    }

    /// The trajectory a controller follows: `attractor_x/y` if present, else `setpoint_x/y`;
    /// returns its name stem and the two curves.
    ///
    /// # Errors
    /// If neither pair is complete.
    pub fn target(&self) -> anyhow::Result<(&'static str, &Polyline, &Polyline)> {
        for stem in ["attractor", "setpoint"] {
            if let (Some(x), Some(y)) = (
                self.curve(&format!("{stem}_x")),
                self.curve(&format!("{stem}_y")),
            ) && !x.is_empty()
                && !y.is_empty()
            {
                return Ok((stem, x, y));
            }
        }
        bail!("no attractor_x/attractor_y or setpoint_x/setpoint_y curves to follow")
    }
}

/// Linear interpolation of a time-ordered polyline at `t` (held constant outside it; at a
/// vertical edge — equal times — the later vertex counts from that time on).
pub fn interpolate(curve: &Polyline, t: f64) -> f64 {
    let Some(&(t0, v0)) = curve.first() else {
        return f64::NAN;
    };
    if t < t0 {
        return v0;
    }
    // First vertex strictly after t.
    let i = curve.partition_point(|&(ti, _)| ti <= t);
    if i == curve.len() {
        return curve[curve.len() - 1].1;
    }
    let (ta, va) = curve[i - 1];
    let (tb, vb) = curve[i];
    if tb <= ta {
        return vb;
    }
    va + (vb - va) * (t - ta) / (tb - ta)
}

/// One run in the tidy format: the twist command and, where measured, the platform pose.
#[derive(Debug, Clone, PartialEq, Default)]
pub struct TidyRun {
    /// Row times, s (strictly increasing).
    pub t_secs: Vec<f64>,
    /// Twist command of the two virtual rods, rad.
    pub phi_rad: Vec<[f64; 2]>,
    /// Measured platform pose (x, y), m, where both were measured.
    pub ee_m: Vec<Option<[f64; 2]>>,
    /// Rows left out before the first and after the last row with a twist command (a plot whose
    /// pose curve starts earlier or ends later than its command curve leaves those cells empty).
    pub rows_without_command: [usize; 2],
}

/// One data row of a tidy file as read, before the commanded span is cut out.
struct TidyRow {
    /// Line number in the file (1-based).
    line: usize,
    /// `t_s`.
    t: f64,
    /// The two twist commands, each if its cell is given.
    phi_rad: [Option<f64>; 2],
    /// The pose, if both coordinates are given.
    ee: Option<[f64; 2]>,
}

impl TidyRun {
    /// Parses the text of a tidy file.
    ///
    /// Rows before the first and after the last row with both twist commands are left out (and
    /// counted in [`Self::rows_without_command`]): the replay covers the span that was commanded.
    ///
    /// # Errors
    /// A missing column, a row with the wrong number of fields, a non-finite twist command or
    /// time, an empty twist command between two commanded rows, a non-finite pose, or a time that
    /// does not increase — naming the line; a file without any twist command.
    pub fn parse(text: &str) -> anyhow::Result<Self> {
        let mut lines = text.lines().enumerate();
        let Some((_, header)) = lines.next() else {
            bail!("the file is empty");
        };
        let cols: Vec<&str> = header.split(',').map(str::trim).collect();
        let col = |name: &str| {
            cols.iter()
                .position(|c| *c == name)
                .ok_or_else(|| anyhow!("line 1: no column `{name}`"))
        };
        let (it, ip1, ip2) = (col("t_s")?, col("phi_goal_1_rad")?, col("phi_goal_2_rad")?);
        let (ix, iy) = (col("ee_x_mm").ok(), col("ee_y_mm").ok());
        let mut run = Self::default();
        let mut rows: Vec<TidyRow> = Vec::new();
        for (i, row) in lines {
            let line = i + 1;
            if row.trim().is_empty() {
                continue;
            }
            let f: Vec<&str> = row.split(',').collect();
            if f.len() != cols.len() {
                bail!(
                    "line {line}: expected {} fields, found {}",
                    cols.len(),
                    f.len()
                );
            }
            let t = number(f[it], line, "t_s")?;
            if let Some(&TidyRow { t: t_prev, .. }) = rows.last()
                && t <= t_prev
            {
                bail!("line {line}: t_s {t} does not increase (previous {t_prev})");
            }
            let phi = |k: usize, name: &str| match f[k].trim() {
                "" => Ok(None),
                v => number(v, line, name).map(Some),
            };
            let phi_rad = [phi(ip1, "phi_goal_1_rad")?, phi(ip2, "phi_goal_2_rad")?];
            let opt = |k: Option<usize>, name: &str| -> anyhow::Result<Option<f64>> {
                match k {
                    Some(k) if !f[k].trim().is_empty() => {
                        Ok(Some(number(f[k], line, name)? * 1e-3))
                    }
                    _ => Ok(None),
                }
            };
            let ee = match (opt(ix, "ee_x_mm")?, opt(iy, "ee_y_mm")?) {
                (Some(x), Some(y)) => Some([x, y]),
                _ => None,
            };
            rows.push(TidyRow {
                line,
                t,
                phi_rad,
                ee,
            });
        }
        let commanded = |r: &TidyRow| r.phi_rad.iter().all(Option::is_some);
        let (Some(first), Some(last)) = (
            rows.iter().position(commanded),
            rows.iter().rposition(commanded),
        ) else {
            bail!(
                "no row has both twist commands (`phi_goal_1_rad`, `phi_goal_2_rad`): a run \
                 without twist commands cannot be replayed"
            );
        };
        run.rows_without_command = [first, rows.len() - 1 - last];
        for r in &rows[first..=last] {
            let [Some(phi_1), Some(phi_2)] = r.phi_rad else {
                bail!(
                    "line {}: `{}` is empty between commanded rows (lines {} to {}): the command \
                     there is unknown",
                    r.line,
                    if r.phi_rad[0].is_none() {
                        "phi_goal_1_rad"
                    } else {
                        "phi_goal_2_rad"
                    },
                    rows[first].line,
                    rows[last].line
                );
            };
            run.t_secs.push(r.t);
            run.phi_rad.push([phi_1, phi_2]);
            run.ee_m.push(r.ee);
        }
        if run.t_secs.len() < 2 {
            bail!("fewer than two rows with twist commands");
        }
        Ok(run)
    }

    /// How long after its first row a run's first measured pose still counts as its rest pose, s:
    /// less than the servos' dead time (0.15–0.18 s), so no command has acted yet.
    pub const REST_POSE_WITHIN_SECS: f64 = 0.1;

    /// The run's first measured pose, if it was measured within [`Self::REST_POSE_WITHIN_SECS`]
    /// of its first row (a frame lost at the start falls back to the next), m.
    pub fn rest_pose_m(&self) -> Option<[f64; 2]> {
        let t0 = *self.t_secs.first()?;
        self.t_secs
            .iter()
            .zip(&self.ee_m)
            .take_while(|(t, _)| **t - t0 <= Self::REST_POSE_WITHIN_SECS)
            .find_map(|(_, p)| *p)
    }

    /// True if a data row of the tidy text has a twist command in either column: a closed-loop
    /// run, for [`TidyRun::parse`] to replay or, if a column is missing or its commands are
    /// incomplete, to refuse with the line named (the system-identification runs have no
    /// command at all). Either column counts, so a damaged run is refused, not left out as if
    /// it were a system-identification run.
    pub fn has_twist_commands(text: &str) -> bool {
        let mut lines = text.lines();
        let Some(header) = lines.next() else {
            return false;
        };
        let columns: Vec<usize> = header
            .split(',')
            .enumerate()
            .filter(|(_, c)| matches!(c.trim(), "phi_goal_1_rad" | "phi_goal_2_rad"))
            .map(|(k, _)| k)
            .collect();
        lines.any(|l| {
            let cells: Vec<&str> = l.split(',').collect();
            columns
                .iter()
                .any(|&k| cells.get(k).is_some_and(|v| !v.trim().is_empty()))
        })
    }

    /// The twist commands as `(t_s, φ)` rows for [`softbci_core::sim::effects::replay_actuation`].
    pub fn rows(&self) -> Vec<(f64, softbci_core::model::Vec2)> {
        self.t_secs
            .iter()
            .zip(&self.phi_rad)
            .map(|(&t, p)| (t, softbci_core::model::Vec2::from(*p)))
            .collect()
    }

    /// Reads a tidy file.
    ///
    /// # Errors
    /// As [`TidyRun::parse`], with the file name, or an I/O error.
    pub fn read(path: &Path) -> anyhow::Result<Self> {
        let text =
            std::fs::read_to_string(path).with_context(|| format!("reading {}", path.display()))?;
        Self::parse(&text).with_context(|| format!("{}", path.display()))
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn err(r: anyhow::Result<impl std::fmt::Debug>) -> String {
        format!("{:#}", r.unwrap_err())
    }

    #[test]
    fn long_format_errors_name_the_line() {
        let head = "curve,t_s,value_mm\n";
        assert!(err(LongCurves::parse("curve,t,v\n")).contains("line 1"));
        let e = err(LongCurves::parse(&format!(
            "{head}setpoint_x,0,1\nspeed_x,1,2\n"
        )));
        assert!(
            e.contains("line 3") && e.contains("unknown curve `speed_x`"),
            "{e}"
        );
        let e = err(LongCurves::parse(&format!(
            "{head}setpoint_x,0,1\nsetpoint_x,1,inf\n"
        )));
        assert!(e.contains("line 3") && e.contains("not finite"), "{e}");
        let e = err(LongCurves::parse(&format!(
            "{head}setpoint_x,0,1\nsetpoint_x,x,1\n"
        )));
        assert!(e.contains("line 3") && e.contains("not a number"), "{e}");
        let e = err(LongCurves::parse(&format!(
            "{head}attractor_x,0,1\nattractor_x,2,1\nattractor_x,1,1\n"
        )));
        assert!(
            e.contains("line 4") && e.contains("goes back in time"),
            "{e}"
        );
        let e = err(LongCurves::parse(&format!("{head}setpoint_x,0\n")));
        assert!(e.contains("line 2") && e.contains("3 fields"), "{e}");
    }

    #[test]
    fn measured_curves_are_sorted_stably_and_steps_interpolate_to_the_later_value() {
        let c = LongCurves::parse(
            "curve,t_s,value_mm\nendeffector_x,1,5\nendeffector_x,0.5,4\nendeffector_x,1,6\n\
             setpoint_x,0,1\nsetpoint_x,10,1\nsetpoint_x,10,3\nsetpoint_x,20,3\nsetpoint_y,0,2\n",
        )
        .unwrap();
        let ee = c.curve("endeffector_x").unwrap();
        assert_eq!(ee, &[(0.5, 4e-3), (1.0, 5e-3), (1.0, 6e-3)]);
        let (stem, x, y) = c.target().unwrap();
        assert_eq!(stem, "setpoint");
        assert_eq!(interpolate(x, 5.0), 1e-3);
        assert_eq!(interpolate(x, 10.0), 3e-3);
        assert_eq!(interpolate(x, 99.0), 3e-3);
        assert_eq!(interpolate(x, -1.0), 1e-3);
        assert_eq!(interpolate(y, 7.0), 2e-3);
        assert!((interpolate(&[(0.0, 0.0), (2.0, 1.0)], 0.5) - 0.25).abs() < 1e-15);
    }

    #[test]
    fn tidy_format_errors_name_the_line() {
        let head = "t_s,phi_goal_1_rad,phi_goal_2_rad,ee_x_mm,ee_y_mm\n";
        let ok = TidyRun::parse(&format!("{head}0,1,1,,\n0.025,1,1.5,1,110\n")).unwrap();
        assert_eq!(ok.ee_m, vec![None, Some([1e-3, 0.11])]);
        let e = err(TidyRun::parse(&format!("{head}0,1,1,,\n0,1,1,,\n")));
        assert!(
            e.contains("line 3") && e.contains("does not increase"),
            "{e}"
        );
        let e = err(TidyRun::parse(&format!("{head}0,1,1,,\n1,,1,,\n2,1,1,,\n")));
        assert!(
            e.contains("line 3")
                && e.contains("`phi_goal_1_rad` is empty between commanded rows (lines 2 to 4)"),
            "{e}"
        );
        let e = err(TidyRun::parse(&format!("{head}0,1,1,,\n1,1,,,\n2,1,1,,\n")));
        assert!(
            e.contains("line 3") && e.contains("`phi_goal_2_rad`"),
            "{e}"
        );
        let e = err(TidyRun::parse(&format!("{head}0,,,1,110\n1,,,1,110\n")));
        assert!(e.contains("no row has both twist commands"), "{e}");
        let e = err(TidyRun::parse(&format!(
            "{head}0,,,1,110\n1,1,1,1,110\n2,,1,1,110\n"
        )));
        assert!(e.contains("fewer than two rows with twist commands"), "{e}");
        let e = err(TidyRun::parse(&format!("{head}0,1,NaN,,\n1,1,1,,\n")));
        assert!(e.contains("line 2") && e.contains("not finite"), "{e}");
        let e = err(TidyRun::parse("t_s,phi_goal_1_rad\n0,1\n"));
        assert!(e.contains("no column `phi_goal_2_rad`"), "{e}");
        let e = err(TidyRun::parse(&format!("{head}0,1,1,\n")));
        assert!(e.contains("line 2") && e.contains("5 fields"), "{e}");
    }

    #[test]
    fn rows_before_the_first_and_after_the_last_twist_command_are_left_out_and_counted() {
        let head = "t_s,phi_goal_1_rad,phi_goal_2_rad,ee_x_mm,ee_y_mm\n";
        // The pose plotted from 0 s and to 0.15 s, the commands only from 0.05 to 0.1 s.
        let run = TidyRun::parse(&format!(
            "{head}0,,,-1,110\n0.025,,,-1,110\n0.05,1,2,-1,110.5\n0.075,1.5,2,-2,111\n\
             0.1,1.5,2.5,-3,112\n0.125,,2.5,-3,112\n0.15,,,-3,112\n"
        ))
        .unwrap();
        assert_eq!(run.t_secs, vec![0.05, 0.075, 0.1]);
        assert_eq!(run.phi_rad, vec![[1.0, 2.0], [1.5, 2.0], [1.5, 2.5]]);
        assert_eq!(
            run.ee_m,
            vec![
                Some([-1e-3, 0.1105]),
                Some([-2e-3, 0.111]),
                Some([-3e-3, 0.112])
            ]
        );
        assert_eq!(run.rows_without_command, [2, 2]);
        // The rest pose is the first commanded row's: no command has acted before it.
        assert_eq!(run.rest_pose_m(), Some([-1e-3, 0.1105]));
        let full = TidyRun::parse(&format!("{head}0,1,1,,\n0.025,1,1.5,1,110\n")).unwrap();
        assert_eq!(full.rows_without_command, [0, 0]);
        // A run whose commands start after its first row is still found by fit-plant.
        assert!(TidyRun::has_twist_commands(&format!(
            "{head}0,,,-1,110\n0.025,1,1,-1,110\n"
        )));
    }

    #[test]
    fn a_runs_rest_pose_is_its_first_pose_measured_before_any_command_acts() {
        let head = "t_s,phi_goal_1_rad,phi_goal_2_rad,ee_x_mm,ee_y_mm\n";
        let run = |rows: &str| TidyRun::parse(&format!("{head}{rows}")).unwrap();
        let first = run("0,1,1,-1,111\n0.025,1,1,-1.5,111.5\n");
        assert_eq!(first.rest_pose_m(), Some([-1e-3, 0.111]));
        // A frame lost at the start: the next one, 25 ms later.
        let lost = run("0,1,1,,\n0.025,1,1,-1.5,111.5\n");
        assert_eq!(lost.rest_pose_m(), Some([-1.5e-3, 0.1115]));
        // Nothing measured in the first 0.1 s: the robot may already be moving.
        let late = run("0,1,1,,\n0.05,1,1,,\n0.1,1,1,,\n0.125,1,1,-1.5,111.5\n");
        assert_eq!(late.rest_pose_m(), None);
        let text = format!("{head}0,1,1,-1,111\n");
        assert!(TidyRun::has_twist_commands(&text));
        assert!(!TidyRun::has_twist_commands(&format!("{head}0,,,-1,111\n")));
        assert!(!TidyRun::has_twist_commands("t_s,ee_x_mm\n0,1\n"));
        // Commands in the second column only still make a closed-loop run, which the parser
        // then refuses naming the line, rather than one left out as a system identification.
        let second_only = format!("{head}0,,1,-1,111\n0.025,,1,-1,111\n");
        assert!(TidyRun::has_twist_commands(&second_only));
        let e = format!("{:#}", TidyRun::parse(&second_only).unwrap_err());
        assert!(e.contains("phi_goal_1_rad"), "{e}");
        let one_column = "t_s,phi_goal_2_rad,ee_x_mm,ee_y_mm\n0,1,1,110\n";
        assert!(TidyRun::has_twist_commands(one_column));
        let e = format!("{:#}", TidyRun::parse(one_column).unwrap_err());
        assert!(e.contains("phi_goal_1_rad"), "{e}");
    }
}
