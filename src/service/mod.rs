//! The daemon: `lightprobe serve`.
//!
//! - [`proto`]: the NDJSON request format and its parser;
//! - [`server`]: the socket, the connections and the capture worker;
//! - [`captures`]: `list` and `get`;
//! - [`devices`]: the camera's USB watch, reconnect and hung-camera reset;
//! - [`journal`]: crash recovery of the captures folder.

pub mod captures;
pub mod devices;
pub mod journal;
pub mod proto;
pub mod server;

#[cfg(test)]
#[path = "fuzz_tests.rs"]
mod fuzz_tests;
