//! The console binds a loopback port and serves its pages.

use tokio::net::TcpListener;

#[tokio::test]
async fn the_console_serves_its_index_over_a_real_socket() {
    let listener = TcpListener::bind("127.0.0.1:0").await.unwrap();
    let addr = listener.local_addr().unwrap();
    let shutdown = tokio_util::sync::CancellationToken::new();
    let server = tokio::spawn({
        let shutdown = shutdown.clone();
        async move {
            axum_serve(listener, shutdown).await;
        }
    });
    let mut stream = tokio::net::TcpStream::connect(addr).await.unwrap();
    use tokio::io::{AsyncReadExt, AsyncWriteExt};
    stream
        .write_all(b"GET /api/health HTTP/1.1\r\nHost: x\r\nConnection: close\r\n\r\n")
        .await
        .unwrap();
    let mut response = String::new();
    stream.read_to_string(&mut response).await.unwrap();
    assert!(response.starts_with("HTTP/1.1 200"), "{response}");
    assert!(response.contains("\"status\":\"ok\""), "{response}");
    shutdown.cancel();
    server.await.unwrap();
}

async fn axum_serve(listener: TcpListener, shutdown: tokio_util::sync::CancellationToken) {
    softbci_server::http::serve(listener, shutdown)
        .await
        .unwrap();
}
