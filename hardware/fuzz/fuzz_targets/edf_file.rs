//! EDF/EDF+ files: any bytes parse without panicking, strictly or in recovery mode; a file read
//! strictly reads the same in recovery mode; every value read is finite.
#![no_main]

use std::path::Path;

use libfuzzer_sys::fuzz_target;
use softbci_hardware::edf::{EdfFile, ReadOptions, parse_edf};

fn check(f: &EdfFile) {
    let n = f.header.n_records.unwrap_or(0) as usize;
    for s in &f.signals {
        let spr = f.header.signals[s.header_index].samples_per_record;
        assert_eq!(s.samples.len(), n * spr, "{}", s.label);
        assert!(s.fs_hz.is_finite() && s.fs_hz >= 0.0, "{}", s.fs_hz);
        assert!(s.samples.iter().all(|v| v.is_finite()), "{}", s.label);
    }
    for a in &f.annotations {
        assert!(a.onset_secs.is_finite(), "{a:?}");
        assert!(a.duration_secs.is_none_or(|d| d.is_finite() && d >= 0.0), "{a:?}");
    }
    assert!(f.record_starts_secs.iter().all(|t| t.is_finite()));
    assert!(f.duration_secs().is_finite());
}

fuzz_target!(|data: &[u8]| {
    let path = Path::new("fuzz.edf");
    let strict = parse_edf(path, data, ReadOptions { recover: false });
    let lenient = parse_edf(path, data, ReadOptions { recover: true });
    if let Ok(s) = &strict {
        check(s);
        let l = lenient
            .as_ref()
            .expect("a file read strictly also reads in recovery mode");
        assert_eq!(s.header, l.header);
        assert_eq!(s.signals, l.signals);
    }
    if let Ok(l) = &lenient {
        check(l);
    }
});
