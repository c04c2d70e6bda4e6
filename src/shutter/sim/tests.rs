//! Tests of the simulated shutter port: the microcontroller protocol, the
//! open glitch with direct wiring, and fault injection.

use super::*;
use crate::shutter::Shutter;

fn rise(log: &SimLog, s: Signal) -> Vec<Duration> {
    let t = log.transitions.iter();
    t.filter(|t| t.signal == s && t.level).map(|t| t.at).collect()
}

#[test]
fn microcontroller_parses_the_protocol() {
    let dev = SimDevice::Microcontroller {
        banner: true,
        boot_time: Duration::ZERO,
    };
    let (mut port, probe) = SimLinePort::open(SimPortConfig::new(dev), Box::new(|_| Ok(())));
    assert_eq!(port.read_line(Duration::ZERO).expect("banner"), "READY");
    let mut ask = |cmd: &str| {
        port.write_line(cmd).expect("write");
        port.read_line(Duration::from_secs(1)).expect("reply")
    };
    assert_eq!(ask("FOCUS"), "OK");
    assert_eq!(ask("FIRE 40"), "OK");
    assert_eq!(ask("FIRE 40"), "OK");
    assert_eq!(ask("RELEASE"), "OK");
    assert!(ask("FIRE soon").starts_with("ERR bad duration"));
    assert!(ask("SHOOT").starts_with("ERR unknown command"));
    let log = probe.log();
    assert_eq!(
        log.shots.iter().map(|s| s.held.as_millis()).collect::<Vec<_>>(),
        [40, 40]
    );
    assert_eq!(rise(&log, Signal::Shutter).len(), 2);
}

#[test]
fn direct_open_glitch_fires_once_then_bulb_is_exact() {
    let wiring = Wiring::Direct {
        focus: Some(Line::Dtr),
        shutter: Line::Rts,
    };
    let cfg = SimPortConfig::new(SimDevice::for_wiring(&wiring));
    let (mut sh, probe) = sim_shutter(wiring, ShutterTiming::default(), cfg, Box::new(|_| Ok(()))).expect("opens");
    {
        let log = probe.log();
        assert_eq!(rise(&log, Signal::Rts), [Duration::ZERO]);
        assert_eq!(rise(&log, Signal::Dtr), [Duration::ZERO]);
        assert_eq!(log.shots.len(), 1, "the open glitch is a shot");
        assert_eq!(log.shots[0].held, Duration::from_millis(5));
    }
    sh.shoot(Duration::from_secs(2)).expect("bulb");
    let log = probe.log();
    assert_eq!(log.shots.len(), 2);
    assert_eq!(log.shots[1].held, Duration::from_secs(2));
    let (f, s) = (rise(&log, Signal::Focus), rise(&log, Signal::Shutter));
    assert_eq!(s[1] - f[1], Duration::from_millis(300), "focus lead");
    let last = log.transitions.last().map(|t| (t.signal, t.level));
    assert_eq!(last, Some((Signal::Focus, false)), "released at the end");
}

#[test]
fn port_goes_away_after_n_writes() {
    let wiring = Wiring::default();
    let mut cfg = SimPortConfig::new(SimDevice::for_wiring(&wiring));
    cfg.disconnect_after_writes = Some(4);
    let (mut sh, _) = sim_shutter(wiring, ShutterTiming::default(), cfg, Box::new(|_| Ok(()))).expect("opens");
    sh.shoot(Duration::from_millis(10)).expect("first shot: 3 writes");
    let e = sh.shoot(Duration::from_millis(10)).expect_err("gone");
    assert!(matches!(e, CameraError::Disconnected { .. }), "{e}");
    assert!(e.to_string().contains("sim-shutter"), "{e}");
}
