//! The HTTP application: a plain function of its state so tests can drive it without a socket.

mod assets;

use axum::{Json, Router, routing::get};

use crate::wire;

/// Builds the app.
pub fn router() -> Router {
    Router::new()
        .route("/api/health", get(health))
        .merge(assets::routes())
}

/// Serves [`router`] on `listener` until `shutdown` is cancelled.
///
/// # Errors
/// The I/O error that ended the server.
pub async fn serve(
    listener: tokio::net::TcpListener,
    shutdown: tokio_util::sync::CancellationToken,
) -> std::io::Result<()> {
    axum::serve(listener, router())
        .with_graceful_shutdown(shutdown.cancelled_owned())
        .await
}

async fn health() -> Json<wire::Health> {
    Json(wire::Health {
        status: "ok",
        version: env!("CARGO_PKG_VERSION"),
    })
}

#[cfg(test)]
mod tests {
    use super::*;
    use axum::body::Body;
    use axum::http::{Request, StatusCode};
    use http_body_util::BodyExt;
    use tower::ServiceExt;

    async fn get_text(path: &str) -> (StatusCode, String, Option<String>) {
        let resp = router()
            .oneshot(Request::get(path).body(Body::empty()).unwrap())
            .await
            .unwrap();
        let status = resp.status();
        let ctype = resp
            .headers()
            .get("content-type")
            .map(|v| v.to_str().unwrap().to_owned());
        let bytes = resp.into_body().collect().await.unwrap().to_bytes();
        (status, String::from_utf8_lossy(&bytes).into_owned(), ctype)
    }

    #[tokio::test]
    async fn health_reports_ok_and_version() {
        let (status, body, _) = get_text("/api/health").await;
        assert_eq!(status, StatusCode::OK);
        let v: serde_json::Value = serde_json::from_str(&body).unwrap();
        assert_eq!(v["status"], "ok");
        assert_eq!(v["version"], env!("CARGO_PKG_VERSION"));
    }

    #[tokio::test]
    async fn the_index_page_is_served_as_html() {
        let (status, body, ctype) = get_text("/").await;
        assert_eq!(status, StatusCode::OK);
        assert!(ctype.unwrap().starts_with("text/html"));
        assert!(body.contains("softbci"));
    }

    #[tokio::test]
    async fn unknown_paths_are_404_with_a_json_message() {
        let (status, body, _) = get_text("/no/such/page").await;
        assert_eq!(status, StatusCode::NOT_FOUND);
        let v: serde_json::Value = serde_json::from_str(&body).unwrap();
        assert!(v["error"].as_str().unwrap().contains("/no/such/page"));
    }
}
