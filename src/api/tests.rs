//! Every request, reply and event through serde and back, and the wire
//! shapes that clients rely on.

use serde_json::{json, Value};

use super::*;

fn round_trip<T>(v: &T) -> T
where
    T: serde::Serialize + serde::de::DeserializeOwned,
{
    let line = serde_json::to_string(v).unwrap();
    assert!(!line.contains('\n'), "one line: {line}");
    serde_json::from_str(&line).unwrap_or_else(|e| panic!("{e}: {line}"))
}

fn progress() -> Event {
    Event::Progress {
        id: "job-1".into(),
        progress: Progress::Stop {
            stop: 1,
            stops: 3,
            label: "1/30 s".into(),
        },
    }
}

fn camera() -> CameraStatus {
    CameraStatus {
        usb: "046d:082d".into(),
        present: true,
        device: Some("046d:082d (bus 1 address 2)".into()),
        arrivals: 1,
        removals: 0,
        resets: 0,
        error: None,
    }
}

fn shutter() -> ShutterStatus {
    ShutterStatus {
        port: "sim-shutter".into(),
        open: true,
        opens: 1,
        shots: 30,
        losses: 0,
        error: None,
        device_shots: Some(31),
    }
}

/// One of every event variant, and of every optional part.
fn every_event() -> Vec<Event> {
    let job = |status, capture: Option<&str>, error: Option<&str>, reason: Option<&str>| {
        Event::Job(JobEvent {
            capture: capture.map(Into::into),
            error: error.map(Into::into),
            reason: reason.map(Into::into),
            ..JobEvent::new("job-2", status)
        })
    };
    vec![
        job(JobStatus::Queued, None, None, None),
        job(JobStatus::Started, None, None, None),
        job(JobStatus::Waiting, None, None, Some("camera not on the USB bus")),
        job(JobStatus::Retrying, None, None, Some("the camera left the USB bus")),
        Event::Job(JobEvent {
            reason: Some("fit ND 3.0 (transmission 1e-3)".into()),
            nd_od: Some(3.0),
            ..JobEvent::new("job-2", JobStatus::Waiting)
        }),
        Event::Job(JobEvent {
            reason: Some("remove the ND filter".into()),
            nd_od: Some(0.0),
            ..JobEvent::new("job-2", JobStatus::Waiting)
        }),
        job(
            JobStatus::Processing,
            Some("capture-20261213T081158Z-sim-1"),
            None,
            None,
        ),
        job(JobStatus::Done, Some("capture-20261213T081158Z-sim-1"), None, None),
        job(JobStatus::Done, None, None, None),
        job(JobStatus::Failed, None, Some("the camera disconnected"), None),
        job(JobStatus::Cancelled, None, Some("cancelled"), None),
        job(JobStatus::Cancelled, None, None, None),
        progress(),
        Event::Progress {
            id: "job-3".into(),
            progress: Progress::Views {
                views: 4,
                of: 20,
                coverage: None,
            },
        },
        Event::Illumination {
            capture: "capture-1".into(),
            dir: "/var/lib/lightprobe/capture-1".into(),
            position_m: [0.0, 1.25, -2.5],
            diffuse: "/var/lib/lightprobe/capture-1/diffuse.exr".into(),
        },
        Event::Calibration {
            id: "job-3".into(),
            result: CalibrationResult {
                dir: "/caps/calibration-job-3".into(),
                fx: 273.8,
                fy: 273.9,
                cx: 160.2,
                cy: 119.7,
                rms_px: 0.15,
                views: 8,
            },
        },
        Event::Device {
            device: "camera".into(),
            state: DeviceState::Removed,
            usb: "046d:082d (bus 1 address 2)".into(),
        },
        Event::Device {
            device: "camera".into(),
            state: DeviceState::Arrived,
            usb: "046d:082d (bus 1 address 3)".into(),
        },
        Event::Device {
            device: "camera".into(),
            state: DeviceState::Reset,
            usb: "046d:082d (bus 1 address 3)".into(),
        },
        Event::Stopping,
    ]
}

