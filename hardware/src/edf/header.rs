//! The EDF/EDF+ header: parsing with a named error for every field, and encoding.
//!
//! Layout (EDF spec, Kemp et al. 1992; EDF+ 2003): 256 fixed bytes, then 256 bytes per signal
//! stored field by field (all labels, then all transducers, …). Every field is printable ASCII,
//! left-aligned and space-padded. **Invariant:** a parsed header is internally consistent
//! (header size = 256·(ns+1), digital min < max, physical min ≠ max, ≥ 1 sample per record,
//! record size fits in memory arithmetic), so readers can index without further checks.

/// Maximum number of signals accepted (a guard against absurd headers).
pub const MAX_SIGNALS: usize = 4096;

/// What is wrong with a header field.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct HeaderError {
    /// The field (e.g. `number of signals`, `signal 3 (C3) digital minimum`).
    pub field: String,
    /// The problem.
    pub problem: String,
}

impl HeaderError {
    fn new(field: impl Into<String>, problem: impl Into<String>) -> Self {
        Self {
            field: field.into(),
            problem: problem.into(),
        }
    }
}

/// One signal's header.
#[derive(Debug, Clone, PartialEq)]
pub struct SignalHeader {
    /// Label (16 chars), trimmed; `EDF Annotations` for EDF+ annotation signals.
    pub label: String,
    /// Transducer type (80 chars), trimmed.
    pub transducer: String,
    /// Physical dimension, e.g. `uV` (8 chars), trimmed.
    pub physical_dimension: String,
    /// Physical minimum.
    pub physical_min: f64,
    /// Physical maximum.
    pub physical_max: f64,
    /// Digital minimum.
    pub digital_min: i32,
    /// Digital maximum.
    pub digital_max: i32,
    /// Prefiltering (80 chars), trimmed.
    pub prefilter: String,
    /// Samples per data record.
    pub samples_per_record: usize,
    /// Reserved (32 chars), trimmed.
    pub reserved: String,
}

impl SignalHeader {
    /// Whether this is an EDF+ annotation signal.
    pub fn is_annotation(&self) -> bool {
        self.label == "EDF Annotations"
    }

    /// Physical value of a digital sample.
    pub fn physical(&self, digital: i16) -> f64 {
        let (dmin, dmax) = (f64::from(self.digital_min), f64::from(self.digital_max));
        (f64::from(digital) - dmin) * (self.physical_max - self.physical_min) / (dmax - dmin)
            + self.physical_min
    }

    /// Nearest digital value of a physical sample, clamped to the digital range; also says
    /// whether it was clipped. NaN maps to the digital value of physical 0 (and counts as clipped).
    pub fn digital(&self, physical: f64) -> (i16, bool) {
        let (dmin, dmax) = (f64::from(self.digital_min), f64::from(self.digital_max));
        let scale = (dmax - dmin) / (self.physical_max - self.physical_min);
        let (x, nan) = if physical.is_nan() {
            (0.0, true)
        } else {
            (physical, false)
        };
        let d = ((x - self.physical_min) * scale + dmin).round();
        let clipped = nan || d < dmin || d > dmax;
        (d.clamp(dmin, dmax) as i16, clipped)
    }
}

/// The whole header.
#[derive(Debug, Clone, PartialEq)]
pub struct EdfHeader {
    /// Version field (`0`).
    pub version: String,
    /// Local patient identification (EDF+: `code sex birthdate name`).
    pub patient: String,
    /// Local recording identification (EDF+: `Startdate dd-MMM-yyyy …`).
    pub recording: String,
    /// Start date field `dd.mm.yy`.
    pub start_date: String,
    /// Start time field `hh.mm.ss`.
    pub start_time: String,
    /// Header size in bytes.
    pub header_bytes: usize,
    /// Reserved field (`EDF+C`, `EDF+D` or empty for plain EDF).
    pub reserved: String,
    /// Number of data records (`None` when the header says −1, i.e. unknown).
    pub n_records: Option<u64>,
    /// Duration of a data record, s.
    pub record_duration_secs: f64,
    /// Signals.
    pub signals: Vec<SignalHeader>,
}

