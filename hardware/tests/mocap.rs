//! NatNet motion capture against the `natnet` crate's SyntheticServer on loopback UDP (unicast on
//! 127.0.0.1 only; never multicast): frame maps, Savitzky–Golay velocity, dropouts, the unicast
//! handshake with a fake Motive, and garbage datagrams.
#![allow(clippy::unwrap_used, clippy::expect_used)]

use std::net::{Ipv4Addr, SocketAddr, SocketAddrV4, UdpSocket};
use std::sync::mpsc::{Receiver, sync_channel};
use std::time::{Duration, Instant};

use natnet::{ConnectionInfo, PlannedBody, ServerInfo, SyntheticServer, Version};
use softbci_core::estimate::MocapFrameMap;
use softbci_hardware::mocap::{
    HoldReason, MocapEvent, MocapSample, NatNetConfig, NatNetMode, NatNetReceiver,
};

const CLOCK_HZ: u64 = 1_000_000;
const DT: f64 = 0.005;
const BASE: [f32; 3] = [0.10, 1.20, -0.30];
/// Platform velocity in the world frame, m/s.
const VEL: [f64; 3] = [0.0, -0.02, 0.04];

fn listen_config() -> NatNetConfig {
    NatNetConfig {
        mode: NatNetMode::Listen,
        listen: SocketAddrV4::new(Ipv4Addr::LOCALHOST, 0),
        clock_frequency_hz: CLOCK_HZ,
        ..NatNetConfig::default()
    }
}

fn platform_at(t: f64) -> [f32; 3] {
    [
        (0.11 + VEL[0] * t) as f32,
        (1.08 + VEL[1] * t) as f32,
        (-0.28 + VEL[2] * t) as f32,
    ]
}

const LEVEL: [f32; 4] = [0.0, 0.0, 0.0, 1.0];

fn bodies(t: f64) -> [PlannedBody; 2] {
    [
        PlannedBody::tracked(3, BASE, [0.3, 0.1, 0.0, 0.95]),
        PlannedBody::tracked(4, platform_at(t), LEVEL),
    ]
}

struct Motive {
    socket: UdpSocket,
    to: SocketAddr,
    server: SyntheticServer,
    frame: i32,
}

impl Motive {
    fn new(to: SocketAddr) -> Self {
        Self {
            socket: UdpSocket::bind("127.0.0.1:0").unwrap(),
            to,
            server: SyntheticServer::new(Version::V4_1, CLOCK_HZ),
            frame: 0,
        }
    }

    /// Sends `n` frames, 5 ms apart in mocap time, paced at 1 ms in real time.
    fn send(&mut self, n: usize, bodies_at: impl Fn(f64) -> Vec<PlannedBody>) {
        for _ in 0..n {
            let t = 1.0 + f64::from(self.frame) * DT;
            let dg = self.server.datagram(self.frame, t, &bodies_at(t)).unwrap();
            self.socket.send_to(&dg, self.to).unwrap();
            self.frame += 1;
            std::thread::sleep(Duration::from_millis(1));
        }
    }
}

/// A receiver with `cfg`, and its events.
fn spawn_receiver(cfg: &NatNetConfig) -> (Receiver<MocapEvent>, NatNetReceiver) {
    let (tx, rx) = sync_channel(1024);
    let rx_thread = NatNetReceiver::spawn(cfg, tx).unwrap();
    (rx, rx_thread)
}

/// A receiver in listen mode on loopback, and its events.
fn listening() -> (Receiver<MocapEvent>, NatNetReceiver) {
    spawn_receiver(&listen_config())
}

/// Unicast from a Motive whose command socket is on loopback at `command_port`.
fn unicast_config(command_port: u16) -> NatNetConfig {
    NatNetConfig {
        mode: NatNetMode::Unicast,
        server: Ipv4Addr::LOCALHOST,
        command_port,
        local_interface: Ipv4Addr::LOCALHOST,
        ..NatNetConfig::default()
    }
}

