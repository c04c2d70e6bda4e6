//! The daemon and the rig's hardware: the shutter port opened once per
//! daemon life (not per job), an ND filter fitted by hand as a job that
//! waits for `confirm`, and `ctl capture` leaving `bracket.auto` to the
//! daemon's config unless told.

use std::process::Command;

use serde_json::{json, Value};

use crate::service::{subscribed, Client, Daemon};

/// The simulated DSLR on a directly wired (RTS/DTR) shutter cable: every
/// opening of its port closes the shutter contact once (the open glitch).
/// Three frames of one exposure a job, timed by the body (exactly, unlike a
/// bulb hold): one exposure is no radiance map, so a job is its shots and
/// little else.
const DIRECT_WIRED: &str = "[sim]\nprofile = \"dslr\"\n[shutter]\nwiring = \"rts-dtr\"\n\
                            [dslr]\nmode = \"body\"\n[bracket]\nstops = [\"1/2\"]\nframes_per_stop = 3\n";

/// `lightprobe ctl --socket <the daemon's> args…`: success, stdout lines, stderr.
fn ctl(d: &Daemon, args: &[&str]) -> (bool, Vec<String>, String) {
    let o = Command::new(env!("CARGO_BIN_EXE_lightprobe"))
        .args(["ctl", "--socket"])
        .arg(d.socket())
        .args(args)
        .output()
        .unwrap();
    let lines = String::from_utf8_lossy(&o.stdout).lines().map(str::to_string).collect();
    (
        o.status.success(),
        lines,
        String::from_utf8_lossy(&o.stderr).into_owned(),
    )
}

fn status_shutter(c: &mut Client) -> Value {
    let s = c.send(json!({"cmd": "status"}));
    s["shutter"].clone()
}

#[test]
fn ten_jobs_on_a_direct_wired_shutter_fire_exactly_the_planned_exposures() {
    let dir = tempfile::tempdir().unwrap();
    let d = Daemon::start(dir.path(), DIRECT_WIRED);
    let (mut events, mut c) = subscribed(&d);
    for _ in 0..10 {
        let a = c.send(json!({"cmd": "capture"}));
        let last = events.until_done(a["job"].as_str().unwrap()).pop().unwrap();
        assert_eq!(last["status"], "done", "{last}");
    }
    let list = c.send(json!({"cmd": "list"}));
    let caps = list["captures"].as_array().unwrap();
    assert_eq!(caps.len(), 10, "{list}");
    assert!(
        caps.iter().all(|c| c["status"] == "complete" && c["frames"] == 3),
        "{list}"
    );
    // The port was opened once, at start-up: one glitch shot for the
    // daemon's life, before any camera was armed; every other shot the
    // body took was a planned exposure.
    let s = status_shutter(&mut c);
    assert_eq!(s["port"], "sim-shutter", "{s}");
    assert_eq!(s["open"], true, "{s}");
    assert_eq!(s["opens"], 1, "the port is opened once per daemon life: {s}");
    assert_eq!(s["shots"], 30, "{s}");
    assert_eq!(
        s["device_shots"], 31,
        "the body's shots: 30 planned and the one open glitch at start-up, no more: {s}"
    );
}

/// Events until the job's final one, answering each ND wait with
/// `answer(job, event)`.
fn until_done_confirming(events: &mut Client, job: &str, mut answer: impl FnMut(&Value)) -> Vec<Value> {
    let mut seen = Vec::new();
    loop {
        let e = events.next();
        if e["event"] == "job" && e["id"] == job && e["status"] == "waiting" && e.get("nd_od").is_some() {
            answer(&e);
        }
        let last = e["event"] == "job"
            && e["id"] == job
            && ["done", "failed", "cancelled"].contains(&e["status"].as_str().unwrap_or(""));
        seen.push(e);
        if last {
            return seen;
        }
    }
}