/// One of every answer, and of every optional part.
fn every_answer() -> Vec<Answer> {
    let status = |running, camera, shutter| {
        Answer::Status(Box::new(DaemonStatus {
            state: DaemonState::Capturing,
            running,
            processing: vec!["job-1".into()],
            queued: vec!["job-3".into(), "job-4".into()],
            done: 7,
            failed: 1,
            camera,
            shutter,
            disk: Some(DiskStatus {
                free_bytes: 1_000_000_000,
                captures: 2,
                capture_bytes: Some(30_000_000),
                fit: Some(33),
            }),
            controls: Some(json!({"id": "sim-1", "width": 1280})),
            subscribers: 2,
            uptime_s: 12.5,
            version: "0.1.0".into(),
        }))
    };
    let running = |progress, nd_od: Option<f64>| {
        Some(Running {
            id: "job-2".into(),
            progress,
            nd_od,
            waiting: nd_od.map(|od| format!("fit ND {od:.1}")),
        })
    };
    vec![
        status(None, None, None),
        status(running(None, None), Some(camera()), None),
        status(
            running(Some(progress()), None),
            Some(CameraStatus {
                present: false,
                device: None,
                error: Some("libusb: no permission".into()),
                ..camera()
            }),
            None,
        ),
        status(running(Some(progress()), Some(3.0)), None, Some(shutter())),
        status(
            None,
            None,
            Some(ShutterStatus {
                open: false,
                losses: 1,
                error: Some("camera /dev/ttyUSB0 disconnected: EIO".into()),
                device_shots: None,
                ..shutter()
            }),
        ),
        Answer::Queued {
            job: "job-4".into(),
            ahead: 2,
        },
        Answer::List { captures: vec![] },
        Answer::List {
            captures: sample_captures(),
        },
        Answer::Get {
            capture: "capture-1".into(),
            manifest: json!({"status": "complete", "frames": [{"exposure_s": 0.005}]}),
            files: vec!["env.png".into(), "frames/".into(), "manifest.json".into()],
        },
        Answer::Cancelled {
            cancelled: "job-2".into(),
        },
        Answer::Confirmed {
            confirmed: "job-2".into(),
        },
        Answer::Subscribed { subscribed: true },
        Answer::error("no such job running or queued (status lists them)"),
    ]
}

fn reqs() -> Vec<Option<Req>> {
    vec![
        None,
        Some(Req::from("a1")),
        Some(Req::from("")),
        Some(Req::from(7u64)),
        Some(Req::from(-3i64)),
        Some(Req::Number(serde_json::Number::from_f64(2.5).unwrap())),
        Some(Req::from(u64::MAX)),
    ]
}

#[test]
fn every_event_survives_a_round_trip() {
    for e in every_event() {
        assert_eq!(round_trip(&e), e);
        // A subscriber may also read it as plain JSON: one object, tagged.
        let v = serde_json::to_value(&e).unwrap();
        assert!(v["event"].is_string(), "{v}");
    }
}

#[test]
fn every_reply_survives_a_round_trip_with_and_without_req() {
    for answer in every_answer() {
        for req in reqs() {
            let reply = Reply::to(req.clone(), answer.clone());
            assert_eq!(round_trip(&reply), reply);
            let v = serde_json::to_value(&reply).unwrap();
            assert_eq!(v["ok"], !matches!(answer, Answer::Error { .. }), "{v}");
            match &req {
                None => assert!(v.get("req").is_none(), "{v}"),
                Some(r) => assert_eq!(v["req"], serde_json::to_value(r).unwrap(), "{v}"),
            }
        }
    }
}

#[test]
fn every_request_survives_a_round_trip_as_a_call() {
    let requests = [
        Request::Status,
        Request::Capture {
            auto: None,
            stops: None,
            label: None,
            position_m: None,
        },
        Request::Capture {
            auto: Some(true),
            stops: Some(vec!["1/200".into(), "1/30".into()]),
            label: Some("kitchen, east wall".into()),
            position_m: Some([1.5, 0.0, -2.25]),
        },
        Request::Aim,
        Request::Calibrate {
            board: "chessboard:9x6:0.025".into(),
            views: Some(8),
        },
        Request::Calibrate {
            board: "chessboard:9x6:0.025".into(),
            views: None,
        },
        Request::List,
        Request::Get { id: "capture-1".into() },
        Request::Cancel { id: None },
        Request::Cancel {
            id: Some("job-2".into()),
        },
        Request::Subscribe,
        Request::Confirm { id: "job-2".into() },
        Request::Delete { id: "capture-1".into() },
    ];
    for request in requests {
        assert_eq!(round_trip(&request), request);
        for req in reqs() {
            let call = Call {
                req: req.clone(),
                request: request.clone(),
            };
            assert_eq!(round_trip(&call), call);
            let v = serde_json::to_value(&call).unwrap();
            assert!(v["cmd"].is_string(), "{v}");
            assert_eq!(v.get("req").is_some(), req.is_some(), "{v}");
        }
    }
}

