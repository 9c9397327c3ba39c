//! The static front end in `web/`, embedded with rust-embed: read from disk in debug builds (edit
//! and reload), compiled into release builds (the console works offline in a lab).

use axum::{
    Json, Router,
    http::{StatusCode, Uri, header},
    response::{IntoResponse, Response},
};
use rust_embed::RustEmbed;

#[derive(RustEmbed)]
#[folder = "../web/"]
struct Web;

/// Routes for the pages; everything else under `/` falls back to a file lookup.
pub(super) fn routes() -> Router {
    Router::new().fallback(static_file)
}

async fn static_file(uri: Uri) -> Response {
    let path = uri.path().trim_start_matches('/');
    let candidates = if path.is_empty() {
        vec!["index.html".to_owned()]
    } else if path.ends_with('/') {
        vec![format!("{path}index.html")]
    } else {
        vec![path.to_owned(), format!("{path}/index.html")]
    };
    for candidate in candidates {
        if let Some(file) = Web::get(&candidate) {
            let mime = file.metadata.mimetype().to_owned();
            return (
                [
                    (header::CONTENT_TYPE, mime),
                    (header::CACHE_CONTROL, "no-cache".to_owned()),
                ],
                file.data,
            )
                .into_response();
        }
    }
    (
        StatusCode::NOT_FOUND,
        Json(serde_json::json!({ "error": format!("no such page: {}", uri.path()) })),
    )
        .into_response()
}
