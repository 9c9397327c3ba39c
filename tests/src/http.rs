//! The one HTTP/1.1 client of the e2e tests, over plain sockets: [`raw_request`] and
//! [`request`] (a whole response, read until the server closes) for the console's own tests,
//! [`http_json`] (read until the response is complete: chromedriver keeps connections open) for
//! JSON calls, and one [`dechunk`].

use std::net::SocketAddr;
use std::time::Duration;

use serde_json::Value;
use tokio::io::{AsyncReadExt, AsyncWriteExt};

use crate::TOKEN;

/// An HTTP response.
#[derive(Debug, Clone)]
pub struct Reply {
    /// Status code.
    pub status: u16,
    /// Header lines, lower-cased names.
    pub headers: Vec<(String, String)>,
    /// Body (chunked encoding removed).
    pub body: String,
    /// The whole response as received (status line, headers, body).
    pub raw: String,
}

impl Reply {
    /// The body as JSON (panics if it is not JSON: a test failure).
    pub fn json(&self) -> serde_json::Value {
        serde_json::from_str(&self.body).unwrap_or_else(|e| {
            panic!(
                "status {} body is not JSON ({e}): {:?}",
                self.status, self.body
            )
        })
    }

    /// The `error` message of a JSON error body, if it is one.
    pub fn error_message(&self) -> Option<String> {
        let v: serde_json::Value = serde_json::from_str(&self.body).ok()?;
        let m = v.get("error")?.as_str()?.to_owned();
        (!m.trim().is_empty()).then_some(m)
    }

    /// A header's value.
    pub fn header(&self, name: &str) -> Option<&str> {
        self.headers
            .iter()
            .find(|(k, _)| k == name)
            .map(|(_, v)| v.as_str())
    }
}

/// Sends raw request bytes (`Connection: close` expected) and parses the response.
///
/// # Panics
/// If the console cannot be reached or answers something that is not HTTP.
pub async fn raw_request(addr: SocketAddr, request: &[u8]) -> Reply {
    let mut stream = tokio::net::TcpStream::connect(addr).await.expect("connect");
    // The server may answer (and close) before it has read a large body: a failed write is
    // not an error as long as a response arrives.
    let _ = stream.write_all(request).await;
    let mut raw = Vec::new();
    let mut buf = [0u8; 16 * 1024];
    let deadline = tokio::time::Instant::now() + Duration::from_secs(30);
    loop {
        match tokio::time::timeout_at(deadline, stream.read(&mut buf)).await {
            Ok(Ok(0)) => break,
            Ok(Ok(n)) => raw.extend_from_slice(&buf[..n]),
            Ok(Err(e)) if !raw.is_empty() => {
                // A reset after the response (unread request bytes): keep what arrived.
                let _ = e;
                break;
            }
            Ok(Err(e)) => panic!("no response: {e}"),
            Err(_) => panic!(
                "no complete response within 30 s: {:?}",
                String::from_utf8_lossy(&raw)
            ),
        }
    }
    let text = String::from_utf8_lossy(&raw).into_owned();
    let (head, body) = text
        .split_once("\r\n\r\n")
        .unwrap_or_else(|| panic!("not an HTTP response: {text:?}"));
    let mut lines = head.split("\r\n");
    let status = lines
        .next()
        .and_then(|l| l.split_whitespace().nth(1))
        .and_then(|s| s.parse().ok())
        .unwrap_or_else(|| panic!("no status line: {head:?}"));
    let headers: Vec<(String, String)> = lines
        .filter_map(|l| l.split_once(':'))
        .map(|(k, v)| (k.trim().to_ascii_lowercase(), v.trim().to_owned()))
        .collect();
    let chunked = headers
        .iter()
        .any(|(k, v)| k == "transfer-encoding" && v.contains("chunked"));
    let body = if chunked {
        String::from_utf8_lossy(&dechunk(body.as_bytes())).into_owned()
    } else {
        body.to_owned()
    };
    Reply {
        status,
        headers,
        body,
        raw: text.clone(),
    }
}

