//! EDF+ annotation lists (TALs): any record bytes parse without panicking, and what parses is
//! finite and survives encoding and parsing again.
#![no_main]

use libfuzzer_sys::fuzz_target;
use softbci_hardware::edf::tal::{encode, parse_record, timekeeping};

fuzz_target!(|data: &[u8]| {
    let Ok(r) = parse_record(data) else {
        return;
    };
    if let Some(t) = r.record_start_secs {
        assert!(t.is_finite(), "record start {t}");
    }
    for a in &r.annotations {
        assert!(a.onset_secs.is_finite(), "{a:?}");
        assert!(a.duration_secs.is_none_or(|d| d.is_finite() && d >= 0.0), "{a:?}");
        assert!(!a.text.is_empty() && !a.text.contains(['\x14', '\0']), "{a:?}");
    }
    // Re-encoding what was read gives the same annotations.
    let mut bytes = timekeeping(r.record_start_secs.unwrap_or(0.0));
    for a in &r.annotations {
        bytes.extend(encode(a));
    }
    let again = parse_record(&bytes).expect("encoded TALs parse");
    assert_eq!(again.annotations.len(), r.annotations.len());
    for (x, y) in again.annotations.iter().zip(&r.annotations) {
        // The encoder turns control bytes in texts into spaces.
        assert_eq!(x.text, y.text.replace('\x15', " "));
        assert!((x.onset_secs - y.onset_secs).abs() <= 1e-6 * (1.0 + y.onset_secs.abs()));
    }
});
