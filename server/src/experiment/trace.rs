//! `trace.csv`: one seed's trace.

use super::*;

pub(super) fn trace_csv(r: &RunResult) -> String {
    let mut t = String::from(
        "t_secs,ee_x_m,ee_y_m,attractor_x_m,attractor_y_m,goal_x_m,goal_y_m,q_kappa,q_shear,q_axial,phi1_rad,phi2_rad,axis,force_n,spraying\n",
    );
    for s in &r.trace.samples {
        let (gx, gy) = s.goal_m.map_or((String::new(), String::new()), |g| {
            (format!("{:.7}", g[0]), format!("{:.7}", g[1]))
        });
        let _ = writeln!(
            t,
            "{:.3},{:.7},{:.7},{:.7},{:.7},{},{},{:.6},{:.6},{:.6},{:.5},{:.5},{},{:.4},{}",
            s.t_secs,
            s.ee_m[0],
            s.ee_m[1],
            s.attractor_m[0],
            s.attractor_m[1],
            gx,
            gy,
            s.q[0],
            s.q[1],
            s.q[2],
            s.phi_rad[0],
            s.phi_rad[1],
            match s.axis {
                softbci_core::bmi::Axis::X => "x",
                softbci_core::bmi::Axis::Y => "y",
            },
            s.force_n,
            u8::from(s.spraying)
        );
    }
    t
}
