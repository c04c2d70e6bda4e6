//! `tools/install` into a temporary root, twice (idempotent, an edited
//! config kept), then the installed unit's `ExecStart` line run as systemd
//! would run it: as its `User=`/`Group=` with its `SupplementaryGroups=`
//! and `NoNewPrivileges=`, in a private mount namespace where the unit's
//! folders (`RuntimeDirectory=`, `StateDirectory=`, the config and the
//! binary) are the temporary root's, with `RUNTIME_DIRECTORY` and
//! `STATE_DIRECTORY` set. It serves a capture on the simulated camera to
//! `lightprobe ctl`, the capture lands in the state folder, and SIGTERM
//! stops it with exit 0.
//!
//! Needs root (it creates the `lightprobe` account if absent and mounts);
//! skipped, saying so, when not root. CI runs as root. Whatever it created
//! on the machine (the account, its groups, a mount point) it removes, so a
//! second run starts as the first did.

use std::collections::BTreeMap;
use std::os::unix::fs::{MetadataExt, PermissionsExt};
use std::path::{Path, PathBuf};
use std::process::{Command, Stdio};
use std::time::{Duration, Instant};

const BIN: &str = env!("CARGO_BIN_EXE_lightprobe");
const REPO: &str = env!("CARGO_MANIFEST_DIR");

fn ok(cmd: &mut Command) -> String {
    let o = cmd.output().unwrap_or_else(|e| panic!("{cmd:?}: {e}"));
    let text = format!(
        "{}{}",
        String::from_utf8_lossy(&o.stdout),
        String::from_utf8_lossy(&o.stderr)
    );
    assert!(o.status.success(), "{cmd:?}: {}\n{text}", o.status);
    text
}

fn exists(db: &str, name: &str) -> bool {
    Command::new("getent")
        .args([db, name])
        .stdout(Stdio::null())
        .status()
        .is_ok_and(|s| s.success())
}

fn id_of(db: &str, name: &str) -> u32 {
    let o = Command::new("getent").args([db, name]).output().unwrap();
    let line = String::from_utf8_lossy(&o.stdout).into_owned();
    line.split(':')
        .nth(2)
        .and_then(|n| n.trim().parse().ok())
        .unwrap_or_else(|| panic!("{db} {name}: {line:?}"))
}

/// The `[Service]` keys of a unit file (a key given twice: its values
/// joined by a space, as systemd joins list settings).
fn service_keys(unit: &str) -> BTreeMap<String, String> {
    let mut keys = BTreeMap::<String, String>::new();
    let mut in_service = false;
    for l in unit.lines().map(str::trim) {
        if l.starts_with('[') {
            in_service = l == "[Service]";
        } else if let (true, Some((k, v))) = (in_service, l.split_once('=')) {
            if !l.starts_with('#') {
                let e = keys.entry(k.trim().into()).or_default();
                if !e.is_empty() {
                    e.push(' ');
                }
                e.push_str(v.trim());
            }
        }
    }
    keys
}

/// What the test created on the machine, removed on drop.
#[derive(Default)]
struct Created {
    user: Option<String>,
    groups: Vec<String>,
    dirs: Vec<PathBuf>,
}

impl Drop for Created {
    fn drop(&mut self) {
        if let Some(u) = &self.user {
            let _ = Command::new("userdel").arg(u).status();
        }
        for g in &self.groups {
            if exists("group", g) {
                let _ = Command::new("groupdel").arg(g).status();
            }
        }
        for d in self.dirs.iter().rev() {
            let _ = std::fs::remove_dir(d);
        }
    }
}