/// Whether `events` has a hold for `reason`.
fn holds_for(events: &[MocapEvent], reason: HoldReason) -> bool {
    events
        .iter()
        .any(|e| matches!(e, MocapEvent::Hold { reason: r, .. } if *r == reason))
}

fn drain(rx: &Receiver<MocapEvent>, settle: Duration) -> Vec<MocapEvent> {
    let mut out = Vec::new();
    let deadline = Instant::now() + settle;
    while let Ok(e) = rx.recv_timeout(deadline.saturating_duration_since(Instant::now())) {
        out.push(e);
    }
    out
}

fn samples(events: &[MocapEvent]) -> Vec<MocapSample> {
    events
        .iter()
        .filter_map(|e| {
            if let MocapEvent::Sample(s) = e {
                Some(*s)
            } else {
                None
            }
        })
        .collect()
}

fn expected_velocity() -> [f64; 3] {
    // For a fixed orientation the pose is affine in the platform position, so the velocity is
    // the map's linear part applied to the world velocity: a difference over one second, exact.
    let map = MocapFrameMap::default();
    let exact = |t: f64| {
        let w = [0.11 + VEL[0] * t, 1.08 + VEL[1] * t, -0.28 + VEL[2] * t];
        map.ee_pose_from_world(BASE.map(f64::from), w, LEVEL.map(f64::from))
            .unwrap()
    };
    let d = exact(1.0) - exact(0.0);
    [d[0], d[1], d[2]]
}

#[test]
fn poses_are_mapped_to_the_base_frame_with_a_savgol_velocity() {
    let (rx, rx_thread) = listening();
    let mut motive = Motive::new(rx_thread.local_addr());
    motive.send(40, |t| bodies(t).to_vec());
    let events = drain(&rx, Duration::from_millis(150));
    let s = samples(&events);
    assert_eq!(s.len(), 40, "{events:?}");
    let map = MocapFrameMap::default();
    for (k, sample) in s.iter().enumerate() {
        let t = 1.0 + k as f64 * DT;
        assert!((sample.t_secs - t).abs() < 1e-6, "camera clock time");
        let want = map
            .ee_pose_from_world(
                BASE.map(f64::from),
                platform_at(t).map(f64::from),
                LEVEL.map(f64::from),
            )
            .unwrap();
        assert!((sample.pose_in_base - want).norm() < 1e-9, "pose {k}");
        assert_eq!(
            sample.velocity_in_base.is_some(),
            k >= 19,
            "velocity once the window of 20 is full"
        );
    }
    let v = expected_velocity();
    // Non-trivial: the platform moves in base x and y.
    assert!(
        v[0].abs() > 0.01 && v[1].abs() > 0.01 && v[2].abs() < 1e-12,
        "{v:?}"
    );
    for sample in &s[19..] {
        let got = sample.velocity_in_base.unwrap();
        // f32 positions (~1e-7 m) through the derivative weights at 5 ms: well under 1 mm/s.
        for c in 0..3 {
            assert!((got[c] - v[c]).abs() < 1e-3, "velocity {got:?} vs {v:?}");
        }
    }
    // No hold while frames flow (one follows once the sender stops, 100 ms later).
    let last_sample = events
        .iter()
        .rposition(|e| matches!(e, MocapEvent::Sample(_)))
        .unwrap();
    assert!(
        !events[..last_sample]
            .iter()
            .any(|e| matches!(e, MocapEvent::Hold { .. }))
    );
    rx_thread.stop();
}

