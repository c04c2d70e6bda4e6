//! Illumination from an environment map: spherical-harmonic irradiance of
//! any order, an exact brute-force reference, and the dominant lights.
//!
//! In: a lat-long radiance map (world frame, DESIGN.md's convention). Out:
//! SH coefficients of the radiance (`sh.json`), the diffuse map E(n)/π
//! (`diffuse.exr`) and the lights (`lights.json`).
//!
//! - [`sh`]: real orthonormal SH with +Y as the polar axis, projection and
//!   irradiance through Â_l (Ramamoorthi & Hanrahan 2001);
//! - [`reference`]: brute-force irradiance, the yardstick of the tests;
//! - [`lights`]: dominant-light extraction and subtraction.

pub mod budget;
pub mod formats;
pub mod formats_disc;
pub mod glossy;
pub mod lights;
pub mod outputs;
pub mod reference;
pub mod sh;
