//! Tests of the pure control mapping, on the controls a Logitech C920 and
//! vivid report.

use super::*;

fn ctl(cid: Cid, min: i64, max: i64, default: i64, value: Option<i64>) -> ControlDesc {
    ControlDesc {
        id: cid.id,
        name: cid.name.into(),
        ctl_name: cid.name.into(),
        kind: ControlKind::Integer,
        min,
        max,
        step: 1,
        default,
        value,
        read_only: false,
        inactive: false,
        disabled: false,
        menu: Vec::new(),
    }
}

fn menu(cid: Cid, items: &[(i64, &str)], value: i64) -> ControlDesc {
    let (min, max) = (items[0].0, items[items.len() - 1].0);
    let mut c = ctl(cid, min, max, value, Some(value));
    c.kind = ControlKind::Menu;
    c.menu = items.iter().map(|(v, l)| (*v, l.to_string())).collect();
    c
}

/// A Logitech C920 as the kernel describes it (auto exposure on).
fn c920(dynamic: i64) -> Vec<ControlDesc> {
    vec![
        ctl(BRIGHTNESS, 0, 255, 128, Some(128)),
        ctl(WHITE_BALANCE_AUTOMATIC, 0, 1, 1, Some(1)),
        ctl(GAIN, 0, 255, 0, Some(0)),
        menu(POWER_LINE_FREQUENCY, &[(0, "Disabled"), (1, "50 Hz"), (2, "60 Hz")], 2),
        menu(AUTO_EXPOSURE, &[(1, "Manual Mode"), (3, "Aperture Priority Mode")], 3),
        ctl(EXPOSURE_ABSOLUTE, 3, 2047, 250, Some(250)),
        ctl(EXPOSURE_DYNAMIC_FRAMERATE, 0, 1, 0, Some(dynamic)),
    ]
}

/// vivid: no exposure control; gain only matters with gain_automatic = 0.
fn vivid() -> Vec<ControlDesc> {
    vec![
        ctl(BRIGHTNESS, 0, 255, 128, Some(128)),
        ctl(GAIN, 0, 255, 100, Some(100)),
        ctl(GAIN_AUTOMATIC, 0, 1, 1, Some(1)),
    ]
}

fn ids(w: &[ControlWrite]) -> Vec<(u32, i64)> {
    w.iter().map(|w| (w.control.id, w.value)).collect()
}

const MS: fn(u64) -> Duration = Duration::from_millis;
const US: fn(u64) -> Duration = Duration::from_micros;

#[test]
fn names_follow_v4l2_ctl() {
    assert_eq!(ctl_name("Exposure Time, Absolute"), "exposure_time_absolute");
    assert_eq!(ctl_name("White Balance, Automatic"), "white_balance_automatic");
    assert_eq!(ctl_name("  Gain, Automatic "), "gain_automatic");
    assert_eq!(ctl_name("Exposure (Absolute)"), "exposure_absolute");
}

#[test]
fn manual_mode_is_written_before_the_exposure() {
    let c = c920(0);
    let w = plan_exposure("c", &c, MS(5), MS(204)).unwrap();
    let want = [(AUTO_EXPOSURE.id, EXPOSURE_MANUAL), (EXPOSURE_ABSOLUTE.id, 50)];
    assert_eq!(ids(&w), want);
    assert_eq!(EXPOSURE_MANUAL, 1);
    // Without an auto-exposure control only the absolute value is written.
    let w = plan_exposure("c", &c[5..6], MS(5), MS(204)).unwrap();
    assert_eq!(ids(&w), [(EXPOSURE_ABSOLUTE.id, 50)]);
}

#[test]
fn exposure_rounds_to_100us_units() {
    let c = c920(0);
    let max = duration_from_v4l2_units(2047);
    let units = |d| plan_exposure("c", &c, d, max).unwrap()[1].value;
    assert_eq!(units(US(300)), 3);
    assert_eq!(units(US(5040)), 50);
    assert_eq!(units(US(5050)), 51);
    assert_eq!(units(Duration::from_secs_f64(1.0 / 30.0)), 333);
    assert_eq!(units(US(204_700)), 2047);
}

