//! The daemon: `lightprobe serve`. Its protocol's types are [`crate::api`]'s.
//!
//! - [`proto`]: the wire: request lines parsed into [`crate::api::Call`]s,
//!   replies and events written as lines;
//! - [`server`]: the daemon's shared state, its start and stop, the event
//!   feed;
//! - `connection`: the socket and one thread per client;
//! - `replies`: the answer to each request;
//! - `jobs`: the capture and processing threads;
//! - `confirm`: a job waiting for the operator (an ND filter to fit) and
//!   the `confirm` that ends the wait;
//! - [`captures`]: `list` and `get`;
//! - [`devices`]: the camera's USB watch, reconnect and hung-camera reset;
//! - [`journal`]: crash recovery of the captures folder;
//! - [`notify`]: systemd's READY, STATUS and watchdog, from the workers'
//!   liveness;
//! - [`preview`]: the live preview for aiming, a mode of the capture
//!   thread while no job has the camera;
//! - [`http`]: the HTTP API and the operator's page.

pub mod captures;
mod confirm;
mod connection;
pub mod devices;
pub mod http;
mod jobs;
pub mod journal;
pub mod notify;
pub mod preview;
pub mod proto;
mod replies;
pub mod server;

#[cfg(test)]
mod fuzz_tests;
#[cfg(test)]
mod proto_tests;
