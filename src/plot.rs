//! Line plots as PNG: camera response curves, error-against-time trade-offs and
//! the like ("plots wherever a curve says more than a table").
//!
//! A [`Plot`] holds one or more [`Series`] of `(x, y)` points and draws them
//! with [`plotters`] into an RGB buffer, which is encoded with the `png` crate:
//! axes with ticks and numeric tick labels, axis labels, a title and a legend.
//! The legend goes into whichever corner of the plot area the curves cross
//! least. Text is rendered from [`FONT_PATH`] (Debian `fonts-dejavu-core`,
//! installed by `tools/setup`); no fontconfig or freetype is involved.
//!
//! Points that are not finite are skipped, and so are points with a value
//! `<= 0` on a [`Scale::Log10`] axis; a skipped point breaks the line there
//! rather than being bridged.

use std::path::Path;

use ab_glyph::FontRef;
use plotters::coord::ranged1d::{DefaultFormatting, KeyPointHint};
use plotters::element::DashedPathElement;
use plotters::prelude::*;

use crate::error::Error;
use crate::io::atomic::write_atomic;

/// The TrueType font the plots' text is drawn with.
pub const FONT_PATH: &str = "/usr/share/fonts/truetype/dejavu/DejaVuSans.ttf";
fn bad(detail: impl Into<String>) -> Error {
    Error::invalid("the plot", detail)
}
/// Per series, its runs of consecutive drawable points.
type Runs = Vec<Vec<Vec<(f64, f64)>>>;

/// One curve: points joined in the order given.
#[derive(Debug, Clone, PartialEq)]
pub struct Series {
    /// Legend text.
    pub label: String,
    /// `(x, y)` points, in drawing order.
    pub points: Vec<(f64, f64)>,
    /// Line colour, RGB.
    pub color: [u8; 3],
    /// Dashed rather than solid line.
    pub dashed: bool,
}

impl Series {
    /// A solid series.
    pub fn new(label: impl Into<String>, points: Vec<(f64, f64)>, color: [u8; 3]) -> Self {
        Series {
            label: label.into(),
            points,
            color,
            dashed: false,
        }
    }
}

/// How an axis maps values to positions.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub enum Scale {
    /// Evenly spaced values.
    #[default]
    Linear,
    /// Evenly spaced decades; values `<= 0` are skipped.
    Log10,
}

/// A line plot. [`Plot::default`] is an untitled 800 × 500 linear plot.
#[derive(Debug, Clone, PartialEq)]
pub struct Plot {
    /// Title above the plot; empty for none.
    pub title: String,
    /// Label under the x axis.
    pub x_label: String,
    /// Label left of the y axis.
    pub y_label: String,
    /// The x axis' scale.
    pub x_scale: Scale,
    /// The y axis' scale.
    pub y_scale: Scale,
    /// The curves, drawn in order (later ones on top).
    pub series: Vec<Series>,
    /// Image width in pixels (160..=8192).
    pub width: u32,
    /// Image height in pixels (160..=8192).
    pub height: u32,
}

impl Default for Plot {
    fn default() -> Self {
        Plot {
            title: String::new(),
            x_label: String::new(),
            y_label: String::new(),
            x_scale: Scale::Linear,
            y_scale: Scale::Linear,
            series: Vec::new(),
            width: 800,
            height: 500,
        }
    }
}

/// The `i`-th of ten distinguishable colours (Tableau 10), repeating after ten.
pub fn palette(i: usize) -> [u8; 3] {
    #[rustfmt::skip]
    const COLORS: [[u8; 3]; 10] = [
        [31, 119, 180], [255, 127, 14], [44, 160, 44], [214, 39, 40], [148, 103, 189],
        [140, 86, 75], [227, 119, 194], [127, 127, 127], [188, 189, 34], [23, 190, 207],
    ];
    COLORS[i % COLORS.len()]
}

/// One axis after looking at the data: its range in drawing space (log10 of
/// the value on a log axis), its ticks and their labels. Plotters maps
/// through it and draws the grid at its ticks.
#[derive(Clone)]
struct Axis {
    lo: f64,
    hi: f64,
    ticks: Vec<f64>,
    minor: Vec<f64>,
    labels: Vec<String>,
}

