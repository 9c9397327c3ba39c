//! The EDF/EDF+ reader on the shared PhysioNet files and on malformed input (hand-made cases and
//! proptest mutations of a real header): clear errors naming the file, never a panic.
#![allow(clippy::unwrap_used, clippy::expect_used)]

use std::path::{Path, PathBuf};

use proptest::prelude::*;
use softbci_hardware::edf::{EdfError, ReadOptions, parse_edf, read_edf};

fn shared_dir() -> PathBuf {
    std::env::var_os("SOFTBCI_SHARED_DIR")
        .map(PathBuf::from)
        .unwrap_or_else(|| PathBuf::from(env!("CARGO_MANIFEST_DIR")).join("../../shared"))
}

fn physionet(run: &str) -> PathBuf {
    shared_dir().join(format!("data/eeg/physionet-eegmmidb/S001/S001{run}.edf"))
}

fn r04_bytes() -> Vec<u8> {
    let p = physionet("R04");
    std::fs::read(&p)
        .unwrap_or_else(|e| panic!("shared PhysioNet data missing at {}: {e}", p.display()))
}

#[test]
fn reads_physionet_s001_r04() {
    let f = read_edf(physionet("R04")).unwrap();
    assert!(f.header.is_edf_plus());
    assert_eq!(f.header.n_records, Some(125));
    assert_eq!(f.signals.len(), 64);
    assert_eq!(f.signals[1].label, "Fc3.");
    assert_eq!(f.signals[1].fs_hz, 160.0);
    assert_eq!(f.signals[1].samples.len(), 20_000);
    assert_eq!(f.signals[1].physical_dimension, "uV");
    // Channel indices from the dataset README (FC3/FCz/FC4 = 1/3/5, CP3/CPz/CP4 = 15/17/19).
    for (name, idx) in [
        ("FC3", 1),
        ("FCz", 3),
        ("FC4", 5),
        ("CP3", 15),
        ("CPz", 17),
        ("CP4", 19),
        ("C3", 8),
    ] {
        assert_eq!(f.signal(name).unwrap().header_index, idx, "{name}");
    }
    // 30 events alternating T0 with T1/T2, 15 rest, onsets 0, 4.2, 8.3, …
    assert_eq!(f.annotations.len(), 30);
    assert_eq!(f.annotations.iter().filter(|a| a.text == "T0").count(), 15);
    assert_eq!(f.annotations[0].onset_secs, 0.0);
    assert_eq!(f.annotations[1].onset_secs, 4.2);
    assert_eq!(f.annotations[0].duration_secs, Some(4.2));
    assert_eq!(f.record_starts_secs.len(), 125);
    assert_eq!(f.record_starts_secs[124], 124.0);
    // Physical = digital here (1 LSB = 1 µV), so every sample is an integer.
    assert!(f.signals[1].samples.iter().all(|v| v.fract() == 0.0));
}

#[test]
fn truncated_file_names_file_and_counts() {
    let bytes = r04_bytes();
    let cut = &bytes[..bytes.len() - 1000];
    let err = parse_edf(Path::new("S001R04.edf"), cut, ReadOptions::default()).unwrap_err();
    let msg = err.to_string();
    assert!(matches!(err, EdfError::Truncated { .. }), "{msg}");
    assert!(
        msg.starts_with("S001R04.edf: ") && msg.contains("125 data records"),
        "{msg}"
    );
    // Recovery reads the complete records.
    let f = parse_edf(Path::new("S001R04.edf"), cut, ReadOptions { recover: true }).unwrap();
    assert_eq!(f.header.n_records, Some(124));
    assert_eq!(f.signals[0].samples.len(), 124 * 160);
}

#[test]
fn line_ending_damage_is_detected() {
    // What had happened to the GitHub copy: every LF became CR LF, so the file grew.
    let bytes = r04_bytes();
    let mut damaged = Vec::with_capacity(bytes.len() + 20_000);
    for &b in &bytes {
        if b == b'\n' {
            damaged.push(b'\r');
        }
        damaged.push(b);
    }
    let err = parse_edf(Path::new("x.edf"), &damaged, ReadOptions::default()).unwrap_err();
    assert!(err.to_string().contains("line-ending"), "{err}");
}

