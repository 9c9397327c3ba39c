//! The softbci console: drivers that run the [`softbci_core`] Engine live (real-time timers,
//! sockets, devices) or offline (virtual clock), the REST + WebSocket API, the embedded web front
//! end, and the command line.
//!
//! **Architecture invariant:** this is the only crate that knows async, HTTP and JSON. Browser JSON
//! types live only in [`wire`]; core types are never serialized to the browser directly.

pub mod config;
pub mod eeg_input;
pub mod emulate;
pub mod evaluate;
pub mod experiment;
pub mod export;
pub mod http;
pub mod journal;
pub mod live;
pub mod metrics;
pub mod outlets;
pub mod realtime;
pub mod record;
pub mod replay;
pub mod report;
pub mod sources;
pub mod startup;
pub mod study;
#[cfg(test)]
mod test_kit;
pub mod token;
pub mod training;
pub mod wire;
