//! The simulated camera's USB descriptors: a UVC 1.1 webcam with one
//! video-control and one video-streaming interface, streaming YUYV over a
//! bulk endpoint.
//!
//! Source: *USB Device Class Definition for Video Devices* 1.1 (§3.7 video
//! control descriptors, §3.9 video streaming descriptors), the *Uncompressed
//! Payload* 1.1 (§3.1 format and frame descriptors), USB 2.0 §9.6, and the
//! Interface Association ECN. `uvcvideo` (Linux 6.1, `uvc_driver.c`) parses
//! exactly these.
//!
//! **Bulk, not isochronous.** UVC allows both, and `uvcvideo` streams over
//! either. Bulk needs no alternate settings with bandwidth tiers (one
//! interface setting), its transfers arrive in order with no per-packet
//! timing, and USB/IP carries it without isochronous packet descriptors; a
//! simulator has no bus bandwidth to reserve. Real webcams mostly stream
//! isochronously, which only changes how the payloads are cut, not what
//! they hold.

/// USB vendor id: pid.codes, the open-source vendor id.
pub const VENDOR: u16 = 0x1209;
/// USB product id: pid.codes' test product id, reserved for testing.
pub const PRODUCT: u16 = 0x0001;
/// The bulk IN endpoint that carries the video (`0x81`).
pub const VIDEO_ENDPOINT: u8 = 0x81;
/// Its largest packet (high speed).
pub const MAX_PACKET: u16 = 512;
/// The camera terminal's entity id.
pub const CAMERA_TERMINAL: u8 = 1;
/// The processing unit's entity id.
pub const PROCESSING_UNIT: u8 = 2;
/// The output (streaming) terminal's entity id.
pub const OUTPUT_TERMINAL: u8 = 3;
/// The video-control interface number.
pub const VC_INTERFACE: u8 = 0;
/// The video-streaming interface number.
pub const VS_INTERFACE: u8 = 1;
/// The device clock (`dwClockFrequency`), Hz.
pub const CLOCK_HZ: u32 = 48_000_000;

/// The frame sizes offered, in frame-descriptor order (index 1 first).
pub const FRAME_SIZES: [(u16, u16); 3] = [(320, 240), (640, 480), (1280, 720)];
/// The frame intervals offered for every size, 100 ns units: 30, 15, 10
/// and 5 frames per second.
pub const FRAME_INTERVALS: [u32; 4] = [333_333, 666_666, 1_000_000, 2_000_000];

/// String descriptor indices.
const I_MANUFACTURER: u8 = 1;
const I_PRODUCT: u8 = 2;
const I_SERIAL: u8 = 3;

fn le16(v: u16) -> [u8; 2] {
    v.to_le_bytes()
}

fn le32(v: u32) -> [u8; 4] {
    v.to_le_bytes()
}

/// The 18-byte device descriptor (USB 2.0 §9.6.1): miscellaneous class with
/// an interface association, as UVC requires for a composite video function.
pub fn device() -> Vec<u8> {
    let mut d = vec![18, 0x01];
    d.extend(le16(0x0200)); // bcdUSB
    d.extend([0xEF, 0x02, 0x01, 64]); // misc / common / IAD, ep0 64 bytes
    d.extend(le16(VENDOR));
    d.extend(le16(PRODUCT));
    d.extend(le16(0x0100)); // bcdDevice
    d.extend([I_MANUFACTURER, I_PRODUCT, I_SERIAL, 1]);
    d
}

/// `bLength` of a descriptor body, checked.
fn sized(mut body: Vec<u8>) -> Vec<u8> {
    body[0] = u8::try_from(body.len()).expect("descriptor under 256 bytes");
    body
}

