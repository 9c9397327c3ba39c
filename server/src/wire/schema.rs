//! Schemas serde's types cannot say themselves: the OpenAPI document must refuse exactly what
//! the server refuses.

use utoipa::openapi::schema::{ArrayBuilder, ObjectBuilder, SchemaType, Type};

fn number_pair() -> ArrayBuilder {
    ArrayBuilder::new()
        .items(ObjectBuilder::new().schema_type(Type::Number).format(Some(
            utoipa::openapi::SchemaFormat::KnownFormat(utoipa::openapi::KnownFormat::Double),
        )))
        .min_items(Some(2))
        .max_items(Some(2))
}

pub(super) fn matrix_schema(description: &str) -> utoipa::openapi::Array {
    ArrayBuilder::new()
        .items(number_pair())
        .min_items(Some(2))
        .max_items(Some(2))
        .description(Some(description))
        .build()
}

pub(super) fn stiffness_matrix_schema() -> utoipa::openapi::Array {
    matrix_schema(
        "Stiffness, N/m, row-major 2×2: symmetric positive definite, largest eigenvalue at most 5000.",
    )
}

pub(super) fn damping_matrix_schema() -> utoipa::openapi::Array {
    matrix_schema(
        "Damping, N·s/m, row-major 2×2: symmetric positive definite, largest eigenvalue at most 100.",
    )
}

pub(super) fn string_enum(
    values: &[&str],
    nullable: bool,
    description: &str,
) -> utoipa::openapi::Object {
    let ty = if nullable {
        SchemaType::from_iter([Type::String, Type::Null])
    } else {
        SchemaType::Type(Type::String)
    };
    let mut values: Vec<serde_json::Value> = values.iter().map(|v| (*v).into()).collect();
    if nullable {
        values.push(serde_json::Value::Null);
    }
    ObjectBuilder::new()
        .schema_type(ty)
        .enum_values(Some(values))
        .description(Some(description))
        .build()
}

/// The session kinds `POST /api/sessions` starts.
pub const SESSION_KINDS: [&str; 6] = [
    "imagery_calibration",
    "jaw_calibration",
    "free_control",
    "setpoint_regulation",
    "privileged_baseline",
    "adl_task",
];

pub(super) fn session_kind_schema() -> utoipa::openapi::Object {
    string_enum(&SESSION_KINDS, false, "Session kind.")
}

pub(super) fn setpoints_schema() -> utoipa::openapi::Object {
    string_enum(
        &["paper", "random"],
        true,
        "Setpoint runs: `paper` (the original nine, default) or `random`.",
    )
}

pub(super) fn lda_schema() -> utoipa::openapi::Object {
    string_enum(
        &["plain", "shrinkage"],
        true,
        "`plain` (OpenViBE-like LDA, default) or `shrinkage` (Ledoit–Wolf).",
    )
}

/// The class-prior names `POST /api/train` and study train steps accept.
pub const PRIOR_NAMES: [&str; 2] = ["balanced", "empirical"];

pub(super) fn prior_schema() -> utoipa::openapi::Object {
    string_enum(
        &PRIOR_NAMES,
        true,
        "Class priors of the LDAs: `balanced` (½ each, default) or `empirical` (the calibration's \
         class shares, as OpenViBE and scikit-learn fit).",
    )
}

/// The pipeline names `POST /api/train` accepts.
pub const PIPELINE_NAMES: [&str; 4] = ["paper", "riemann", "auto", "shrinkage"];

pub(super) fn pipeline_schema() -> utoipa::openapi::Object {
    string_enum(
        &PIPELINE_NAMES,
        true,
        "`paper` (default), `riemann`, `auto` (chosen per participant by nested CV) or `shrinkage`.",
    )
}

pub(super) fn mains_schema() -> utoipa::openapi::Object {
    string_enum(
        &["auto", "50", "60", "off"],
        true,
        "Mains notch: `auto` (default: detected in the calibration EEG), `50`, `60` or `off`.",
    )
}

pub(super) fn ica_remove_schema() -> utoipa::openapi::Array {
    ArrayBuilder::new()
        .schema_type(SchemaType::from_iter([Type::Array, Type::Null]))
        .items(
            ObjectBuilder::new()
                .schema_type(Type::Integer)
                .minimum(Some(0))
                .maximum(Some(2)),
        )
        .description(Some(
            "ICA components to remove, each 0, 1 or 2 (default: those the blink rule flags).",
        ))
        .build()
}