#[test]
fn exposure_outside_the_range_is_an_error_not_a_clamp() {
    let c = c920(1);
    let max = duration_from_v4l2_units(2047);
    let e = plan_exposure("c", &c, MS(500), max).unwrap_err();
    assert!(
        matches!(&e, CameraError::ControlOutOfRange { control, value, max, .. }
        if control == "exposure_time_absolute" && value.contains("5000 units")
           && max.contains("2047 units")),
        "{e}"
    );
    let e = plan_exposure("c", &c, US(140), max).unwrap_err(); // 1 unit < 3
    assert!(matches!(&e, CameraError::ControlOutOfRange { min, .. } if min.contains("3 units")));
    // Clipped to a 1/30 s frame interval: 0.1 s is within the device range
    // but not within what a frame can hold.
    let e = plan_exposure("c", &c, MS(100), US(33_300)).unwrap_err();
    assert!(e.to_string().contains("frame interval"), "{e}");
    assert!(plan_exposure("c", &c, US(33_300), US(33_300)).is_ok());
    assert!(plan_exposure("c", &c, Duration::MAX, max).is_err());
    // A 64-bit control with an absurd range cannot overflow a Duration.
    let huge = [ctl(EXPOSURE_ABSOLUTE, i64::MIN, i64::MAX, 0, Some(0))];
    let (l, _) = limits(&huge, Duration::ZERO, 1.0, false);
    assert_eq!(
        (l.exposure_min, l.exposure_max),
        (Duration::ZERO, Duration::from_secs(86_400))
    );
}

#[test]
fn missing_exposure_lists_what_the_camera_has() {
    let e = plan_exposure("vivid0", &vivid(), MS(5), MS(200)).unwrap_err();
    match e {
        CameraError::ControlMissing {
            camera,
            control,
            available,
        } => {
            assert_eq!(camera, "vivid0");
            assert_eq!(control, "exposure_time_absolute");
            assert_eq!(available, "brightness, gain, gain_automatic");
        }
        e => panic!("wrong error {e}"),
    }
    let e = plan_gain("x", &[], 1.0, 1.0).unwrap_err();
    assert!(matches!(e, CameraError::ControlMissing { available, .. } if available == "no controls"));
}

#[test]
fn gain_maps_linearly_and_checks_the_range() {
    assert_eq!(gain_to_raw(2.0, 16.0, 0, 255), Some(32));
    assert_eq!(gain_to_raw(15.96, 16.0, 0, 255), Some(255)); // 255.36: rounding clamped
    assert_eq!(gain_to_raw(16.0, 16.0, 0, 255), None); // 256
    assert_eq!(gain_to_raw(0.5, 16.0, 16, 255), None); // 8 < 16
    assert_eq!(gain_to_raw(f64::NAN, 16.0, 0, 255), None);
    assert_eq!(gain_to_raw(-0.01, 16.0, 0, 255), None);
    assert_eq!(raw_to_gain(32, 16.0), 2.0);
    assert_eq!(unity_raw(Some(16.0), Some(100)), Some(16.0));
    assert_eq!(unity_raw(None, Some(100)), Some(100.0));
    assert_eq!(unity_raw(None, Some(0)), Some(1.0)); // C920 defaults gain to 0
    assert_eq!(unity_raw(Some(0.0), None), None);
    assert_eq!(unity_raw(Some(f64::NAN), None), None);
}

#[test]
fn auto_gain_is_turned_off_before_gain() {
    let w = plan_gain("v", &vivid(), 1.5, 100.0).unwrap();
    assert_eq!(ids(&w), [(GAIN_AUTOMATIC.id, 0), (GAIN.id, 150)]);
    let w = plan_gain("c", &c920(0), 4.0, 16.0).unwrap();
    assert_eq!(ids(&w), [(GAIN.id, 64)]);
    let e = plan_gain("v", &vivid(), 3.0, 100.0).unwrap_err();
    assert!(
        matches!(&e, CameraError::ControlOutOfRange { control, max, .. }
        if control == "gain" && max.contains("raw 255")),
        "{e}"
    );
}

#[test]
fn power_line_menu() {
    assert_eq!(power_line_menu_value(0), Some(0));
    assert_eq!(power_line_menu_value(50), Some(1));
    assert_eq!(power_line_menu_value(60), Some(2));
    assert_eq!(power_line_menu_value(55), None);
    let e = plan_setup("c", &c920(0), Some(55), None).unwrap_err();
    assert!(e.to_string().contains("55 Hz"), "{e}");
    // A camera whose menu lacks "Disabled".
    let c = [menu(POWER_LINE_FREQUENCY, &[(1, "50 Hz"), (2, "60 Hz")], 1)];
    let e = plan_setup("c", &c, Some(0), None).unwrap_err();
    assert!(matches!(&e, CameraError::ControlOutOfRange { max, .. } if max.contains("2 = 60 Hz")));
}

