//! The static front end in `web/`, embedded with rust-embed: read from disk in debug builds (edit
//! and reload), compiled into release builds (the console works offline in a lab).

use axum::{
    Json,
    http::{StatusCode, Uri, header},
    response::{IntoResponse, Response},
};
use rust_embed::RustEmbed;

#[derive(RustEmbed)]
#[folder = "../web/"]
struct Web;

/// Serves `web/<path>`, `web/<path>/index.html` or a JSON 404.
pub(super) async fn static_file(uri: Uri) -> Response {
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
        Json(super::error::ErrorBody {
            error: format!("no such page: {}", uri.path()),
        }),
    )
        .into_response()
}
