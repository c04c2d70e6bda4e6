//! `lightprobe ctl status` for people: [`DaemonStatus::summary`], a few
//! lines an operator reads at a glance (`--json` prints the reply as it is).

use super::event::{Event, Progress};
use super::reply::{CameraStatus, DaemonState, DaemonStatus, DiskStatus, ShutterStatus};

/// `2 h 03 min`, `4 min 10 s`, `12 s`.
fn uptime(s: f64) -> String {
    let s = s.max(0.0) as u64;
    match (s / 3600, s % 3600 / 60, s % 60) {
        (0, 0, sec) => format!("{sec} s"),
        (0, m, sec) => format!("{m} min {sec:02} s"),
        (h, m, _) => format!("{h} h {m:02} min"),
    }
}

/// `1 arrival`, `2 removals`.
fn count(n: u64, one: &str, many: &str) -> String {
    format!("{n} {}", if n == 1 { one } else { many })
}

fn camera_line(c: &CameraStatus) -> String {
    let place = match (&c.device, c.present) {
        (Some(d), true) => format!("present: {d}"),
        _ => "NOT on the USB bus (check the cable)".into(),
    };
    let mut line = format!(
        "camera   {} {place}; {}, {}, {}",
        c.usb,
        count(c.arrivals, "arrival", "arrivals"),
        count(c.removals, "removal", "removals"),
        count(c.resets, "reset", "resets")
    );
    if let Some(e) = &c.error {
        line += &format!("; the bus cannot be listed: {e}");
    }
    line
}

/// `12.3 GB`, `88.0 MB`, `512 kB`: decimal units, as `df -H` prints.
fn bytes(n: u64) -> String {
    let n = n as f64;
    match n {
        _ if n >= 1e12 => format!("{:.1} TB", n / 1e12),
        _ if n >= 1e9 => format!("{:.1} GB", n / 1e9),
        _ if n >= 1e6 => format!("{:.1} MB", n / 1e6),
        _ => format!("{:.0} kB", n / 1e3),
    }
}

fn disk_line(d: &DiskStatus) -> String {
    let room = match (d.fit, d.capture_bytes) {
        (Some(fit), Some(each)) => format!(": room for about {fit} more captures of {}", bytes(each)),
        _ => String::new(),
    };
    format!(
        "disk     {} free{room} ({} so far)",
        bytes(d.free_bytes),
        count(d.captures as u64, "capture", "captures")
    )
}

fn shutter_line(s: &ShutterStatus) -> String {
    let mut line = format!(
        "shutter  {} {}; {}, {}, {}",
        s.port,
        if s.open { "open" } else { "CLOSED" },
        count(s.opens, "opening", "openings"),
        count(s.shots, "shot", "shots"),
        count(s.losses, "loss", "losses")
    );
    if let Some(e) = &s.error {
        line += &format!("; last error: {e}");
    }
    line
}

impl DaemonStatus {
    /// The status in a few lines: state and uptime, the camera's USB device,
    /// a DSLR's shutter, the running job (its stop, or what it waits for),
    /// the processing and queued jobs, and the counts since start.
    pub fn summary(&self) -> String {
        let state = match self.state {
            DaemonState::Capturing => "capturing",
            DaemonState::Processing => "processing",
            DaemonState::Idle => "idle",
        };
        let mut lines = vec![format!(
            "lightprobe {}, up {}: {state}",
            self.version,
            uptime(self.uptime_s)
        )];
        lines.push(match &self.camera {
            Some(c) => camera_line(c),
            None => "camera   not watched on the USB bus".into(),
        });
        if let Some(s) = &self.shutter {
            lines.push(shutter_line(s));
        }
        if let Some(d) = &self.disk {
            lines.push(disk_line(d));
        }
        if let Some(r) = &self.running {
            let at = match &r.progress {
                Some(Event::Progress {
                    progress: Progress::Stop { stop, stops, label },
                    ..
                }) => format!(": stop {} of {stops} ({label})", stop + 1),
                Some(Event::Progress {
                    progress: Progress::Landed(l),
                    ..
                }) => format!(": stop {} of {} ({}) landed", l.stop + 1, l.stops, l.label),
                Some(Event::Progress {
                    progress: Progress::Views { views, of, .. },
                    ..
                }) => format!(": {views} of {of} calibration views"),
                _ => String::new(),
            };
            lines.push(format!("running  {}{at}", r.id));
            if let Some(w) = &r.waiting {
                lines.push(format!(
                    "         WAITING for you: {w} (then `lightprobe ctl confirm {}`)",
                    r.id
                ));
            }
        }
        if !self.processing.is_empty() {
            lines.push(format!("processing {}", self.processing.join(", ")));
        }
        lines.push(if self.queued.is_empty() {
            "queued   none".into()
        } else {
            format!("queued   {}", self.queued.join(", "))
        });
        lines.push(format!("since start: {} done, {} failed", self.done, self.failed));
        lines.join("\n")
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::api::reply::Running;

    fn idle() -> DaemonStatus {
        DaemonStatus {
            state: DaemonState::Idle,
            running: None,
            processing: vec![],
            queued: vec![],
            done: 3,
            failed: 1,
            camera: None,
            shutter: None,
            disk: None,
            controls: None,
            subscribers: 0,
            uptime_s: 7385.0,
            version: "0.1.0".into(),
        }
    }

    #[test]
    fn an_idle_daemon_in_four_lines() {
        assert_eq!(
            idle().summary(),
            "lightprobe 0.1.0, up 2 h 03 min: idle\ncamera   not watched on the USB bus\nqueued   none\n\
             since start: 3 done, 1 failed"
        );
    }

    #[test]
    fn a_capture_waiting_for_the_operator_with_the_camera_and_shutter() {
        let s = DaemonStatus {
            state: DaemonState::Capturing,
            running: Some(Running {
                id: "job-4".into(),
                progress: Some(Event::Progress {
                    id: "job-4".into(),
                    progress: Progress::Stop {
                        stop: 0,
                        stops: 6,
                        label: "1/200 s".into(),
                    },
                }),
                nd_od: Some(3.0),
                waiting: Some("fit the ND 3.0 filter".into()),
            }),
            processing: vec!["job-3".into()],
            queued: vec!["job-5".into(), "job-6".into()],
            camera: Some(CameraStatus {
                usb: "1209:0001".into(),
                present: false,
                device: None,
                arrivals: 1,
                removals: 1,
                resets: 0,
                error: None,
            }),
            shutter: Some(ShutterStatus {
                port: "/dev/ttyUSB0".into(),
                open: true,
                opens: 1,
                shots: 12,
                losses: 0,
                error: None,
                device_shots: None,
            }),
            disk: Some(DiskStatus {
                free_bytes: 12_345_000_000,
                captures: 4,
                capture_bytes: Some(88_000_000),
                fit: Some(140),
            }),
            uptime_s: 250.0,
            ..idle()
        };
        let text = s.summary();
        for want in [
            "up 4 min 10 s: capturing",
            "camera   1209:0001 NOT on the USB bus (check the cable); 1 arrival, 1 removal, 0 resets",
            "shutter  /dev/ttyUSB0 open; 1 opening, 12 shots, 0 losses",
            "running  job-4: stop 1 of 6 (1/200 s)",
            "WAITING for you: fit the ND 3.0 filter (then `lightprobe ctl confirm job-4`)",
            "disk     12.3 GB free: room for about 140 more captures of 88.0 MB (4 captures so far)",
            "processing job-3",
            "queued   job-5, job-6",
        ] {
            assert!(text.contains(want), "{want:?} missing from:\n{text}");
        }
    }
}
