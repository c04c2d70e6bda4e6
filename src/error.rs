//! Typed errors, grouped by what the caller can do about them.
//!
//! - [`CameraError`]: the device — reconnect, fix permissions, pick another
//!   control value.
//! - [`ConfigError`]: the operator's configuration — edit the named key.
//! - [`Error`]: everything a pipeline stage can return, wrapping the two above
//!   plus what the user can act on:
//!   - [`Error::Io`]: the disk (free space, permissions);
//!   - [`Error::BadInput`]: an input *file* that is corrupt or of the wrong
//!     kind (re-export it, pick another);
//!   - [`Error::Invalid`]: a value, option or argument the stage cannot use
//!     (change it);
//!   - [`Error::NotSupported`]: this build or this device cannot do it (use
//!     another build, backend or option);
//!   - [`Error::Gpu`]: the GPU or its driver (check the Vulkan driver);
//!   - `Error::OpenCv` (feature `opencv`): OpenCV refused, with its error
//!     kept as the source;
//!   - [`Error::Encode`]: an encoder could not write an output format;
//!   - [`Error::NotSettled`], [`Error::Cancelled`]: what happened to a job.
//!
//! Every message names the cause and, where there is one, the fix.

use std::path::PathBuf;
use std::time::Duration;

/// Errors from a camera backend.
#[derive(Debug, thiserror::Error)]
pub enum CameraError {
    /// The device went away (unplugged, USB reset, serial port lost).
    #[error("camera {camera} disconnected: {detail}; check the cable and restart the capture")]
    Disconnected {
        /// Camera id.
        camera: String,
        /// What was observed.
        detail: String,
    },
    /// No frame arrived in time.
    #[error("camera {camera} sent no frame for {waited:?}; it may be hung (unplug it, or let the daemon reset it)")]
    Timeout {
        /// Camera id.
        camera: String,
        /// How long we waited.
        waited: Duration,
    },
    /// The device has no such control.
    #[error("camera {camera} has no control {control:?} (it offers: {available})")]
    ControlMissing {
        /// Camera id.
        camera: String,
        /// The control's name.
        control: String,
        /// The controls the device does offer.
        available: String,
    },
    /// A value outside the control's range.
    #[error("{control} = {value} is outside the camera's range {min}..={max}")]
    ControlOutOfRange {
        /// The control's name.
        control: String,
        /// The value asked for.
        value: String,
        /// Minimum the device accepts.
        min: String,
        /// Maximum the device accepts.
        max: String,
    },
    /// The backend cannot do this at all.
    #[error("camera {camera} cannot {what}")]
    Unsupported {
        /// Camera id.
        camera: String,
        /// What was asked.
        what: String,
    },
    /// The driver refused an operation.
    #[error("camera {camera}: {context}: {source}")]
    Device {
        /// Camera id.
        camera: String,
        /// What we were doing.
        context: String,
        /// The OS error.
        #[source]
        source: std::io::Error,
    },
    /// The device produced data we cannot use.
    #[error("camera {camera}: {detail}")]
    BadData {
        /// Camera id.
        camera: String,
        /// What was wrong.
        detail: String,
    },
    /// A USB operation (enumeration, reset) failed.
    #[error("USB device {device}: {context}: {detail}")]
    Usb {
        /// `VID:PID` and bus/address, or the node it was looked up from.
        device: String,
        /// What was being done.
        context: String,
        /// The cause and, where there is one, the fix.
        detail: String,
    },
}

/// Errors in a configuration file or in command-line plan values.
#[derive(Debug, thiserror::Error)]
pub enum ConfigError {
    /// The file could not be read.
    #[error("cannot read config {path}: {source}")]
    Io {
        /// The file.
        path: PathBuf,
        /// The OS error.
        #[source]
        source: std::io::Error,
    },
    /// TOML syntax error, unknown key or wrong type. The message names the key.
    #[error("config {path}: {message}")]
    Syntax {
        /// The file.
        path: PathBuf,
        /// The parser's message, naming the key and line.
        message: String,
    },
    /// A value that parses but makes no sense.
    #[error("config key `{key}`: {message}")]
    Invalid {
        /// Dotted key, e.g. `sim.sensor.full_well_e`.
        key: String,
        /// Why and what to use instead.
        message: String,
    },
}

