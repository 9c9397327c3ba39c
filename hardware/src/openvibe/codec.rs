//! The TCP Writer wire format: header, stimulation codes, the incremental decoder.

/// Length of the TCP Writer header, bytes.
pub const HEADER_LEN: usize = 32;
/// Length of one stimulation frame, bytes.
pub const FRAME_LEN: usize = 8;

/// OpenViBE stimulation codes used by the original scenarios (toolkit defines).
pub mod codes {
    /// `OVTK_GDF_Left`.
    pub const GDF_LEFT: u64 = 0x301;
    /// `OVTK_GDF_Right`.
    pub const GDF_RIGHT: u64 = 0x302;
    /// `OVTK_GDF_Down`.
    pub const GDF_DOWN: u64 = 0x306;
    /// `OVTK_GDF_Up`: jaw clench ("switch") in the jaw classifier.
    pub const GDF_UP: u64 = 0x30C;
    /// `OVTK_GDF_Wake`: plain EEG in the jaw classifier.
    pub const GDF_WAKE: u64 = 0x410;
    /// `OVTK_StimulationId_Label_01`.
    pub const LABEL_01: u64 = 0x8101;
    /// `OVTK_StimulationId_Label_02`.
    pub const LABEL_02: u64 = 0x8102;
}

/// The jaw classifier's verdict from the low byte, as the original reads it: 12 → clench,
/// 16 → no clench, anything else unknown.
pub fn jaw_clench(code: u64) -> Option<bool> {
    match code & 0xFF {
        12 => Some(true),
        16 => Some(false),
        _ => None,
    }
}

/// The imagery classifier's direction from the low byte: 1 → rest (−1), 2 → imagery (+1).
pub fn imagery_sign(code: u64) -> Option<i8> {
    match code & 0xFF {
        1 => Some(-1),
        2 => Some(1),
        _ => None,
    }
}

/// Byte order announced by the writer.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Endianness {
    /// Little-endian (x86 and ARM OpenViBE hosts).
    Little,
    /// Big-endian.
    Big,
}

/// The decoded 32-byte header.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct WriterHeader {
    /// Format version (1).
    pub version: u32,
    /// Sender byte order.
    pub endianness: Endianness,
    /// Sampling rate field (0 for stimulations).
    pub sampling_hz: u32,
    /// Channel count field (0 for stimulations).
    pub channels: u32,
    /// Samples-per-chunk field (0 for stimulations).
    pub samples_per_chunk: u32,
}

/// Why a writer's stream was refused.
#[derive(Debug, Clone, PartialEq, Eq, thiserror::Error)]
pub enum OpenVibeError {
    /// Unknown format version.
    #[error("unsupported TCP Writer format version {0} (expected 1)")]
    Version(u32),
    /// Unknown or unsupported byte order code.
    #[error("unsupported sender endianness code {0} (expected 1 little or 2 big)")]
    Endianness(u32),
    /// The stream is a signal/matrix stream, not stimulations.
    #[error(
        "stream carries a signal ({sampling_hz} Hz, {channels} channels), not stimulations: wrong port or box input"
    )]
    NotStimulations {
        /// Sampling rate field.
        sampling_hz: u32,
        /// Channel count field.
        channels: u32,
    },
}

/// Parses the 32-byte header.
///
/// # Errors
/// [`OpenVibeError`] for a version other than 1, an endianness other than little or big, or a
/// signal stream.
pub fn parse_header(bytes: &[u8; HEADER_LEN]) -> Result<WriterHeader, OpenVibeError> {
    let be = |i: usize| u32::from_be_bytes([bytes[i], bytes[i + 1], bytes[i + 2], bytes[i + 3]]);
    let version = be(0);
    if version != 1 {
        return Err(OpenVibeError::Version(version));
    }
    let endianness = match be(4) {
        1 => Endianness::Little,
        2 => Endianness::Big,
        other => return Err(OpenVibeError::Endianness(other)),
    };
    let host = |i: usize| {
        let b = [bytes[i], bytes[i + 1], bytes[i + 2], bytes[i + 3]];
        match endianness {
            Endianness::Little => u32::from_le_bytes(b),
            Endianness::Big => u32::from_be_bytes(b),
        }
    };
    let header = WriterHeader {
        version,
        endianness,
        sampling_hz: host(8),
        channels: host(12),
        samples_per_chunk: host(16),
    };
    if header.sampling_hz != 0 || header.channels != 0 {
        return Err(OpenVibeError::NotStimulations {
            sampling_hz: header.sampling_hz,
            channels: header.channels,
        });
    }
    Ok(header)
}

/// Encodes a header as a writer would (for tests and fake writers).
pub fn encode_header(endianness: Endianness) -> [u8; HEADER_LEN] {
    let mut h = [0u8; HEADER_LEN];
    h[0..4].copy_from_slice(&1u32.to_be_bytes());
    let code: u32 = match endianness {
        Endianness::Little => 1,
        Endianness::Big => 2,
    };
    h[4..8].copy_from_slice(&code.to_be_bytes());
    h
}

/// Encodes one stimulation frame in the given byte order.
pub fn encode_stimulation(code: u64, endianness: Endianness) -> [u8; FRAME_LEN] {
    match endianness {
        Endianness::Little => code.to_le_bytes(),
        Endianness::Big => code.to_be_bytes(),
    }
}

/// Incremental decoder of one connection's byte stream: header first, then 8-byte frames.
#[derive(Debug, Clone, Default)]
pub struct StreamDecoder {
    header: Option<WriterHeader>,
    pending: Vec<u8>,
}

impl StreamDecoder {
    /// A decoder waiting for a header.
    pub fn new() -> Self {
        Self::default()
    }

    /// The header, once received.
    pub fn header(&self) -> Option<WriterHeader> {
        self.header
    }

    /// Feeds received bytes; appends every complete stimulation code to `out`. Partial frames
    /// wait for the next call.
    ///
    /// # Errors
    /// A bad header; the decoder then stays failed (reconnect with a new decoder).
    pub fn push(&mut self, mut bytes: &[u8], out: &mut Vec<u64>) -> Result<(), OpenVibeError> {
        if self.header.is_none() {
            let need = HEADER_LEN - self.pending.len();
            let take = need.min(bytes.len());
            self.pending.extend_from_slice(&bytes[..take]);
            bytes = &bytes[take..];
            if self.pending.len() < HEADER_LEN {
                return Ok(());
            }
            let mut h = [0u8; HEADER_LEN];
            h.copy_from_slice(&self.pending);
            self.pending.clear();
            self.header = Some(parse_header(&h)?);
        }
        let Some(header) = self.header else {
            return Ok(());
        };
        for &b in bytes {
            self.pending.push(b);
            if self.pending.len() == FRAME_LEN {
                let mut f = [0u8; FRAME_LEN];
                f.copy_from_slice(&self.pending);
                self.pending.clear();
                out.push(match header.endianness {
                    Endianness::Little => u64::from_le_bytes(f),
                    Endianness::Big => u64::from_be_bytes(f),
                });
            }
        }
        Ok(())
    }
}