#[test]
fn a_dropout_holds_with_a_reason_and_resets_the_velocity_window() {
    let (rx, rx_thread) = listening();
    let mut motive = Motive::new(rx_thread.local_addr());
    motive.send(25, |t| bodies(t).to_vec());
    let events = drain(&rx, Duration::from_millis(250));
    let hold = events.iter().find_map(|e| match e {
        MocapEvent::Hold { reason, since_ms } => Some((*reason, *since_ms)),
        _ => None,
    });
    let (reason, since_ms) = hold.expect("a hold after 100 ms without frames");
    assert_eq!(reason, HoldReason::NoFrames);
    assert!((100..200).contains(&since_ms), "{since_ms}");
    motive.send(25, |t| bodies(t).to_vec());
    let events = drain(&rx, Duration::from_millis(60));
    assert_eq!(events.first(), Some(&MocapEvent::Resumed));
    let s = samples(&events);
    assert_eq!(s.len(), 25);
    assert!(
        s[..19].iter().all(|x| x.velocity_in_base.is_none()),
        "the window never spans the gap"
    );
    assert!(s[19].velocity_in_base.is_some());

    // The platform loses tracking: frames keep coming, the hold names the platform.
    motive.send(150, |t| vec![bodies(t)[0], PlannedBody::dropout(4)]);
    let events = drain(&rx, Duration::from_millis(50));
    assert!(
        holds_for(&events, HoldReason::PlatformNotTracked),
        "{events:?}"
    );
    assert!(samples(&events).is_empty());
    rx_thread.stop();
}

#[test]
fn a_missing_base_body_is_reported_and_garbage_datagrams_are_harmless() {
    let (rx, rx_thread) = listening();
    let to = rx_thread.local_addr();
    let mut motive = Motive::new(to);
    motive.send(150, |t| vec![bodies(t)[1]]);
    let events = drain(&rx, Duration::from_millis(50));
    assert!(holds_for(&events, HoldReason::BaseMissing), "{events:?}");
    // Garbage: truncated frames, random bytes, a wrong message id.
    let good = SyntheticServer::new(Version::V4_1, CLOCK_HZ)
        .datagram(1, 1.0, &bodies(1.0))
        .unwrap();
    let mut seed = 0x1234_5678_u64;
    for k in 0..200 {
        seed ^= seed << 13;
        seed ^= seed >> 7;
        seed ^= seed << 17;
        let mut dg = good.clone();
        match k % 3 {
            0 => dg.truncate((seed as usize) % good.len()),
            1 => {
                let i = (seed as usize) % dg.len();
                dg[i] ^= (seed >> 32) as u8 | 1;
            }
            _ => dg = seed.to_le_bytes().repeat(1 + k % 5),
        }
        motive.socket.send_to(&dg, to).unwrap();
    }
    // The receiver is alive and still decodes good frames afterwards.
    motive.send(30, |t| bodies(t).to_vec());
    let events = drain(&rx, Duration::from_millis(100));
    assert!(samples(&events).len() >= 30, "{}", samples(&events).len());
    rx_thread.stop();
}

/// What the fake Motive answers a connect request with (unicast, NatNet 4.1).
fn motive_info() -> ServerInfo {
    ServerInfo {
        application_name: "Motive".into(),
        server_version: Version::new(3, 1, 0, 0),
        protocol_version: Version::V4_1,
        high_res_clock_frequency: CLOCK_HZ,
        connection: ConnectionInfo {
            data_port: 1511,
            multicast: false,
            multicast_group: [239, 255, 42, 99],
        },
    }
}

/// A fake Motive on a command socket of 127.0.0.1: its port and the thread that runs `serve`.
fn fake_motive<T: Send + 'static>(
    serve: impl FnOnce(UdpSocket) -> T + Send + 'static,
) -> (u16, std::thread::JoinHandle<T>) {
    let motive_cmd = UdpSocket::bind("127.0.0.1:0").unwrap();
    let port = motive_cmd.local_addr().unwrap().port();
    let fake = std::thread::Builder::new()
        .name("fake-motive".into())
        .spawn(move || serve(motive_cmd))
        .unwrap();
    (port, fake)
}

