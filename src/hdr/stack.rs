//! Exposure stacks: which frames, at what effective exposure.
//!
//! Two inputs (DESIGN.md, "Exposure list"):
//! - a list file, one frame per line: `PATH SECONDS [gain=G] [nd=T]`, with
//!   `T` the ND *transmission* and `#` comments; paths relative to the list;
//! - a capture's `manifest.json`.
//!
//! A frame's effective exposure is seconds × gain × transmission.

use std::path::{Path, PathBuf};

use crate::error::Error;
use crate::image::RgbImage;
use crate::io::png::read_png;
use crate::manifest::Manifest;

/// One frame of a stack.
#[derive(Clone, Debug, PartialEq)]
pub struct StackFrame {
    /// Image file.
    pub path: PathBuf,
    /// Exposure time, seconds.
    pub seconds: f64,
    /// Linear gain.
    pub gain: f64,
    /// ND transmission (1 = none).
    pub transmission: f64,
}

impl StackFrame {
    /// seconds × gain × transmission.
    pub fn effective_s(&self) -> f64 {
        self.seconds * self.gain * self.transmission
    }
}

/// The frames of one bracket, from one camera.
#[derive(Clone, Debug, Default, PartialEq)]
pub struct ExposureStack {
    /// Frames in file order.
    pub frames: Vec<StackFrame>,
    /// Camera id, when the source records one.
    pub camera_id: String,
}

fn positive(v: f64, what: &str, path: &Path, line: usize) -> Result<f64, Error> {
    if v.is_finite() && v > 0.0 {
        Ok(v)
    } else {
        Err(Error::bad_input(
            path,
            format!("line {line}: {what} = {v} must be a positive, finite number"),
        ))
    }
}

impl ExposureStack {
    /// Reads an exposure list or a `manifest.json`.
    pub fn read(path: &Path) -> Result<ExposureStack, Error> {
        let text = std::fs::read_to_string(path).map_err(|e| Error::io("cannot read exposure list", path, e))?;
        let base = path.parent().unwrap_or(Path::new("."));
        let stack = if text.trim_start().starts_with('{') {
            Self::from_manifest(&Manifest::read(path)?, base)
        } else {
            Self::parse_list(&text, path, base)?
        };
        if stack.frames.is_empty() {
            return Err(Error::bad_input(path, "no frames listed"));
        }
        for f in &stack.frames {
            if !f.path.is_file() {
                return Err(Error::bad_input(
                    path,
                    format!("frame {} does not exist", f.path.display()),
                ));
            }
        }
        Ok(stack)
    }

    /// Parses the list format.
    pub fn parse_list(text: &str, path: &Path, base: &Path) -> Result<ExposureStack, Error> {
        let mut frames = Vec::new();
        for (i, raw) in text.lines().enumerate() {
            let line = raw.split('#').next().unwrap_or("").trim();
            if line.is_empty() {
                continue;
            }
            let n = i + 1;
            let mut fields = line.split_whitespace();
            let (Some(file), Some(secs)) = (fields.next(), fields.next()) else {
                return Err(Error::bad_input(
                    path,
                    format!("line {n}: expected `PATH SECONDS [gain=G] [nd=T]`, got {line:?}"),
                ));
            };
            let seconds: f64 = match crate::units::parse_exposure(secs) {
                Ok(d) => d.as_secs_f64(),
                Err(_) => secs.parse::<f64>().unwrap_or(f64::NAN),
            };
            let seconds = positive(seconds, "exposure time", path, n)?;
            let (mut gain, mut transmission) = (1.0, 1.0);
            for kv in fields {
                let (k, v) = kv
                    .split_once('=')
                    .ok_or_else(|| Error::bad_input(path, format!("line {n}: {kv:?} is not `gain=G` or `nd=T`")))?;
                let v: f64 = v.parse().unwrap_or(f64::NAN);
                match k {
                    "gain" => gain = positive(v, "gain", path, n)?,
                    "nd" => {
                        transmission = positive(v, "nd transmission", path, n)?;
                        if transmission > 1.0 {
                            return Err(Error::bad_input(
                                path,
                                format!("line {n}: nd={v} is a transmission, in (0, 1]"),
                            ));
                        }
                    }
                    _ => {
                        return Err(Error::bad_input(
                            path,
                            format!("line {n}: unknown field {k:?} (gain= or nd=)"),
                        ))
                    }
                }
            }
            frames.push(StackFrame {
                path: base.join(file),
                seconds,
                gain,
                transmission,
            });
        }
        Ok(ExposureStack {
            frames,
            camera_id: String::new(),
        })
    }

