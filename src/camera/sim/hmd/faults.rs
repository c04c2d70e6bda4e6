//! Injected faults of the simulated HMD's video (`[sim.faults]` of an HMD
//! profile): a test hook for the live loop's stale frames, applied by
//! whoever builds its source (`SimHmdSource::with_stall`, `with_disconnect`).

use serde::{Deserialize, Serialize};

use crate::error::ConfigError;

/// Frames of the simulated video that never come, or whose slots report the
/// camera gone. None by default.
#[derive(Clone, Debug, Default, PartialEq, Eq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct SimFaults {
    /// `[first, end)`: these frames never come (a hung camera); the stream
    /// resumes with frame `end`.
    pub stall: Option<[u64; 2]>,
    /// `[first, end)`: in these frames' slots the camera is disconnected.
    pub disconnect: Option<[u64; 2]>,
}

impl SimFaults {
    /// Checks the ranges; errors name the key under `sim.faults.`.
    pub fn validate(&self) -> Result<(), ConfigError> {
        for (key, r) in [("stall", self.stall), ("disconnect", self.disconnect)] {
            if let Some([a, b]) = r {
                if a >= b || b > 1 << 40 {
                    return Err(ConfigError::invalid(
                        format!("sim.faults.{key}"),
                        format!("[{a}, {b}] must be [first, end) frames with first < end"),
                    ));
                }
            }
        }
        Ok(())
    }

    /// The stalled frames as a range.
    pub fn stall_range(&self) -> Option<std::ops::Range<u64>> {
        self.stall.map(|[a, b]| a..b)
    }

    /// The disconnected slots as a range.
    pub fn disconnect_range(&self) -> Option<std::ops::Range<u64>> {
        self.disconnect.map(|[a, b]| a..b)
    }
}
