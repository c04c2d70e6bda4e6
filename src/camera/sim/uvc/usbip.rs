//! The USB/IP wire protocol, the part a device server speaks once the
//! kernel's `vhci-hcd` has been handed the socket: `USBIP_CMD_SUBMIT` and
//! `USBIP_CMD_UNLINK` in, `USBIP_RET_SUBMIT` and `USBIP_RET_UNLINK` out.
//!
//! Source: Linux `Documentation/usb/usbip_protocol.rst` (6.1). Every header
//! is 48 bytes, its 32-bit fields big-endian (network order); the 8-byte
//! setup packet and the transfer data travel as they are on the bus. The
//! `OP_REQ_IMPORT` handshake is not spoken here: it happens between two
//! userspace programs before the attach, and `sim-uvc` is both of them.
//! Isochronous transfers are never used by the simulated camera (it streams
//! over bulk), so their packet descriptors are read past, not decoded.

use std::io::{self, Read, Write};

/// `USBIP_CMD_SUBMIT`.
pub const CMD_SUBMIT: u32 = 0x0001;
/// `USBIP_CMD_UNLINK`.
pub const CMD_UNLINK: u32 = 0x0002;
/// `USBIP_RET_SUBMIT`.
pub const RET_SUBMIT: u32 = 0x0003;
/// `USBIP_RET_UNLINK`.
pub const RET_UNLINK: u32 = 0x0004;
/// `-EPIPE`: the status of a stalled transfer (a refused control request).
pub const EPIPE: i32 = -32;
/// `-ECONNRESET`: an URB unlinked before it completed.
pub const ECONNRESET: i32 = -104;
/// `-ESHUTDOWN`: the device is going away.
pub const ESHUTDOWN: i32 = -108;

/// Largest transfer the server accepts (uvcvideo's bulk URBs are 32 × 512
/// bytes; control transfers are at most 64 KiB).
const MAX_TRANSFER: u32 = 1 << 20;

/// A request from the host controller.
#[derive(Clone, Debug, PartialEq, Eq)]
pub enum Command {
    /// An URB to complete.
    Submit(Submit),
    /// Cancel the URB `victim`.
    Unlink {
        /// This request's own sequence number.
        seqnum: u32,
        /// The URB to cancel.
        victim: u32,
    },
}

/// One `USBIP_CMD_SUBMIT`.
#[derive(Clone, Debug, PartialEq, Eq)]
pub struct Submit {
    /// Sequence number, echoed in the reply.
    pub seqnum: u32,
    /// The device id the attach gave.
    pub devid: u32,
    /// Device to host.
    pub dir_in: bool,
    /// Endpoint number (no direction bit).
    pub ep: u32,
    /// URB transfer flags.
    pub flags: u32,
    /// Buffer length: what an IN transfer may return, what an OUT one carries.
    pub length: u32,
    /// The setup packet (control transfers).
    pub setup: [u8; 8],
    /// The data of an OUT transfer.
    pub data: Vec<u8>,
}

fn be(b: &[u8], at: usize) -> u32 {
    u32::from_be_bytes([b[at], b[at + 1], b[at + 2], b[at + 3]])
}

fn bad(detail: String) -> io::Error {
    io::Error::new(io::ErrorKind::InvalidData, detail)
}

