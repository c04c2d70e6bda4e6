//! The light probe: from a merged radiance map of a mirror ball to a
//! world-frame environment map.
//!
//! - [`ball`]: finding the ball's circle (from the config, or a sub-pixel
//!   fit on the rim);
//! - [`unwrap`]: unwrapping the ball into a lat-long map (orthographic or
//!   perspective-correct), with Jacobian-sized filtering, a reliability map
//!   and the blind spot masked and filled.

pub mod ball;
pub mod unwrap;
