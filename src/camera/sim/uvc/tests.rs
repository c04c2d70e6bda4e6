//! The server against a host played by the test over a socket pair: the
//! requests `uvcvideo` makes, in its order, checked byte by byte.

use std::io::Read;
use std::os::unix::net::UnixStream;
use std::time::Duration;

use super::*;
use crate::envmap::ProceduralSky;

/// A `USBIP_CMD_SUBMIT`.
fn submit(seqnum: u32, dir_in: bool, ep: u32, length: u32, setup: [u8; 8], data: &[u8]) -> Vec<u8> {
    let words = [1, seqnum, 1, u32::from(dir_in), ep, 0, length, 0, 0, 0];
    let mut b: Vec<u8> = words.iter().flat_map(|w: &u32| w.to_be_bytes()).collect();
    b.extend(setup);
    b.extend(data);
    b
}

fn unlink(seqnum: u32, victim: u32) -> Vec<u8> {
    let words = [2, seqnum, 1, 0, 0, victim, 0, 0, 0, 0, 0, 0];
    words.iter().flat_map(|w: &u32| w.to_be_bytes()).collect()
}

/// (command, seqnum, status, data) of one reply; an IN transfer's carries
/// its data (an OUT one only counts what was taken).
fn reply_to(host: &mut UnixStream, dir_in: bool) -> (u32, u32, i32, Vec<u8>) {
    let mut h = [0u8; 48];
    host.read_exact(&mut h).expect("a reply header");
    let w = |i: usize| u32::from_be_bytes([h[i], h[i + 1], h[i + 2], h[i + 3]]);
    let (cmd, seq, status) = (w(0), w(4), w(20) as i32);
    let mut data = vec![
        0u8;
        if cmd == usbip::RET_SUBMIT && dir_in {
            w(24) as usize
        } else {
            0
        }
    ];
    host.read_exact(&mut data).expect("reply data");
    (cmd, seq, status, data)
}

struct Host {
    sock: UnixStream,
    seq: u32,
}

impl Host {
    /// A control transfer; (status, data).
    fn control(&mut self, setup: [u8; 8], data: &[u8]) -> (i32, Vec<u8>) {
        self.seq += 1;
        let dir_in = setup[0] & 0x80 != 0;
        let len = u32::from(u16::from_le_bytes([setup[6], setup[7]]));
        use std::io::Write;
        self.sock
            .write_all(&submit(self.seq, dir_in, 0, len, setup, data))
            .unwrap();
        let (cmd, seq, status, data) = reply_to(&mut self.sock, dir_in);
        assert_eq!((cmd, seq), (usbip::RET_SUBMIT, self.seq));
        (status, data)
    }

    /// A class request to `entity` on interface `iface`.
    fn class(&mut self, request: u8, iface: u8, entity: u8, selector: u8, data: &[u8], len: u16) -> (i32, Vec<u8>) {
        let kind = if request & 0x80 != 0 { 0xA1 } else { 0x21 };
        let len = if request & 0x80 != 0 { len } else { data.len() as u16 };
        let [l0, l1] = len.to_le_bytes();
        self.control([kind, request, 0, selector, iface, entity, l0, l1], data)
    }

    fn bulk(&mut self) -> u32 {
        use std::io::Write;
        self.seq += 1;
        self.sock
            .write_all(&submit(self.seq, true, 1, probe::MAX_PAYLOAD, [0; 8], &[]))
            .unwrap();
        self.seq
    }
}

fn small_scene() -> SimUvcOptions {
    let sim = SimParams {
        width: 640,
        height: 480,
        lens: crate::camera::sim::params::LensParams {
            fx: 550.0,
            fy: 550.0,
            ..Default::default()
        },
        antialias: 1,
        ..SimParams::default()
    };
    SimUvcOptions {
        sim,
        env: Environment::Procedural(ProceduralSky::default()),
        marker_texture: None,
        serial: "sim-test".into(),
        record: None,
        hang_after_frames: None,
        detach_after_frames: None,
    }
}