#[test]
fn tools_install_then_the_units_exec_start_serves_a_capture_as_its_user_and_stops_on_sigterm() {
    if !nix_is_root() {
        println!("skipped: needs root (it creates the lightprobe account and mounts in a namespace); CI runs as root");
        return;
    }
    for tool in ["unshare", "setpriv", "useradd", "getent"] {
        if Command::new("sh")
            .args(["-c", &format!("command -v {tool}")])
            .stdout(Stdio::null())
            .status()
            .map_or(true, |s| !s.success())
        {
            println!("skipped: {tool} is not installed (util-linux, passwd)");
            return;
        }
    }
    let mut created = Created::default();
    if !exists("passwd", "lightprobe") {
        created.user = Some("lightprobe".into());
    }
    for g in ["lightprobe", "video", "dialout", "plugdev"] {
        if !exists("group", g) {
            created.groups.push(g.into());
        }
    }
    let dir = tempfile::tempdir().unwrap();
    let root = dir.path().join("root");
    let install = || {
        let mut c = Command::new(format!("{REPO}/tools/install"));
        c.arg("--root").arg(&root).args(["--binary", BIN, "--create-user"]);
        ok(&mut c)
    };
    let t = Instant::now();
    let first = install();
    let cfg = root.join("etc/lightprobe/lightprobe.toml");
    let shipped = std::fs::read_to_string(format!("{REPO}/configs/sim.toml")).unwrap();
    assert_eq!(std::fs::read_to_string(&cfg).unwrap(), shipped, "{first}");
    // The rig's own config (the small simulated camera, quick to capture).
    let edited = crate::common::small_config_text("");
    std::fs::write(&cfg, &edited).unwrap();
    let second = install();
    println!("tools/install twice: {:.2} s\n{second}", t.elapsed().as_secs_f64());
    assert!(second.contains("unchanged") && second.contains("present"), "{second}");
    let installed: Vec<&str> = second.lines().filter(|l| l.contains(": installed ")).collect();
    assert!(
        installed.iter().all(|l| l.ends_with(".new")),
        "only the shipped config, beside the edited one: {installed:?}"
    );
    assert_eq!(
        std::fs::read_to_string(&cfg).unwrap(),
        edited,
        "an edited config is kept"
    );
    assert_eq!(
        std::fs::read_to_string(cfg.with_extension("toml.new")).unwrap(),
        shipped
    );
    for f in [
        "usr/local/bin/lightprobe",
        "etc/udev/rules.d/70-lightprobe.rules",
        "usr/share/doc/lightprobe/install.md",
    ] {
        assert!(root.join(f).is_file(), "{f}");
    }
    let (uid, gid) = (id_of("passwd", "lightprobe"), id_of("group", "lightprobe"));
    let groups = ok(Command::new("id").args(["-nG", "lightprobe"]));
    for g in ["video", "dialout", "plugdev"] {
        assert!(groups.split_whitespace().any(|x| x == g), "{groups}");
    }

    // The unit as installed.
    let unit = std::fs::read_to_string(root.join("etc/systemd/system/lightprobe.service")).unwrap();
    let k = service_keys(&unit);
    let key = |name: &str| k.get(name).cloned().unwrap_or_else(|| panic!("no {name}= in the unit"));
    assert_eq!((key("User"), key("Group")), ("lightprobe".into(), "lightprobe".into()));
    assert!(key("RestartPreventExitStatus").split_whitespace().any(|s| s == "78"));
    let exec: Vec<String> = key("ExecStart").split_whitespace().map(String::from).collect();
    let config_arg = exec
        .iter()
        .position(|a| a == "--config")
        .map(|i| PathBuf::from(&exec[i + 1]))
        .unwrap();
    let runtime = Path::new("/run").join(key("RuntimeDirectory"));
    let state = Path::new("/var/lib").join(key("StateDirectory"));
    let mode = |m: &str| u32::from_str_radix(m, 8).unwrap();
    for (d, m) in [
        (&runtime, key("RuntimeDirectoryMode")),
        (&state, key("StateDirectoryMode")),
    ] {
        let under = root.join(d.strip_prefix("/").unwrap());
        std::fs::create_dir_all(&under).unwrap();
        std::fs::set_permissions(&under, std::fs::Permissions::from_mode(mode(&m))).unwrap();
        std::os::unix::fs::chown(&under, Some(uid), Some(gid)).unwrap();
    }
    // Mount points: the binary's folder, /run and /var/lib exist on any
    // machine; the config's folder is made if absent (and removed after).
    let config_dir = config_arg.parent().unwrap().to_path_buf();
    if !config_dir.exists() {
        std::fs::create_dir_all(&config_dir).unwrap();
        created.dirs.push(config_dir.clone());
    }
    let bin_dir = Path::new(&exec[0]).parent().unwrap().to_path_buf();
    let binds: Vec<String> = [
        bin_dir.clone(),
        PathBuf::from("/run"),
        PathBuf::from("/var/lib"),
        config_dir,
    ]
    .iter()
    .map(|p| {
        format!(
            "mount --bind '{}' '{}'",
            root.join(p.strip_prefix("/").unwrap()).display(),
            p.display()
        )
    })
    .collect();
    let supplementary = key("SupplementaryGroups")
        .split_whitespace()
        .collect::<Vec<_>>()
        .join(",");
    let script = format!(
        "set -e; {}; cd '{}'; exec setpriv --reuid lightprobe --regid lightprobe --groups {supplementary} \
         --no-new-privs -- env -i PATH=/usr/local/bin:/usr/bin:/bin HOME={} USER=lightprobe LOGNAME=lightprobe \
         RUNTIME_DIRECTORY={} STATE_DIRECTORY={} \"$@\"",
        binds.join("; "),
        key("WorkingDirectory"),
        state.display(),
        runtime.display(),
        state.display()
    );
    // systemd's own check of the unit, with its binary in place (a warning
    // is a line on stderr; it exits 0 on those, so none is allowed).
    if Command::new("sh")
        .args(["-c", "command -v systemd-analyze"])
        .stdout(Stdio::null())
        .status()
        .is_ok_and(|s| s.success())
    {
        let verify = format!(
            "mount --bind '{}' '{}' && exec systemd-analyze verify '{}'",
            root.join(bin_dir.strip_prefix("/").unwrap()).display(),
            bin_dir.display(),
            root.join("etc/systemd/system/lightprobe.service").display()
        );
        let o = Command::new("unshare")
            .args(["--mount", "--", "sh", "-c", &verify])
            .output()
            .unwrap();
        let said = String::from_utf8_lossy(&o.stderr);
        assert!(
            o.status.success() && said.trim().is_empty(),
            "systemd-analyze verify: {said}"
        );
    } else {
        println!("systemd-analyze is not installed: the unit's syntax is not checked");
    }
    let mut daemon = Command::new("unshare")
        .args(["--mount", "--propagation", "private", "--", "sh", "-c", &script, "sh"])
        .args(&exec)
        .stdout(Stdio::null())
        .stderr(Stdio::piped())
        .spawn()
        .unwrap();
    let socket = root.join("run/lightprobe/api.sock");
    let t = Instant::now();
    while std::os::unix::net::UnixStream::connect(&socket).is_err() {
        if let Some(status) = daemon.try_wait().unwrap() {
            let o = daemon.wait_with_output().unwrap();
            panic!("the daemon exited {status}: {}", String::from_utf8_lossy(&o.stderr));
        }
        assert!(t.elapsed() < Duration::from_secs(20), "the daemon did not listen");
        std::thread::sleep(Duration::from_millis(20));
    }
    let meta = std::fs::metadata(&socket).unwrap();
    assert_eq!(
        (meta.uid(), meta.gid(), meta.mode() & 0o777),
        (uid, gid, 0o660),
        "the socket"
    );
    // The client, as an operator would use it.
    let out = ok(Command::new(BIN).args(["ctl", "--socket"]).arg(&socket).args([
        "capture",
        "--wait",
        "--stops",
        "1/200,1/30,1/2",
    ]));
    assert!(out.contains("\"done\""), "{out}");
    let caps = root.join("var/lib/lightprobe/captures");
    let landed: Vec<_> = std::fs::read_dir(&caps).unwrap().flatten().map(|e| e.path()).collect();
    assert_eq!(landed.len(), 1, "{landed:?}");
    assert!(landed[0].join("manifest.json").is_file(), "{landed:?}");
    assert_eq!(
        std::fs::metadata(&landed[0]).unwrap().uid(),
        uid,
        "written by the lightprobe user"
    );
    assert!(
        !root.join("etc/lightprobe/captures").exists(),
        "nothing beside the config"
    );
    let t = Instant::now();
    assert!(Command::new("kill")
        .args(["-TERM", &daemon.id().to_string()])
        .status()
        .unwrap()
        .success());
    let o = daemon.wait_with_output().unwrap();
    println!("SIGTERM: exited {} after {:.2} s", o.status, t.elapsed().as_secs_f64());
    assert!(
        o.status.success(),
        "{}: {}",
        o.status,
        String::from_utf8_lossy(&o.stderr)
    );
    assert!(!socket.exists(), "the socket is removed");
}

fn nix_is_root() -> bool {
    std::fs::read_to_string("/proc/self/status")
        .ok()
        .and_then(|s| {
            s.lines()
                .find_map(|l| l.strip_prefix("Uid:"))
                .map(|v| v.split_whitespace().next() == Some("0"))
        })
        .unwrap_or(false)
}
