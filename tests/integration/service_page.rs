//! The operator's page and what it draws on, end to end on the simulated
//! camera: the live preview's aim against the simulator's truth (scoring
//! only), the preview pausing for a capture's bracket, each stop's landed
//! event and thumbnail, the capture's label and position, and the page
//! itself in headless Chromium — aim, capture, check, status — with a
//! screenshot of each step kept in `target/tmp/page/` and no console error.

use std::path::{Path, PathBuf};
use std::time::{Duration, Instant};

use serde_json::{json, Value};

use super::service_http::{daemon_with, event_stream, request, Api};
use super::webdriver::Browser;

/// The ball's true circle in the daemon's simulated camera (scoring only).
pub(super) fn true_ball(dir: &Path) -> [f64; 3] {
    let cfg = lightprobe::config::Config::load(&dir.join("lightprobe.toml")).unwrap();
    let b = lightprobe::capture::sim_camera(&cfg).unwrap().truth().ball;
    [b.cx, b.cy, b.radius]
}

/// `GET path` with the token: (status, head, body).
fn get(api: &Api, path: &str) -> (u16, String, Vec<u8>) {
    let auth = api.bearer();
    request(api.port, "GET", path, &[("Authorization", &auth)], b"")
}

/// The aim once it has a circle and both ends measured.
fn measured_aim(api: &Api) -> Value {
    let t = Instant::now();
    loop {
        let (code, _, body) = get(api, "/api/aim");
        assert_eq!(code, 200);
        let v: Value = serde_json::from_slice(&body).unwrap();
        let aim = v["aim"].clone();
        if aim["source"] == "live" && aim["circle"].is_array() && aim["longest"].is_object() {
            return aim;
        }
        assert!(t.elapsed() < Duration::from_secs(60), "no measured aim: {aim}");
        std::thread::sleep(Duration::from_millis(200));
    }
}

#[test]
fn the_preview_finds_the_ball_pauses_for_a_capture_and_each_stop_lands_with_its_thumbnail() {
    let dir = tempfile::tempdir().unwrap();
    let (d, api) = daemon_with(dir.path(), "");
    let aim = measured_aim(&api);
    let truth = true_ball(dir.path());
    let c: Vec<f64> = serde_json::from_value(aim["circle"].clone()).unwrap();
    let off = (c[0] - truth[0]).hypot(c[1] - truth[1]);
    assert!(off < 1.0 && (c[2] - truth[2]).abs() < 1.0, "aim {c:?}, truth {truth:?}");
    assert!(aim["focus"].as_f64().unwrap() > 0.0, "{aim}");
    let (short, long) = (&aim["shortest"], &aim["longest"]);
    assert_eq!(
        (short["label"].as_str(), short["exposure_s"].as_f64()),
        (Some("1/200 s"), Some(0.005))
    );
    assert!(long["label"].as_str().unwrap().starts_with("2 s"), "{long}");
    // Longer exposures clip more of the ball.
    assert!(long["clipped"].as_f64() > short["clipped"].as_f64(), "{aim}");
    let (code, head, jpeg) = get(&api, "/api/aim.jpg");
    assert!(
        code == 200 && head.contains("image/jpeg") && jpeg.starts_with(&[0xFF, 0xD8]),
        "{head}"
    );

    // A capture takes the camera: the aim pauses; each stop lands.
    let events = event_stream(&api);
    let (_, reply) = api.call(json!({
        "cmd": "capture", "stops": ["1/200", "1/30", "1/2"],
        "label": "hall, east wall", "position_m": [1.25, 0.0, -2.5],
    }));
    let job = reply["job"].as_str().expect("queued").to_string();
    let mut landed = Vec::new();
    let mut paused = false;
    let capture = loop {
        let e = events.recv_timeout(Duration::from_secs(120)).expect("the job's events");
        if e["event"] == "progress" && e["landed"] == true {
            let hist: Vec<u64> = serde_json::from_value(e["histogram"].clone()).unwrap();
            assert_eq!(hist.len(), 64);
            assert_eq!(hist.iter().sum::<u64>(), 320 * 240 * 3, "every sample counted once");
            let stop = e["stop"].as_u64().unwrap();
            let (code, _, thumb) = get(&api, &format!("/api/jobs/{job}/stops/{stop}.jpg"));
            assert!(
                code == 200 && thumb.starts_with(&[0xFF, 0xD8]),
                "stop {stop}'s thumbnail"
            );
            let (_, _, body) = get(&api, "/api/aim");
            let v: Value = serde_json::from_slice(&body).unwrap();
            paused |= v["aim"]["source"] == "paused";
            landed.push((stop, e["clipped"].as_f64().unwrap(), e["attempts"].as_u64().unwrap()));
        }
        if e["event"] == "job" && e["id"] == job.as_str() {
            assert_ne!(e["status"], "failed", "{e}");
            if e["status"] == "done" {
                break e["capture"].as_str().unwrap().to_string();
            }
        }
    };
    assert!(paused, "the preview pauses while the bracket runs");
    assert_eq!(landed.iter().map(|l| l.0).collect::<Vec<_>>(), [0, 1, 2], "{landed:?}");
    assert!(landed.iter().all(|l| l.2 >= 1));
    // The landed figures are the manifest's.
    let (_, got) = api.call(json!({"cmd": "get", "id": capture}));
    let m = &got["manifest"];
    for (stop, clipped, _) in &landed {
        let f = m["frames"]
            .as_array()
            .unwrap()
            .iter()
            .find(|f| f["stop"] == *stop && f["stack_index"] == 0)
            .unwrap();
        assert_eq!(f["clipped_fraction"].as_f64(), Some(*clipped), "stop {stop}");
    }
    assert_eq!(m["label"], "hall, east wall");
    assert_eq!(m["probe"]["position_m"], json!([1.25, 0.0, -2.5]));
    assert_eq!(m["probe"]["position_source"], "operator");
    let files: Vec<String> = serde_json::from_value(got["files"].clone()).unwrap();
    for f in ["env.png", "response.png", "manifest.json", "radiance.exr", "frames/"] {
        assert!(files.iter().any(|x| x == f), "{f} in {files:?}");
    }
    let (_, list) = api.call(json!({"cmd": "list"}));
    assert_eq!(list["captures"][0]["label"], "hall, east wall");
    // After the capture the preview is live again.
    let again = measured_aim(&api);
    assert!(again["seq"].as_u64() > aim["seq"].as_u64());
    drop(d);
}

