//! NatNet decoding path used by the mocap adapter: arbitrary datagrams never panic and never
//! produce a non-finite pose or velocity.
#![no_main]

use std::time::{Duration, Instant};

use libfuzzer_sys::fuzz_target;
use softbci_hardware::mocap::{MocapEvent, MocapProcessor, NatNetConfig};

fuzz_target!(|data: &[u8]| {
    let t0 = Instant::now();
    let Ok(mut p) = MocapProcessor::new(
        &NatNetConfig::default(),
        natnet::Version::V4_1,
        1_000_000,
        t0,
    ) else {
        return;
    };
    let mut out = Vec::new();
    // Feed the input as several datagrams so the velocity window sees sequences too.
    for (k, dg) in data.split(|&b| b == 0xA5).enumerate() {
        p.on_datagram(dg, t0 + Duration::from_millis(k as u64), &mut out);
    }
    p.on_idle(t0 + Duration::from_secs(1), &mut out);
    for e in out {
        if let MocapEvent::Sample(s) = e {
            assert!(s.pose_in_base.iter().all(|v| v.is_finite()));
            if let Some(v) = s.velocity_in_base {
                assert!(v.iter().all(|x| x.is_finite()));
            }
        }
    }
});
