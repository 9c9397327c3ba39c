//! The mutating endpoints and their documented fields: kind, range, required, nullable.

use serde_json::{Value, json};

#[derive(Debug, Clone, Copy)]
pub(super) enum Kind {
    /// A number; valid in the interval (open or closed ends), integer if `int`.
    Num {
        lo: f64,
        lo_closed: bool,
        hi: f64,
        hi_closed: bool,
        int: bool,
    },
    /// Any finite number (no documented range).
    AnyNum,
    Bool,
    /// One of these strings.
    Enum(&'static [&'static str]),
    /// Free text.
    Text,
    Vec2,
    Mat2 {
        max_eig: f64,
    },
    TextList,
    IntList,
}

#[derive(Debug, Clone, Copy)]
pub(super) struct Field {
    pub(super) name: &'static str,
    pub(super) kind: Kind,
    /// Must be present.
    pub(super) required: bool,
    /// `null` is accepted.
    pub(super) nullable: bool,
}

const fn f(name: &'static str, kind: Kind, required: bool, nullable: bool) -> Field {
    Field {
        name,
        kind,
        required,
        nullable,
    }
}

const fn num(lo: f64, lo_closed: bool, hi: f64, hi_closed: bool) -> Kind {
    Kind::Num {
        lo,
        lo_closed,
        hi,
        hi_closed,
        int: false,
    }
}

const fn int(lo: f64, hi: f64) -> Kind {
    Kind::Num {
        lo,
        lo_closed: true,
        hi,
        hi_closed: true,
        int: true,
    }
}

#[derive(Debug, Clone)]
pub(super) struct Endpoint {
    pub(super) method: &'static str,
    pub(super) path: &'static str,
    /// A valid body (the generator breaks exactly one thing in it).
    pub(super) valid: Value,
    pub(super) fields: Vec<Field>,
}

const KINDS: &[&str] = &[
    "imagery_calibration",
    "jaw_calibration",
    "free_control",
    "setpoint_regulation",
    "privileged_baseline",
    "adl_task",
];

pub(super) fn endpoints() -> Vec<Endpoint> {
    let stiff = num(0.0, false, 5000.0, true);
    let damp = num(0.0, false, 100.0, true);
    vec![
        Endpoint {
            method: "PUT",
            path: "/api/impedance",
            valid: json!({"mode":"isotropic","kp_n_per_m":120.0,"kd_ns_per_m":2.0}),
            fields: vec![
                f("mode", Kind::Enum(&["isotropic"]), true, false),
                f("kp_n_per_m", stiff, true, false),
                f("kd_ns_per_m", damp, true, false),
            ],
        },
        Endpoint {
            method: "PUT",
            path: "/api/impedance",
            valid: json!({"mode":"oriented","k_perp_n_per_m":500.0,"k_par_n_per_m":50.0,
                "theta_perp_rad":1.31,"kd_ns_per_m":1.5}),
            fields: vec![
                f("mode", Kind::Enum(&["oriented"]), true, false),
                f("k_perp_n_per_m", stiff, true, false),
                f("k_par_n_per_m", stiff, true, false),
                f("theta_perp_rad", Kind::AnyNum, true, false),
                f("kd_ns_per_m", damp, true, false),
            ],
        },
        Endpoint {
            method: "PUT",
            path: "/api/impedance",
            valid: json!({"mode":"matrix","kp_n_per_m":[[300.0,10.0],[10.0,200.0]],
                "kd_ns_per_m":[[1.5,0.0],[0.0,1.5]]}),
            fields: vec![
                f("mode", Kind::Enum(&["matrix"]), true, false),
                f("kp_n_per_m", Kind::Mat2 { max_eig: 5000.0 }, true, false),
                f("kd_ns_per_m", Kind::Mat2 { max_eig: 100.0 }, true, false),
            ],
        },
        Endpoint {
            method: "PUT",
            path: "/api/planner",
            valid: json!({"step_mm":0.5,"clamp_to_workspace":true,"dead_band":0.1,
                "jaw_window_labels":40,"jaw_ratio":0.7,"jaw_refractory_labels":20}),
            fields: vec![
                f("step_mm", num(0.0, false, 10.0, true), false, true),
                f("clamp_to_workspace", Kind::Bool, false, true),
                f("dead_band", num(0.0, true, 0.5, false), false, true),
                f("jaw_window_labels", int(1.0, 512.0), false, true),
                f("jaw_ratio", num(0.0, false, 1.0, true), false, true),
                f("jaw_refractory_labels", int(0.0, 10000.0), false, true),
            ],
        },
        Endpoint {
            method: "PUT",
            path: "/api/setpoint",
            valid: json!({"goal_m":[0.0,0.13]}),
            fields: vec![f("goal_m", Kind::Vec2, false, true)],
        },
        Endpoint {
            method: "PUT",
            path: "/api/attractor",
            valid: json!({"attractor_m":[0.0,0.13]}),
            fields: vec![f("attractor_m", Kind::Vec2, true, false)],
        },
        Endpoint {
            method: "PUT",
            path: "/api/keyboard",
            valid: json!({"enabled":true}),
            fields: vec![f("enabled", Kind::Bool, true, false)],
        },
        Endpoint {
            method: "POST",
            path: "/api/key",
            valid: json!({"key":"positive"}),
            fields: vec![f(
                "key",
                Kind::Enum(&["positive", "negative", "switch_axis"]),
                true,
                false,
            )],
        },
        Endpoint {
            method: "POST",
            path: "/api/sessions",
            valid: json!({"kind":"setpoint_regulation","note":"n","trials_per_class":6,
                "seed":3,"setpoints":"paper","step_secs":5.0,"duration_secs":30.0}),
            fields: vec![
                f("kind", Kind::Enum(KINDS), true, false),
                f("note", Kind::Text, false, true),
                f("trials_per_class", Kind::AnyNum, false, true),
                f("seed", int(0.0, f64::INFINITY), false, true),
                f("setpoints", Kind::Enum(&["paper", "random"]), false, true),
                f("step_secs", num(1.0, true, 3600.0, true), false, true),
                f(
                    "duration_secs",
                    num(0.0, false, f64::INFINITY, false),
                    false,
                    true,
                ),
            ],
        },
        Endpoint {
            method: "POST",
            path: "/api/train",
            valid: json!({"imagery":["none-such"],"jaw":["none-such"],"ica_remove":[0],
                "lda":"shrinkage"}),
            fields: vec![
                f("imagery", Kind::TextList, false, false),
                f("jaw", Kind::TextList, false, false),
                f("ica_remove", Kind::IntList, false, true),
                f("lda", Kind::Enum(&["plain", "shrinkage"]), false, true),
                f(
                    "pipeline",
                    Kind::Enum(&["auto", "paper", "shrinkage", "riemann"]),
                    false,
                    true,
                ),
                f(
                    "mains",
                    Kind::Enum(&["auto", "50", "60", "off"]),
                    false,
                    true,
                ),
            ],
        },
        Endpoint {
            method: "POST",
            path: "/api/model/accept",
            valid: json!({"training_id":"training-1"}),
            fields: vec![f("training_id", Kind::Text, true, false)],
        },
    ]
}