impl Ranged for Axis {
    type FormatOption = DefaultFormatting;
    type ValueType = f64;
    fn map(&self, v: &f64, (a, b): (i32, i32)) -> i32 {
        a + ((v - self.lo) / (self.hi - self.lo) * (b - a) as f64).round() as i32
    }
    fn key_points<H: KeyPointHint>(&self, hint: H) -> Vec<f64> {
        match hint.weight().allow_light_points() {
            true => self.minor.clone(),
            false => self.ticks.clone(),
        }
    }
    fn range(&self) -> std::ops::Range<f64> {
        self.lo..self.hi
    }
}

fn to_space(scale: Scale, v: f64) -> Option<f64> {
    match scale {
        Scale::Linear if v.is_finite() => Some(v),
        Scale::Log10 if v.is_finite() && v > 0.0 => Some(v.log10()),
        _ => None,
    }
}

/// Ticks at 1, 2 or 5 × 10^k, about five over `lo..=hi`.
fn nice_ticks(lo: f64, hi: f64) -> (Vec<f64>, f64) {
    let raw = (hi - lo) / 5.0;
    let mag = 10f64.powf(raw.log10().floor());
    let step = mag
        * match raw / mag {
            n if n < 1.5 => 1.0,
            n if n < 3.5 => 2.0,
            n if n < 7.5 => 5.0,
            _ => 10.0,
        };
    let (first, last) = ((lo / step).ceil() as i64, (hi / step).floor() as i64);
    ((first..=last).map(|k| k as f64 * step).collect(), step)
}

/// `v` written to the resolution `res` (a power of ten or 1, 2, 5 times one).
fn fmt_tick(v: f64, res: f64) -> String {
    if v.abs() < res * 1e-6 {
        return "0".into();
    }
    let place = res.log10().floor() as i32;
    if v.abs() >= 1e5 || v.abs() < 1e-3 {
        let digits = (v.abs().log10().floor() as i32 - place).clamp(0, 6) as usize;
        let s = format!("{v:.digits$e}");
        match s.split_once('e') {
            Some((m, e)) if m.contains('.') => format!("{}e{e}", m.trim_end_matches('0').trim_end_matches('.')),
            _ => s,
        }
    } else {
        format!("{v:.*}", (-place).max(0) as usize)
    }
}

fn make_axis(scale: Scale, lo: f64, hi: f64) -> Axis {
    let flat = hi - lo <= f64::EPSILON * lo.abs().max(hi.abs()).max(1e-300);
    let pad = match scale {
        _ if !flat => 0.03 * (hi - lo),
        Scale::Log10 => 0.5,
        Scale::Linear if lo == 0.0 => 1.0,
        Scale::Linear => 0.1 * lo.abs(),
    };
    let (lo, hi) = (lo - pad, hi + pad);
    let (mut ticks, mut minor, mut labels) = (Vec::new(), Vec::new(), Vec::new());
    if scale == Scale::Log10 {
        // Decades (every `stride`-th), with 2 and 5 too when there are few.
        let (d0, d1) = (lo.ceil() as i64, hi.floor() as i64);
        let stride = ((d1 - d0) / 8 + 1).max(1);
        let mults: &[i32] = if d1 - d0 < 2 { &[1, 2, 5] } else { &[1] };
        for d in (lo.floor() as i32)..=(hi.ceil() as i32) {
            for m in 1..10 {
                let t = (m as f64 * 10f64.powi(d)).log10();
                if t < lo || t > hi {
                    continue;
                } else if mults.contains(&m) && (m > 1 || (d as i64 - d0).rem_euclid(stride) == 0) {
                    ticks.push(t);
                    labels.push(fmt_tick(10f64.powf(t), 10f64.powi(d)));
                } else if stride == 1 {
                    minor.push(t);
                }
            }
        }
        if ticks.len() < 2 {
            // Under a decade with at most one 1-2-5 tick: plain ticks in value space.
            let (vals, step) = nice_ticks(10f64.powf(lo), 10f64.powf(hi));
            labels = vals.iter().map(|&v| fmt_tick(v, step)).collect();
            ticks = vals.iter().map(|v| v.log10()).collect();
            minor.clear();
        }
    } else {
        let (vals, step) = nice_ticks(lo, hi);
        labels = vals.iter().map(|&v| fmt_tick(v, step)).collect();
        ticks = vals;
    }
    Axis {
        lo,
        hi,
        ticks,
        minor,
        labels,
    }
}

