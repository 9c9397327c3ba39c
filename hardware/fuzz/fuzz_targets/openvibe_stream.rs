//! OpenViBE TCP Writer stream: any bytes in any split decode without panicking, and the codes
//! decoded do not depend on how the stream was split.
#![no_main]

use libfuzzer_sys::fuzz_target;
use softbci_hardware::openvibe::StreamDecoder;

fuzz_target!(|data: &[u8]| {
    let Some((&split, bytes)) = data.split_first() else {
        return;
    };
    let mut whole = StreamDecoder::new();
    let mut a = Vec::new();
    let ra = whole.push(bytes, &mut a);
    let mut pieces = StreamDecoder::new();
    let mut b = Vec::new();
    let mut rb = Ok(());
    for chunk in bytes.chunks(usize::from(split).max(1)) {
        rb = pieces.push(chunk, &mut b);
        if rb.is_err() {
            break;
        }
    }
    assert_eq!(ra.is_ok(), rb.is_ok());
    if ra.is_ok() {
        assert_eq!(a, b);
        assert_eq!(a.len(), bytes.len().saturating_sub(32) / 8);
    }
});