impl EdfHeader {
    /// Bytes of one data record (2 bytes per sample).
    pub fn record_bytes(&self) -> usize {
        self.signals.iter().map(|s| s.samples_per_record * 2).sum()
    }

    /// Whether the file declares itself EDF+.
    pub fn is_edf_plus(&self) -> bool {
        self.reserved.starts_with("EDF+")
    }

    /// Whether the records are declared discontinuous (`EDF+D`).
    pub fn is_discontinuous(&self) -> bool {
        self.reserved.starts_with("EDF+D")
    }

    /// Sampling rate of signal `i`, Hz (0 for a zero record duration).
    pub fn sample_rate_hz(&self, i: usize) -> f64 {
        match self.signals.get(i) {
            Some(s) if self.record_duration_secs > 0.0 => {
                s.samples_per_record as f64 / self.record_duration_secs
            }
            _ => 0.0,
        }
    }
}

fn ascii_field<'a>(bytes: &'a [u8], field: &str) -> Result<&'a str, HeaderError> {
    if let Some(b) = bytes.iter().find(|b| !(32..=126).contains(*b)) {
        return Err(HeaderError::new(
            field,
            format!("contains byte 0x{b:02x}, but EDF header fields must be printable ASCII"),
        ));
    }
    // All bytes are ASCII, so this cannot fail; map the impossible error anyway.
    std::str::from_utf8(bytes).map_err(|_| HeaderError::new(field, "is not ASCII"))
}

fn int_field(bytes: &[u8], field: &str) -> Result<i64, HeaderError> {
    let s = ascii_field(bytes, field)?.trim();
    s.parse::<i64>()
        .map_err(|_| HeaderError::new(field, format!("{s:?} is not an integer")))
}

fn float_field(bytes: &[u8], field: &str) -> Result<f64, HeaderError> {
    let s = ascii_field(bytes, field)?.trim();
    match s.parse::<f64>() {
        Ok(v) if v.is_finite() => Ok(v),
        _ => Err(HeaderError::new(field, format!("{s:?} is not a number"))),
    }
}

