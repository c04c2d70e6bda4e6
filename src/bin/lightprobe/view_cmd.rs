//! `lightprobe view`: the same scene and frames as `render`, in a window
//! (winit, X11), until it is closed or `--frames` have been shown; the
//! timing report adds the latency from each frame's timestamp to its
//! present. `--move` swings the object back and forth over 240 frames.

use std::sync::Arc;
use std::time::Instant;

use anyhow::{Context, Result};
use winit::application::ApplicationHandler;
use winit::dpi::PhysicalSize;
use winit::event::WindowEvent;
use winit::event_loop::{ActiveEventLoop, EventLoop};
use winit::window::{Window, WindowId};

use lightprobe::render::gpu::Gpu;
use lightprobe::render::present::Presenter;
use lightprobe::render::session::{Model, Session};

use crate::render_cmd::RenderCmd;
use crate::render_session::{probe_report, stats, swap_report};

/// Frames per swing of `--move` in the window.
const SWING: u32 = 240;

struct App<'s, 'a> {
    session: &'s mut Session<'a>,
    gpu: &'a Gpu,
    window: Arc<Window>,
    presenter: Presenter,
    frames: Option<u32>,
    shown: u32,
    times: Vec<f64>,
    latency: Vec<f64>,
    error: Option<anyhow::Error>,
}

impl App<'_, '_> {
    fn draw(&mut self) -> Result<()> {
        let stamp = Instant::now();
        let k = self.shown % SWING;
        // 0 → 1 → 0 over a swing.
        let t = 1.0 - (2.0 * k as f64 / SWING as f64 - 1.0).abs();
        let img = self.session.frame(self.shown, t)?;
        let rendered = stamp.elapsed().as_secs_f64() * 1e3;
        self.presenter.present(self.gpu, &self.session.scene.encode(&img))?;
        self.times.push(rendered);
        self.latency.push(stamp.elapsed().as_secs_f64() * 1e3);
        self.shown += 1;
        Ok(())
    }
}

impl WindowApp for App<'_, '_> {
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

/// A window's frame loop, as `view` and `view --live` run it: redraw,
/// present, redraw again until closed or done; a draw's error ends it.
pub trait WindowApp {
    /// Draws and presents one frame.
    fn draw(&mut self) -> Result<()>;
    /// Whether enough frames were shown (`--frames`).
    fn done(&self) -> bool;
    /// The window.
    fn window(&self) -> &Window;
    /// The window was resized to `size` pixels.
    fn resize(&mut self, size: (u32, u32));
    /// Keeps the error that ended the loop.
    fn fail(&mut self, e: anyhow::Error);
}

/// Runs `app` in `event_loop` until the window closes or it is done.
pub fn run_window<A: WindowApp>(event_loop: EventLoop<()>, app: &mut A) -> Result<()> {
    event_loop
        .run_app(&mut Handler(app))
        .context("the window's event loop failed")
}

/// winit's side of [`run_window`].
struct Handler<'a, A>(&'a mut A);

impl<A: WindowApp> ApplicationHandler for Handler<'_, A> {
    fn resumed(&mut self, _: &ActiveEventLoop) {
        self.0.window().request_redraw();
    }

    fn window_event(&mut self, event_loop: &ActiveEventLoop, _: WindowId, event: WindowEvent) {
        match event {
            WindowEvent::CloseRequested => event_loop.exit(),
            WindowEvent::Resized(size) => self.0.resize((size.width, size.height)),
            WindowEvent::RedrawRequested => {
                if let Err(e) = self.0.draw() {
                    self.0.fail(e);
                    event_loop.exit();
                } else if self.0.done() {
                    event_loop.exit();
                } else {
                    self.0.window().request_redraw();
                }
            }
            _ => {}
        }
    }
}

/// An X11 window titled `title`, its surface, and a GPU that can present
/// to it (the frame's size is set later: [`sized_presenter`]).
pub fn open_window(title: &str) -> Result<(EventLoop<()>, Arc<Window>, wgpu::Surface<'static>, Gpu)> {
    let event_loop = EventLoop::new()
        .context("cannot open a window: no X11 display (set DISPLAY; without a screen, run under `xvfb-run -a`)")?;
    let instance = wgpu::Instance::new(wgpu::InstanceDescriptor {
        backends: wgpu::Backends::from_env().unwrap_or(wgpu::Backends::PRIMARY),
        ..wgpu::InstanceDescriptor::new_with_display_handle(Box::new(event_loop.owned_display_handle()))
    });
    #[allow(deprecated)] // winit 0.30: windows are made before run_app here.
    let window = Arc::new(
        event_loop
            .create_window(Window::default_attributes().with_title(title).with_visible(true))
            .context("cannot create the window")?,
    );
    let surface = instance
        .create_surface(window.clone())
        .context("cannot draw into the window")?;
    let gpu = Gpu::with(&instance, Some(&surface))?;
    Ok((event_loop, window, surface, gpu))
}

/// Sizes `window` to frames of `frame` pixels (as far as the window
/// manager lets it) and presents them on `surface`.
pub fn sized_presenter(
    gpu: &Gpu,
    window: &Window,
    surface: wgpu::Surface<'static>,
    frame: (u32, u32),
) -> Result<Presenter> {
    let size = window
        .request_inner_size(PhysicalSize::new(frame.0, frame.1))
        .unwrap_or(window.inner_size());
    Ok(Presenter::new(gpu, surface, (size.width, size.height), frame)?)
}

/// Runs `lightprobe view` (`--live`: [`crate::view_live::view_live`]).
pub fn view(cmd: RenderCmd) -> Result<()> {
    if cmd.live.live {
        return crate::view_live::view_live(&cmd.live, &cmd);
    }
    if let Some(n) = cmd.frames {
        anyhow::ensure!(
            n >= 1,
            "--frames must be at least 1 (leave it out to run until the window closes)"
        );
    }
    let opts = cmd.options();
    let model = Model::load(opts.mesh.as_deref())?;
    let (event_loop, window, surface, gpu) = open_window("lightprobe view")?;
    let mut session = Session::new(&opts, &gpu, &model)?;
    let (w, h) = session.size();
    let presenter = sized_presenter(&gpu, &window, surface, (w, h))?;
    let mut app = App {
        session: &mut session,
        gpu: &gpu,
        window,
        presenter,
        frames: cmd.frames,
        shown: 0,
        times: Vec::new(),
        latency: Vec::new(),
        error: None,
    };
    run_window(event_loop, &mut app)?;
    if let Some(e) = app.error.take() {
        return Err(e);
    }
    anyhow::ensure!(!app.times.is_empty(), "the window closed before a frame was shown");
    let shown = app.shown;
    let swaps = swap_report(app.session, &app.times);
    let (median, p95) = stats(&mut app.times);
    let (lat, lat95) = stats(&mut app.latency);
    drop(app);
    println!(
        "{shown} frames of {w}×{h} ({} samples each) presented on {}: render median {median:.1} ms ({:.1} fps), \
         p95 {p95:.1} ms; latency (frame timestamp → present) median {lat:.1} ms, p95 {lat95:.1} ms \
         (each frame: the video upload, {}); probes: {}{}",
        cmd.samples,
        gpu.name,
        1e3 / median,
        session.passes,
        probe_report(&session),
        swaps
    );
    Ok(())
}