#[test]
fn enumerates_takes_controls_and_streams_yuyv_frames_with_toggling_fid() {
    let dir = tempfile::tempdir().unwrap();
    let record = dir.path().join("record.jsonl");
    let uvc = SimUvc::start(SimUvcOptions {
        record: Some(record.clone()),
        ..small_scene()
    })
    .unwrap();
    let (ours, theirs) = UnixStream::pair().unwrap();
    theirs.set_read_timeout(Some(Duration::from_secs(30))).unwrap();
    let _conn = uvc.connect(ours).unwrap();
    let mut host = Host { sock: theirs, seq: 0 };

    // Enumeration.
    let (st, dev) = host.control([0x80, 6, 0, 1, 0, 0, 64, 0], &[]);
    assert_eq!((st, dev.len(), dev[8], dev[9]), (0, 18, 0x09, 0x12));
    let (_, head) = host.control([0x80, 6, 0, 2, 0, 0, 9, 0], &[]);
    let total = u16::from_le_bytes([head[2], head[3]]);
    let (_, config) = host.control([0x80, 6, 0, 2, 0, 0, total as u8, (total >> 8) as u8], &[]);
    assert_eq!(config, descriptors::configuration());
    let (_, serial) = host.control([0x80, 6, 3, 3, 0x09, 0x04, 255, 0], &[]);
    assert_eq!(serial.len(), 2 + 2 * "sim-test".len());
    assert_eq!(
        host.control([0x80, 6, 0, 0x0F, 0, 0, 5, 0], &[]).0,
        usbip::EPIPE,
        "no BOS"
    );
    assert_eq!(host.control([0x00, 9, 1, 0, 0, 0, 0, 0], &[]).0, 0);

    // Controls: exposure is refused in the automatic mode, then taken.
    let ct = descriptors::CAMERA_TERMINAL;
    let exposure = |units: u32| units.to_le_bytes();
    assert_eq!(
        host.class(controls::SET_CUR, 0, ct, 0x04, &exposure(50), 0).0,
        usbip::EPIPE
    );
    assert_eq!(
        host.class(controls::GET_CUR, 0, 0, 0x02, &[], 1).1,
        vec![0x02],
        "wrong state"
    );
    assert_eq!(host.class(controls::SET_CUR, 0, ct, 0x02, &[1], 0).0, 0, "manual mode");
    assert_eq!(
        host.class(controls::SET_CUR, 0, ct, 0x04, &exposure(5000), 0).0,
        usbip::EPIPE
    );
    assert_eq!(
        host.class(controls::GET_CUR, 0, 0, 0x02, &[], 1).1,
        vec![0x04],
        "out of range"
    );
    assert_eq!(host.class(controls::SET_CUR, 0, ct, 0x04, &exposure(100), 0).0, 0);
    assert_eq!(
        host.class(controls::GET_CUR, 0, 0, 0x02, &[], 1).1,
        vec![0],
        "cleared by a success"
    );
    assert_eq!(
        host.class(controls::GET_CUR, 0, ct, 0x04, &[], 4).1,
        exposure(100).to_vec()
    );
    assert_eq!(
        host.class(controls::GET_MAX, 0, ct, 0x04, &[], 4).1,
        exposure(2047).to_vec()
    );

    // Probe and commit 320×240 at 30 fps.
    let ask = probe::Probe::default().encode(26);
    assert_eq!(host.class(controls::SET_CUR, 1, 0, 1, &ask, 0).0, 0);
    let (_, got) = host.class(controls::GET_CUR, 1, 0, 1, &[], 26);
    assert_eq!(u32::from_le_bytes([got[18], got[19], got[20], got[21]]), 320 * 240 * 2);
    assert_eq!(host.class(controls::SET_CUR, 1, 0, 2, &got, 0).0, 0);

    // Stream: five URBs in flight, as uvcvideo keeps them.
    let mut pending: Vec<u32> = (0..5).map(|_| host.bulk()).collect();
    let mut frames: Vec<(u8, Vec<u8>)> = Vec::new();
    let mut current = Vec::new();
    while frames.len() < 2 {
        let (cmd, seq, status, data) = reply_to(&mut host.sock, true);
        assert_eq!((cmd, status), (usbip::RET_SUBMIT, 0));
        let at = pending.iter().position(|&s| s == seq).expect("a reply to a queued URB");
        pending.remove(at);
        assert!(data.len() <= probe::MAX_PAYLOAD as usize && data.len() >= 2);
        assert_eq!(data[0], 2, "bHeaderLength");
        assert_eq!(data[1] & 0x80, 0x80, "EOH");
        current.extend_from_slice(&data[2..]);
        if data[1] & 0x02 != 0 {
            frames.push((data[1] & 1, std::mem::take(&mut current)));
        }
        pending.push(host.bulk());
    }
    for (_, f) in &frames {
        assert_eq!(f.len(), 320 * 240 * 2, "one whole YUYV frame");
    }
    assert_ne!(frames[0].0, frames[1].0, "FID toggles between frames");
    let rgb = crate::camera::convert::yuyv_to_rgb("t", &frames[1].1, 320, 240, 640).unwrap();
    let (lo, hi) = (rgb.iter().min().unwrap(), rgb.iter().max().unwrap());
    assert!(hi - lo > 50, "an image, not a flat field: {lo}..={hi}");

    // Stream off: the host cancels the queued URBs, then clears the halt.
    let victim = *pending.last().unwrap();
    host.seq += 1;
    let unlink_seq = host.seq;
    std::io::Write::write_all(&mut host.sock, &unlink(unlink_seq, victim)).unwrap();
    // Payloads already on the way may come first.
    loop {
        let (cmd, seq, status, _) = reply_to(&mut host.sock, true);
        if cmd == usbip::RET_UNLINK {
            assert_eq!((seq, status), (unlink_seq, usbip::ECONNRESET));
            break;
        }
        assert_ne!(seq, victim, "a cancelled URB is never answered");
    }
    assert_eq!(host.control([0x02, 1, 0, 0, 0x81, 0, 0, 0], &[]).0, 0);

    // The record: the exposure each sent frame really had.
    let text = std::fs::read_to_string(&record).unwrap();
    let frames: Vec<serde_json::Value> = text
        .lines()
        .map(|l| serde_json::from_str::<serde_json::Value>(l).unwrap())
        .filter(|v| v["event"] == "frame" && v["complete"] == true)
        .collect();
    assert!(frames.len() >= 2, "{text}");
    assert_eq!(frames[0]["seq"], 0);
    assert_eq!(
        frames[0]["exposure_us"], 10_000,
        "the stream starts with the control's value"
    );
    assert!(text.contains("\"event\":\"commit\"") && text.contains("\"event\":\"stream_off\""));
}