/// Parses a header from the start of a file. `bytes` may be longer than the header.
///
/// # Errors
/// [`HeaderError`] naming the field and the problem (including a header cut short).
pub fn parse_header(bytes: &[u8]) -> Result<EdfHeader, HeaderError> {
    if bytes.len() < 256 {
        return Err(HeaderError::new(
            "fixed header",
            format!(
                "file is {} bytes long, shorter than the 256-byte EDF header",
                bytes.len()
            ),
        ));
    }
    if bytes[0] == 0xFF {
        return Err(HeaderError::new(
            "version",
            "this is a BDF (24-bit) file; only EDF/EDF+ is supported",
        ));
    }
    let version = ascii_field(&bytes[0..8], "version")?.trim().to_string();
    if version != "0" {
        return Err(HeaderError::new(
            "version",
            format!("{version:?} is not an EDF version (expected \"0\")"),
        ));
    }
    let patient = ascii_field(&bytes[8..88], "patient identification")?
        .trim_end()
        .to_string();
    let recording = ascii_field(&bytes[88..168], "recording identification")?
        .trim_end()
        .to_string();
    let start_date = ascii_field(&bytes[168..176], "start date")?
        .trim()
        .to_string();
    let start_time = ascii_field(&bytes[176..184], "start time")?
        .trim()
        .to_string();
    let header_bytes = int_field(&bytes[184..192], "number of header bytes")?;
    let reserved = ascii_field(&bytes[192..236], "reserved")?
        .trim()
        .to_string();
    let n_records = int_field(&bytes[236..244], "number of data records")?;
    let n_records = match n_records {
        -1 => None,
        n if n >= 0 => Some(n as u64),
        n => {
            return Err(HeaderError::new(
                "number of data records",
                format!("{n} is negative (only −1, unknown, is allowed)"),
            ));
        }
    };
    let record_duration_secs = float_field(&bytes[244..252], "duration of a data record")?;
    if record_duration_secs < 0.0 {
        return Err(HeaderError::new(
            "duration of a data record",
            format!("{record_duration_secs} s is negative"),
        ));
    }
    let ns = int_field(&bytes[252..256], "number of signals")?;
    if ns < 1 || ns as usize > MAX_SIGNALS {
        return Err(HeaderError::new(
            "number of signals",
            format!("{ns} is outside 1..={MAX_SIGNALS}"),
        ));
    }
    let ns = ns as usize;
    let expected = 256 * (ns + 1);
    if header_bytes != expected as i64 {
        return Err(HeaderError::new(
            "number of header bytes",
            format!("{header_bytes} does not match 256·(1 + {ns} signals) = {expected}"),
        ));
    }
    if bytes.len() < expected {
        return Err(HeaderError::new(
            "signal headers",
            format!(
                "file is {} bytes long but the header of {ns} signals needs {expected}",
                bytes.len()
            ),
        ));
    }
    let mut offset = 256;
    let mut take = |width: usize| -> Vec<&[u8]> {
        let v = (0..ns)
            .map(|i| &bytes[offset + i * width..offset + (i + 1) * width])
            .collect();
        offset += ns * width;
        v
    };
    let labels = take(16);
    let transducers = take(80);
    let dims = take(8);
    let pmins = take(8);
    let pmaxs = take(8);
    let dmins = take(8);
    let dmaxs = take(8);
    let prefilters = take(80);
    let sprs = take(8);
    let reserveds = take(32);
    let mut signals = Vec::with_capacity(ns);
    for i in 0..ns {
        let label = ascii_field(labels[i], &format!("signal {i} label"))?
            .trim()
            .to_string();
        let name = |what: &str| format!("signal {i} ({label}) {what}");
        let physical_min = float_field(pmins[i], &name("physical minimum"))?;
        let physical_max = float_field(pmaxs[i], &name("physical maximum"))?;
        let digital_min = int_field(dmins[i], &name("digital minimum"))?;
        let digital_max = int_field(dmaxs[i], &name("digital maximum"))?;
        let spr = int_field(sprs[i], &name("samples per record"))?;
        let range = i64::from(i16::MIN)..=i64::from(i16::MAX);
        if !range.contains(&digital_min) || !range.contains(&digital_max) {
            return Err(HeaderError::new(
                name("digital range"),
                format!("{digital_min}..{digital_max} exceeds the 16-bit range of EDF"),
            ));
        }
        if digital_min >= digital_max {
            return Err(HeaderError::new(
                name("digital range"),
                format!("minimum {digital_min} is not below maximum {digital_max}"),
            ));
        }
        if physical_min == physical_max {
            return Err(HeaderError::new(
                name("physical range"),
                format!("minimum equals maximum ({physical_min})"),
            ));
        }
        if !(1..=10_000_000).contains(&spr) {
            return Err(HeaderError::new(
                name("samples per record"),
                format!("{spr} is outside 1..=10000000"),
            ));
        }
        signals.push(SignalHeader {
            transducer: ascii_field(transducers[i], &name("transducer"))?
                .trim()
                .to_string(),
            physical_dimension: ascii_field(dims[i], &name("physical dimension"))?
                .trim()
                .to_string(),
            physical_min,
            physical_max,
            digital_min: digital_min as i32,
            digital_max: digital_max as i32,
            prefilter: ascii_field(prefilters[i], &name("prefiltering"))?
                .trim()
                .to_string(),
            samples_per_record: spr as usize,
            reserved: ascii_field(reserveds[i], &name("reserved"))?
                .trim()
                .to_string(),
            label,
        });
    }
    let header = EdfHeader {
        version,
        patient,
        recording,
        start_date,
        start_time,
        header_bytes: expected,
        reserved,
        n_records,
        record_duration_secs,
        signals,
    };
    if header.record_duration_secs == 0.0 && header.signals.iter().any(|s| !s.is_annotation()) {
        return Err(HeaderError::new(
            "duration of a data record",
            "is 0 but the file has ordinary signals (only annotation-only files may use 0)",
        ));
    }
    Ok(header)
}

