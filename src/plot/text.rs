//! Text for the plots: the TrueType font ([`FONT_PATH`], read once per
//! process) shaped with `ab_glyph` and drawn straight into an RGB buffer.

use std::sync::Mutex;

use ab_glyph::{Font, FontRef, ScaleFont};

use super::FONT_PATH;
use crate::error::Error;

static FONT_BYTES: Mutex<Option<&'static [u8]>> = Mutex::new(None);

/// [`FONT_PATH`], read once per process (a failed read is retried next time).
pub(super) fn load_font() -> Result<FontRef<'static>, Error> {
    let mut cached = FONT_BYTES.lock().unwrap_or_else(|p| p.into_inner());
    let bytes = match *cached {
        Some(b) => b,
        None => {
            let b = std::fs::read(FONT_PATH).map_err(|e| {
                let fix = "install fonts-dejavu-core (run tools/setup as root)";
                Error::bad_input(FONT_PATH, format!("cannot read the plot font ({e}); {fix}"))
            })?;
            *cached.insert(Box::leak(b.into_boxed_slice()))
        }
    };
    let fix = "reinstall fonts-dejavu-core";
    FontRef::try_from_slice(bytes).map_err(|e| Error::bad_input(FONT_PATH, format!("not a usable font ({e}); {fix}")))
}

/// The glyphs of `s` at `px` pixels per em, placed on a baseline one ascent
/// down; the text's width and height.
pub(super) fn shape(font: &FontRef, px: f32, s: &str) -> (Vec<ab_glyph::Glyph>, f32, f32) {
    let f = font.as_scaled(px);
    let (mut pen, mut prev, mut glyphs) = (0.0, None, Vec::new());
    for c in s.chars() {
        let id = f.glyph_id(c);
        pen += prev.map_or(0.0, |p| f.kern(p, id));
        prev = Some(id);
        glyphs.push(id.with_scale_and_position(px, ab_glyph::point(pen, f.ascent())));
        pen += f.h_advance(id);
    }
    (glyphs, pen, f.ascent() - f.descent())
}

/// Width and height of `s` at `px` pixels per em.
pub(super) fn measure(font: &FontRef, px: f32, s: &str) -> (f32, f32) {
    let (_, w, h) = shape(font, px, s);
    (w, h)
}

/// Black text drawn with `ab_glyph` straight into an RGB buffer (also used by
/// the raster plots in `calib::plots`).
pub(crate) struct Pen<'a> {
    pub(super) font: FontRef<'static>,
    pub(super) buf: &'a mut [u8],
    pub(super) w: i32,
    pub(super) h: i32,
}

impl<'a> Pen<'a> {
    /// A pen over the `w × h` RGB buffer `buf`.
    pub(crate) fn new(buf: &'a mut [u8], w: u32, h: u32) -> Result<Pen<'a>, Error> {
        Ok(Pen {
            font: load_font()?,
            buf,
            w: w as i32,
            h: h as i32,
        })
    }

    /// Draws `s` so that the point `anchor` (fractions of its width and
    /// height) of its box lands on `at`; `up`: rotated to read upwards.
    pub(crate) fn text(&mut self, px: f32, s: &str, at: (f32, f32), anchor: (f32, f32), up: bool) {
        let (glyphs, tw, th) = shape(&self.font, px, s);
        let (x0, y0) = match up {
            false => (at.0 - anchor.0 * tw, at.1 - anchor.1 * th),
            true => (at.0 - anchor.1 * th, at.1 + anchor.0 * tw),
        };
        let (x0, y0) = (x0.round() as i32, y0.round() as i32);
        for outline in glyphs.into_iter().filter_map(|g| self.font.outline_glyph(g)) {
            let b = outline.px_bounds();
            let (bx, by) = (b.min.x as i32, b.min.y as i32);
            let (w, h, buf) = (self.w, self.h, &mut *self.buf);
            outline.draw(|gx, gy, cov| {
                let (tx, ty) = (bx + gx as i32, by + gy as i32);
                let (x, y) = if up { (x0 + ty, y0 - tx) } else { (x0 + tx, y0 + ty) };
                if (0..w).contains(&x) && (0..h).contains(&y) {
                    let i = 3 * (y as usize * w as usize + x as usize);
                    for d in &mut buf[i..i + 3] {
                        *d = (*d as f32 * (1.0 - cov.clamp(0.0, 1.0))).round() as u8;
                    }
                }
            });
        }
    }
}
