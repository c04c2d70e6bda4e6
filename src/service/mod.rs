//! The daemon (issue 7, in progress): `lightprobe serve`.
//!
//! - [`proto`]: the NDJSON request format and its parser;
//! - [`server`]: the socket, the connections and the capture worker;
//! - [`captures`]: `list` and `get`;
//! - [`journal`]: crash recovery of the captures folder.

pub mod captures;
pub mod journal;
pub mod proto;
pub mod server;

#[cfg(test)]
#[path = "fuzz_tests.rs"]
mod fuzz_tests;