#[test]
fn unicast_handshake_with_a_fake_motive_then_frames_on_the_command_socket() {
    let (port, fake) = fake_motive(move |motive_cmd| {
        motive_cmd
            .set_read_timeout(Some(Duration::from_secs(3)))
            .unwrap();
        let mut buf = [0u8; 2048];
        let (n, client) = motive_cmd.recv_from(&mut buf).unwrap();
        assert!(n >= 4 && u16::from_le_bytes([buf[0], buf[1]]) == natnet::NAT_CONNECT);
        let info = motive_info();
        motive_cmd
            .send_to(&info.to_datagram().unwrap(), client)
            .unwrap();
        let server = SyntheticServer::new(Version::V4_1, CLOCK_HZ);
        for k in 0..30 {
            let t = 2.0 + f64::from(k) * DT;
            motive_cmd
                .send_to(&server.datagram(k, t, &bodies(t)).unwrap(), client)
                .unwrap();
            std::thread::sleep(Duration::from_millis(5));
        }
        // Count keep-alives for a while.
        motive_cmd
            .set_read_timeout(Some(Duration::from_millis(50)))
            .unwrap();
        let mut keepalives = 0;
        let end = Instant::now() + Duration::from_millis(600);
        while Instant::now() < end {
            if let Ok((n, _)) = motive_cmd.recv_from(&mut buf)
                && n >= 2
                && u16::from_le_bytes([buf[0], buf[1]]) == natnet::NAT_KEEPALIVE
            {
                keepalives += 1;
            }
        }
        keepalives
    });
    let (rx, rx_thread) = spawn_receiver(&unicast_config(port));
    let events = drain(&rx, Duration::from_millis(400));
    let s = samples(&events);
    assert_eq!(s.len(), 30, "{events:?}");
    assert!(
        (s[0].t_secs - 2.0).abs() < 1e-6,
        "clock frequency learned from the handshake"
    );
    let keepalives = fake.join().unwrap();
    assert!(
        keepalives >= 2,
        "keep-alives every 250 ms, got {keepalives}"
    );
    rx_thread.stop();
}

#[test]
fn unicast_reconnects_after_motive_restarts() {
    let (port, fake) = fake_motive(move |motive_cmd| {
        let info = motive_info();
        let server = SyntheticServer::new(Version::V4_1, CLOCK_HZ);
        motive_cmd
            .set_read_timeout(Some(Duration::from_secs(5)))
            .unwrap();
        let mut buf = [0u8; 2048];
        let mut connects = 0;
        let mut frame = 0;
        // Two lives of Motive: each answers a NAT_CONNECT and streams 25 frames, then the
        // first one "restarts" (forgets the client and goes quiet).
        while connects < 2 {
            let (n, client) = motive_cmd.recv_from(&mut buf).unwrap();
            if n < 4 || u16::from_le_bytes([buf[0], buf[1]]) != natnet::NAT_CONNECT {
                continue; // keep-alives
            }
            connects += 1;
            motive_cmd
                .send_to(&info.to_datagram().unwrap(), client)
                .unwrap();
            for _ in 0..25 {
                let t = 3.0 + f64::from(frame) * DT;
                motive_cmd
                    .send_to(&server.datagram(frame, t, &bodies(t)).unwrap(), client)
                    .unwrap();
                frame += 1;
                std::thread::sleep(Duration::from_millis(2));
            }
        }
        connects
    });
    let (rx, rx_thread) = spawn_receiver(&unicast_config(port));
    let mut events = Vec::new();
    let deadline = Instant::now() + Duration::from_secs(5);
    while samples(&events).len() < 50 && Instant::now() < deadline {
        if let Ok(e) = rx.recv_timeout(Duration::from_millis(20)) {
            events.push(e);
        }
    }
    assert_eq!(
        fake.join().unwrap(),
        2,
        "the receiver sent NAT_CONNECT again while holding"
    );
    assert_eq!(samples(&events).len(), 50, "{events:?}");
    let hold = events
        .iter()
        .position(|e| {
            matches!(
                e,
                MocapEvent::Hold {
                    reason: HoldReason::NoFrames,
                    ..
                }
            )
        })
        .unwrap();
    let resumed = events
        .iter()
        .position(|e| *e == MocapEvent::Resumed)
        .unwrap();
    assert!(hold < resumed);
    rx_thread.stop();
}