/// Where the page test's screenshots go.
fn artifacts() -> PathBuf {
    let dir = Path::new(env!("CARGO_TARGET_TMPDIR")).join("page");
    std::fs::create_dir_all(&dir).unwrap();
    dir
}

/// The console's errors (level SEVERE) since the last look.
fn console_errors(b: &mut Browser) -> Vec<String> {
    b.console()
        .iter()
        .filter(|e| e["level"] == "SEVERE")
        .map(|e| e["message"].as_str().unwrap_or_default().to_string())
        .collect()
}

/// Logs the browser in with the daemon's token through its login form.
pub(super) fn log_in(b: &mut Browser, api: &Api) {
    let base = format!("http://127.0.0.1:{}", api.port);
    b.goto(&format!("{base}/login"));
    b.type_into("input[name=token]", &api.token);
    b.click("form button");
    b.wait_for(
        "the page after logging in",
        "return location.pathname === '/' && document.getElementById('tab-aim') !== null",
        Duration::from_secs(30),
    );
}

#[test]
fn the_page_in_chromium_aims_captures_and_checks_with_no_console_error() {
    let dir = tempfile::tempdir().unwrap();
    let (d, api) = daemon_with(dir.path(), "");
    let shots = artifacts();
    let mut b = Browser::start();
    // Before logging in, the page says so instead of failing.
    b.goto(&format!("http://127.0.0.1:{}/", api.port));
    b.wait_for(
        "a log-in link",
        "return [...document.querySelectorAll('a')].some(a => a.getAttribute('href') === '/login' && a.offsetParent !== null)",
        Duration::from_secs(30),
    );
    b.screenshot(&shots.join("0-logged-out.png"));
    log_in(&mut b, &api);

    // Aim: the live preview with the ball's circle, where the truth has it.
    b.click("#tab-aim");
    let circle = b.wait_for(
        "the ball's circle over the live preview",
        "const c = document.getElementById('aim-circle'); const i = document.getElementById('aim-img');
         if (!c || !i || !i.complete || i.naturalWidth === 0) return null;
         const r = parseFloat(c.getAttribute('r'));
         if (!(r > 0) || getComputedStyle(c).display === 'none' || c.getAttribute('visibility') === 'hidden') return null;
         return [parseFloat(c.getAttribute('cx')), parseFloat(c.getAttribute('cy')), r];",
        Duration::from_secs(60),
    );
    let c: Vec<f64> = serde_json::from_value(circle).unwrap();
    let truth = true_ball(dir.path());
    assert!(
        (c[0] - truth[0]).hypot(c[1] - truth[1]) < 1.5 && (c[2] - truth[2]).abs() < 1.5,
        "the page's circle {c:?}, truth {truth:?}"
    );
    b.wait_for(
        "the clip at the shortest stop",
        "return document.getElementById('aim-clip-short').textContent.includes('1/200')",
        Duration::from_secs(60),
    );
    let radius = b.eval("return document.getElementById('aim-radius').textContent", json!([]));
    assert!(radius.as_str().unwrap().contains("px"), "{radius}");
    b.screenshot(&shots.join("1-aim.png"));

    // Capture: start one with a label; every stop lands; done.
    b.click("#tab-capture");
    b.type_into("#capture-label", "browser test");
    b.eval(
        "const m = document.getElementById('capture-mode'); m.value = 'custom'; m.dispatchEvent(new Event('change'));",
        json!([]),
    );
    b.type_into("#capture-stops", "1/200, 1/30, 1/2");
    b.click("#capture-start");
    b.wait_for(
        "the first stop's thumbnail",
        "const i = document.querySelector('#progress .stop.landed img.thumb'); return i && i.complete && i.naturalWidth > 0",
        Duration::from_secs(60),
    );
    b.screenshot(&shots.join("2-capture-progress.png"));
    // A stop has landed: the job line has followed it past `queued`, even
    // when its first events came before the start's answer.
    let line = b.eval("return document.getElementById('job-state').textContent", json!([]));
    assert!(!line.as_str().unwrap().contains("queued"), "{line}");
    b.wait_for(
        "three stops landed and the job done",
        "return document.querySelectorAll('#progress .stop.landed').length === 3
           && /done/i.test(document.getElementById('job-state').textContent)",
        Duration::from_secs(180),
    );
    b.screenshot(&shots.join("3-capture-done.png"));

    // Check: the new capture with its preview and probe thumbnails.
    b.click("#tab-check");
    let id = b.wait_for(
        "the new capture's preview and probe",
        "const c = document.querySelector('#captures .capture');
         if (!c) return null;
         const ok = sel => { const i = c.querySelector(sel); return i && i.complete && i.naturalWidth > 0; };
         return ok('img.probe') && ok('img.preview') && ok('img.response') ? c.dataset.id : null;",
        Duration::from_secs(60),
    );
    let id = id.as_str().unwrap().to_string();
    let (_, listed) = api.call(json!({"cmd": "list"}));
    assert_eq!(listed["captures"][0]["id"], id.as_str());
    assert_eq!(listed["captures"][0]["label"], "browser test");
    let links = b.eval(
        "return [...document.querySelectorAll('#captures .capture a.download')].map(a => a.getAttribute('href'))",
        json!([]),
    );
    let links: Vec<String> = serde_json::from_value(links).unwrap();
    assert!(links.iter().any(|l| l.ends_with("/radiance.exr")), "{links:?}");
    let (code, _, exr) = {
        let auth = api.bearer();
        request(api.port, "GET", &links[0], &[("Authorization", &auth)], b"")
    };
    assert!(
        code == 200 && exr.starts_with(&[0x76, 0x2f, 0x31, 0x01]),
        "an EXR download"
    );
    b.screenshot(&shots.join("4-check.png"));

    // Status: the camera, the queue and the disk.
    b.click("#tab-status");
    b.wait_for(
        "the status",
        "return document.getElementById('status-disk').textContent.length > 0
           && document.getElementById('status-camera').textContent.length > 0",
        Duration::from_secs(30),
    );
    b.screenshot(&shots.join("5-status.png"));
    let errors = console_errors(&mut b);
    assert!(errors.is_empty(), "console errors: {errors:#?}");
    drop(b);
    drop(d);
}

