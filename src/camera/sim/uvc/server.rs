//! The device side of one USB/IP connection: the control endpoint (standard
//! requests, the UVC controls, probe and commit) and the queue of bulk IN
//! URBs the video thread ([`super::sensor`]) fills.
//!
//! Locking: [`Shared::state`] before [`Shared::out`], always. A bulk URB is
//! taken from the queue and answered under the state lock, so an unlink
//! the host sends meanwhile finds it either still queued (cancelled:
//! `-ECONNRESET`) or already answered (status 0), never in between. The
//! kernel drops the connection if it gets a reply for an URB it has given
//! back (`vhci_recv_ret_submit`: "cannot find a urb").

use std::collections::VecDeque;
use std::io::{self, Write};
use std::os::unix::net::UnixStream;
use std::sync::{Condvar, Mutex, MutexGuard};

use tracing::{debug, info, warn};

use super::controls::{self, ControlState, Outcome, RequestError};
use super::descriptors::{self, VC_INTERFACE, VIDEO_ENDPOINT, VS_INTERFACE};
use super::probe::Probe;
use super::record::Record;
use super::usbip::{self, Command, Submit};

/// A bulk IN URB waiting for video.
#[derive(Clone, Copy, Debug)]
pub(super) struct Urb {
    pub seqnum: u32,
    pub length: u32,
}

/// Everything the connection and the video thread share.
pub(super) struct State {
    /// Bumped on every attach, commit, stop and reset: the video thread
    /// abandons a frame whose stream has ended.
    pub generation: u64,
    /// The committed setting while streaming.
    pub streaming: Option<Probe>,
    /// Commits so far (the record's stream number).
    pub streams: u64,
    pub probe: Probe,
    pub controls: ControlState,
    pub urbs: VecDeque<Urb>,
    /// The last request's UVC error code (0: none).
    pub error_code: u8,
    pub configuration: u8,
    /// The camera has stopped sending frames until a USB reset.
    pub hung: bool,
    /// Set when the process is shutting down.
    pub quit: bool,
}

/// The shared state, its condition variable and the socket's write half.
pub(super) struct Shared {
    pub state: Mutex<State>,
    pub wake: Condvar,
    pub out: Mutex<Option<UnixStream>>,
    pub record: Record,
    pub serial: String,
}

impl Shared {
    pub fn new(controls: ControlState, record: Record, serial: String) -> Self {
        Shared {
            state: Mutex::new(State {
                generation: 0,
                streaming: None,
                streams: 0,
                probe: Probe::default(),
                controls,
                urbs: VecDeque::new(),
                error_code: 0,
                configuration: 0,
                hung: false,
                quit: false,
            }),
            wake: Condvar::new(),
            out: Mutex::new(None),
            record,
            serial,
        }
    }

