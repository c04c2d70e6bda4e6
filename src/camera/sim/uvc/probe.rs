//! The video-streaming interface's probe and commit controls (UVC 1.1
//! §4.3.1.1): how the host and the camera agree on a format, frame size,
//! frame interval and payload size before streaming.
//!
//! The host `SET_CUR`s a proposal; the camera answers `GET_CUR` with what
//! it will do (a supported frame and interval, the frame and payload
//! sizes); `SET_CUR` on commit fixes it. The layout is the 34-byte UVC 1.1
//! one; the host may send the 26-byte UVC 1.0 prefix.

use super::descriptors::{frame_bytes, CLOCK_HZ, FRAME_INTERVALS, FRAME_SIZES, MAX_PACKET};

/// Largest payload (header included): 32 high-speed packets, the most
/// `uvcvideo` puts in one bulk URB, so each payload is one URB.
pub const MAX_PAYLOAD: u32 = 32 * MAX_PACKET as u32;

/// One negotiated streaming setting.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct Probe {
    /// `bFrameIndex`, 1-based into [`FRAME_SIZES`].
    pub frame: u8,
    /// `dwFrameInterval`, 100 ns units, one of [`FRAME_INTERVALS`].
    pub interval: u32,
}

impl Default for Probe {
    fn default() -> Self {
        Probe {
            frame: 1,
            interval: FRAME_INTERVALS[0],
        }
    }
}

impl Probe {
    /// The frame size.
    pub fn size(&self) -> (u16, u16) {
        FRAME_SIZES[usize::from(self.frame - 1)]
    }

    /// The nearest supported setting to a host's proposal (UVC lets the
    /// camera pick; an out-of-range index falls back to the first frame).
    pub fn negotiate(data: &[u8]) -> Probe {
        let frame = data.get(3).copied().unwrap_or(1);
        let frame = if (1..=FRAME_SIZES.len() as u8).contains(&frame) {
            frame
        } else {
            1
        };
        let asked = data
            .get(4..8)
            .map_or(FRAME_INTERVALS[0], |b| u32::from_le_bytes([b[0], b[1], b[2], b[3]]));
        let interval = FRAME_INTERVALS
            .iter()
            .copied()
            .min_by_key(|&iv| iv.abs_diff(asked))
            .unwrap_or(FRAME_INTERVALS[0]);
        Probe { frame, interval }
    }

    /// The control's bytes, `len` long (26 or 34).
    pub fn encode(&self, len: usize) -> Vec<u8> {
        let (w, h) = self.size();
        let mut d = Vec::with_capacity(34);
        d.extend(1u16.to_le_bytes()); // bmHint: dwFrameInterval fixed
        d.extend([1, self.frame]); // bFormatIndex, bFrameIndex
        d.extend(self.interval.to_le_bytes());
        d.extend([0u8; 8]); // key frame rate, P frame rate, quality, window
        d.extend(0u16.to_le_bytes()); // wDelay
        d.extend(frame_bytes(w, h).to_le_bytes()); // dwMaxVideoFrameSize
        d.extend(MAX_PAYLOAD.to_le_bytes()); // dwMaxPayloadTransferSize
        d.extend(CLOCK_HZ.to_le_bytes());
        d.extend([0x03, 1, 1, 1]); // bmFramingInfo (FID, EOF), versions
        d.resize(len.min(34), 0);
        d
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_proposal_gets_the_nearest_supported_setting() {
        let mut ask = Probe { frame: 2, interval: 0 }.encode(26);
        ask[4..8].copy_from_slice(&700_000u32.to_le_bytes());
        let p = Probe::negotiate(&ask);
        assert_eq!((p.frame, p.interval, p.size()), (2, 666_666, (640, 480)));
        let d = p.encode(26);
        assert_eq!(u32::from_le_bytes([d[18], d[19], d[20], d[21]]), 640 * 480 * 2);
        assert_eq!(u32::from_le_bytes([d[22], d[23], d[24], d[25]]), MAX_PAYLOAD);
        assert_eq!(p.encode(34).len(), 34);
        assert_eq!(Probe::negotiate(&[0, 0, 1, 9]).frame, 1, "bad index falls back");
        assert_eq!(Probe::negotiate(&[]), Probe::default());
    }
}
