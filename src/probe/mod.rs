//! The light probe: from a merged radiance map of a mirror ball to a
//! world-frame environment map.
//!
//! - [`ball`]: finding the ball's circle (from the config, or a sub-pixel
//!   fit on the rim);
//! - [`unwrap`]: unwrapping the ball into a lat-long map (orthographic or
//!   perspective-correct), with Jacobian-sized filtering, a reliability map
//!   and the blind spot masked and filled;
//! - [`mapper`]: the ball's inverse mapping (direction → ball pixel);
//! - [`placement`]: the ball's centre from its circle, and the probe in a
//!   marker's frame;
//! - [`reflectance`]: measuring the ball's reflectance from a source (or the
//!   background) seen both directly and in the ball;
//! - [`views`]: merging views taken from different directions (two shots
//!   90° apart fill the blind spot and remove the camera).

pub mod ball;
pub mod mapper;
pub mod placement;
pub mod reflectance;
pub mod unwrap;
pub mod views;
