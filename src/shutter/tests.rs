//! Tests of [`SerialShutter`] over the simulated port: the protocol
//! handshake and shot timing, boot waits, refusals and wiring checks.

use super::sim::{sim_shutter, SimDevice, SimPortConfig, SimProbe};
use super::*;

fn protocol(boot: BootWait) -> Wiring {
    let reply_timeout = Duration::from_secs(1);
    Wiring::Protocol { boot, reply_timeout }
}

fn open(wiring: Wiring, refuse: Option<&str>) -> Result<(SerialShutter, SimProbe), CameraError> {
    let mut cfg = SimPortConfig::new(SimDevice::for_wiring(&wiring));
    cfg.refuse = refuse.map(String::from);
    sim_shutter(wiring, ShutterTiming::default(), cfg, Box::new(|_| Ok(())))
}

#[test]
fn protocol_shot_waits_for_ready_and_leads_with_focus() {
    let (mut sh, probe) = open(Wiring::default(), None).expect("opens");
    sh.shoot(Duration::from_millis(250)).expect("shot");
    let log = probe.log();
    assert_eq!(log.received, ["FOCUS", "FIRE 250", "RELEASE"]);
    assert_eq!(log.shots.len(), 1, "the reset on open fires nothing");
    assert_eq!(log.shots[0].held, Duration::from_millis(250));
    let at = |s, level| {
        log.transitions
            .iter()
            .find(|t| t.signal == s && t.level == level)
            .map(|t| t.at)
    };
    let lead = at(sim::Signal::Shutter, true)
        .zip(at(sim::Signal::Focus, true))
        .map(|(s, f)| s - f);
    assert_eq!(lead, Some(Duration::from_millis(300)));
}

#[test]
fn boot_delay_too_short_loses_commands() {
    let (mut sh, probe) = open(protocol(BootWait::Delay(Duration::from_millis(500))), None).expect("opens");
    let e = sh.shoot(Duration::from_millis(10)).expect_err("lost during boot");
    assert!(
        matches!(e, CameraError::Timeout { .. }) && e.to_string().contains("FOCUS"),
        "{e}"
    );
    assert_eq!(probe.log().lost_in_boot.first().map(String::as_str), Some("FOCUS"));
    // Long enough, and the banner left in the buffer is discarded.
    let (mut sh, probe) = open(protocol(BootWait::Delay(Duration::from_secs(2))), None).expect("opens");
    sh.shoot(Duration::from_millis(10)).expect("shot after boot delay");
    assert_eq!(probe.log().shots.len(), 1);
}

#[test]
fn err_answer_is_an_error_naming_port_and_command() {
    let (mut sh, _) = open(Wiring::default(), Some("camera not connected")).expect("opens");
    let e = sh.shoot(Duration::from_millis(10)).expect_err("refused").to_string();
    assert!(
        e.contains("sim-shutter") && e.contains("FOCUS") && e.contains("camera not connected"),
        "{e}"
    );
    let banner = BootWait::Banner {
        text: "HELLO".into(),
        timeout: Duration::from_secs(3),
    };
    let e = open(protocol(banner), None)
        .err()
        .map(|e| e.to_string())
        .unwrap_or_default();
    assert!(e.contains("HELLO") && e.contains("banner"), "{e}");
}

#[test]
fn same_line_for_focus_and_shutter_is_refused() {
    let wiring = Wiring::Direct {
        focus: Some(Line::Rts),
        shutter: Line::Rts,
    };
    assert!(matches!(open(wiring, None), Err(CameraError::Unsupported { .. })));
}
