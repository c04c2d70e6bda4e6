//! `lightprobe sim-uvc --attach` as a child process, and its record.

use std::collections::HashMap;
use std::io::{BufRead, BufReader};
use std::path::{Path, PathBuf};
use std::process::{Child, Command, Stdio};
use std::sync::mpsc::{channel, Receiver};
use std::time::Duration;

/// The capture and server config (`configs/sim-uvc.toml`), carried in the
/// binary: the VM has no repository.
pub const CONFIG: &str = include_str!("../../configs/sim-uvc.toml");

/// The `lightprobe` binary: `LIGHTPROBE_BIN` (the VM's copy) or cargo's.
pub fn bin() -> PathBuf {
    std::env::var_os("LIGHTPROBE_BIN").map_or_else(|| PathBuf::from(env!("CARGO_BIN_EXE_lightprobe")), PathBuf::from)
}

/// Where the VM leaves what the host scores: `LIGHTPROBE_UVC_OUT`.
pub fn out_dir() -> PathBuf {
    std::env::var_os("LIGHTPROBE_UVC_OUT").map_or_else(|| PathBuf::from("/tmp/uvc-out"), PathBuf::from)
}

/// A running `sim-uvc --attach`.
pub struct Server {
    child: Child,
    lines: Receiver<String>,
    /// The V4L2 node it printed.
    pub node: PathBuf,
    /// Its record file.
    pub record: PathBuf,
    /// Its folder (config, record).
    pub dir: PathBuf,
}

impl Server {
    /// Starts one in `out_dir()/name` with `extra` arguments, and waits for
    /// its node.
    pub fn start(name: &str, extra: &[&str]) -> Server {
        let dir = out_dir().join(name);
        std::fs::create_dir_all(&dir).unwrap();
        let config = dir.join("sim-uvc.toml");
        std::fs::write(&config, CONFIG).unwrap();
        let record = dir.join("record.jsonl");
        let mut child = Command::new(bin())
            .args(["sim-uvc", "--attach", "--config"])
            .arg(&config)
            .arg("--record")
            .arg(&record)
            .args(extra)
            .env(
                "RUST_LOG",
                std::env::var("LIGHTPROBE_SIM_UVC_LOG").unwrap_or_else(|_| "info".into()),
            )
            .stdout(Stdio::piped())
            .spawn()
            .expect("start lightprobe sim-uvc");
        let out = child.stdout.take().unwrap();
        let (tx, lines) = channel();
        std::thread::spawn(move || {
            for l in BufReader::new(out).lines().map_while(Result::ok) {
                if tx.send(l).is_err() {
                    break;
                }
            }
        });
        let mut s = Server {
            child,
            lines,
            node: PathBuf::new(),
            record,
            dir,
        };
        s.node = s.next_node();
        s
    }

    /// The next line it prints, within `timeout`.
    pub fn line(&self, timeout: Duration) -> Option<String> {
        self.lines.recv_timeout(timeout).ok()
    }

    /// Waits for the next `node /dev/videoN`.
    pub fn next_node(&self) -> PathBuf {
        loop {
            let l = self
                .line(Duration::from_secs(90))
                .expect("sim-uvc printed no `node` line (see its log above)");
            if let Some(n) = l.strip_prefix("node ") {
                println!("sim-uvc: {l}");
                return PathBuf::from(n);
            }
        }
    }

    /// Sends a signal by name (`USR1`: unplug or plug back in).
    pub fn signal(&self, sig: &str) {
        let ok = Command::new("kill")
            .args([&format!("-{sig}"), &self.child.id().to_string()])
            .status()
            .is_ok_and(|s| s.success());
        assert!(ok, "kill -{sig}");
    }

    /// The config path.
    pub fn config(&self) -> PathBuf {
        self.dir.join("sim-uvc.toml")
    }
}

impl Drop for Server {
    fn drop(&mut self) {
        // SIGTERM: it unplugs itself.
        let _ = Command::new("kill")
            .args(["-TERM", &self.child.id().to_string()])
            .status();
        for _ in 0..100 {
            if let Ok(Some(_)) = self.child.try_wait() {
                return;
            }
            std::thread::sleep(Duration::from_millis(50));
        }
        let _ = self.child.kill();
        let _ = self.child.wait();
    }
}

/// One sent frame in the record.
#[derive(Clone, Debug, PartialEq)]
pub struct Sent {
    /// The stream (commit) it belongs to.
    pub stream: u64,
    /// Its number in that stream (uvcvideo's sequence).
    pub seq: u64,
    /// Exposure the simulator applied.
    pub exposure: Duration,
    /// Gain applied.
    pub gain: f64,
    /// `CLOCK_MONOTONIC` when its first payload left, µs.
    pub sent_us: u64,
}

/// Every line of a record file.
pub fn record_lines(path: &Path) -> Vec<serde_json::Value> {
    let text = std::fs::read_to_string(path).unwrap_or_default();
    text.lines()
        .filter_map(|l| serde_json::from_str::<serde_json::Value>(l).ok())
        .collect()
}

/// The frames sent whole, by (stream, seq).
pub fn sent_frames(path: &Path) -> HashMap<(u64, u64), Sent> {
    record_lines(path)
        .into_iter()
        .filter(|v| v["event"] == "frame" && v["complete"] == true)
        .map(|v| {
            let s = Sent {
                stream: v["stream"].as_u64().unwrap(),
                seq: v["seq"].as_u64().unwrap(),
                exposure: Duration::from_micros(v["exposure_us"].as_u64().unwrap()),
                gain: v["gain"].as_f64().unwrap(),
                sent_us: v["sent_us"].as_u64().unwrap(),
            };
            ((s.stream, s.seq), s)
        })
        .collect()
}

/// The newest stream with frames in the record.
pub fn last_stream(path: &Path) -> u64 {
    sent_frames(path).keys().map(|k| k.0).max().unwrap_or(0)
}

/// Frame `seq` of the last stream in the record, waiting up to a second
/// for its line: the server records a frame as its last payload leaves,
/// and uvcvideo may hand the buffer to a reader before that line lands.
pub fn sent_frame(path: &Path, seq: u64) -> Option<Sent> {
    for _ in 0..50 {
        if let Some(f) = sent_frames(path).remove(&(last_stream(path), seq)) {
            return Some(f);
        }
        std::thread::sleep(Duration::from_millis(20));
    }
    None
}