/// Reads one command. `Ok(None)` at a clean end of stream (the host closed
/// the socket between commands).
pub fn read_command(r: &mut impl Read) -> io::Result<Option<Command>> {
    let mut h = [0u8; 48];
    // A clean end is EOF before the first byte of a header.
    let mut got = 0;
    while got < h.len() {
        match r.read(&mut h[got..]) {
            Ok(0) if got == 0 => return Ok(None),
            Ok(0) => {
                return Err(bad(format!(
                    "the host closed the socket inside a header ({got} of 48 bytes)"
                )))
            }
            Ok(n) => got += n,
            Err(e) if e.kind() == io::ErrorKind::Interrupted => {}
            Err(e) => return Err(e),
        }
    }
    let (command, seqnum, devid, dir, ep) = (be(&h, 0), be(&h, 4), be(&h, 8), be(&h, 12), be(&h, 16));
    match command {
        CMD_SUBMIT => {
            let length = be(&h, 24);
            let packets = be(&h, 32);
            if length > MAX_TRANSFER {
                return Err(bad(format!(
                    "a {length}-byte transfer is larger than any this device makes"
                )));
            }
            let mut setup = [0u8; 8];
            setup.copy_from_slice(&h[40..48]);
            let dir_in = dir == 1;
            let mut data = Vec::new();
            if !dir_in {
                data = vec![0u8; length as usize];
                r.read_exact(&mut data)?;
            }
            // Isochronous packet descriptors (16 bytes each) follow; this
            // device has no isochronous endpoint, so they are skipped.
            if packets != 0 && packets != u32::MAX {
                if packets > 1024 {
                    return Err(bad(format!("{packets} isochronous packets in one URB")));
                }
                io::copy(&mut r.by_ref().take(u64::from(packets) * 16), &mut io::sink())?;
            }
            Ok(Some(Command::Submit(Submit {
                seqnum,
                devid,
                dir_in,
                ep,
                flags: be(&h, 20),
                length,
                setup,
                data,
            })))
        }
        CMD_UNLINK => Ok(Some(Command::Unlink {
            seqnum,
            victim: be(&h, 20),
        })),
        other => Err(bad(format!("unknown USB/IP command {other:#x}"))),
    }
}

/// The bytes of a `USBIP_RET_SUBMIT` for `seqnum`: its status (0, or a
/// negative errno such as [`EPIPE`]) and, for an IN transfer, the data.
pub fn ret_submit(seqnum: u32, status: i32, data: &[u8]) -> Vec<u8> {
    ret_submit_len(seqnum, status, data.len() as u32, data)
}

/// A `USBIP_RET_SUBMIT` for an OUT transfer: `actual` bytes taken, no data
/// back (the host checks the count: `uvcvideo` logs "Failed to set UVC
/// probe control : 0 (exp. 34)" for a zero).
pub fn ret_submit_out(seqnum: u32, status: i32, actual: u32) -> Vec<u8> {
    ret_submit_len(seqnum, status, actual, &[])
}

fn ret_submit_len(seqnum: u32, status: i32, actual: u32, data: &[u8]) -> Vec<u8> {
    let mut out = Vec::with_capacity(48 + data.len());
    for word in [RET_SUBMIT, seqnum, 0, 0, 0] {
        out.extend_from_slice(&word.to_be_bytes());
    }
    out.extend_from_slice(&status.to_be_bytes());
    out.extend_from_slice(&actual.to_be_bytes()); // actual_length
    out.extend_from_slice(&0u32.to_be_bytes()); // start_frame
    out.extend_from_slice(&0u32.to_be_bytes()); // number_of_packets: not isochronous
    out.extend_from_slice(&0u32.to_be_bytes()); // error_count
    out.extend_from_slice(&[0u8; 8]);
    out.extend_from_slice(data);
    out
}

/// The bytes of a `USBIP_RET_UNLINK` answering unlink request `seqnum`:
/// [`ECONNRESET`] when the URB was cancelled, 0 when it had completed.
pub fn ret_unlink(seqnum: u32, status: i32) -> Vec<u8> {
    let mut out = Vec::with_capacity(48);
    for word in [RET_UNLINK, seqnum, 0, 0, 0] {
        out.extend_from_slice(&word.to_be_bytes());
    }
    out.extend_from_slice(&status.to_be_bytes());
    out.extend_from_slice(&[0u8; 24]);
    out
}

/// Writes one reply whole (callers hold the socket's lock).
pub fn send(w: &mut impl Write, bytes: &[u8]) -> io::Result<()> {
    w.write_all(bytes)
}