/// How a request authenticates.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Auth<'a> {
    /// No `Authorization` header.
    None,
    /// `Authorization: Bearer <token>`.
    Bearer(&'a str),
    /// The header verbatim.
    Raw(&'a str),
}

/// One request with an optional JSON body.
pub async fn request(
    addr: SocketAddr,
    method: &str,
    path: &str,
    auth: Auth<'_>,
    body: Option<&[u8]>,
) -> Reply {
    let mut req = format!("{method} {path} HTTP/1.1\r\nHost: localhost\r\nConnection: close\r\n");
    match auth {
        Auth::None => {}
        Auth::Bearer(t) => req.push_str(&format!("Authorization: Bearer {t}\r\n")),
        Auth::Raw(v) => req.push_str(&format!("Authorization: {v}\r\n")),
    }
    let body = body.unwrap_or(b"");
    if !body.is_empty() || method != "GET" {
        req.push_str(&format!(
            "Content-Type: application/json\r\nContent-Length: {}\r\n",
            body.len()
        ));
    }
    req.push_str("\r\n");
    let mut bytes = req.into_bytes();
    bytes.extend_from_slice(body);
    raw_request(addr, &bytes).await
}

/// A request with the operator token.
pub async fn operator(addr: SocketAddr, method: &str, path: &str, body: &str) -> Reply {
    request(
        addr,
        method,
        path,
        Auth::Bearer(TOKEN),
        Some(body.as_bytes()),
    )
    .await
}

/// `GET /api/state` as JSON (what the dashboard shows).
pub async fn state_json(addr: SocketAddr) -> serde_json::Value {
    let r = request(addr, "GET", "/api/state", Auth::None, None).await;
    assert_eq!(r.status, 200, "{}", r.body);
    r.json()
}

/// One REST call to the console at `addr` with the operator token ([`crate::TOKEN`]) over a
/// plain socket: returns the status and the JSON body (`Null` when empty or not JSON).
///
/// # Panics
/// If the console does not answer within 10 s.
pub async fn rest(addr: SocketAddr, method: &str, path: &str, body: Option<Value>) -> (u16, Value) {
    let auth = format!("Bearer {TOKEN}");
    http_json(addr, method, path, &[("Authorization", &auth)], body).await
}

/// One HTTP/1.1 exchange with a JSON body over a plain socket.
pub async fn http_json(
    addr: SocketAddr,
    method: &str,
    path: &str,
    headers: &[(&str, &str)],
    body: Option<Value>,
) -> (u16, Value) {
    let body = body.map(|b| b.to_string()).unwrap_or_default();
    let extra: String = headers
        .iter()
        .map(|(k, v)| format!("{k}: {v}\r\n"))
        .collect();
    let req = format!(
        "{method} {path} HTTP/1.1\r\nHost: {addr}\r\nConnection: close\r\n\
         {extra}Content-Type: application/json\r\nContent-Length: {}\r\n\r\n{body}",
        body.len()
    );
    let exchange = async {
        let mut s = tokio::net::TcpStream::connect(addr)
            .await
            .expect("connect to the console");
        s.write_all(req.as_bytes()).await.expect("send the request");
        // Until the body is complete: chromedriver keeps the connection open.
        let mut raw = Vec::new();
        let mut buf = [0u8; 16 * 1024];
        while !response_complete(&raw) {
            let n = s.read(&mut buf).await.expect("read the response");
            if n == 0 {
                break;
            }
            raw.extend_from_slice(&buf[..n]);
        }
        raw
    };
    let raw = tokio::time::timeout(Duration::from_secs(10), exchange)
        .await
        .unwrap_or_else(|_| panic!("{method} {path}: no answer within 10 s"));
    let split = raw
        .windows(4)
        .position(|w| w == b"\r\n\r\n")
        .unwrap_or(raw.len());
    let head = String::from_utf8_lossy(&raw[..split]).to_ascii_lowercase();
    let payload = raw.get(split + 4..).unwrap_or_default();
    let status = head
        .split_whitespace()
        .nth(1)
        .and_then(|s| s.parse().ok())
        .unwrap_or(0);
    let payload = if head.contains("transfer-encoding: chunked") {
        dechunk(payload)
    } else {
        payload.to_vec()
    };
    (
        status,
        serde_json::from_slice(&payload).unwrap_or(Value::Null),
    )
}

/// Whether `raw` holds a whole HTTP/1.1 response (by Content-Length or the last chunk).
fn response_complete(raw: &[u8]) -> bool {
    let Some(split) = raw.windows(4).position(|w| w == b"\r\n\r\n") else {
        return false;
    };
    let head = String::from_utf8_lossy(&raw[..split]).to_ascii_lowercase();
    let body = &raw[split + 4..];
    if head.contains("transfer-encoding: chunked") {
        return body.ends_with(b"0\r\n\r\n");
    }
    head.lines()
        .find_map(|l| l.strip_prefix("content-length:"))
        .and_then(|n| n.trim().parse::<usize>().ok())
        .is_some_and(|n| body.len() >= n)
}

/// Decodes an HTTP/1.1 chunked body (`<hex size>\r\n<data>\r\n` … `0\r\n\r\n`).
pub fn dechunk(mut rest: &[u8]) -> Vec<u8> {
    let mut out = Vec::new();
    while let Some(eol) = rest.windows(2).position(|w| w == b"\r\n") {
        let size = String::from_utf8_lossy(&rest[..eol]);
        let Ok(n) = usize::from_str_radix(size.split(';').next().unwrap_or("").trim(), 16) else {
            break;
        };
        let data = &rest[eol + 2..];
        if n == 0 || data.len() < n {
            break;
        }
        out.extend_from_slice(&data[..n]);
        rest = data[n..].strip_prefix(b"\r\n").unwrap_or(&data[n..]);
    }
    out
}
