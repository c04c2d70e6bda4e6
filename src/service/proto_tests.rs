//! The wire ([`super::proto`]): which refusals can echo `req`, and the
//! daemon's lines byte for byte as it wrote them before its protocol had
//! types (the `json!` literals it used, whose keys come out sorted).

use serde_json::json;

use super::proto::{line, parse_call, reply_line, Refusal};
use crate::api::{
    Answer, DaemonState, DaemonStatus, Event, JobEvent, JobStatus, Progress, Reply, Req, Request, Running,
};

fn refused(line: &str) -> Refusal {
    parse_call(line.as_bytes(), 4096).expect_err(line)
}

#[test]
fn req_is_read_before_anything_that_can_fail_after_it() {
    let call = parse_call(br#"{"cmd":"get","id":"capture-1","req":"x"}"#, 4096).unwrap();
    assert_eq!(call.req, Some(Req::from("x")));
    assert_eq!(call.request, Request::Get { id: "capture-1".into() });
    let call = parse_call(br#"{"req":41,"cmd":"capture","stops":["1/30"]}"#, 4096).unwrap();
    assert_eq!(call.req, Some(Req::from(41u64)));
    // Refusals that had a readable req echo it.
    for (l, why) in [
        (r#"{"cmd":"fly","req":1}"#, "unknown command"),
        (r#"{"req":1}"#, "no \"cmd\""),
        (r#"{"cmd":7,"req":1}"#, "must be a string"),
        (r#"{"cmd":"capture","iso":100,"req":1}"#, "unknown field `iso`"),
        (r#"{"cmd":"capture","stops":["fast"],"req":1}"#, "stops[0]"),
        (
            r#"{"cmd":"calibrate","board":"chessboard:9x6:0.025","views":1,"req":1}"#,
            "4 to 200",
        ),
        (r#"{"cmd":"get","req":1}"#, "missing field `id`"),
    ] {
        let r = refused(l);
        assert_eq!(r.req, Some(Req::from(1u64)), "{l}");
        assert!(r.message.contains(why), "{l}: {}", r.message);
    }
    // Those that had none cannot.
    for (l, why) in [
        ("{not json", "malformed JSON"),
        ("[1,2]", "JSON object"),
        (r#""req""#, "JSON object"),
        (r#"{"cmd":"status","req":true}"#, "\"req\" must be a string or a number"),
        (r#"{"cmd":"status","req":[1]}"#, "\"req\" must be a string or a number"),
        (r#"{"cmd":"fly"}"#, "unknown command"),
    ] {
        let r = refused(l);
        assert_eq!(r.req, None, "{l}");
        assert!(r.message.contains(why), "{l}: {}", r.message);
    }
    let over = format!(r#"{{"cmd":"status","req":1,"pad":"{}"}}"#, "x".repeat(5000));
    assert_eq!(refused(&over).req, None, "over the limit: unread");
    // The error reply carries it.
    let v: serde_json::Value =
        serde_json::from_str(&reply_line(&refused(r#"{"cmd":"fly","req":"q"}"#).reply())).unwrap();
    assert_eq!((v["ok"].as_bool(), v["req"].as_str()), (Some(false), Some("q")), "{v}");
}

#[test]
fn replies_are_written_byte_for_byte_as_before() {
    let cases = [
        (
            Reply::to(
                None,
                Answer::Queued {
                    job: "job-1".into(),
                    ahead: 0,
                },
            ),
            json!({"ok": true, "job": "job-1", "ahead": 0}),
        ),
        (
            Reply::to(None, Answer::error("nope")),
            json!({"ok": false, "error": "nope"}),
        ),
        (
            Reply::to(None, Answer::Subscribed { subscribed: true }),
            json!({"ok": true, "subscribed": true}),
        ),
        (
            Reply::to(
                None,
                Answer::Cancelled {
                    cancelled: "job-2".into(),
                },
            ),
            json!({"ok": true, "cancelled": "job-2"}),
        ),
        (
            Reply::to(
                None,
                Answer::Get {
                    capture: "c".into(),
                    manifest: json!({"status": "complete", "b": [1, 2]}),
                    files: vec!["manifest.json".into()],
                },
            ),
            json!({"ok": true, "capture": "c", "manifest": {"status": "complete", "b": [1, 2]}, "files": ["manifest.json"]}),
        ),
        (
            Reply::to(
                None,
                Answer::List {
                    captures: crate::api::tests::sample_captures(),
                },
            ),
            json!({"ok": true, "captures": [
                {"id": "capture-1", "status": "complete", "created_utc": "2026-12-13T08:11:58Z", "frames": 5, "error": null, "label": "hall"},
                {"id": "capture-2.failed", "status": "failed", "error": "interrupted"},
            ]}),
        ),
        (
            Reply::to(
                None,
                Answer::Status(Box::new(DaemonStatus {
                    state: DaemonState::Capturing,
                    running: Some(Running {
                        id: "job-1".into(),
                        progress: Some(Event::Progress {
                            id: "job-1".into(),
                            progress: Progress::Stop {
                                stop: 0,
                                stops: 3,
                                label: "1/200 s".into(),
                            },
                        }),
                        nd_od: None,
                        waiting: None,
                    }),
                    processing: vec![],
                    queued: vec!["job-2".into()],
                    done: 0,
                    failed: 0,
                    camera: None,
                    shutter: None,
                    disk: None,
                    controls: None,
                    subscribers: 0,
                    uptime_s: 0.25,
                    version: "0.1.0".into(),
                })),
            ),
            json!({
                "ok": true, "state": "capturing",
                "running": {"id": "job-1", "progress":
                    {"event": "progress", "id": "job-1", "stop": 0, "stops": 3, "label": "1/200 s"}},
                "processing": [], "queued": ["job-2"], "done": 0, "failed": 0, "camera": null,
                "subscribers": 0, "uptime_s": 0.25, "version": "0.1.0",
            }),
        ),
    ];
    for (reply, old) in cases {
        assert_eq!(reply_line(&reply), old.to_string());
    }
    // With a req: the one new key, in its sorted place.
    let r = Reply::to(
        Some(Req::from("a1")),
        Answer::Queued {
            job: "job-1".into(),
            ahead: 0,
        },
    );
    assert_eq!(reply_line(&r), r#"{"ahead":0,"job":"job-1","ok":true,"req":"a1"}"#);
}

#[test]
fn events_are_written_byte_for_byte_as_before() {
    let job = |status| JobEvent::new("job-1", status);
    let dir = std::path::PathBuf::from("/caps/capture-1");
    let cases = [
        (
            Event::Job(job(JobStatus::Queued)),
            json!({"event": "job", "id": "job-1", "status": "queued"}),
        ),
        (
            Event::Job(JobEvent {
                capture: Some("capture-1".into()),
                ..job(JobStatus::Processing)
            }),
            json!({"event": "job", "id": "job-1", "status": "processing", "capture": "capture-1"}),
        ),
        (
            Event::Job(JobEvent {
                error: Some("disconnected".into()),
                ..job(JobStatus::Failed)
            }),
            json!({"event": "job", "id": "job-1", "status": "failed", "error": "disconnected"}),
        ),
        (
            Event::Job(JobEvent {
                reason: Some("camera not on the USB bus".into()),
                ..job(JobStatus::Waiting)
            }),
            json!({"event": "job", "id": "job-1", "status": "waiting", "reason": "camera not on the USB bus"}),
        ),
        (
            Event::Progress {
                id: "job-3".into(),
                progress: Progress::Views {
                    views: 2,
                    of: 8,
                    coverage: None,
                },
            },
            json!({"event": "progress", "id": "job-3", "views": 2, "of": 8}),
        ),
        (
            Event::Illumination {
                capture: "capture-1".into(),
                dir: dir.clone(),
                position_m: [0.0, 1.5, -2.0],
                diffuse: dir.join("diffuse.exr"),
            },
            json!({
                "event": "illumination", "capture": "capture-1", "dir": dir,
                "position_m": [0.0, 1.5, -2.0], "diffuse": dir.join("diffuse.exr"),
            }),
        ),
        (
            Event::Device {
                device: "camera".into(),
                state: crate::api::DeviceState::Arrived,
                usb: "1209:0001 (bus 1 address 4)".into(),
            },
            json!({"event": "device", "device": "camera", "state": "arrived", "usb": "1209:0001 (bus 1 address 4)"}),
        ),
        (Event::Stopping, json!({"event": "stopping"})),
    ];
    for (event, old) in cases {
        assert_eq!(line(&event).unwrap(), old.to_string());
    }
}

#[test]
fn aim_and_a_labelled_capture_parse_and_bad_labels_and_positions_are_refused() {
    use super::proto::parse;
    use crate::api::Request;
    assert_eq!(parse(br#"{"cmd":"aim"}"#, 4096), Ok(Request::Aim));
    assert_eq!(
        parse(br#"{"cmd":"capture","label":"hall","position_m":[1,0,-2.5]}"#, 4096),
        Ok(Request::Capture {
            auto: None,
            stops: None,
            label: Some("hall".into()),
            position_m: Some([1.0, 0.0, -2.5]),
        })
    );
    let long = format!(r#"{{"cmd":"capture","label":"{}"}}"#, "x".repeat(201));
    for (line, why) in [
        (long.as_str(), "200 characters"),
        (r#"{"cmd":"capture","label":"a\nb"}"#, "control characters"),
        (r#"{"cmd":"capture","position_m":[1,2]}"#, "length 3"),
        (r#"{"cmd":"capture","position_m":[1,2,1e300]}"#, "finite"),
    ] {
        let e = parse(line.as_bytes(), 4096).unwrap_err();
        assert!(e.contains(why), "{line}: {e}");
    }
}
