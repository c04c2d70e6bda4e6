//! `lightprobe sim-uvc`: the simulated camera as a USB webcam on this
//! machine's USB/IP host controller, bound by the real `uvcvideo`.

use std::io::Write;
use std::path::PathBuf;
use std::time::Duration;

use anyhow::{bail, Context, Result};
use crossbeam_channel::select;
use lightprobe::camera::sim::uvc::{attach, Attachment, Event, SimUvc};
use signal_hook::consts::{SIGINT, SIGTERM, SIGUSR1};

/// `lightprobe sim-uvc`.
#[derive(clap::Args)]
pub struct SimUvcCmd {
    /// Config whose `[sim]` is the scene and sensor (default: the built-in
    /// configs/sim.toml; its marker is left out in builds without OpenCV).
    #[arg(long)]
    config: Option<PathBuf>,
    /// Plug the camera into the local vhci-hcd (as root, after
    /// `modprobe vhci-hcd uvcvideo`), print `node /dev/videoN`, unplug on exit.
    #[arg(long)]
    attach: bool,
    /// Write what every frame really was, and every device event, as JSON lines.
    #[arg(long)]
    record: Option<PathBuf>,
    /// USB serial number (default: sim-<seed>).
    #[arg(long)]
    serial: Option<String>,
    /// Fault: unplug after this many frames (SIGUSR1 plugs it back in).
    #[arg(long)]
    detach_after_frames: Option<u64>,
    /// Fault: stop sending frames after this many, until the host resets the USB port.
    #[arg(long)]
    hang_after_frames: Option<u64>,
    /// How long to wait for uvcvideo's /dev/video* node, seconds.
    #[arg(long, default_value_t = 30)]
    node_timeout_s: u64,
}

pub fn sim_uvc(cmd: SimUvcCmd) -> Result<()> {
    if !cmd.attach {
        bail!(
            "nothing to serve: `lightprobe sim-uvc --attach` plugs the camera into this machine's vhci-hcd \
             (a USB/IP server for remote hosts is not built)"
        );
    }
    let cfg = crate::load_config(cmd.config.as_deref())?;
    let marked = cfg!(feature = "opencv") || cmd.config.is_some();
    let mut opts = lightprobe::capture::sim_uvc_options(&cfg, marked)?;
    if let Some(s) = cmd.serial {
        opts.serial = s;
    }
    opts.record = cmd.record;
    opts.hang_after_frames = cmd.hang_after_frames;
    opts.detach_after_frames = cmd.detach_after_frames;
    let serial = opts.serial.clone();
    let uvc = SimUvc::start(opts)?;
    let sys = PathBuf::from("/sys");
    let (sig_tx, signals) = crossbeam_channel::unbounded();
    let mut sigs =
        signal_hook::iterator::Signals::new([SIGINT, SIGTERM, SIGUSR1]).context("installing signal handlers")?;
    std::thread::spawn(move || {
        for s in sigs.forever() {
            if sig_tx.send(s).is_err() {
                break;
            }
        }
    });
    let timeout = Duration::from_secs(cmd.node_timeout_s);
    let plug = |uvc: &SimUvc| -> Result<Attachment> {
        let att = uvc.attach(&sys)?;
        let node = attach::wait_for_node(&sys, std::path::Path::new("/dev"), &serial, timeout)?;
        tracing::info!("the simulated camera is {} (serial {serial})", node.display());
        // One line per plug-in, for scripts: `node /dev/videoN`.
        println!("node {}", node.display());
        std::io::stdout().flush().ok();
        Ok(att)
    };
    let mut attached = Some(plug(&uvc)?);
    loop {
        select! {
            recv(signals) -> s => match s {
                Ok(SIGUSR1) => {
                    attached = match attached.take() {
                        Some(att) => {
                            uvc.detach(&sys, att)?;
                            println!("unplugged");
                            std::io::stdout().flush().ok();
                            None
                        }
                        None => Some(plug(&uvc)?),
                    };
                }
                _ => break,
            },
            recv(uvc.events()) -> e => if let Ok(Event::DetachNow) = e {
                if let Some(att) = attached.take() {
                    tracing::info!("simulated fault: unplugging after {} frames", cmd.detach_after_frames.unwrap_or(0));
                    uvc.detach(&sys, att)?;
                    println!("unplugged");
                    std::io::stdout().flush().ok();
                }
            },
        }
    }
    if let Some(att) = attached.take() {
        uvc.detach(&sys, att)?;
    }
    Ok(())
}
