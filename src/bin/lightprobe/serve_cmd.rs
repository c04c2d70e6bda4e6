//! `lightprobe serve` (the daemon) and `lightprobe ctl` (its client).

use std::io::{BufRead, BufReader, Write};
use std::os::unix::net::UnixStream;
use std::path::PathBuf;

use anyhow::{Context, Result};
use clap::{Args, Subcommand};
use serde_json::json;

use lightprobe::api::{Answer, Call, Event, JobEvent, JobStatus, Reply, Request};
use lightprobe::service::server::Service;

/// Arguments of `lightprobe serve`.
#[derive(Args)]
pub struct ServeCmd {
    /// Config file (default: the built-in configs/sim.toml).
    #[arg(long)]
    config: Option<PathBuf>,
    /// The API socket (default: service.socket).
    #[arg(long)]
    socket: Option<PathBuf>,
}

/// Runs the daemon until it is stopped.
pub fn serve(cmd: ServeCmd) -> Result<()> {
    let mut cfg = crate::load_config(cmd.config.as_deref())?;
    if let Some(s) = cmd.socket {
        cfg.service.socket = s;
    }
    let socket = cfg.resolve(&cfg.service.socket);
    let service = Service::start(cfg)?;
    // SIGTERM (systemctl stop) or SIGINT: cancel the jobs, let the capture
    // thread finish its clean failure, remove the socket, exit 0.
    let stop = std::sync::Arc::new(std::sync::atomic::AtomicBool::new(false));
    for sig in [signal_hook::consts::SIGTERM, signal_hook::consts::SIGINT] {
        signal_hook::flag::register(sig, stop.clone()).context("cannot handle SIGTERM")?;
    }
    {
        let (service, socket) = (service.clone(), socket.clone());
        std::thread::spawn(move || {
            while !stop.load(std::sync::atomic::Ordering::SeqCst) {
                std::thread::sleep(std::time::Duration::from_millis(50));
            }
            // Publishes `stopping`: systemd gets STOPPING=1 (service::notify).
            let clean = service.stop(std::time::Duration::from_secs(8));
            let _ = std::fs::remove_file(&socket);
            tracing::info!(clean, "stopped");
            std::process::exit(if clean { 0 } else { 1 });
        });
    }
    service.serve_http()?;
    service.serve(|| {
        tracing::info!(socket = %socket.display(), captures = %service.captures().display(), "serving");
        // systemd (Type=notify): READY=1, STATUS=idle, and the watchdog's
        // pings from the workers' liveness.
        service.notify_ready();
    })?;
    Ok(())
}

/// Arguments of `lightprobe ctl`.
#[derive(Args)]
pub struct CtlCmd {
    /// The daemon's socket (default: the config's service.socket).
    #[arg(long)]
    socket: Option<PathBuf>,
    /// Config file whose service.socket to use.
    #[arg(long)]
    config: Option<PathBuf>,
    #[command(subcommand)]
    what: Ctl,
}

/// What to ask.
#[derive(Subcommand)]
enum Ctl {
    /// The daemon's state, in a few lines (`--json`: the reply as it is).
    Status {
        /// The JSON reply, for scripts.
        #[arg(long)]
        json: bool,
    },
    /// Queue a capture.
    Capture {
        /// Meter the stops (default: the daemon's bracket.auto).
        #[arg(long, conflicts_with = "no_auto")]
        auto: bool,
        /// Shoot the planned stops even if the daemon's bracket.auto is set.
        #[arg(long)]
        no_auto: bool,
        /// The stops, e.g. 1/200,1/30,1/2.
        #[arg(long, value_delimiter = ',')]
        stops: Option<Vec<String>>,
        /// A name for the capture, kept in its manifest.
        #[arg(long)]
        label: Option<String>,
        /// Where the probe stands, X,Y,Z in metres (the probe's frame),
        /// instead of the config's probe.position_m.
        #[arg(long, value_delimiter = ',', allow_negative_numbers = true)]
        position: Option<Vec<f64>>,
        /// Wait for the job to finish, printing its events.
        #[arg(long)]
        wait: bool,
    },
    /// The captures.
    List,
    /// One capture's manifest.
    Get {
        /// Its name (from list).
        id: String,
    },
    /// Cancel the running job, or a queued one.
    Cancel {
        /// The job id; none: the running one.
        id: Option<String>,
    },
    /// Tell a waiting job that what it asked is done (the ND filter its
    /// `waiting` event names is fitted, or taken off).
    Confirm {
        /// The waiting job's id.
        id: String,
    },
    /// Delete a finished capture (asks first on a terminal).
    Delete {
        /// Its name (from list).
        id: String,
        /// Do not ask.
        #[arg(long)]
        yes: bool,
    },
    /// Print events as they come.
    Subscribe {
        /// Stop after this many events.
        #[arg(long)]
        count: Option<usize>,
    },
    /// Send one raw JSON request line.
    Raw {
        /// The request.
        json: String,
    },
}

