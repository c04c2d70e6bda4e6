//! Opening real hardware (V4L2 webcam, DSLR + serial shutter) from a config.
use crate::capture::OpenedCamera;
use crate::config::Config;
use crate::error::{ConfigError, Error};

/// Opens the V4L2 or DSLR backend the config names.
pub fn open_hardware(cfg: &Config) -> Result<OpenedCamera, Error> {
    Err(ConfigError::invalid(
        "camera.backend",
        format!("{:?} is being wired", cfg.camera.backend),
    )
    .into())
}
