//! JSON types exchanged with the browser. Mirrored in `web/js/protocol.js`; change both together.
//!
//! Field names carry their units (`_m`, `_rad`, `_secs`); messages are tagged enums.

use serde::Serialize;

/// `GET /api/health`.
#[derive(Debug, Clone, Serialize)]
pub struct Health {
    /// Always `"ok"` while the server answers.
    pub status: &'static str,
    /// Server version (the package version).
    pub version: &'static str,
}
