//! Calibration plots as PNG: where the corners were seen (coverage), how
//! uncertain the projection is across the image, and the residuals.
//!
//! These are images of the sensor, not curves, so they are rasters drawn
//! straight into an RGB buffer (text through [`crate::plot`]'s pen): the
//! image frame is scaled to at most 800 px wide.

use glam::DVec2;

use super::uncertainty::{PixelGrid, ViewObs};
use crate::error::Error;
use crate::plot::{palette, Pen};

const MAX_W: f64 = 800.0;
const TOP: u32 = 36;
const BAR: u32 = 90;

/// An RGB raster with a title band on top and an optional colour bar on the right.
struct Canvas {
    w: u32,
    h: u32,
    buf: Vec<u8>,
    /// Image pixels → canvas pixels.
    scale: f64,
}

impl Canvas {
    fn new(img_w: u32, img_h: u32, bar: bool) -> Canvas {
        let scale = (MAX_W / img_w as f64).min(1.0).max(120.0 / img_w as f64);
        let w = (img_w as f64 * scale).round() as u32 + if bar { BAR } else { 0 } + 20;
        let h = (img_h as f64 * scale).round() as u32 + TOP + 20;
        Canvas {
            w,
            h,
            buf: vec![255; (w * h * 3) as usize],
            scale,
        }
    }
    fn to_canvas(&self, q: DVec2) -> (i64, i64) {
        (
            (10.0 + (q.x + 0.5) * self.scale) as i64,
            (TOP as f64 + (q.y + 0.5) * self.scale) as i64,
        )
    }
    fn put(&mut self, x: i64, y: i64, c: [u8; 3]) {
        if x >= 0 && y >= 0 && (x as u32) < self.w && (y as u32) < self.h {
            let i = 3 * (y as usize * self.w as usize + x as usize);
            self.buf[i..i + 3].copy_from_slice(&c);
        }
    }
    fn rect(&mut self, x0: i64, y0: i64, x1: i64, y1: i64, c: [u8; 3]) {
        for y in y0..y1 {
            for x in x0..x1 {
                self.put(x, y, c);
            }
        }
    }
    fn frame(&mut self, x0: i64, y0: i64, x1: i64, y1: i64) {
        for x in x0..=x1 {
            self.put(x, y0, [0; 3]);
            self.put(x, y1, [0; 3]);
        }
        for y in y0..=y1 {
            self.put(x0, y, [0; 3]);
            self.put(x1, y, [0; 3]);
        }
    }
    fn dot(&mut self, q: DVec2, r: i64, c: [u8; 3]) {
        let (x, y) = self.to_canvas(q);
        for dy in -r..=r {
            for dx in -r..=r {
                if dx * dx + dy * dy <= r * r {
                    self.put(x + dx, y + dy, c);
                }
            }
        }
    }
    fn text(&mut self, px: f32, s: &str, at: (f32, f32), anchor: (f32, f32)) -> Result<(), Error> {
        let (w, h) = (self.w, self.h);
        Pen::new(&mut self.buf, w, h)?.text(px, s, at, anchor, false);
        Ok(())
    }
    fn png(&self) -> Result<Vec<u8>, Error> {
        crate::io::png::encode_8bit(self.w, self.h, 3, &self.buf)
    }
    fn image_frame(&mut self, img_w: u32, img_h: u32) {
        let (x0, y0) = self.to_canvas(DVec2::splat(-0.5));
        let (x1, y1) = self.to_canvas(DVec2::new(img_w as f64 - 0.5, img_h as f64 - 0.5));
        self.frame(x0 - 1, y0 - 1, x1, y1);
    }
}

/// A perceptually ordered colour map (five viridis anchors, linearly interpolated).
pub fn colormap(t: f64) -> [u8; 3] {
    const A: [[f64; 3]; 5] = [
        [68.0, 1.0, 84.0],
        [59.0, 82.0, 139.0],
        [33.0, 145.0, 140.0],
        [94.0, 201.0, 98.0],
        [253.0, 231.0, 37.0],
    ];
    let t = if t.is_finite() { t.clamp(0.0, 1.0) } else { 1.0 } * 4.0;
    let i = (t.floor() as usize).min(3);
    let f = t - i as f64;
    std::array::from_fn(|c| (A[i][c] * (1.0 - f) + A[i + 1][c] * f).round() as u8)
}

/// Corners of every view over the image frame, a colour per view; cells of a
/// 10 × 10 grid that no corner reached are shaded.
pub fn coverage_png(views: &[ViewObs], width: u32, height: u32) -> Result<Vec<u8>, Error> {
    let mut c = Canvas::new(width, height, false);
    let mut hit = [false; 100];
    for q in views.iter().flat_map(|v| &v.image) {
        let i = ((q.x + 0.5) / width as f64 * 10.0).floor().clamp(0.0, 9.0) as usize;
        let j = ((q.y + 0.5) / height as f64 * 10.0).floor().clamp(0.0, 9.0) as usize;
        hit[j * 10 + i] = true;
    }
    for (k, h) in hit.iter().enumerate() {
        if !h {
            let a = DVec2::new(
                (k % 10) as f64 * width as f64 / 10.0 - 0.5,
                (k / 10) as f64 * height as f64 / 10.0 - 0.5,
            );
            let b = a + DVec2::new(width as f64 / 10.0, height as f64 / 10.0);
            let (x0, y0) = c.to_canvas(a);
            let (x1, y1) = c.to_canvas(b);
            c.rect(x0, y0, x1, y1, [255, 220, 220]);
        }
    }
    for (i, v) in views.iter().enumerate() {
        for q in &v.image {
            c.dot(*q, 2, palette(i));
        }
    }
    c.image_frame(width, height);
    let covered = hit.iter().filter(|h| **h).count();
    c.text(
        16.0,
        &format!(
            "Corner coverage: {} views, {covered}% of cells (unreached cells shaded)",
            views.len()
        ),
        (10.0, 8.0),
        (0.0, 0.0),
    )?;
    c.png()
}

