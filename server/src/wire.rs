//! JSON types exchanged with the browser and REST clients. Mirrored in `web/js/protocol.js`;
//! change both together.
//!
//! Field names carry their units (`_m`, `_rad`, `_secs`, `_ms`, `_n_per_m`); messages pushed on
//! the WebSocket are tagged by `"type"`. Core structs are converted here, never serialized to
//! the browser directly, so a refactor inside `softbci-core` cannot silently change the
//! protocol; a core enum whose serde names are the protocol's (the axis, a hold, a class prior)
//! appears as itself, its names pinned by the tests of `wire::names`.

// The preset schema states θ⊥'s bounds as 2π written out: utoipa's `minimum`/`maximum` take
// a literal, and its generated code is where clippy sees the approximate constant.
#![allow(clippy::approx_constant)]

use serde::{Deserialize, Serialize};
use softbci_core::bmi::{Axis, NoMotion, PlannerConfig};
use softbci_core::control::ImpedanceGains;
use softbci_core::control::LmStop;
use softbci_core::decode::{ClassPrior, PipelineChoice};
use softbci_core::engine::{
    self, FaultSource, HoldKind, LatencySummary, Marker, MarkerKind, Mode, Snapshot,
};
use softbci_core::experiment::graz::{CueClass, GrazEvent};
use softbci_core::model::{HsaModel, RobotShape};
use softbci_core::quality::{ChannelQuality, QualityStatus};
use utoipa::ToSchema;

mod marker;
pub(crate) mod names;
mod presets;
mod requests;
mod scene;
mod schema;
mod state;
mod study;

pub use marker::*;
pub use names::{
    Closed, Lda, Mains, SessionKind, SessionStatus, Setpoints, StudyStepKind, name_of,
};
pub use presets::*;
pub use requests::*;
pub use scene::*;
use schema::*;
pub use state::*;
pub use study::*;

/// `GET /api/health`.
#[derive(Debug, Clone, Serialize, Deserialize, ToSchema)]
pub struct Health {
    /// Always `"ok"` while the server answers.
    pub status: String,
    /// Server version (the package version).
    pub version: String,
}

/// A messages pushed on `/ws`.
#[derive(Debug, Clone, Serialize, ToSchema)]
#[serde(tag = "type", rename_all = "snake_case")]
pub enum ServerMsg {
    /// Sent once, first: what does not change.
    Scene(Scene),
    /// The latest state, at the snapshot rate.
    Snapshot(Box<StateFrame>),
    /// A timeline marker (cues, steps, e-stop, axis changes), as it happens.
    Marker(MarkerMsg),
    /// This client fell behind and missed `skipped_markers` markers (the snapshots carry on).
    Lagged {
        /// Markers not delivered.
        skipped_markers: u64,
    },
}

/// Integers as JSON Schema defines them: `3` and `3.0` are the same integer (a schema-driven
/// client may send either); `3.5`, negative numbers and values beyond the type are refused.
mod integral {
    use serde::{Deserialize, Deserializer, de::Error};

    /// One JSON number that must be a whole number in `T`'s range.
    fn whole<T: TryFrom<u64>, E: Error>(n: &serde_json::Number) -> Result<T, E> {
        let v = if let Some(u) = n.as_u64() {
            Some(u)
        } else {
            // 2^64 as f64: the first value beyond u64.
            n.as_f64()
                .filter(|f| f.fract() == 0.0 && *f >= 0.0 && *f < 18_446_744_073_709_551_616.0)
                .map(|f| f as u64)
        };
        v.and_then(|u| T::try_from(u).ok()).ok_or_else(|| {
            E::custom(format!(
                "invalid value: {n}, expected a non-negative integer"
            ))
        })
    }

    pub(super) fn option<'de, D: Deserializer<'de>, T: TryFrom<u64>>(
        d: D,
    ) -> Result<Option<T>, D::Error> {
        Option::<serde_json::Number>::deserialize(d)?
            .map(|n| whole(&n))
            .transpose()
    }

    pub(super) fn option_vec<'de, D: Deserializer<'de>, T: TryFrom<u64>>(
        d: D,
    ) -> Result<Option<Vec<T>>, D::Error> {
        Option::<Vec<serde_json::Number>>::deserialize(d)?
            .map(|v| v.iter().map(whole).collect())
            .transpose()
    }
}
