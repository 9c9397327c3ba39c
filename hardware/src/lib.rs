//! Device adapters for softbci: EEG sources and file formats, the Dynamixel servo bus, NatNet
//! motion capture and the session recorder.
//!
//! **Architecture invariant:** drivers here are blocking and runtime-agnostic; they run on named
//! threads owned by the server. Protocol codecs are pure functions tested without hardware. This
//! crate knows nothing of HTTP, JSON wire types or async runtimes.

pub mod dynamixel;
pub mod edf;
#[cfg(feature = "lsl")]
pub mod lsl;
pub mod mocap;
pub mod motor;
pub mod openvibe;
pub mod sink;
mod worker;
