//! The shipped files: configs parse, udev rules are well formed and never
//! open a device.

use std::path::Path;

use lightprobe::config::{Backend, Config};

fn repo(rel: &str) -> std::path::PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR")).join(rel)
}

#[test]
fn shipped_configs_parse_and_name_their_backend() {
    for (file, backend) in [
        ("sim.toml", Backend::Sim),
        ("uvc-webcam.toml", Backend::V4l2),
        ("dslr-serial.toml", Backend::Dslr),
    ] {
        let cfg = Config::load(&repo("configs").join(file)).unwrap_or_else(|e| panic!("{file}: {e}"));
        assert_eq!(cfg.camera.backend, backend, "{file}");
        assert!(!cfg.bracket.stops.is_empty(), "{file}");
    }
}

/// Splits a rules line into `KEY{attr}OP"value"` tokens.
fn tokens(line: &str) -> Vec<String> {
    let mut out = Vec::new();
    let mut cur = String::new();
    let mut quoted = false;
    for ch in line.chars() {
        match ch {
            '"' => {
                quoted = !quoted;
                cur.push(ch);
            }
            ',' if !quoted => {
                out.push(cur.trim().to_string());
                cur.clear();
            }
            _ => cur.push(ch),
        }
    }
    if !cur.trim().is_empty() {
        out.push(cur.trim().to_string());
    }
    out
}

#[test]
fn udev_rules_are_well_formed_and_never_open_a_device() {
    let text = std::fs::read_to_string(repo("udev/70-lightprobe.rules")).unwrap();
    let match_keys = ["SUBSYSTEM", "KERNEL", "ATTR", "ATTRS", "ENV", "DEVTYPE"];
    let assign_keys = ["GROUP", "MODE", "TAG", "SYMLINK", "ENV", "IMPORT"];
    let mut rules = 0;
    for (n, line) in text.lines().enumerate() {
        let line = line.trim();
        if line.is_empty() || line.starts_with('#') {
            continue;
        }
        rules += 1;
        let mut assigns = 0;
        for tok in tokens(line) {
            let op_at = tok
                .find(['=', '!', '+', ':', '-'])
                .unwrap_or_else(|| panic!("line {}: no operator in {tok:?}", n + 1));
            let key = tok[..op_at].split('{').next().unwrap();
            let rest = &tok[op_at..];
            let (op, value) = ["==", "!=", "+=", "-=", ":=", "="]
                .iter()
                .find_map(|op| rest.strip_prefix(op).map(|v| (*op, v)))
                .unwrap_or_else(|| panic!("line {}: bad operator in {tok:?}", n + 1));
            assert!(
                value.starts_with('"') && value.ends_with('"') && value.len() >= 2,
                "line {}: unquoted value {tok:?}",
                n + 1
            );
            assert!(
                !["RUN", "PROGRAM"].contains(&key),
                "line {}: rules must never run anything (opening a port fires the shutter)",
                n + 1
            );
            if op == "==" || op == "!=" {
                assert!(match_keys.contains(&key), "line {}: {key} cannot be matched", n + 1);
            } else {
                assert!(assign_keys.contains(&key), "line {}: {key} cannot be assigned", n + 1);
                assigns += 1;
            }
        }
        assert!(assigns > 0, "line {} assigns nothing", n + 1);
    }
    assert!(rules >= 8, "{rules} rules");
    for vendor in ["0403", "1a86", "10c4", "2341"] {
        assert!(
            text.contains(&format!("\"{vendor}")) || text.contains(&format!("|{vendor}")),
            "vendor {vendor} missing"
        );
    }
    assert!(
        text.contains("ID_MM_DEVICE_IGNORE}=\"1\""),
        "ModemManager must be told to leave shutter ports alone"
    );
    assert!(text.contains("lightprobe/cam-") && text.contains("lightprobe/shutter-"));
}
