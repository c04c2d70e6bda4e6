//! HDR: camera response recovery and the radiance merge.
//!
//! In: an exposure stack (frames with their effective exposures: time × gain
//! × ND transmission) and optionally a known response. Out: a [`Response`]
//! (g(z) = ln X per code) and a [`RadianceMap`] with per-pixel variance,
//! frame counts and bound flags.
//!
//! Sources: Debevec & Malik, "Recovering High Dynamic Range Radiance Maps
//! from Photographs", SIGGRAPH 1997 (response recovery); Robertson, Borman &
//! Stevenson, "Estimation-theoretic approach to dynamic range enhancement
//! using multiple exposures", JEI 2003 (iterative recovery); Granados et al.,
//! "Optimal HDR reconstruction with linear digital cameras", CVPR 2010, and
//! Hasinoff, Durand & Freeman, "Noise-optimal capture for high dynamic range
//! photography", CVPR 2010 (variance-optimal merge weights).

pub mod choose;
pub mod debevec;
pub mod debias;
pub mod merge;
pub mod merge_tiled;
pub mod noise;
pub mod pipeline;
pub mod prior;
pub mod response;
pub mod robertson;
pub mod samples;
pub mod spline;
pub mod stack;

pub use response::Response;

/// The radiance maps' unit. Each channel's curve is pinned at g(z_mid) = 0
/// and the merge scales exposures by z_mid, so the middle code reads as z_mid
/// DN: linearised camera DN per second of effective exposure (time × gain ×
/// ND transmission). Relative, not photometric: an absolute unit needs a
/// reference of known luminance in the scene.
pub const UNITS: &str = "camera DN per second at gain 1 (linearised; g(z_mid) = ln z_mid)";