/// Writes `text` left-aligned into a field of `width` bytes (non-ASCII replaced by `_`, cut at
/// `width`).
fn put(out: &mut Vec<u8>, text: &str, width: usize) {
    let mut b: Vec<u8> = text
        .chars()
        .map(|c| {
            if (' '..='~').contains(&c) {
                c as u8
            } else {
                b'_'
            }
        })
        .take(width)
        .collect();
    b.resize(width, b' ');
    out.extend_from_slice(&b);
}

/// Shortest decimal text of `v` that fits `width` characters (for numeric header fields).
pub fn format_number(v: f64, width: usize) -> Option<String> {
    if !v.is_finite() {
        return None;
    }
    let plain = format!("{v}");
    if plain.len() <= width {
        return Some(plain);
    }
    // Fewer decimals until it fits; never change the integer part.
    for decimals in (0..width).rev() {
        let s = format!("{v:.decimals$}");
        let s = if s.contains('.') {
            s.trim_end_matches('0').trim_end_matches('.').to_string()
        } else {
            s
        };
        if s.len() <= width {
            return Some(s);
        }
    }
    None
}

/// Encodes a header (the inverse of [`parse_header`]).
///
/// # Errors
/// [`HeaderError`] when a number does not fit its field.
pub fn encode_header(h: &EdfHeader) -> Result<Vec<u8>, HeaderError> {
    let ns = h.signals.len();
    let mut out = Vec::with_capacity(256 * (ns + 1));
    let num = |v: f64, width: usize, field: &str| -> Result<String, HeaderError> {
        format_number(v, width).ok_or_else(|| {
            HeaderError::new(field, format!("{v} does not fit in {width} characters"))
        })
    };
    put(&mut out, &h.version, 8);
    put(&mut out, &h.patient, 80);
    put(&mut out, &h.recording, 80);
    put(&mut out, &h.start_date, 8);
    put(&mut out, &h.start_time, 8);
    put(&mut out, &(256 * (ns + 1)).to_string(), 8);
    put(&mut out, &h.reserved, 44);
    let n = h.n_records.map_or("-1".to_string(), |n| n.to_string());
    if n.len() > 8 {
        return Err(HeaderError::new(
            "number of data records",
            format!("{n} does not fit"),
        ));
    }
    put(&mut out, &n, 8);
    put(
        &mut out,
        &num(h.record_duration_secs, 8, "duration of a data record")?,
        8,
    );
    put(&mut out, &ns.to_string(), 4);
    for s in &h.signals {
        put(&mut out, &s.label, 16);
    }
    for s in &h.signals {
        put(&mut out, &s.transducer, 80);
    }
    for s in &h.signals {
        put(&mut out, &s.physical_dimension, 8);
    }
    for s in &h.signals {
        put(&mut out, &num(s.physical_min, 8, "physical minimum")?, 8);
    }
    for s in &h.signals {
        put(&mut out, &num(s.physical_max, 8, "physical maximum")?, 8);
    }
    for s in &h.signals {
        put(&mut out, &s.digital_min.to_string(), 8);
    }
    for s in &h.signals {
        put(&mut out, &s.digital_max.to_string(), 8);
    }
    for s in &h.signals {
        put(&mut out, &s.prefilter, 80);
    }
    for s in &h.signals {
        put(&mut out, &s.samples_per_record.to_string(), 8);
    }
    for s in &h.signals {
        put(&mut out, &s.reserved, 32);
    }
    Ok(out)
}

/// Byte offset of the "number of data records" field.
pub const N_RECORDS_OFFSET: u64 = 236;
