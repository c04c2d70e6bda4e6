//! Illumination from an environment map: spherical-harmonic irradiance of
//! any order, an exact brute-force reference, glossy prefiltering, the
//! dominant lights, and the choice of the cheapest model within an error
//! budget.
//!
//! In: a lat-long radiance map (world frame; the crate's conventions). Out:
//! SH coefficients of the radiance (`sh.json`), the diffuse map E(n)/π
//! (`diffuse*.exr`), glossy maps (`glossy_s<EXP>*.exr`) and the lights
//! (`lights.json`).
//!
//! - [`sh`]: real orthonormal SH with +Y as the polar axis, projection and
//!   irradiance through Â_l (Ramamoorthi & Hanrahan 2001);
//! - [`reference`]: brute-force irradiance, the yardstick of the tests;
//! - [`lights`]: median cut (`lights/median_cut.rs`) and dominant-light
//!   extraction and subtraction (`lights/dominant.rs`);
//! - [`budget`]: the number of lights and the SH order (or direct
//!   filtering) that meet an irradiance error budget;
//! - [`glossy`]: Phong-lobe prefiltered radiance;
//! - [`formats`], [`formats_disc`]: cube, dual-paraboloid, angular and
//!   sphere maps and the conversions between them;
//! - [`outputs`]: one map written in every format.
//!
//! Every kernel here that sums over or samples at a lat-long map's texels
//! (the SH projection, the brute-force references, the glossy reference,
//! the lights, the budget's grids of normals) does so through the one walk
//! of [`crate::envmap::Texels`]: each texel's (i, j), centre direction,
//! exact solid angle and value, in a fixed order, serially or in parallel
//! over rows with the rows reduced top to bottom.

pub mod accuracy;
pub mod budget;
pub mod formats;
pub mod formats_disc;
pub mod glossy;
pub mod lights;
pub mod outputs;
pub mod reference;
pub mod sh;