impl ConfigError {
    /// Builds an [`ConfigError::Invalid`].
    pub fn invalid(key: impl Into<String>, message: impl Into<String>) -> Self {
        ConfigError::Invalid {
            key: key.into(),
            message: message.into(),
        }
    }
}

/// Any error a lightprobe stage can return.
#[derive(Debug, thiserror::Error)]
pub enum Error {
    /// From the camera.
    #[error(transparent)]
    Camera(#[from] CameraError),
    /// From the configuration.
    #[error(transparent)]
    Config(#[from] ConfigError),
    /// An exposure never settled.
    #[error("stop {stop}: exposure did not settle: {detail}")]
    NotSettled {
        /// The stop, formatted (`1/200 s`).
        stop: String,
        /// What the check saw and what to do.
        detail: String,
    },
    /// A file or folder could not be written or read.
    #[error("{context} {path}: {source}")]
    Io {
        /// What we were doing.
        context: &'static str,
        /// The path.
        path: PathBuf,
        /// The OS error.
        #[source]
        source: std::io::Error,
    },
    /// An input file is corrupt or of the wrong kind.
    #[error("{path}: {detail}")]
    BadInput {
        /// The file.
        path: PathBuf,
        /// What is wrong with it and how to fix it.
        detail: String,
    },
    /// A value, option or argument the stage cannot use: what it is and
    /// what to use instead.
    #[error("{what}: {detail}")]
    Invalid {
        /// The option, argument or quantity (`--at`, `the probes`, `the stack`).
        what: String,
        /// What is wrong and the fix.
        detail: String,
    },
    /// This build, backend or device cannot do it.
    #[error("{what} is not supported: {fix}")]
    NotSupported {
        /// What was asked.
        what: String,
        /// What to do instead.
        fix: String,
    },
    /// The GPU or its driver failed.
    #[error("GPU: {detail} (check the Vulkan driver: Mesa's lavapipe is `apt-get install mesa-vulkan-drivers`)")]
    Gpu {
        /// What failed.
        detail: String,
    },
    /// OpenCV refused; its error is kept.
    #[cfg(feature = "opencv")]
    #[error("OpenCV {context}: {}", source.message)]
    OpenCv {
        /// What we asked OpenCV to do.
        context: String,
        /// OpenCV's error.
        #[source]
        source: opencv::Error,
    },
    /// An encoder could not write an output format.
    #[error("{format} encoder: {detail}")]
    Encode {
        /// The format (`PNG`, `JPEG`, `TOML`).
        format: &'static str,
        /// The encoder's message.
        detail: String,
    },
    /// The job was cancelled.
    #[error("cancelled")]
    Cancelled,
}

impl Error {
    /// Wraps an I/O error with its path.
    pub fn io(context: &'static str, path: impl Into<PathBuf>, source: std::io::Error) -> Self {
        Error::Io {
            context,
            path: path.into(),
            source,
        }
    }

    /// A corrupt or unsuitable input file.
    pub fn bad_input(path: impl Into<PathBuf>, detail: impl Into<String>) -> Self {
        Error::BadInput {
            path: path.into(),
            detail: detail.into(),
        }
    }

    /// A value, option or argument the stage cannot use.
    pub fn invalid(what: impl Into<String>, detail: impl Into<String>) -> Self {
        Error::Invalid {
            what: what.into(),
            detail: detail.into(),
        }
    }

    /// The GPU or its driver failed.
    pub fn gpu(detail: impl std::fmt::Display) -> Self {
        Error::Gpu {
            detail: detail.to_string(),
        }
    }

    /// An encoder failed.
    pub fn encode(format: &'static str, detail: impl std::fmt::Display) -> Self {
        Error::Encode {
            format,
            detail: detail.to_string(),
        }
    }
}

/// Shorthand.
pub type Result<T, E = Error> = std::result::Result<T, E>;
