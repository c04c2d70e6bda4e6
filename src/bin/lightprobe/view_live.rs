//! `lightprobe view --live`: the live see-through loop of `render --live`
//! (assembled alike: [`crate::live_cmd::assemble`]) in a window (winit,
//! X11) sized to the side-by-side frame, until it is closed or `--frames`
//! have been shown. Each frame is encoded through each eye's measured
//! response ([`DisplayEncoder`]) and presented; the latency is also measured
//! up to the present (after [`Presenter::present`] returns).
//!
//! Faults: when no new video comes (the loop shows its last video frame,
//! `stale`, or has nothing new at all) or the camera is gone, the window
//! keeps showing the last frame with a red border and banner
//! ([`mark_stale`]) and the newest of the loop's messages as its title;
//! when frames come back it shows them as before.

use std::sync::Arc;
use std::time::Instant;

use anyhow::{Context, Result};
use serde::Serialize;
use winit::window::Window;

use lightprobe::camera::video::Clock;
use lightprobe::render::gpu::Gpu;
use lightprobe::render::present::{mark_stale, Presenter};
use lightprobe::render::seethrough::encode::DisplayEncoder;
use lightprobe::render::seethrough::report::{LiveReport, Spread};
use lightprobe::render::seethrough::run::{LiveLoop, Step};

use crate::live_cmd::{assemble, write_report, Assembled, LiveArgs};
use crate::render_cmd::RenderCmd;
use crate::view_cmd::{open_window, run_window, sized_presenter, WindowApp};

/// The window's title while frames come.
const TITLE: &str = "lightprobe view --live";

/// What the window adds to the loop's report (`--report`: beside its keys).
#[derive(Serialize)]
struct WindowReport {
    /// Frames presented (the stale ones again included).
    shown: u32,
    /// Of those, marked stale.
    marked_stale: u32,
    /// Capture → after the present, ms, over the loop's frames.
    present_latency_ms: Spread,
    /// The same for each of the loop's frames (`per_frame`), in order.
    per_frame_present_latency_ms: Vec<f64>,
    /// Of that, after the loop's read-back: the encode (and stale mark), ms.
    encode_ms: Spread,
    /// And the upload and present ([`Presenter::present`]), ms.
    present_ms: Spread,
}

/// `--report`'s JSON: the loop's report and the window's.
#[derive(Serialize)]
struct ViewReport<'a> {
    #[serde(flatten)]
    live: &'a LiveReport,
    window: &'a WindowReport,
}

struct App<'g> {
    lp: LiveLoop<'g>,
    gpu: &'g Gpu,
    window: Arc<Window>,
    presenter: Presenter,
    clock: Clock,
    eye: (usize, usize),
    /// The encoder of the last exposure seen.
    encoder: Option<(f64, DisplayEncoder)>,
    /// The last fresh frame, encoded and unmarked.
    last: Option<Vec<u8>>,
    title: String,
    frames: Option<u32>,
    shown: u32,
    marked_stale: u32,
    latency: Vec<f64>,
    encode_ms: Vec<f64>,
    present_ms: Vec<f64>,
    error: Option<anyhow::Error>,
}

impl App<'_> {
    /// The step's frame in 8-bit RGB through each eye's response.
    fn encode(&mut self, step: &Step) -> Result<Vec<u8>> {
        let e = step.exposure_s;
        if self.encoder.as_ref().is_none_or(|(at, _)| *at != e) {
            self.encoder = Some((e, DisplayEncoder::new(&self.lp.measured().responses, e)));
        }
        let enc = &self.encoder.as_ref().context("no encoder")?.1;
        Ok(enc.encode(&step.image, self.eye.0, self.eye.1)?)
    }

    /// One frame of the loop, presented.
    fn draw(&mut self) -> Result<()> {
        let step = self.lp.step()?;
        let stepped = Instant::now();
        let (rgb, stale) = match &step {
            Some(s) => {
                let rgb = self.encode(s)?;
                if !s.record.stale {
                    self.last = Some(rgb.clone());
                }
                (rgb, s.record.stale)
            }
            // Nothing new at all: the last frame again.
            None => match &self.last {
                Some(l) => (l.clone(), true),
                None => return Ok(()),
            },
        };
        let mut rgb = rgb;
        let (w, h) = (2 * self.eye.0 as u32, self.eye.1 as u32);
        let title = if stale {
            let why = self.lp.messages().last().map_or("no new video", String::as_str);
            mark_stale(&mut rgb, w, h, &format!("STALE: {why}"))?;
            self.marked_stale += 1;
            format!("{TITLE}: STALE: {why}")
        } else {
            TITLE.to_string()
        };
        if title != self.title {
            self.window.set_title(&title);
            self.title = title;
        }
        let encoded = Instant::now();
        self.presenter.present(self.gpu, &rgb)?;
        self.encode_ms.push((encoded - stepped).as_secs_f64() * 1e3);
        self.present_ms.push(encoded.elapsed().as_secs_f64() * 1e3);
        if let Some(s) = &step {
            // Capture → now, on the loop's clock; a virtual clock stands
            // at the loop's read-back: the wall time since is added.
            let ms = match &self.clock {
                Clock::Monotonic => self.clock.now().as_secs_f64() * 1e3 - s.record.captured_ms,
                Clock::Virtual(_) => s.record.latency_ms + stepped.elapsed().as_secs_f64() * 1e3,
            };
            self.latency.push(ms);
        }
        self.shown += 1;
        Ok(())
    }
}