    /// The state, even if a thread panicked holding it (its data is plain).
    pub fn lock(&self) -> MutexGuard<'_, State> {
        self.state.lock().unwrap_or_else(|p| p.into_inner())
    }

    /// Sends one reply. The caller holds the state lock (the lock order).
    pub fn send(&self, _held: &MutexGuard<'_, State>, bytes: &[u8]) -> io::Result<()> {
        let mut out = self.out.lock().unwrap_or_else(|p| p.into_inner());
        match out.as_mut() {
            Some(s) => {
                s.write_all(bytes)?;
                s.flush()
            }
            None => Err(io::Error::new(io::ErrorKind::NotConnected, "not attached")),
        }
    }

    /// Ends the stream (stream off, detach, reset): queued URBs are dropped
    /// (the host cancels them, or has gone).
    pub fn stop_stream(st: &mut State, why: &str) {
        if st.streaming.take().is_some() {
            debug!("stream stopped: {why}");
        }
        st.generation += 1;
    }

    /// Serves one connection until the host closes it. `apply` carries a
    /// control write to the simulated sensor.
    pub fn serve(&self, mut sock: UnixStream, apply: &dyn Fn(&State, &str)) -> io::Result<()> {
        loop {
            let cmd = match usbip::read_command(&mut sock)? {
                Some(c) => c,
                None => return Ok(()),
            };
            let mut st = self.lock();
            match cmd {
                Command::Unlink { seqnum, victim } => {
                    let before = st.urbs.len();
                    st.urbs.retain(|u| u.seqnum != victim);
                    let status = if st.urbs.len() < before { usbip::ECONNRESET } else { 0 };
                    self.send(&st, &usbip::ret_unlink(seqnum, status))?;
                }
                Command::Submit(s) if s.ep == 0 => {
                    let reply = self.control(&mut st, &s, apply);
                    let bytes = match reply {
                        Ok(mut data) => {
                            data.truncate(s.length as usize);
                            st.error_code = 0;
                            if s.dir_in {
                                usbip::ret_submit(s.seqnum, 0, &data)
                            } else {
                                usbip::ret_submit_out(s.seqnum, 0, s.data.len() as u32)
                            }
                        }
                        Err(code) => {
                            st.error_code = code as u8;
                            debug!(?code, setup = ?s.setup, "request refused (stall)");
                            usbip::ret_submit(s.seqnum, usbip::EPIPE, &[])
                        }
                    };
                    self.send(&st, &bytes)?;
                }
                Command::Submit(s) if s.dir_in && u32::from(VIDEO_ENDPOINT & 0x0F) == s.ep => {
                    st.urbs.push_back(Urb {
                        seqnum: s.seqnum,
                        length: s.length,
                    });
                    self.wake.notify_all();
                }
                Command::Submit(s) => {
                    warn!(
                        ep = s.ep,
                        dir_in = s.dir_in,
                        "a transfer to an endpoint this camera lacks"
                    );
                    self.send(&st, &usbip::ret_submit(s.seqnum, usbip::EPIPE, &[]))?;
                }
            }
        }
    }

    /// One control transfer on endpoint 0: the reply's data, or the UVC
    /// error code of a stall.
    fn control(&self, st: &mut State, s: &Submit, apply: &dyn Fn(&State, &str)) -> Result<Vec<u8>, RequestError> {
        let [kind, request, v_lo, v_hi, i_lo, i_hi, ..] = s.setup;
        let value = u16::from_le_bytes([v_lo, v_hi]);
        let index = u16::from_le_bytes([i_lo, i_hi]);
        match (kind, request) {
            // GET_STATUS
            (0x80..=0x82, 0x00) => Ok(vec![0, 0]),
            // CLEAR_FEATURE(ENDPOINT_HALT) on the video endpoint: how
            // uvcvideo ends a bulk stream (UVC 1.1 §2.4.3.2.2).
            (0x02, 0x01) => {
                if index == u16::from(VIDEO_ENDPOINT) && st.streaming.is_some() {
                    Shared::stop_stream(st, "endpoint halt cleared");
                    self.record.event("stream_off", serde_json::json!({}));
                    self.wake.notify_all();
                }
                Ok(vec![])
            }
            (0x00, 0x01 | 0x03) | (0x01, 0x01 | 0x03) | (0x02, 0x03) => Ok(vec![]),
            // SET_ADDRESS (vhci answers it itself; accepted anyway).
            (0x00, 0x05) => Ok(vec![]),
            // GET_DESCRIPTOR
            (0x80, 0x06) => {
                let [index, kind] = value.to_le_bytes();
                match kind {
                    1 => {
                        if st.configuration != 0 {
                            // Read again while configured: the host reset the
                            // port and is enumerating anew.
                            st.configuration = 0;
                            Shared::stop_stream(st, "USB reset");
                            if st.hung {
                                info!("USB reset: the camera sends frames again");
                            }
                            st.hung = false;
                            self.record.event("usb_reset", serde_json::json!({}));
                            self.wake.notify_all();
                        }
                        Ok(descriptors::device())
                    }
                    2 => Ok(descriptors::configuration()),
                    3 => descriptors::string(index, &self.serial).ok_or(RequestError::InvalidRequest),
                    _ => Err(RequestError::InvalidRequest),
                }
            }
            // GET_CONFIGURATION / SET_CONFIGURATION
            (0x80, 0x08) => Ok(vec![st.configuration]),
            (0x00, 0x09) => {
                st.configuration = value as u8;
                Ok(vec![])
            }
            // GET_INTERFACE / SET_INTERFACE: one setting per interface.
            (0x81, 0x0A) => Ok(vec![0]),
            (0x01, 0x0B) => {
                if value == 0 {
                    Ok(vec![])
                } else {
                    Err(RequestError::OutOfRange)
                }
            }
            // Class requests to an interface.
            (0x21 | 0xA1, _) => {
                let [interface, entity] = index.to_le_bytes();
                let selector = (value >> 8) as u8;
                match interface {
                    VC_INTERFACE if entity == 0 => match (request, selector) {
                        // VC_REQUEST_ERROR_CODE_CONTROL
                        (controls::GET_CUR, 0x02) => Ok(vec![st.error_code]),
                        (controls::GET_INFO, 0x02) => Ok(vec![0x01]),
                        _ => Err(RequestError::InvalidControl),
                    },
                    VC_INTERFACE => match st.controls.request(request, entity, selector, &s.data)? {
                        Outcome::Read(data) => Ok(data),
                        Outcome::Written { name, value } => {
                            self.record
                                .event("control", serde_json::json!({ "name": name, "value": value }));
                            apply(st, name);
                            Ok(vec![])
                        }
                    },
                    VS_INTERFACE => self.streaming_request(st, request, selector, s),
                    _ => Err(RequestError::InvalidControl),
                }
            }
            _ => Err(RequestError::InvalidRequest),
        }
    }

    /// Probe and commit (UVC 1.1 §4.3.1.1).
    fn streaming_request(
        &self,
        st: &mut State,
        request: u8,
        selector: u8,
        s: &Submit,
    ) -> Result<Vec<u8>, RequestError> {
        let len = s.length as usize;
        match (selector, request) {
            (1 | 2, controls::GET_CUR) => Ok(st.probe.encode(len)),
            (1, controls::GET_MIN | controls::GET_DEF) => Ok(Probe::default().encode(len)),
            (1, controls::GET_MAX) => Ok(Probe {
                frame: descriptors::FRAME_SIZES.len() as u8,
                interval: *descriptors::FRAME_INTERVALS.last().unwrap_or(&0),
            }
            .encode(len)),
            (1 | 2, controls::GET_INFO) => Ok(vec![0x03]),
            (1 | 2, controls::GET_LEN) => Ok(34u16.to_le_bytes().to_vec()),
            (1, controls::SET_CUR) => {
                st.probe = Probe::negotiate(&s.data);
                Ok(vec![])
            }
            (2, controls::SET_CUR) => {
                let p = Probe::negotiate(&s.data);
                st.probe = p;
                Shared::stop_stream(st, "new commit");
                st.streaming = Some(p);
                st.streams += 1;
                let (w, h) = p.size();
                info!("streaming {w}×{h} YUYV at {:.1} fps", 1e7 / f64::from(p.interval));
                self.record.event(
                    "commit",
                    serde_json::json!({ "stream": st.streams, "width": w, "height": h, "interval_100ns": p.interval }),
                );
                self.wake.notify_all();
                Ok(vec![])
            }
            _ => Err(RequestError::InvalidControl),
        }
    }
}