#[test]
fn setup_order_and_notes() {
    let p = plan_setup("c", &c920(0), Some(50), Some(true)).unwrap();
    let want = [
        (AUTO_EXPOSURE.id, 1),
        (EXPOSURE_DYNAMIC_FRAMERATE.id, 1),
        (POWER_LINE_FREQUENCY.id, 1),
        (WHITE_BALANCE_AUTOMATIC.id, 0),
    ];
    assert_eq!(ids(&p.writes), want);
    assert!(p.notes.is_empty());
    let p = plan_setup("v", &vivid(), Some(60), Some(false)).unwrap();
    assert_eq!(ids(&p.writes), [(GAIN_AUTOMATIC.id, 0)]);
    assert_eq!(p.notes.len(), 2, "{:?}", p.notes);
    let p = plan_setup("c", &c920(0), None, None).unwrap();
    assert_eq!(p.writes.len(), 2); // manual exposure, AWB off
}

#[test]
fn exposure_max_and_dynamic_framerate() {
    let c920_max = duration_from_v4l2_units(2047);
    let fi30 = Duration::from_secs_f64(1.0 / 30.0);
    assert_eq!(exposure_max(c920_max, fi30, false), (US(33_300), true));
    assert_eq!(exposure_max(c920_max, fi30, true), (c920_max, false));
    assert_eq!(exposure_max(c920_max, MS(500), false), (c920_max, false));
    // 1/15 s = 666.7 units: rounded down, never above the interval.
    let fi15 = Duration::from_secs_f64(1.0 / 15.0);
    assert_eq!(exposure_max(c920_max, fi15, false), (US(66_600), true));
}

#[test]
fn limits_from_controls() {
    let fi = Duration::from_secs_f64(1.0 / 30.0);
    let (l, warn) = limits(&c920(0), fi, 1.0, false);
    assert_eq!((l.exposure_min, l.exposure_max), (US(300), US(33_300)));
    assert_eq!(l.exposure_step, US(100));
    assert_eq!((l.gain_min, l.gain_max), (0.0, 255.0));
    assert!(warn.is_some_and(|w| w.contains("frame interval")));
    let (l, warn) = limits(&c920(1), fi, 1.0, true);
    assert_eq!(l.exposure_max, US(204_700));
    assert!(warn.is_none() && l.nd_available);
    let (l, _) = limits(&vivid(), fi, 100.0, false);
    assert_eq!((l.exposure_min, l.exposure_max, l.frame_interval), (fi, fi, fi));
    assert_eq!((l.gain_min, l.gain_max), (0.0, 2.55));
}

#[test]
fn descriptions_from_v4l() {
    use v4l::control::Flags;
    let d = Description {
        id: AUTO_EXPOSURE.id,
        typ: Type::Menu,
        name: "Auto Exposure".into(),
        minimum: 0,
        maximum: 3,
        step: 1,
        default: 3,
        flags: Flags::from(0x10),
        items: Some(vec![
            (1, MenuItem::Name("Manual Mode".into())),
            (3, MenuItem::Name("Aperture Priority Mode".into())),
        ]),
    };
    let c = ControlDesc::from_v4l(&d, Some(3));
    assert_eq!(
        (c.ctl_name.as_str(), c.kind.clone()),
        ("auto_exposure", ControlKind::Menu)
    );
    assert!(c.inactive && !c.read_only && !c.disabled);
    assert_eq!(c.menu[0], (1, "Manual Mode".to_string()));
    // 2 is within 0..=3 but not offered by the menu.
    let e = check_value("c", &c, 2, "2").unwrap_err();
    assert!(e.to_string().contains("1 = Manual Mode"), "{e}");
    assert!(check_value("c", &c, 1, "1").is_ok());
    let ro = ControlDesc {
        read_only: true,
        ..c.clone()
    };
    assert!(matches!(
        check_value("c", &ro, 1, "1"),
        Err(CameraError::Unsupported { .. })
    ));
    let button = ControlDesc::from_v4l(
        &Description {
            typ: Type::Button,
            items: None,
            ..d
        },
        None,
    );
    assert!(!button.is_value());
}