#[cfg(test)]
mod tests {
    use super::*;

    fn header(words: [u32; 10], setup: [u8; 8]) -> Vec<u8> {
        let mut h: Vec<u8> = words.iter().flat_map(|w| w.to_be_bytes()).collect();
        h.extend_from_slice(&setup);
        h
    }

    /// A GET_DESCRIPTOR(device) control IN, laid out as in the protocol
    /// document's example: command, seqnum, devid, direction, ep, flags,
    /// length, start_frame, packets, interval, setup.
    #[test]
    fn a_control_in_submit_decodes() {
        let setup = [0x80, 0x06, 0x00, 0x01, 0x00, 0x00, 0x12, 0x00];
        let bytes = header([1, 7, 0x0001_0002, 1, 0, 0x200, 18, 0, 0, 0], setup);
        let Some(Command::Submit(s)) = read_command(&mut &bytes[..]).unwrap() else {
            panic!("not a submit")
        };
        assert_eq!(
            (s.seqnum, s.devid, s.dir_in, s.ep, s.length),
            (7, 0x0001_0002, true, 0, 18)
        );
        assert_eq!(s.setup, setup);
        assert!(s.data.is_empty());
    }

    #[test]
    fn an_out_submit_carries_its_data_and_iso_descriptors_are_skipped() {
        let mut bytes = header([1, 9, 1, 0, 0, 0, 4, 0, 1, 0], [0x21, 0x01, 0, 1, 0, 1, 4, 0]);
        bytes.extend_from_slice(&[1, 2, 3, 4]);
        bytes.extend_from_slice(&[0xee; 16]); // one packet descriptor
        bytes.extend(header([2, 10, 1, 0, 0, 9, 0, 0, 0, 0], [0; 8]));
        let mut r = &bytes[..];
        let Some(Command::Submit(s)) = read_command(&mut r).unwrap() else {
            panic!("not a submit")
        };
        assert_eq!((s.dir_in, s.data.clone()), (false, vec![1, 2, 3, 4]));
        assert_eq!(
            read_command(&mut r).unwrap(),
            Some(Command::Unlink { seqnum: 10, victim: 9 })
        );
        assert_eq!(read_command(&mut r).unwrap(), None, "clean end of stream");
    }

    #[test]
    fn truncated_or_unknown_input_is_an_error_not_a_panic() {
        let whole = header([1, 7, 1, 0, 0, 0, 8, 0, 0, 0], [0; 8]);
        assert!(read_command(&mut &whole[..20]).is_err(), "short header");
        assert!(read_command(&mut &whole[..]).is_err(), "OUT data missing");
        let unknown = header([0x77, 1, 1, 0, 0, 0, 0, 0, 0, 0], [0; 8]);
        assert!(read_command(&mut &unknown[..]).is_err());
        let huge = header([1, 1, 1, 1, 0, 0, u32::MAX, 0, 0, 0], [0; 8]);
        assert!(read_command(&mut &huge[..]).is_err());
    }

    #[test]
    fn replies_have_the_documented_layout() {
        let r = ret_submit(5, EPIPE, &[9, 8]);
        assert_eq!(r.len(), 50);
        assert_eq!(be(&r, 0), RET_SUBMIT);
        assert_eq!(be(&r, 4), 5);
        assert_eq!(be(&r, 20) as i32, -32);
        assert_eq!(be(&r, 24), 2, "actual_length");
        assert_eq!(&r[48..], &[9, 8]);
        let o = ret_submit_out(7, 0, 34);
        assert_eq!(
            (o.len(), be(&o, 24)),
            (48, 34),
            "an OUT reply counts what it took, carries nothing"
        );
        let u = ret_unlink(6, ECONNRESET);
        assert_eq!(
            (u.len(), be(&u, 0), be(&u, 4), be(&u, 20) as i32),
            (48, RET_UNLINK, 6, -104)
        );
    }
}