#[test]
fn an_nd_filter_fitted_by_hand_is_a_waiting_job_that_confirm_resumes() {
    let dir = tempfile::tempdir().unwrap();
    let d = Daemon::start(
        dir.path(),
        "[sim]\nprofile = \"dslr\"\n[filter]\nkind = \"prompt\"\n[dslr]\nmode = \"bulb\"\n\
         [bracket]\nstops = [\"1/2\"]\nnd_stops = [{ exposure = \"1/2\", od = 3.0 }]\n",
    );
    let (mut events, mut c) = subscribed(&d);
    // Nothing waits: a clear error for an unknown job.
    let r = c.send(json!({"cmd": "confirm", "id": "job-9"}));
    assert_eq!(r["ok"], false, "{r}");
    assert!(r["error"].as_str().unwrap().contains("no such job"), "{r}");
    let a = c.send(json!({"cmd": "capture"}));
    let job = a["job"].as_str().unwrap().to_string();
    let mut asked = Vec::new();
    let mut via_ctl = true;
    let seen = until_done_confirming(&mut events, &job, |e| {
        asked.push((e["nd_od"].as_f64().unwrap(), e["reason"].as_str().unwrap().to_string()));
        // While it waits, `status` says for what.
        let s = c.send(json!({"cmd": "status"}));
        assert_eq!(s["running"]["id"], job.as_str(), "{s}");
        assert_eq!(s["running"]["nd_od"], e["nd_od"], "{s}");
        // Confirmed once through `ctl`, once on the socket.
        if via_ctl {
            let (ok, out, err) = ctl(&d, &["confirm", &job]);
            assert!(ok && out[0].contains("\"confirmed\""), "{out:?} {err}");
        } else {
            let r = c.send(json!({"cmd": "confirm", "id": job}));
            assert_eq!(r["confirmed"], job.as_str(), "{r}");
        }
        via_ctl = !via_ctl;
    });
    let last = seen.last().unwrap();
    assert_eq!(last["status"], "done", "{seen:?}");
    // The bracket runs darkest first: ND 3.0 for its stop, then off for
    // the others, each named in its event.
    let ods: Vec<f64> = asked.iter().map(|a| a.0).collect();
    assert_eq!(ods, [3.0, 0.0], "{asked:?}");
    assert!(asked[0].1.contains("fit ND 3.0"), "{asked:?}");
    assert!(asked[1].1.contains("remove the ND filter"), "{asked:?}");
    // Each confirm resumed the job.
    let resumed = seen.iter().filter(|e| e["status"] == "started").count();
    assert_eq!(resumed, 3, "started, then once per confirm: {seen:?}");
    // The capture holds the ND stop, shot through the simulated filter.
    let name = last["capture"].as_str().unwrap();
    let m = c.send(json!({"cmd": "get", "id": name}));
    let frames = m["manifest"]["frames"].as_array().unwrap();
    let nd: Vec<&Value> = frames.iter().filter(|f| f["nd_od"] == 3.0).collect();
    assert_eq!(nd.len(), 1, "{frames:?}");
    assert!((nd[0]["nd_transmission"].as_f64().unwrap() - 1e-3).abs() < 1e-12);
    // A job that is not waiting: a clear error, through `ctl` too.
    let r = c.send(json!({"cmd": "confirm", "id": job}));
    assert_eq!(r["ok"], false, "{r}");
    let (ok, out, _) = ctl(&d, &["confirm", "job-77"]);
    assert!(!ok && out[0].contains("no such job"), "{out:?}");

    // The next job, a plain stop only: the filter is known to be off, so
    // nothing is asked and nothing waits.
    let b = c.send(json!({"cmd": "capture", "stops": ["1/2"]}));
    let job = b["job"].as_str().unwrap().to_string();
    let seen = until_done_confirming(&mut events, &job, |e| panic!("asked: {e}"));
    assert_eq!(seen.last().unwrap()["status"], "done", "{seen:?}");
    // Then ND 3.0 again; a cancel while it waits ends the job cleanly.
    let b = c.send(json!({"cmd": "capture"}));
    let job = b["job"].as_str().unwrap().to_string();
    let seen = until_done_confirming(&mut events, &job, |e| {
        assert_eq!(e["nd_od"], 3.0, "{e}");
        let r = c.send(json!({"cmd": "cancel", "id": job}));
        assert_eq!(r["cancelled"], job.as_str(), "{r}");
    });
    let last = seen.last().unwrap();
    assert_eq!(last["status"], "cancelled", "{seen:?}");
    let s = c.send(json!({"cmd": "status"}));
    assert_eq!(s["state"], "idle", "{s}");
    let r = c.send(json!({"cmd": "confirm", "id": job}));
    assert_eq!(r["ok"], false, "{r}");
    let left = crate::service::names(&d);
    assert!(left.iter().all(|n| !n.starts_with(".staging-")), "{left:?}");
    assert_eq!(left.iter().filter(|n| n.ends_with(".failed")).count(), 1, "{left:?}");
}

#[test]
fn ctl_capture_leaves_auto_to_the_config_unless_told() {
    let dir = tempfile::tempdir().unwrap();
    // One stop at most: the plan is the point, not the radiance map.
    let d = Daemon::start(
        dir.path(),
        "[bracket]\nauto = true\n[bracket.auto_limits]\nmax_stops = 1\n",
    );
    let decisions = |args: &[&str]| -> Vec<String> {
        let (ok, out, err) = ctl(&d, args);
        assert!(ok, "{out:?} {err}");
        let done: Value = serde_json::from_str(out.last().unwrap()).unwrap();
        let name = done["capture"].as_str().unwrap_or_else(|| panic!("{out:?}"));
        let (ok, got, _) = ctl(&d, &["get", name]);
        assert!(ok);
        let m: Value = serde_json::from_str(&got[0]).unwrap();
        let d = m["manifest"]["plan"]["decisions"].as_array().unwrap();
        d.iter().map(|s| s.as_str().unwrap().to_string()).collect()
    };
    let metered = |d: &[String]| d.iter().any(|s| s.starts_with("metered"));
    let config = decisions(&["capture", "--wait"]);
    assert!(metered(&config), "bracket.auto = true: {config:?}");
    let no = decisions(&["capture", "--no-auto", "--stops", "1/30", "--wait"]);
    assert!(!metered(&no) && no[0].starts_with("fixed plan"), "{no:?}");
    let yes = decisions(&["capture", "--auto", "--wait"]);
    assert!(metered(&yes), "{yes:?}");
}