/// The class-specific video-control descriptors: header, camera terminal,
/// processing unit, output terminal.
fn video_control() -> Vec<u8> {
    // Camera terminal (UVC 1.1 §3.7.2.3): auto-exposure mode (D1),
    // auto-exposure priority (D2), exposure time absolute (D3).
    let mut ct = vec![0, 0x24, 0x02, CAMERA_TERMINAL];
    ct.extend(le16(0x0201)); // ITT_CAMERA
    ct.extend([0, 0]); // bAssocTerminal, iTerminal
    ct.extend([0; 6]); // focal lengths: none
    ct.extend([3, 0x0E, 0x00, 0x00]);
    // Processing unit (§3.7.2.5, 1.1 layout with bmVideoStandards):
    // brightness (D0), white balance temperature (D6), gain (D9), power line
    // frequency (D10), white balance temperature auto (D12).
    let mut pu = vec![0, 0x24, 0x05, PROCESSING_UNIT, CAMERA_TERMINAL];
    pu.extend(le16(0)); // wMaxMultiplier
    pu.extend([2, 0x41, 0x16, 0, 0]); // bControlSize, bmControls, iProcessing, bmVideoStandards
    let mut ot = vec![0, 0x24, 0x03, OUTPUT_TERMINAL];
    ot.extend(le16(0x0101)); // TT_STREAMING
    ot.extend([0, PROCESSING_UNIT, 0]);
    let (ct, pu, ot) = (sized(ct), sized(pu), sized(ot));
    let total = 13 + ct.len() + pu.len() + ot.len();
    let mut h = vec![13, 0x24, 0x01];
    h.extend(le16(0x0110)); // bcdUVC 1.1
    h.extend(le16(total as u16));
    h.extend(le32(CLOCK_HZ));
    h.extend([1, VS_INTERFACE]);
    [h, ct, pu, ot].concat()
}

/// Bytes of one YUYV frame.
pub fn frame_bytes(width: u16, height: u16) -> u32 {
    u32::from(width) * u32::from(height) * 2
}

/// The class-specific video-streaming descriptors: input header, the YUY2
/// format, its frames, colour matching.
fn video_streaming() -> Vec<u8> {
    let mut format = vec![27, 0x24, 0x04, 1, FRAME_SIZES.len() as u8];
    // GUID YUY2: 32595559-0000-0010-8000-00AA00389B71.
    format.extend(b"YUY2");
    format.extend([0x00, 0x00, 0x10, 0x00, 0x80, 0x00, 0x00, 0xAA, 0x00, 0x38, 0x9B, 0x71]);
    format.extend([16, 1, 0, 0, 0, 0]); // bpp, default frame 1, aspect, interlace, copy protect
    let mut frames = Vec::new();
    for (i, &(w, h)) in FRAME_SIZES.iter().enumerate() {
        let size = frame_bytes(w, h);
        let fastest = 1e7 / f64::from(FRAME_INTERVALS[0]);
        let slowest = 1e7 / f64::from(FRAME_INTERVALS[FRAME_INTERVALS.len() - 1]);
        let mut f = vec![0, 0x24, 0x05, i as u8 + 1, 0];
        f.extend(le16(w));
        f.extend(le16(h));
        f.extend(le32((f64::from(size) * 8.0 * slowest) as u32)); // dwMinBitRate
        f.extend(le32((f64::from(size) * 8.0 * fastest) as u32)); // dwMaxBitRate
        f.extend(le32(size));
        f.extend(le32(FRAME_INTERVALS[0]));
        f.push(FRAME_INTERVALS.len() as u8);
        for iv in FRAME_INTERVALS {
            f.extend(le32(iv));
        }
        frames.push(sized(f));
    }
    // sRGB primaries and transfer, BT.601 (SMPTE 170M) matrix: what
    // `camera::convert` decodes.
    let colour = vec![6, 0x24, 0x0D, 1, 1, 4];
    let body: Vec<u8> = [format, frames.concat(), colour].concat();
    let mut h = vec![14, 0x24, 0x01, 1];
    h.extend(le16((14 + body.len()) as u16));
    h.extend([VIDEO_ENDPOINT, 0, OUTPUT_TERMINAL, 0, 0, 0, 1, 0]);
    [h, body].concat()
}