/// The corner (0 upper right, 1 upper left, 2 lower right, 3 lower left) whose
/// legend-sized box (fractions `fw`, `fh` of the plot area) the curves cross
/// least; ties go to the earlier corner.
fn legend_corner(runs: &Runs, x: &Axis, y: &Axis, fw: f64, fh: f64) -> usize {
    let norm = |(a, b): (f64, f64)| ((a - x.lo) / (x.hi - x.lo), (b - y.lo) / (y.hi - y.lo));
    let corners = [(1.0 - fw, 1.0 - fh), (0.0, 1.0 - fh), (1.0 - fw, 0.0), (0.0, 0.0)];
    let mut hits = [0usize; 4];
    for run in runs.iter().flatten() {
        for (i, p) in run.iter().enumerate() {
            let ((a, b), (c, d)) = (norm(*p), norm(*run.get(i + 1).unwrap_or(p)));
            let n = ((c - a).hypot(d - b) * 200.0).ceil().clamp(1.0, 200.0) as usize;
            for k in 0..n {
                let f = k as f64 / n as f64;
                let (u, v) = (a + f * (c - a), b + f * (d - b));
                for (h, (x0, y0)) in hits.iter_mut().zip(&corners) {
                    *h += usize::from(u >= *x0 && u <= x0 + fw && v >= *y0 && v <= y0 + fh);
                }
            }
        }
    }
    (0..4).min_by_key(|&i| hits[i]).unwrap_or(0)
}

/// Where everything goes, in pixels: text size (px per em) and line height,
/// padding and tick length, the plot area (inclusive), dash and gap lengths
/// and the length of a legend's sample line, the legend box (left, top,
/// width, height) and its row height.
struct Layout {
    font: f32,
    line: f32,
    pad: i32,
    tick: i32,
    x0: i32,
    x1: i32,
    y0: i32,
    y1: i32,
    dash: (f32, f32),
    sample: f32,
    legend: (i32, i32, i32, i32),
    row: i32,
}

impl Layout {
    /// The left end and height of series `i`'s sample line in the legend.
    fn legend_row(&self, i: usize) -> (i32, i32) {
        let (x, y, _, _) = self.legend;
        (x + self.pad / 2, y + self.pad / 2 + self.row * i as i32 + self.row / 2)
    }
}

impl Plot {
    /// Draws the plot and encodes it as an 8-bit RGB PNG.
    ///
    /// Fails with [`Error::Invalid`] (`the plot`) for a size outside
    /// 160..=8192 or too small for the labels, no series, or a series with no
    /// drawable point (see the module docs for which points are skipped), and
    /// with `BadInput` naming [`FONT_PATH`] when the font is missing.
    pub fn to_png(&self) -> Result<Vec<u8>, Error> {
        let (w, h) = (self.width, self.height);
        if !(160..=8192).contains(&w) || !(160..=8192).contains(&h) {
            return Err(bad(format!("size {w}×{h} px: each side must be 160..=8192")));
        }
        if self.series.is_empty() {
            return Err(bad(format!("plot {:?} has no series to draw", self.title)));
        }
        let runs = self.runs()?;
        let bounds = |f: fn(&(f64, f64)) -> f64| {
            let all = runs.iter().flatten().flatten().map(f);
            all.fold((f64::INFINITY, f64::NEG_INFINITY), |(a, b), v| (a.min(v), b.max(v)))
        };
        let ((x0, x1), (y0, y1)) = (bounds(|p| p.0), bounds(|p| p.1));
        if !(x1 - x0).is_finite() || !(y1 - y0).is_finite() {
            return Err(bad(format!(
                "plot {:?}: the values span more than an f64 can hold",
                self.title
            )));
        }
        let (xa, ya) = (make_axis(self.x_scale, x0, x1), make_axis(self.y_scale, y0, y1));
        let font = load_font()?;
        let lay = self.layout(&font, &runs, &xa, &ya)?;
        let mut buf = vec![255u8; w as usize * h as usize * 3];
        self.draw_lines(&mut buf, &lay, &runs, &xa, &ya)?;
        let mut pen = Pen {
            font,
            buf: &mut buf,
            w: w as i32,
            h: h as i32,
        };
        self.draw_text(&mut pen, &lay, &xa, &ya);
        crate::io::png::encode_8bit(w, h, 3, &buf)
    }

