//! EDF+ time-stamped annotation lists (TALs) inside `EDF Annotations` signals.
//!
//! A TAL is `±onset[\x15duration]\x14[text\x14]…\x00`; a record's annotation bytes hold TALs
//! followed by `\x00` padding. The first TAL of every record is the time-keeping TAL (no text):
//! the record's start time. Texts are UTF-8.

/// One EDF+ annotation.
#[derive(Debug, Clone, PartialEq)]
pub struct Annotation {
    /// Onset relative to the file's start time, s.
    pub onset_secs: f64,
    /// Duration, s, when given.
    pub duration_secs: Option<f64>,
    /// Text.
    pub text: String,
}

/// Decoded TALs of one record.
#[derive(Debug, Clone, PartialEq, Default)]
pub struct RecordTals {
    /// Start time of the record (the time-keeping TAL), when present.
    pub record_start_secs: Option<f64>,
    /// Annotations with text.
    pub annotations: Vec<Annotation>,
}

fn parse_time(s: &str, what: &str) -> Result<f64, String> {
    let body = s
        .strip_prefix('+')
        .or_else(|| s.strip_prefix('-'))
        .ok_or_else(|| format!("{what} {s:?} does not start with + or -"))?;
    if body.is_empty() || !body.chars().all(|c| c.is_ascii_digit() || c == '.') {
        return Err(format!("{what} {s:?} is not a decimal number"));
    }
    let v: f64 = body
        .parse()
        .map_err(|_| format!("{what} {s:?} is not a decimal number"))?;
    Ok(if s.starts_with('-') { -v } else { v })
}

/// Parses the annotation bytes of one record.
///
/// # Errors
/// A description of the first malformed TAL.
pub fn parse_record(bytes: &[u8]) -> Result<RecordTals, String> {
    let mut out = RecordTals::default();
    let mut first = true;
    for tal in bytes.split(|b| *b == 0).filter(|t| !t.is_empty()) {
        let text = std::str::from_utf8(tal).map_err(|_| "TAL is not valid UTF-8".to_string())?;
        let mut parts = text.split('\x14');
        let time = parts.next().unwrap_or_default();
        let (onset, duration) = match time.split_once('\x15') {
            Some((o, d)) => (
                parse_time(o, "onset")?,
                Some(parse_time(&format!("+{d}"), "duration")?),
            ),
            None => (parse_time(time, "onset")?, None),
        };
        if !text.ends_with('\x14') {
            return Err(format!("TAL {text:?} does not end with byte 0x14"));
        }
        let texts: Vec<&str> = parts.filter(|t| !t.is_empty()).collect();
        if texts.is_empty() {
            if first {
                out.record_start_secs = Some(onset);
            }
        } else {
            for t in texts {
                out.annotations.push(Annotation {
                    onset_secs: onset,
                    duration_secs: duration,
                    text: t.to_string(),
                });
            }
        }
        first = false;
    }
    Ok(out)
}

/// Decimal text of a time for a TAL: at most 6 decimals, no trailing zeros, with sign.
pub fn format_time(secs: f64) -> String {
    let s = format!("{:.6}", secs.abs());
    let s = s.trim_end_matches('0').trim_end_matches('.');
    format!("{}{}", if secs < 0.0 { '-' } else { '+' }, s)
}

/// Encodes the time-keeping TAL of a record starting at `secs`.
pub fn timekeeping(secs: f64) -> Vec<u8> {
    let mut v = format_time(secs).into_bytes();
    v.extend_from_slice(b"\x14\x14\x00");
    v
}

/// Encodes one annotation as a TAL. Control bytes 0x00, 0x14, 0x15 in the text become spaces.
pub fn encode(a: &Annotation) -> Vec<u8> {
    let mut v = format_time(a.onset_secs).into_bytes();
    if let Some(d) = a.duration_secs {
        v.push(0x15);
        v.extend_from_slice(format_time(d.abs()).trim_start_matches('+').as_bytes());
    }
    v.push(0x14);
    let clean: String = a
        .text
        .chars()
        .map(|c| {
            if matches!(c, '\0' | '\x14' | '\x15') {
                ' '
            } else {
                c
            }
        })
        .collect();
    v.extend_from_slice(clean.as_bytes());
    v.extend_from_slice(b"\x14\x00");
    v
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn parses_physionet_record() {
        let bytes = b"+0\x14\x14\x00+0\x154.2\x14T0\x14\x00\x00\x00\x00";
        let r = parse_record(bytes).unwrap();
        assert_eq!(r.record_start_secs, Some(0.0));
        assert_eq!(
            r.annotations,
            vec![Annotation {
                onset_secs: 0.0,
                duration_secs: Some(4.2),
                text: "T0".into()
            }]
        );
    }

    #[test]
    fn round_trip() {
        let a = Annotation {
            onset_secs: 12.345678,
            duration_secs: Some(2.5),
            text: "imagery ü".into(),
        };
        let mut bytes = timekeeping(12.0);
        bytes.extend(encode(&a));
        let r = parse_record(&bytes).unwrap();
        assert_eq!(r.record_start_secs, Some(12.0));
        assert_eq!(r.annotations, vec![a]);
        assert_eq!(format_time(-0.5), "-0.5");
        assert_eq!(format_time(3.0), "+3");
    }

    #[test]
    fn malformed_tals_are_errors() {
        assert!(parse_record(b"0\x14\x14\x00").is_err());
        assert!(parse_record(b"+x\x14\x14\x00").is_err());
        assert!(parse_record(b"+1\x14text\x00").is_err());
        assert!(parse_record(&[b'+', b'1', 0x14, 0xff, 0x14, 0]).is_err());
    }
}