#[test]
fn the_wire_shapes_clients_read() {
    fn v<T: serde::Serialize>(x: &T) -> Value {
        serde_json::to_value(x).unwrap()
    }
    assert_eq!(
        v(&Reply::to(
            None,
            Answer::Queued {
                job: "job-1".into(),
                ahead: 0
            }
        )),
        json!({"ok": true, "job": "job-1", "ahead": 0})
    );
    assert_eq!(
        v(&Reply::to(Some("x".into()), Answer::error("nope"))),
        json!({"ok": false, "req": "x", "error": "nope"})
    );
    assert_eq!(
        v(&Reply::to(None, Answer::Subscribed { subscribed: true })),
        json!({"ok": true, "subscribed": true})
    );
    assert_eq!(
        v(&progress()),
        json!({"event": "progress", "id": "job-1", "stop": 1, "stops": 3, "label": "1/30 s"})
    );
    assert_eq!(v(&Event::Stopping), json!({"event": "stopping"}));
    assert_eq!(
        v(&Event::Job(JobEvent {
            reason: Some("fit ND 3.0 (transmission 1e-3)".into()),
            nd_od: Some(3.0),
            ..JobEvent::new("job-4", JobStatus::Waiting)
        })),
        json!({"event": "job", "id": "job-4", "status": "waiting", "reason": "fit ND 3.0 (transmission 1e-3)", "nd_od": 3.0})
    );
    assert_eq!(
        v(&Call::from(Request::Delete { id: "capture-1".into() })),
        json!({"cmd": "delete", "id": "capture-1"})
    );
    assert_eq!(
        v(&Reply::to(
            None,
            Answer::Deleted {
                deleted: "capture-1".into()
            }
        )),
        json!({"ok": true, "deleted": "capture-1"})
    );
    assert_eq!(
        v(&Call::from(Request::Confirm { id: "job-4".into() })),
        json!({"cmd": "confirm", "id": "job-4"})
    );
    assert_eq!(
        v(&Reply::to(
            None,
            Answer::Confirmed {
                confirmed: "job-4".into()
            }
        )),
        json!({"ok": true, "confirmed": "job-4"})
    );
    assert_eq!(
        v(&Call {
            req: Some(9u64.into()),
            request: Request::Cancel { id: None }
        }),
        json!({"cmd": "cancel", "req": 9})
    );
}

#[test]
fn a_call_takes_req_as_a_string_or_a_number_and_refuses_other_unknown_fields() {
    let call: Call = serde_json::from_str(r#"{"cmd":"get","id":"c","req":"r-1"}"#).unwrap();
    assert_eq!(call.req, Some(Req::from("r-1")));
    assert_eq!(call.request, Request::Get { id: "c".into() });
    let call: Call = serde_json::from_str(r#"{"req":12,"cmd":"status"}"#).unwrap();
    assert_eq!(call.req, Some(Req::from(12u64)));
    let call: Call = serde_json::from_str(r#"{"cmd":"status","req":null}"#).unwrap();
    assert_eq!(call.req, None);
    for bad in [
        r#"{"cmd":"status","req":true}"#,
        r#"{"cmd":"status","req":{"a":1}}"#,
        r#"{"cmd":"status","req":[1]}"#,
    ] {
        let e = serde_json::from_str::<Call>(bad).unwrap_err().to_string();
        assert!(e.contains("a string or a number"), "{bad}: {e}");
    }
    for bad in [
        r#"{"cmd":"get","id":"c","iso":100}"#,
        r#"{"cmd":"capture","req":1,"iso":100}"#,
        r#"{"cmd":"cancel","id":"job-1","rid":1}"#,
    ] {
        let e = serde_json::from_str::<Call>(bad).unwrap_err().to_string();
        assert!(e.contains("unknown field"), "{bad}: {e}");
    }
    // A bare request has no `req`: there it is an unknown field.
    let e = serde_json::from_str::<Request>(r#"{"cmd":"capture","req":1}"#).unwrap_err();
    assert!(e.to_string().contains("unknown field `req`"), "{e}");
}

#[test]
fn a_reply_whose_ok_disagrees_with_its_fields_is_refused() {
    for bad in [
        json!({"ok": true, "error": "x"}),
        json!({"ok": false, "job": "job-1", "ahead": 0}),
        json!({"job": "job-1", "ahead": 0}),
        json!({"ok": true, "what": 1}),
    ] {
        assert!(serde_json::from_value::<Reply>(bad.clone()).is_err(), "{bad}");
    }
    // Fields a newer daemon adds are ignored.
    let r: Reply = serde_json::from_value(json!({"ok": true, "job": "job-1", "ahead": 0, "eta_s": 3})).unwrap();
    assert_eq!(
        r.answer,
        Answer::Queued {
            job: "job-1".into(),
            ahead: 0
        }
    );
    let e: Value = serde_json::to_value(&every_event()[0]).unwrap();
    assert!(serde_json::from_value::<Reply>(e).is_err(), "an event is no reply");
}

/// A complete and a failed capture, as `list` reports them (shared with the
/// server's wire tests).
pub(crate) fn sample_captures() -> Vec<CaptureEntry> {
    vec![
        CaptureEntry {
            id: "capture-1".into(),
            status: CaptureState::Complete,
            created_utc: Some("2026-12-13T08:11:58Z".into()),
            frames: Some(5),
            error: None,
            label: Some("hall".into()),
        },
        CaptureEntry {
            id: "capture-2.failed".into(),
            status: CaptureState::Failed,
            created_utc: None,
            frames: None,
            label: None,
            error: Some("interrupted".into()),
        },
    ]
}