    /// Each series split at skipped points into runs of drawable points, in
    /// drawing space (log10 of the value on a log axis).
    fn runs(&self) -> Result<Runs, Error> {
        let mut runs = Vec::with_capacity(self.series.len());
        for s in &self.series {
            let (mut parts, mut run) = (Vec::new(), Vec::new());
            for &(x, y) in &s.points {
                match (to_space(self.x_scale, x), to_space(self.y_scale, y)) {
                    (Some(u), Some(v)) => run.push((u, v)),
                    _ if !run.is_empty() => parts.push(std::mem::take(&mut run)),
                    _ => {}
                }
            }
            if !run.is_empty() {
                parts.push(run);
            }
            if parts.is_empty() {
                let (label, title, n) = (&s.label, &self.title, s.points.len());
                let why = "non-finite points and, on a log axis, points <= 0 are skipped";
                return Err(bad(format!(
                    "series {label:?} of plot {title:?} has no drawable point ({n} given; {why})"
                )));
            }
            runs.push(parts);
        }
        Ok(runs)
    }

    fn layout(&self, font: &FontRef, runs: &Runs, xa: &Axis, ya: &Axis) -> Result<Layout, Error> {
        let (w, h) = (self.width as i32, self.height as i32);
        let px = (w.min(h) as f32 / 32.0).clamp(12.0, 32.0);
        let size = |s: &str| measure(font, px, s);
        let widest = |l: &mut dyn Iterator<Item = &String>| l.map(|s| size(s).0).fold(0.0, f32::max) as i32;
        let has = |s: &str| i32::from(!s.is_empty());
        let (line, title_h) = (size("0").1, measure(font, 1.25 * px, &self.title).1);
        let (pad, tick, li) = ((px * 0.6).round() as i32, (px * 0.35).round() as i32, line as i32);
        let x0 = pad + has(&self.y_label) * (li + pad) + widest(&mut ya.labels.iter()) + tick + pad / 2;
        let x1 = w - 1 - (2 * pad).max(widest(&mut xa.labels.iter()) / 2 + pad);
        let y0 = pad + has(&self.title) * (title_h as i32 + pad);
        let y1 = h - 1 - (tick + pad / 2 + li + has(&self.x_label) * (li + pad / 2) + pad);
        let (dash, row) = ((px * 0.7, px * 0.45), (line * 1.1).ceil() as i32);
        let sample = 2.0 * dash.0 + dash.1;
        let lw = sample as i32 + widest(&mut self.series.iter().map(|s| &s.label)) + 2 * pad;
        let lh = row * self.series.len() as i32 + pad;
        if x1 - x0 < lw.max(4 * pad) || y1 - y0 < lh.max(4 * pad) {
            return Err(bad(format!(
                "{w}×{h} px is too small for this plot's labels and legend"
            )));
        }
        let fw = (lw + pad) as f64 / (x1 - x0) as f64;
        let fh = (lh + pad) as f64 / (y1 - y0) as f64;
        let corner = legend_corner(runs, xa, ya, fw.min(1.0), fh.min(1.0));
        let lx = [x1 - pad / 2 - lw, x0 + pad / 2][corner % 2];
        let ly = [y0 + pad / 2, y1 - pad / 2 - lh][corner / 2];
        #[rustfmt::skip]
        let lay = Layout { font: px, line, pad, tick, x0, x1, y0, y1, dash, sample, legend: (lx, ly, lw, lh), row };
        Ok(lay)
    }