impl WindowApp for App<'_> {
    fn draw(&mut self) -> Result<()> {
        App::draw(self)
    }
    fn done(&self) -> bool {
        self.frames.is_some_and(|n| self.shown >= n)
    }
    fn window(&self) -> &Window {
        &self.window
    }
    fn resize(&mut self, size: (u32, u32)) {
        self.presenter.resize(self.gpu, size);
    }
    fn fail(&mut self, e: anyhow::Error) {
        self.error = Some(e);
    }
}

/// Runs `lightprobe view --live`.
pub fn view_live(args: &LiveArgs, cmd: &RenderCmd) -> Result<()> {
    if let Some(n) = cmd.frames {
        anyhow::ensure!(
            (1..=1_000_000).contains(&n),
            "--frames must be 1 to 1000000 (leave it out to run until the window closes)"
        );
    }
    let (event_loop, window, surface, gpu) = open_window(TITLE)?;
    let Assembled { profile, model, inputs } = assemble(args, cmd, &gpu)?;
    let clock = inputs.clock.clone();
    let eye = (profile.eye.width, profile.eye.height);
    let lp = LiveLoop::new(&gpu, &profile, &model, inputs)?;
    let presenter = sized_presenter(&gpu, &window, surface, (2 * eye.0, eye.1))?;
    let mut app = App {
        lp,
        gpu: &gpu,
        window,
        presenter,
        clock,
        eye: (eye.0 as usize, eye.1 as usize),
        encoder: None,
        last: None,
        title: TITLE.to_string(),
        frames: cmd.frames,
        shown: 0,
        marked_stale: 0,
        latency: Vec::new(),
        encode_ms: Vec::new(),
        present_ms: Vec::new(),
        error: None,
    };
    run_window(event_loop, &mut app)?;
    if let Some(e) = app.error.take() {
        return Err(e);
    }
    anyhow::ensure!(app.shown > 0, "the window closed before a frame was shown");
    let report = app.lp.report();
    let window = WindowReport {
        shown: app.shown,
        marked_stale: app.marked_stale,
        present_latency_ms: Spread::of(app.latency.iter().copied()),
        per_frame_present_latency_ms: app.latency.clone(),
        encode_ms: Spread::of(app.encode_ms.iter().copied()),
        present_ms: Spread::of(app.present_ms.iter().copied()),
    };
    write_report(
        args,
        &ViewReport {
            live: &report,
            window: &window,
        },
    )?;
    println!("{}", report.summary());
    let l = window.present_latency_ms;
    println!(
        "window: {} frames presented ({} marked stale), {}×{}; latency capture → present p50 {:.2} ms, \
         p99 {:.2} ms, max {:.2} ms{} (after the loop's read-back: encode {:.2}, present {:.2} ms p50)",
        window.shown,
        window.marked_stale,
        2 * eye.0,
        eye.1,
        l.p50,
        l.p99,
        l.max,
        if report.virtual_clock {
            " (the loop's virtual latency + the wall time to the present)"
        } else {
            ""
        },
        window.encode_ms.p50,
        window.present_ms.p50,
    );
    if let Some(p) = &args.report {
        println!("report: {}", p.display());
    }
    Ok(())
}
