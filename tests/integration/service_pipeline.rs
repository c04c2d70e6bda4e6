//! The daemon's two stages: the capture thread shoots the next bracket
//! while the processing thread works on the last, and a processing stage
//! that is behind holds the camera back (a rendezvous hand-off).

use serde_json::json;

use super::service::{listed_complete, subscribed, Daemon};

#[test]
fn the_next_bracket_is_shot_while_the_last_is_processed_and_backpressure_holds_the_third() {
    let dir = tempfile::tempdir().unwrap();
    let d = Daemon::start(dir.path(), "");
    let (mut events, mut c) = subscribed(&d);
    let jobs: Vec<String> = (0..3)
        .map(|_| {
            let a = c.send(json!({"cmd": "capture", "stops": ["1/200", "1/30", "1/2"]}));
            a["job"].as_str().unwrap().to_string()
        })
        .collect();
    let mut trail = Vec::new();
    for job in &jobs {
        for e in events.until_done(job) {
            if e["event"] == "job" {
                trail.push(format!(
                    "{}:{}",
                    e["id"].as_str().unwrap(),
                    e["status"].as_str().unwrap()
                ));
            }
        }
    }
    let at = |s: &str| {
        trail
            .iter()
            .position(|x| x == s)
            .unwrap_or_else(|| panic!("no {s} in {trail:?}"))
    };
    // Overlap: job-2's bracket starts before job-1's processing ends.
    assert!(at("job-1:started") < at("job-2:started"), "{trail:?}");
    assert!(at("job-2:started") < at("job-1:done"), "{trail:?}");
    assert!(at("job-1:processing") < at("job-1:done"), "{trail:?}");
    // Backpressure: job-2's shot waits for the processing thread, so job-3's
    // bracket cannot start before job-1 is done.
    assert!(at("job-1:done") < at("job-3:started"), "{trail:?}");
    for j in &jobs {
        assert!(trail.contains(&format!("{j}:done")), "{trail:?}");
    }
    assert_eq!(listed_complete(&mut c), 3);
    let st = c.send(json!({"cmd": "status"}));
    assert_eq!(
        (st["state"].as_str(), st["processing"].as_array().map(Vec::len)),
        (Some("idle"), Some(0)),
        "{st}"
    );
}