/// Runs `lightprobe ctl`: prints each reply line; exits non-zero on an
/// error reply.
pub fn ctl(cmd: CtlCmd) -> Result<()> {
    let socket = match cmd.socket {
        Some(s) => s,
        None => {
            let cfg = crate::load_config(cmd.config.as_deref())?;
            cfg.resolve(&cfg.service.socket)
        }
    };
    let stream = UnixStream::connect(&socket).with_context(|| {
        format!(
            "cannot reach the daemon at {}: is `lightprobe serve` running (and is this its socket)?",
            socket.display()
        )
    })?;
    let mut writer = stream.try_clone()?;
    let mut reader = BufReader::new(stream);
    let request = match &cmd.what {
        Ctl::Status { .. } => Request::Status,
        Ctl::Capture {
            auto,
            no_auto,
            stops,
            label,
            position,
            ..
        } => Request::Capture {
            auto: auto_choice(*auto, *no_auto),
            stops: stops.clone(),
            label: label.clone(),
            position_m: match position.as_deref() {
                None => None,
                Some(&[x, y, z]) => Some([x, y, z]),
                Some(p) => anyhow::bail!(
                    "--position takes X,Y,Z (three numbers, metres), not {} numbers",
                    p.len()
                ),
            },
        },
        Ctl::List => Request::List,
        Ctl::Get { id } => Request::Get { id: id.clone() },
        Ctl::Cancel { id } => Request::Cancel { id: id.clone() },
        Ctl::Confirm { id } => Request::Confirm { id: id.clone() },
        Ctl::Delete { id, yes } => {
            if !yes && !confirmed_on_terminal(&format!("delete capture {id} and all its files?"))? {
                anyhow::bail!("not deleted (`--yes` deletes without asking)");
            }
            Request::Delete { id: id.clone() }
        }
        Ctl::Subscribe { .. } => Request::Subscribe,
        Ctl::Raw { json } => {
            // Sent as typed (compacted to one line when it is JSON): the
            // daemon is the judge of what it accepts.
            let line = serde_json::from_str::<serde_json::Value>(json).map_or_else(|_| json.clone(), |v| v.to_string());
            return exchange(&mut writer, &mut reader, &line, None);
        }
    };
    let line = serde_json::to_string(&Call::from(request))?;
    match cmd.what {
        // Subscribe first on a second connection, so no event is missed.
        Ctl::Capture { wait: true, .. } => capture_and_wait(&socket, &line),
        Ctl::Subscribe { count } => exchange(&mut writer, &mut reader, &line, Some(count.unwrap_or(usize::MAX))),
        Ctl::Status { json: false } => status_summary(&mut writer, &mut reader, &line),
        _ => exchange(&mut writer, &mut reader, &line, None),
    }
}

/// Sends one request line and prints the reply; then, after `subscribe`,
/// `events` event lines. An error reply (or one that is not a reply) is
/// an error.
fn exchange(
    writer: &mut UnixStream,
    reader: &mut BufReader<UnixStream>,
    line: &str,
    events: Option<usize>,
) -> Result<()> {
    writeln!(writer, "{line}")?;
    let mut reply = String::new();
    reader.read_line(&mut reply)?;
    println!("{}", reply.trim_end());
    let ok = serde_json::from_str::<Reply>(&reply).is_ok_and(|r| r.ok());
    anyhow::ensure!(ok, "the daemon refused the request");
    if let Some(n) = events {
        for line in reader.lines().take(n) {
            println!("{}", line?);
        }
    }
    Ok(())
}

/// Asks `question` on the terminal; `y` or `yes` is a yes. Without a
/// terminal there is no one to ask: an error naming `--yes`.
fn confirmed_on_terminal(question: &str) -> Result<bool> {
    use std::io::IsTerminal;
    if !std::io::stdin().is_terminal() {
        anyhow::bail!("{question} There is no terminal to ask on: pass --yes");
    }
    eprint!("{question} [y/N] ");
    let mut answer = String::new();
    std::io::stdin().read_line(&mut answer)?;
    Ok(matches!(answer.trim().to_ascii_lowercase().as_str(), "y" | "yes"))
}

/// `ctl status` for people: the reply as [`DaemonStatus::summary`] lines.
fn status_summary(writer: &mut UnixStream, reader: &mut BufReader<UnixStream>, line: &str) -> Result<()> {
    writeln!(writer, "{line}")?;
    let mut reply = String::new();
    reader.read_line(&mut reply)?;
    let reply: Reply =
        serde_json::from_str(&reply).with_context(|| format!("the daemon's reply is not a reply: {reply:?}"))?;
    match reply.answer {
        Answer::Status(s) => {
            println!("{}", s.summary());
            Ok(())
        }
        Answer::Error { error } => anyhow::bail!("the daemon refused status: {error}"),
        other => anyhow::bail!("the daemon answered status with {other:?}"),
    }
}

