//! The USB watch and job recovery against the simulated bus.

use std::cell::Cell;

use super::*;
use crate::camera::sim::usb::{SimUsb, SimUsbBus, SIM_USB_ID};

const POLL: Duration = Duration::from_millis(10);

fn watch() -> (Arc<SimUsb>, Arc<DeviceWatch>, Arc<Mutex<Vec<Value>>>) {
    let usb = Arc::new(SimUsb::default());
    let events = Arc::new(Mutex::new(Vec::new()));
    let sink = events.clone();
    let publish: Publish = Arc::new(move |v| sink.lock().unwrap().push(v));
    let w = DeviceWatch::start(Arc::new(SimUsbBus(usb.clone())), SIM_USB_ID, POLL, publish);
    (usb, w, events)
}

fn states(events: &Mutex<Vec<Value>>, event: &str, key: &str) -> Vec<String> {
    let events = events.lock().unwrap();
    let hits = events.iter().filter(|e| e["event"] == event);
    hits.map(|e| e[key].as_str().unwrap_or_default().to_string()).collect()
}

/// A recovery for job `job` on watch `w`, waiting up to `wait`.
fn recovery<'a>(
    w: &'a DeviceWatch,
    wait: Duration,
    cancel: &'a AtomicBool,
    job: &'a str,
    publish: &'a dyn Fn(Value),
) -> Recovery<'a> {
    Recovery {
        watch: Some(w),
        wait,
        node: None,
        cancel,
        job,
        publish,
    }
}

fn disconnected() -> Error {
    Error::Camera(CameraError::Disconnected {
        camera: "sim".into(),
        detail: "gone".into(),
    })
}

#[test]
fn an_unplug_and_replug_are_events_and_counted() {
    let (usb, w, events) = watch();
    assert!(w.present().is_some());
    usb.unplug(Some(Duration::from_millis(80)));
    let never = AtomicBool::new(false);
    assert!(w.wait_for(Duration::from_secs(2), &never, |s| s.removals == 1));
    assert!(w.present().is_none());
    assert_eq!(w.status()["present"], false);
    assert!(w.wait_for(Duration::from_secs(2), &never, |s| s.arrivals == 2));
    assert_eq!(states(&events, "device", "state"), ["removed", "arrived"]);
    let st = w.status();
    assert_eq!(
        (st["present"].as_bool(), st["usb"].as_str()),
        (Some(true), Some("1209:0001"))
    );
    // The replugged device has a new address, as a real one does.
    assert!(st["device"].as_str().unwrap().contains("address 3"), "{st}");
}

/// A job whose first attempt unplugs the camera (back 100 ms later) and
/// fails with `error`: retried once the camera is back, with these events.
fn unplugged_job(error: fn() -> Error) {
    let (usb, w, events) = watch();
    let never = AtomicBool::new(false);
    let publish = |v: Value| events.lock().unwrap().push(v);
    let r = recovery(&w, Duration::from_secs(5), &never, "job-1", &publish);
    let tries = Cell::new(0);
    let out = run_recovering(&r, || {
        tries.set(tries.get() + 1);
        if tries.get() == 1 {
            usb.unplug(Some(Duration::from_millis(100)));
            return Err(error());
        }
        // The retry runs only once the camera is back.
        usb.check_open("sim").map_err(Error::from)?;
        Ok(tries.get())
    });
    assert_eq!(out.unwrap(), 2);
    assert_eq!(states(&events, "job", "status"), ["retrying"]);
    assert_eq!(states(&events, "device", "state"), ["removed", "arrived"]);
}

#[test]
fn a_job_that_loses_the_camera_is_retried_once_it_is_back() {
    unplugged_job(disconnected);
}

#[test]
fn a_device_error_as_the_camera_leaves_the_bus_is_an_unplug() {
    unplugged_job(|| {
        Error::Camera(CameraError::Device {
            camera: "sim".into(),
            context: "capture".into(),
            source: std::io::Error::from_raw_os_error(22),
        })
    });
}

#[test]
fn a_disconnect_without_leaving_the_bus_is_not_retried() {
    let (_usb, w, _) = watch();
    let never = AtomicBool::new(false);
    let r = recovery(&w, Duration::from_secs(5), &never, "job-1", &|_| {});
    let tries = Cell::new(0);
    let out: Result<(), _> = run_recovering(&r, || {
        tries.set(tries.get() + 1);
        Err(disconnected())
    });
    assert!(matches!(out, Err(Error::Camera(CameraError::Disconnected { .. }))));
    assert_eq!(tries.get(), 1);
}

#[test]
fn a_hung_camera_is_reset_and_the_job_retried() {
    let (usb, w, events) = watch();
    let never = AtomicBool::new(false);
    let publish = |v: Value| events.lock().unwrap().push(v);
    let r = recovery(&w, Duration::from_secs(5), &never, "job-2", &publish);
    let faults = crate::camera::sim::params::FaultParams {
        hang_after_frames: Some(0),
        hang_timeout_ms: 5,
        ..Default::default()
    };
    let tries = Cell::new(0);
    let out = run_recovering(&r, || {
        tries.set(tries.get() + 1);
        usb.before_frame(&faults, 0, "sim").map_err(Error::from)
    });
    out.unwrap();
    assert_eq!((tries.get(), usb.resets()), (2, 1));
    let device = states(&events, "device", "state");
    assert_eq!(device.first().map(String::as_str), Some("reset"), "{device:?}");
    assert_eq!(w.status()["resets"], 1);
}

#[test]
fn a_camera_that_stays_away_fails_the_job_naming_the_wait() {
    let (usb, w, events) = watch();
    usb.unplug(None);
    let never = AtomicBool::new(false);
    assert!(w.wait_for(Duration::from_secs(2), &never, |s| s.present.is_none()));
    let publish = |v: Value| events.lock().unwrap().push(v);
    let r = recovery(&w, Duration::from_millis(100), &never, "job-3", &publish);
    let tries = Cell::new(0);
    let e = run_recovering(&r, || {
        tries.set(tries.get() + 1);
        Ok(())
    })
    .unwrap_err()
    .to_string();
    assert_eq!(tries.get(), 0, "the job never ran");
    assert!(e.contains("reconnect_wait_s") && e.contains("plug it back in"), "{e}");
    assert_eq!(states(&events, "job", "status"), ["waiting"]);
    // A cancel ends the wait at once.
    let cancel = AtomicBool::new(true);
    let r = Recovery {
        cancel: &cancel,
        wait: Duration::from_secs(60),
        ..r
    };
    let t = Instant::now();
    assert!(matches!(run_recovering(&r, || Ok(())), Err(Error::Cancelled)));
    assert!(t.elapsed() < Duration::from_secs(5));
}