fn set_field(bytes: &mut [u8], offset: usize, width: usize, text: &str) {
    let mut f = text.as_bytes().to_vec();
    f.resize(width, b' ');
    bytes[offset..offset + width].copy_from_slice(&f);
}

#[test]
fn malformed_headers_give_named_fields() {
    let good = r04_bytes();
    let ns = 65;
    let check = |mutate: &dyn Fn(&mut Vec<u8>), field: &str| {
        let mut b = good.clone();
        mutate(&mut b);
        let err = parse_edf(Path::new("bad.edf"), &b, ReadOptions::default()).unwrap_err();
        let msg = err.to_string();
        assert!(msg.starts_with("bad.edf: "), "{msg}");
        assert!(msg.contains(field), "expected `{field}` in: {msg}");
    };
    check(&|b| b.truncate(100), "shorter than the 256-byte EDF header");
    check(&|b| b.truncate(3000), "signal headers");
    check(&|b| set_field(b, 252, 4, "abc"), "number of signals");
    check(&|b| set_field(b, 252, 4, "0"), "number of signals");
    check(&|b| set_field(b, 184, 8, "256"), "number of header bytes");
    check(&|b| set_field(b, 236, 8, "-7"), "number of data records");
    check(
        &|b| set_field(b, 244, 8, "one"),
        "duration of a data record",
    );
    check(&|b| set_field(b, 0, 8, "1"), "version");
    check(&|b| b[0] = 0xFF, "BDF");
    check(&|b| b[10] = 0xE9, "printable ASCII");
    // Signal 2's samples per record (field block after 9 earlier blocks).
    let spr_off = 256 + ns * (16 + 80 + 8 + 8 + 8 + 8 + 8 + 80);
    check(
        &|b| set_field(b, spr_off + 2 * 8, 8, "x"),
        "signal 2 (Fc1.) samples per record",
    );
    let dmin_off = 256 + ns * (16 + 80 + 8 + 8 + 8);
    check(&|b| set_field(b, dmin_off, 8, "9000"), "digital range");
    let pmax_off = 256 + ns * (16 + 80 + 8 + 8);
    check(&|b| set_field(b, pmax_off, 8, "-8092"), "physical range");
    // A broken TAL names the record.
    check(
        &|b| {
            let hdr = 256 * 66;
            let rec = 64 * 160 * 2 + 80 * 2;
            let ann = hdr + 5 * rec + 64 * 160 * 2;
            b[ann] = b'x';
        },
        "data record 5",
    );
}

#[test]
fn missing_file_names_the_path() {
    let err = read_edf("/nonexistent/dir/none.edf").unwrap_err();
    assert!(
        err.to_string().contains("/nonexistent/dir/none.edf"),
        "{err}"
    );
}

proptest! {
    #![proptest_config(ProptestConfig { cases: 256, ..ProptestConfig::default() })]

    /// Random bytes never panic the parser.
    #[test]
    fn random_bytes_never_panic(bytes in proptest::collection::vec(any::<u8>(), 0..3000)) {
        let _ = parse_edf(Path::new("fuzz.edf"), &bytes, ReadOptions::default());
        let _ = parse_edf(Path::new("fuzz.edf"), &bytes, ReadOptions { recover: true });
    }

    /// A real header (first 2 records) with random byte changes and a random cut never panics,
    /// and every error names the file.
    #[test]
    fn mutated_real_file_never_panics(
        edits in proptest::collection::vec((0usize..20_000, any::<u8>()), 1..12),
        cut in 0usize..60_000,
        recover in any::<bool>(),
    ) {
        let good = r04_bytes();
        let hdr = 256 * 66;
        let rec = 64 * 160 * 2 + 80 * 2;
        let mut b = good[..hdr + 2 * rec].to_vec();
        // Make the header consistent with the 2 records kept.
        set_field(&mut b, 236, 8, "2");
        for (pos, val) in edits {
            let i = pos % b.len();
            b[i] = val;
        }
        b.truncate(cut.min(b.len()));
        if let Err(e) = parse_edf(Path::new("fuzz.edf"), &b, ReadOptions { recover }) {
            prop_assert!(e.to_string().starts_with("fuzz.edf: "), "{}", e);
        }
    }
}