fn capture_and_wait(socket: &std::path::Path, request: &str) -> Result<()> {
    let events = UnixStream::connect(socket)?;
    let mut ev_writer = events.try_clone()?;
    writeln!(ev_writer, "{}", serde_json::to_string(&Call::from(Request::Subscribe))?)?;
    let mut ev = BufReader::new(events);
    let mut first = String::new();
    ev.read_line(&mut first)?;
    let mut s = UnixStream::connect(socket)?;
    writeln!(s, "{request}")?;
    let mut reply = String::new();
    BufReader::new(s.try_clone()?).read_line(&mut reply)?;
    println!("{}", reply.trim_end());
    let reply: Reply = serde_json::from_str(&reply).context("the daemon's reply is not a reply")?;
    let job = match reply.answer {
        Answer::Queued { job, .. } => job,
        Answer::Error { error } => anyhow::bail!("the daemon refused the capture: {error}"),
        other => anyhow::bail!("the daemon answered a capture with {other:?}"),
    };
    for line in ev.lines() {
        let line = line?;
        // An event this client does not know (a newer daemon's) is skipped.
        let Ok(event) = serde_json::from_str::<Event>(&line) else {
            continue;
        };
        if event.job_id() == Some(job.as_str()) || matches!(event, Event::Illumination { .. }) {
            println!("{line}");
        }
        if let Event::Job(JobEvent {
            id,
            status,
            error,
            reason,
            nd_od,
            ..
        }) = &event
        {
            if *id != job {
                continue;
            }
            if let (JobStatus::Waiting, Some(_)) = (status, nd_od) {
                eprintln!(
                    "lightprobe: {job} waits for the operator: {}; then run `lightprobe ctl confirm {job}`",
                    reason.as_deref().unwrap_or("fit the ND filter")
                );
            }
            match status {
                JobStatus::Done => return Ok(()),
                JobStatus::Failed | JobStatus::Cancelled => anyhow::bail!(
                    "the capture did not complete: {}",
                    error.as_deref().unwrap_or("cancelled before it started")
                ),
                _ => {}
            }
        }
    }
    anyhow::bail!("the daemon closed the connection before the job finished")
}

/// `lightprobe devices`: the V4L2 nodes with their USB devices, and the bus.
pub fn devices(as_json: bool) -> Result<()> {
    use lightprobe::camera::usb::{v4l2_nodes, RusbBus, UsbBus};
    let nodes = v4l2_nodes(std::path::Path::new("/sys"), std::path::Path::new("/dev"));
    let bus = RusbBus.list();
    if as_json {
        let nodes: Vec<_> = nodes
            .iter()
            .map(|(n, u)| match u {
                Ok(u) => json!({"node": n, "usb": u.id().to_string(), "bus": u.bus, "address": u.address}),
                Err(e) => json!({"node": n, "usb": null, "why": e.to_string()}),
            })
            .collect();
        let bus = match &bus {
            Ok(list) => json!(list.iter().map(|d| d.to_string()).collect::<Vec<_>>()),
            Err(e) => json!({"error": e.to_string()}),
        };
        println!("{}", json!({"v4l2": nodes, "usb_bus": bus}));
        return Ok(());
    }
    println!("V4L2 nodes (sysfs):");
    if nodes.is_empty() {
        println!("  none (is the camera plugged in, and uvcvideo loaded?)");
    }
    for (n, u) in &nodes {
        match u {
            Ok(u) => println!("  {}  USB {u}  (service.camera_usb = \"{}\")", n.display(), u.id()),
            Err(e) => println!("  {}  no USB device: {e}", n.display()),
        }
    }
    println!("USB bus (libusb):");
    match bus {
        Ok(list) if list.is_empty() => println!("  no devices"),
        Ok(list) => list.iter().for_each(|d| println!("  {d}")),
        Err(e) => println!("  {e}"),
    }
    Ok(())
}

/// `--auto`, `--no-auto` or neither (the daemon's `bracket.auto` decides).
fn auto_choice(auto: bool, no_auto: bool) -> Option<bool> {
    match (auto, no_auto) {
        (true, _) => Some(true),
        (_, true) => Some(false),
        _ => None,
    }
}

#[cfg(test)]
mod tests {
    use clap::Parser;

    use super::*;

    #[derive(Parser)]
    struct Ctl1 {
        #[command(flatten)]
        cmd: CtlCmd,
    }

    fn auto_of(args: &[&str]) -> Option<bool> {
        let c = Ctl1::try_parse_from(["ctl"].iter().chain(args)).unwrap();
        match c.cmd.what {
            Ctl::Capture { auto, no_auto, .. } => auto_choice(auto, no_auto),
            _ => panic!("not a capture"),
        }
    }

    #[test]
    fn ctl_capture_leaves_auto_to_the_daemon_unless_told() {
        assert_eq!(auto_of(&["capture"]), None);
        assert_eq!(auto_of(&["capture", "--auto"]), Some(true));
        assert_eq!(auto_of(&["capture", "--no-auto"]), Some(false));
        assert!(Ctl1::try_parse_from(["ctl", "capture", "--auto", "--no-auto"]).is_err());
    }
}
