//! The console binds a loopback port and serves its pages and API over a real socket.

use softbci_e2e::http::raw_request;

/// The whole response (status line, headers, body) to `GET path`.
async fn get(addr: std::net::SocketAddr, path: &str) -> String {
    let req = format!("GET {path} HTTP/1.1\r\nHost: {addr}\r\nConnection: close\r\n\r\n");
    raw_request(addr, req.as_bytes()).await.raw
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn the_console_serves_pages_and_api_over_a_real_socket() {
    let rig = softbci_e2e::Console::start_label_level().await;
    let health = get(rig.addr, "/api/health").await;
    assert!(health.starts_with("HTTP/1.1 200"), "{health}");
    assert!(health.contains("\"status\":\"ok\""), "{health}");
    let index = get(rig.addr, "/").await;
    assert!(
        index.starts_with("HTTP/1.1 200") && index.contains("text/html"),
        "{index}"
    );
    let projection = get(rig.addr, "/projection").await;
    assert!(projection.contains("<canvas"), "{projection}");
    let missing = get(rig.addr, "/no/such/page").await;
    assert!(
        missing.starts_with("HTTP/1.1 404") && missing.contains("\"error\""),
        "{missing}"
    );
    rig.stop().await;
}