    /// The frames a capture recorded.
    pub fn from_manifest(m: &Manifest, base: &Path) -> ExposureStack {
        let frames = m
            .frames
            .iter()
            .map(|f| StackFrame {
                path: base.join(&f.file),
                seconds: f.exposure_s,
                gain: f.gain,
                transmission: f.nd_transmission,
            })
            .collect();
        let camera_id = m
            .camera
            .get("id")
            .and_then(|v| v.as_str())
            .unwrap_or_default()
            .to_string();
        ExposureStack { frames, camera_id }
    }

    /// Loads frame `i`, checking it matches `size` when given.
    pub fn load(&self, i: usize, size: Option<(u32, u32)>) -> Result<RgbImage, Error> {
        let f = &self.frames[i];
        let img = read_png(&f.path)?;
        if let Some((w, h)) = size {
            if (img.width, img.height) != (w, h) {
                return Err(Error::bad_input(
                    &f.path,
                    format!(
                        "is {}×{} but the first frame is {w}×{h}: every frame of a stack must have the same size",
                        img.width, img.height
                    ),
                ));
            }
        }
        Ok(img)
    }

    /// Loads every frame, checking sizes and bit depths against the first.
    pub fn load_all(&self) -> Result<Vec<RgbImage>, Error> {
        let (w, h, bits) = crate::io::png::png_info(&self.frames[0].path)?;
        self.load_parallel((w, h), bits)
    }

    /// The whole stack decoded (every frame at once, in parallel) if its
    /// decoded samples fit in `budget` bytes, else frame 0 alone, to
    /// stream the rest: frame 0's header says which before anything is
    /// decoded.
    pub fn load_within(&self, budget: usize) -> Result<Result<Vec<RgbImage>, RgbImage>, Error> {
        let (w, h, bits) = crate::io::png::png_info(&self.frames[0].path)?;
        let bytes = (w as usize * h as usize * 3 * 2).saturating_mul(self.frames.len());
        if bytes <= budget {
            return Ok(Ok(self.load_parallel((w, h), bits)?));
        }
        Ok(Err(self.load(0, None)?))
    }

    /// Loads every frame in parallel, each checked against `size` and
    /// `bits`; errors in frame order.
    fn load_parallel(&self, size: (u32, u32), bits: u8) -> Result<Vec<RgbImage>, Error> {
        use rayon::prelude::*;
        let loaded: Vec<Result<RgbImage, Error>> = (0..self.frames.len())
            .into_par_iter()
            .map(|i| self.load_like(i, size, bits))
            .collect();
        loaded.into_iter().collect()
    }

    /// Loads frame `i`, checking it has the first frame's `size` and `bits`.
    pub fn load_like(&self, i: usize, size: (u32, u32), bits: u8) -> Result<RgbImage, Error> {
        let im = self.load(i, Some(size))?;
        if im.bit_depth != bits {
            return Err(Error::bad_input(
                &self.frames[i].path,
                format!(
                    "is {}-bit but the first frame is {bits}-bit: every frame of a stack must have the same depth",
                    im.bit_depth
                ),
            ));
        }
        Ok(im)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn parse(t: &str) -> Result<ExposureStack, Error> {
        ExposureStack::parse_list(t, Path::new("list.txt"), Path::new("/d"))
    }

    #[test]
    fn list_format_with_gain_nd_and_comments() {
        let s = parse("# bracket\na.png 0.005\nb.png 1/100 gain=2  # comment\nc.png 2 nd=0.001\n").unwrap();
        assert_eq!(s.frames.len(), 3);
        assert_eq!(s.frames[0].path, PathBuf::from("/d/a.png"));
        assert!((s.frames[1].effective_s() - 0.02).abs() < 1e-12);
        assert!((s.frames[2].effective_s() - 0.002).abs() < 1e-12);
    }

    #[test]
    fn bad_times_and_fields_name_the_line() {
        for (t, needle) in [
            ("a.png 0\n", "line 1"),
            ("a.png -1\n", "line 1"),
            ("a.png NaN\n", "line 1"),
            ("\na.png inf\n", "line 2"),
            ("a.png\n", "expected `PATH SECONDS"),
            ("a.png 1 gain=0\n", "gain"),
            ("a.png 1 nd=3\n", "transmission"),
            ("a.png 1 iso=100\n", "unknown field"),
        ] {
            let e = parse(t).unwrap_err().to_string();
            assert!(e.contains(needle), "{t:?}: {e}");
        }
    }
}