/// The whole configuration descriptor set (`GET_DESCRIPTOR(CONFIGURATION)`).
pub fn configuration() -> Vec<u8> {
    let iad = vec![8, 0x0B, VC_INTERFACE, 2, 0x0E, 0x03, 0x00, I_PRODUCT];
    let vc_if = vec![9, 0x04, VC_INTERFACE, 0, 0, 0x0E, 0x01, 0x00, I_PRODUCT];
    let vs_if = vec![9, 0x04, VS_INTERFACE, 0, 1, 0x0E, 0x02, 0x00, 0];
    let mut ep = vec![7, 0x05, VIDEO_ENDPOINT, 0x02];
    ep.extend(le16(MAX_PACKET));
    ep.push(0);
    let body = [iad, vc_if, video_control(), vs_if, video_streaming(), ep].concat();
    let mut c = vec![9, 0x02];
    c.extend(le16((9 + body.len()) as u16));
    c.extend([2, 1, 0, 0x80, 250]); // 2 interfaces, value 1, bus powered, 500 mA
    [c, body].concat()
}

/// String descriptor `index` (0: the language list, US English), `serial`
/// being the camera's serial number.
pub fn string(index: u8, serial: &str) -> Option<Vec<u8>> {
    let text = match index {
        0 => return Some(vec![4, 0x03, 0x09, 0x04]),
        I_MANUFACTURER => "lightprobe",
        I_PRODUCT => "lightprobe sim-uvc",
        I_SERIAL => serial,
        _ => return None,
    };
    let mut d = vec![0, 0x03];
    for unit in text.encode_utf16().take(126) {
        d.extend(unit.to_le_bytes());
    }
    Some(sized(d))
}

#[cfg(test)]
mod tests {
    use super::*;

    /// Walks a descriptor set: every `bLength` lands on the next descriptor
    /// and the set ends exactly at its end.
    fn walk(set: &[u8]) -> Vec<(u8, u8)> {
        let mut at = 0;
        let mut out = Vec::new();
        while at < set.len() {
            let len = set[at] as usize;
            assert!(len >= 2 && at + len <= set.len(), "descriptor at {at} has length {len}");
            out.push((set[at + 1], if set[at + 1] == 0x24 { set[at + 2] } else { 0 }));
            at += len;
        }
        out
    }

    #[test]
    fn the_configuration_is_well_formed_and_its_totals_add_up() {
        let c = configuration();
        assert_eq!(u16::from_le_bytes([c[2], c[3]]) as usize, c.len(), "wTotalLength");
        let kinds = walk(&c);
        // config, IAD, VC interface, VC header, CT, PU, OT, VS interface,
        // input header, format, 3 frames, colour matching, endpoint.
        let expected = [
            (2, 0),
            (0x0B, 0),
            (4, 0),
            (0x24, 1),
            (0x24, 2),
            (0x24, 5),
            (0x24, 3),
            (4, 0),
            (0x24, 1),
            (0x24, 4),
            (0x24, 5),
            (0x24, 5),
            (0x24, 5),
            (0x24, 0x0D),
            (5, 0),
        ];
        assert_eq!(kinds, expected);
        // The VC header's wTotalLength spans header..OT.
        let vc = c.iter().position(|_| true).map(|_| 9 + 8 + 9).unwrap();
        let vc_total = u16::from_le_bytes([c[vc + 5], c[vc + 6]]) as usize;
        assert_eq!(vc_total, 13 + 18 + 12 + 9);
        // The VS input header's wTotalLength spans header..colour matching.
        let vs = vc + vc_total + 9;
        let vs_total = u16::from_le_bytes([c[vs + 4], c[vs + 5]]) as usize;
        assert_eq!(
            vs + vs_total + 7,
            c.len(),
            "only the endpoint follows the VS descriptors"
        );
    }

    #[test]
    fn the_device_descriptor_and_strings() {
        let d = device();
        assert_eq!((d.len(), d[0], d[1]), (18, 18, 1));
        assert_eq!(u16::from_le_bytes([d[8], d[9]]), VENDOR);
        let s = string(3, "sim-1").unwrap();
        assert_eq!(s[0] as usize, s.len());
        let text: Vec<u16> = s[2..].chunks(2).map(|c| u16::from_le_bytes([c[0], c[1]])).collect();
        assert_eq!(String::from_utf16(&text).unwrap(), "sim-1");
        assert!(string(9, "x").is_none());
    }
}
