//! Loopback ports for sockets another process binds after the test picked the number. Std only:
//! the server's process tests include this file too (`server/tests/process/`), since they cannot
//! depend on this crate.

use std::net::{Ipv4Addr, TcpListener, UdpSocket};

/// A loopback UDP port that is free now and that no other socket of this machine will be handed
/// before the console binds it: below Linux's ephemeral range (32768–60999), where a bind to port
/// 0 never lands (a port taken from that range and released could go to the next sender socket —
/// CI saw "Address already in use" from exactly that), walked per process from a pid-dependent
/// start so parallel test binaries do not try the same ones.
pub fn free_udp_port() -> u16 {
    free_port("UDP", |port| {
        UdpSocket::bind((Ipv4Addr::LOCALHOST, port)).is_ok()
    })
}

/// [`free_udp_port`] for a TCP listener another process will bind (chromedriver): the same walk,
/// checked with a TCP bind.
pub fn free_tcp_port() -> u16 {
    free_port("TCP", |port| {
        TcpListener::bind((Ipv4Addr::LOCALHOST, port)).is_ok()
    })
}

fn free_port(what: &str, free: impl Fn(u16) -> bool) -> u16 {
    static NEXT: std::sync::atomic::AtomicU32 = std::sync::atomic::AtomicU32::new(0);
    const LO: u32 = 20_000;
    const SPAN: u32 = 12_000;
    let start = (std::process::id() % 600) * 20;
    for _ in 0..SPAN {
        let k = NEXT.fetch_add(1, std::sync::atomic::Ordering::Relaxed);
        let port = (LO + (start + k) % SPAN) as u16;
        if free(port) {
            return port;
        }
    }
    panic!("no free {what} port in {LO}..{}", LO + SPAN)
}
