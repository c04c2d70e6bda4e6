//! The udev rules under umockdev: `udevadm test` on recorded-style device
//! descriptions (a UVC webcam, an FTDI shutter cable, another USB-serial
//! adapter), isolated by `tools/udev-test` (unshare -m, tmpfs /dev and
//! /run). Checks what each rule line does, by line.

use std::process::Command;

fn udev_test(device: &str, sys: &str) -> String {
    let root = env!("CARGO_MANIFEST_DIR");
    let o = Command::new(format!("{root}/tools/udev-test"))
        .arg(format!("{root}/tests/data/udev/{device}"))
        .arg(sys)
        .output()
        .expect("tools/udev-test runs (umockdev and unshare: tools/setup)");
    let text = String::from_utf8_lossy(&o.stdout).into_owned();
    assert!(o.status.success(), "{text}{}", String::from_utf8_lossy(&o.stderr));
    assert!(
        text.contains("Reading rules file: /run/udev/rules.d/70-lightprobe.rules"),
        "{text}"
    );
    text
}

fn gid(name: &str) -> String {
    let groups = std::fs::read_to_string("/etc/group").unwrap();
    groups
        .lines()
        .find_map(|l| {
            let f: Vec<&str> = l.split(':').collect();
            (f[0] == name).then(|| f[2].to_string())
        })
        .unwrap_or_else(|| panic!("no group {name}"))
}

fn has(text: &str, line: &str) -> bool {
    text.lines().any(|l| l.contains(line))
}

#[test]
fn a_webcam_gets_its_group_mode_seat_access_and_stable_name() {
    let t = udev_test("c920.umockdev", "/sys/class/video4linux/video0");
    let video = gid("video");
    assert!(has(&t, "70-lightprobe.rules:12 LINK 'lightprobe/cam-A1B2C3D4'"), "{t}");
    assert!(has(&t, &format!("70-lightprobe.rules:13 GROUP {video}")), "{t}");
    assert!(has(&t, "70-lightprobe.rules:13 MODE 0660"), "{t}");
    assert!(has(&t, "TAGS=") && t.contains(":uaccess:"), "{t}");
    // Its USB device node too, so the daemon can reset a hung camera.
    let t = udev_test("c920.umockdev", "/sys/devices/pci0000:00/0000:00:14.0/usb1/1-1");
    assert!(has(&t, &format!("70-lightprobe.rules:19 GROUP {video}")), "{t}");
    assert!(has(&t, "70-lightprobe.rules:19 MODE 0660"), "{t}");
}

#[test]
fn a_shutter_cable_is_named_and_kept_from_modemmanager_and_others_are_left_alone() {
    let t = udev_test("ftdi-shutter.umockdev", "/sys/class/tty/ttyUSB0");
    assert!(has(&t, "ID_MM_DEVICE_IGNORE=1"), "{t}");
    assert!(
        has(&t, &format!("70-lightprobe.rules:31 GROUP {}", gid("dialout"))),
        "{t}"
    );
    assert!(
        has(&t, "70-lightprobe.rules:32 LINK 'lightprobe/shutter-FT9Z1ABC'"),
        "{t}"
    );
    // A USB-serial adapter that is not a known shutter cable: untouched.
    let t = udev_test("pl2303-other.umockdev", "/sys/class/tty/ttyUSB0");
    assert!(
        !t.contains("ID_MM_DEVICE_IGNORE=1") && !t.contains("lightprobe/shutter"),
        "{t}"
    );
    assert!(
        !t.lines()
            .any(|l| l.contains("70-lightprobe.rules:") && !l.contains("Reading")),
        "{t}"
    );
}

#[test]
fn the_rules_never_open_a_device() {
    let rules = include_str!("../../udev/70-lightprobe.rules");
    for l in rules.lines().filter(|l| !l.trim_start().starts_with('#')) {
        assert!(!l.contains("RUN") && !l.contains("PROGRAM"), "{l}");
    }
}