    /// Draws everything but the text with plotters.
    fn draw_lines(&self, buf: &mut [u8], l: &Layout, runs: &Runs, xa: &Axis, ya: &Axis) -> Result<(), Error> {
        let err = |e: &dyn std::fmt::Display| bad(format!("drawing the plot failed: {e}"));
        let (w, h) = (self.width as i32, self.height as i32);
        let root = BitMapBackend::with_buffer(buf, (self.width, self.height)).into_drawing_area();
        let area = root.margin(l.y0, h - 1 - l.y1, l.x0, w - 1 - l.x1);
        let mut chart = ChartBuilder::on(&area)
            .build_cartesian_2d(xa.clone(), ya.clone())
            .map_err(|e| err(&e))?;
        let mut mesh = chart.configure_mesh();
        mesh.bold_line_style(RGBColor(215, 215, 215));
        mesh.light_line_style(RGBColor(238, 238, 238));
        mesh.draw().map_err(|e| err(&e))?;
        let stroke = (l.font / 7.0).round().max(2.0) as u32;
        let style = |s: &Series| RGBColor(s.color[0], s.color[1], s.color[2]).stroke_width(stroke);
        let (dash, gap) = l.dash;
        for (s, parts) in self.series.iter().zip(runs) {
            let st = style(s);
            if s.dashed {
                let paths = parts.iter().map(|r| DashedPathElement::new(r.clone(), dash, gap, st));
                chart.draw_series(paths).map_err(|e| err(&e))?;
            } else {
                let paths = parts.iter().map(|r| PathElement::new(r.clone(), st));
                chart.draw_series(paths).map_err(|e| err(&e))?;
            }
            let dots = parts.iter().filter(|r| r.len() == 1);
            let dots = dots.map(|r| Circle::new(r[0], stroke + 2, st.filled()));
            chart.draw_series(dots).map_err(|e| err(&e))?;
        }
        let line = |pts: &[(i32, i32)], st: ShapeStyle| root.draw(&PathElement::new(pts, st)).map_err(|e| err(&e));
        let black = ShapeStyle::from(BLACK);
        let frame = [(l.x0, l.y0), (l.x1, l.y0), (l.x1, l.y1), (l.x0, l.y1), (l.x0, l.y0)];
        line(&frame, black)?;
        for t in &xa.ticks {
            let x = xa.map(t, (l.x0, l.x1));
            line(&[(x, l.y1), (x, l.y1 + l.tick)], black)?;
        }
        for t in &ya.ticks {
            let y = ya.map(t, (l.y1, l.y0));
            line(&[(l.x0 - l.tick, y), (l.x0, y)], black)?;
        }
        let (bx, by, bw, bh) = l.legend;
        let corners = [(bx, by), (bx + bw, by + bh)];
        let rect = |st: ShapeStyle| root.draw(&Rectangle::new(corners, st)).map_err(|e| err(&e));
        rect(WHITE.mix(0.92).filled())?;
        rect(RGBColor(160, 160, 160).into())?;
        for (i, s) in self.series.iter().enumerate() {
            let (x, y) = l.legend_row(i);
            let seg = |a: f32, b: f32| line(&[(x + a as i32, y), (x + b as i32, y)], style(s));
            match s.dashed {
                true => seg(0.0, dash).and_then(|_| seg(dash + gap, l.sample))?,
                false => seg(0.0, l.sample)?,
            }
        }
        root.present().map_err(|e| err(&e))
    }

    /// Draws the title, tick labels (skipping any that would overlap the one
    /// before), axis labels and legend text.
    fn draw_text(&self, pen: &mut Pen, l: &Layout, xa: &Axis, ya: &Axis) {
        let f = l.font;
        let mut last = f32::NEG_INFINITY;
        for (t, s) in xa.ticks.iter().zip(&xa.labels) {
            let x = xa.map(t, (l.x0, l.x1)) as f32;
            let half = measure(&pen.font, f, s).0 / 2.0;
            if x - half > last + f * 0.5 {
                pen.text(f, s, (x, (l.y1 + l.tick + l.pad / 3) as f32), (0.5, 0.0), false);
                last = x + half;
            }
        }
        let mut last = f32::INFINITY;
        for (t, s) in ya.ticks.iter().zip(&ya.labels) {
            let y = ya.map(t, (l.y1, l.y0)) as f32;
            if y + l.line / 2.0 < last {
                pen.text(f, s, ((l.x0 - l.tick - l.pad / 3) as f32, y), (1.0, 0.5), false);
                last = y - l.line / 2.0;
            }
        }
        let mid = ((l.x0 + l.x1) as f32 / 2.0, (l.y0 + l.y1) as f32 / 2.0);
        let (w, h, pad) = (pen.w as f32, pen.h as f32, l.pad as f32);
        pen.text(1.25 * f, &self.title, (w / 2.0, pad), (0.5, 0.0), false);
        pen.text(f, &self.x_label, (mid.0, h - pad), (0.5, 1.0), false);
        pen.text(f, &self.y_label, (pad, mid.1), (0.5, 0.0), true);
        for (i, s) in self.series.iter().enumerate() {
            let (x, y) = l.legend_row(i);
            let at = (x as f32 + l.sample + pad / 2.0, y as f32);
            pen.text(f, &s.label, at, (0.0, 0.5), false);
        }
    }

    /// Draws the plot and writes it to `path` as PNG, atomically.
    pub fn write_png(&self, path: &Path) -> Result<(), Error> {
        let bytes = self.to_png().map_err(|e| match e {
            Error::Invalid { what, detail } if what == "the plot" => {
                Error::invalid(format!("the plot {}", path.display()), detail)
            }
            e => e,
        })?;
        write_atomic(path, &bytes)
    }
}

mod text;

pub(crate) use text::Pen;
use text::{load_font, measure};

#[cfg(test)]
mod tests;
