//! lightprobe's integration tests: one binary (so OpenCV and wgpu link once).
//! Each test gets its own temporary folder. Real data is read from the
//! repository's own `tests/data/` (provenance in its README), nothing outside.

mod bracket;
mod calib;
#[cfg(feature = "opencv")]
mod calib_models;
mod calib_more;
mod capture;
mod cli;
mod colour;
mod common;
mod files;
mod hdr;
mod hdr_cli;
mod hdr_deep;
mod hdr_extremes;
mod hdr_memory;
mod hdr_noise;
mod hdr_outliers;
#[cfg(feature = "gpu")]
mod hmd;
mod house;
mod illum;
mod illum_budget;
mod install;
mod layering;
#[cfg(all(feature = "gpu", feature = "opencv"))]
mod live;
#[cfg(all(feature = "gpu", feature = "opencv"))]
mod live_view;
mod mesh;
mod pipeline_score;
#[cfg(feature = "gpu")]
mod place;
mod probe;
mod probe_set;
#[cfg(feature = "gpu")]
mod render;
mod service;
mod service_devices;
mod service_http;
mod service_notify;
mod service_page;
mod service_pipeline;
mod service_rig;
mod service_viewers;
#[cfg(feature = "gpu")]
mod shadows;
mod sim_physics;
mod sim_scene;
mod truth;
mod udev;
mod video;
mod webdriver;