#[test]
fn on_a_dslr_rig_the_page_asks_for_the_nd_filter_and_aims_on_the_last_shot() {
    let dir = tempfile::tempdir().unwrap();
    let (d, api) = daemon_with(
        dir.path(),
        "[sim]\nprofile = \"dslr\"\n[filter]\nkind = \"prompt\"\n[dslr]\nmode = \"bulb\"\n\
         [bracket]\nstops = [\"1/30\", \"1/8\", \"1/2\"]\nnd_stops = [{ exposure = \"1/30\", od = 3.0 }]\n",
    );
    let shots = artifacts();
    let mut b = Browser::start();
    log_in(&mut b, &api);
    // No shot yet: the aim says what to do.
    b.click("#tab-aim");
    b.wait_for(
        "the DSLR's first-shot advice",
        "return document.getElementById('aim-warnings').textContent.includes('last shot')",
        Duration::from_secs(30),
    );
    b.click("#tab-capture");
    b.click("#capture-start");
    // The darkest stop first: fit ND 3.0, then take it off. Each prompt
    // is answered from the page.
    for (says, shot) in [
        ("Fit ND 3.0", Some("6-nd-prompt.png")),
        ("Take the ND filter off", None),
    ] {
        b.wait_for(
            &format!("the prompt {says:?}"),
            &format!(
                "const p = document.getElementById('nd-prompt');
                 return p && !p.hidden && p.offsetParent !== null && p.textContent.includes('{says}')"
            ),
            Duration::from_secs(60),
        );
        if let Some(name) = shot {
            b.screenshot(&shots.join(name));
        }
        b.click("#nd-done");
        b.wait_for(
            "the prompt answered",
            &format!(
                "const p = document.getElementById('nd-prompt');
                 return p.hidden || p.offsetParent === null || !p.textContent.includes('{says}')"
            ),
            Duration::from_secs(30),
        );
    }
    b.wait_for(
        "the DSLR capture done",
        "return /done/i.test(document.getElementById('job-state').textContent)",
        Duration::from_secs(180),
    );
    // Aim on a DSLR: the newest capture's frame, its ball found.
    b.click("#tab-aim");
    let c = b.wait_for(
        "the last shot's circle",
        "const c = document.getElementById('aim-circle'); const i = document.getElementById('aim-img');
         const src = document.getElementById('aim-source').textContent;
         if (!/last shot/i.test(src) || !i.complete || i.naturalWidth === 0) return null;
         return [parseFloat(c.getAttribute('cx')), parseFloat(c.getAttribute('cy')), parseFloat(c.getAttribute('r'))];",
        Duration::from_secs(60),
    );
    let c: Vec<f64> = serde_json::from_value(c).unwrap();
    let truth = true_ball(dir.path());
    assert!(
        (c[0] - truth[0]).hypot(c[1] - truth[1]) < 1.5 && (c[2] - truth[2]).abs() < 1.5,
        "the last shot's circle {c:?}, truth {truth:?}"
    );
    b.screenshot(&shots.join("7-dslr-last-shot.png"));
    let errors = console_errors(&mut b);
    assert!(errors.is_empty(), "console errors: {errors:#?}");
    drop(b);
    drop(d);
}

