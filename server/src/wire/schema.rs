//! Schemas serde's types cannot say themselves: the OpenAPI document must refuse exactly what
//! the server refuses.

use softbci_core::control::LmStop;
use softbci_core::decode::{ClassPrior, PipelineChoice};
use softbci_core::engine::FaultSource;
use utoipa::openapi::schema::{ArrayBuilder, ObjectBuilder, SchemaType, Type};

use super::names::{Closed, Lda, Mains, SessionKind, SessionStatus, Setpoints};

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

/// A string that is one of `T`'s names (or null, if `nullable`).
pub(super) fn string_enum<T: Closed>(nullable: bool, description: &str) -> utoipa::openapi::Object {
    let ty = if nullable {
        SchemaType::from_iter([Type::String, Type::Null])
    } else {
        SchemaType::Type(Type::String)
    };
    let mut values: Vec<serde_json::Value> = T::names().into_iter().map(Into::into).collect();
    if nullable {
        values.push(serde_json::Value::Null);
    }
    ObjectBuilder::new()
        .schema_type(ty)
        .enum_values(Some(values))
        .description(Some(description))
        .build()
}

pub(super) fn fault_source_schema() -> utoipa::openapi::Object {
    string_enum::<FaultSource>(false, "The device that reported the fault.")
}

pub(super) fn lm_stop_schema() -> utoipa::openapi::Object {
    string_enum::<LmStop>(false, "Why the LM stopped.")
}

pub(super) fn session_status_schema() -> utoipa::openapi::Object {
    string_enum::<SessionStatus>(
        false,
        "`recording`, `complete`, `incomplete` (the server stopped without closing it) or \
         `not_recorded` (recording is off).",
    )
}

pub(super) fn session_kind_schema() -> utoipa::openapi::Object {
    string_enum::<SessionKind>(false, "Session kind.")
}

pub(super) fn setpoints_schema() -> utoipa::openapi::Object {
    string_enum::<Setpoints>(
        true,
        "Setpoint runs: `paper` (the original nine, default) or `random`.",
    )
}

pub(super) fn lda_schema() -> utoipa::openapi::Object {
    string_enum::<Lda>(
        true,
        "`plain` (OpenViBE-like LDA, default) or `shrinkage` (Ledoit–Wolf).",
    )
}

pub(super) fn prior_schema() -> utoipa::openapi::Object {
    string_enum::<ClassPrior>(
        true,
        "Class priors of the LDAs: `balanced` (½ each, default) or `empirical` (the calibration's \
         class shares, as OpenViBE and scikit-learn fit).",
    )
}

pub(super) fn pipeline_schema() -> utoipa::openapi::Object {
    string_enum::<PipelineChoice>(
        true,
        "`paper` (default), `riemann`, `auto` (chosen per participant by nested CV) or `shrinkage`.",
    )
}

pub(super) fn mains_schema() -> utoipa::openapi::Object {
    string_enum::<Mains>(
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