/// A heat map of `grid` (values in px) over the image frame, with a
/// logarithmic colour bar (uncertainty spans decades from the centre to the
/// unobserved corners).
pub fn heatmap_png(grid: &PixelGrid, width: u32, height: u32, title: &str) -> Result<Vec<u8>, Error> {
    let mut c = Canvas::new(width, height, true);
    let vmax = grid.max().max(1e-12);
    let vmin = grid
        .values
        .iter()
        .copied()
        .filter(|v| *v > 0.0)
        .fold(vmax, f64::min)
        .max(vmax * 1e-3);
    let (lmin, lmax) = (vmin.log10(), vmax.log10().max(vmin.log10() + 1e-9));
    let t_of = |v: f64| (v.max(vmin).log10() - lmin) / (lmax - lmin);
    let (iw, ih) = ((width as f64 * c.scale) as i64, (height as f64 * c.scale) as i64);
    for y in 0..ih {
        for x in 0..iw {
            // Bilinear interpolation of the grid at this image position.
            let gx = (x as f64 / c.scale) / (width - 1).max(1) as f64 * (grid.nx - 1) as f64;
            let gy = (y as f64 / c.scale) / (height - 1).max(1) as f64 * (grid.ny - 1) as f64;
            let (i0, j0) = (
                (gx.floor() as usize).min(grid.nx - 1),
                (gy.floor() as usize).min(grid.ny - 1),
            );
            let (i1, j1) = ((i0 + 1).min(grid.nx - 1), (j0 + 1).min(grid.ny - 1));
            let (fx, fy) = (gx - i0 as f64, gy - j0 as f64);
            let v = |i: usize, j: usize| grid.values[j * grid.nx + i];
            let val =
                (v(i0, j0) * (1.0 - fx) + v(i1, j0) * fx) * (1.0 - fy) + (v(i0, j1) * (1.0 - fx) + v(i1, j1) * fx) * fy;
            c.put(10 + x, TOP as i64 + y, colormap(t_of(val)));
        }
    }
    c.image_frame(width, height);
    let bx = 10 + iw + 20;
    for y in 0..ih {
        let col = colormap(1.0 - y as f64 / ih.max(1) as f64);
        c.rect(bx, TOP as i64 + y, bx + 18, TOP as i64 + y + 1, col);
    }
    c.frame(bx, TOP as i64, bx + 18, TOP as i64 + ih);
    for k in 0..=4 {
        let y = TOP as f32 + ih as f32 * (1.0 - k as f32 / 4.0);
        let v = 10f64.powf(lmin + (lmax - lmin) * k as f64 / 4.0);
        c.text(12.0, &format!("{v:.3}"), (bx as f32 + 22.0, y), (0.0, 0.5))?;
    }
    c.text(16.0, title, (10.0, 8.0), (0.0, 0.0))?;
    c.png()
}

/// Residual vectors (projected − detected) of every corner as a scatter about
/// the origin, a colour per view, with the 1σ circle of the estimated noise.
pub fn residuals_png(residuals: &[Vec<DVec2>], sigma_px: f64) -> Result<Vec<u8>, Error> {
    let side = 600u32;
    let mut c = Canvas::new(side, side, false);
    let r_max = residuals
        .iter()
        .flatten()
        .map(|d| d.x.abs().max(d.y.abs()))
        .fold(3.0 * sigma_px, f64::max)
        .max(1e-6)
        * 1.1;
    let to = |d: DVec2| {
        DVec2::new(
            (d.x / r_max + 1.0) * 0.5 * (side - 1) as f64,
            (d.y / r_max + 1.0) * 0.5 * (side - 1) as f64,
        )
    };
    for t in 0..2 * side {
        let t = t as f64 / (2 * side) as f64 * std::f64::consts::TAU;
        c.dot(to(DVec2::new(t.cos(), t.sin()) * sigma_px), 0, [120, 120, 120]);
        c.dot(to(DVec2::new(t.cos(), 0.0) * r_max), 0, [200, 200, 200]);
        c.dot(to(DVec2::new(0.0, t.sin()) * r_max), 0, [200, 200, 200]);
    }
    for (i, v) in residuals.iter().enumerate() {
        for d in v {
            c.dot(to(*d), 1, palette(i));
        }
    }
    c.image_frame(side, side);
    c.text(
        16.0,
        &format!("Residuals (px), axes ±{r_max:.2}; grey circle: σ̂ = {sigma_px:.3} px"),
        (10.0, 8.0),
        (0.0, 0.0),
    )?;
    c.png()
}