#[cfg(feature = "opencv")]
#[test]
fn the_page_runs_a_live_calibration_and_shows_its_coverage_and_result() {
    let dir = tempfile::tempdir().unwrap();
    let (d, api) = daemon_with(dir.path(), "");
    let shots = artifacts();
    let mut b = Browser::start();
    log_in(&mut b, &api);
    b.click("#tab-calibrate");
    b.type_into("#calib-board", "chessboard:9x6:0.025");
    b.type_into("#calib-views", "6");
    b.click("#calib-start");
    b.wait_for(
        "the coverage after some views",
        "return /^[1-5] of 6 views/.test(document.getElementById('calib-progress').textContent)",
        Duration::from_secs(120),
    );
    b.screenshot(&shots.join("8-calibrate-progress.png"));
    let line = b.eval("return document.getElementById('calib-state').textContent", json!([]));
    assert!(!line.as_str().unwrap().contains("queued"), "views have come: {line}");
    let fx = b.wait_for(
        "the calibration's result",
        "const r = document.getElementById('calib-result').textContent;
         const m = r.match(/fx[^0-9]*([0-9.]+)/); return m ? parseFloat(m[1]) : null;",
        Duration::from_secs(300),
    );
    b.screenshot(&shots.join("9-calibrate-result.png"));
    // The simulated lens's focal length (truth, for scoring): within 5 %
    // from six views of a 320 × 240 camera.
    let cfg = lightprobe::config::Config::load(&dir.path().join("lightprobe.toml")).unwrap();
    let truth = cfg.sim.camera_model().fx;
    let fx = fx.as_f64().unwrap();
    assert!((fx / truth - 1.0).abs() < 0.05, "fx {fx}, truth {truth}");
    let errors = console_errors(&mut b);
    assert!(errors.is_empty(), "console errors: {errors:#?}");
    drop(b);
    drop(d);
}
