//! What the operator's page shows while aiming, and the live progress it
//! draws: the preview's [`Aim`], a stop's [`Landed`] frame, a live
//! calibration's [`Coverage`].

use serde::{Deserialize, Serialize};

/// Where the preview's picture comes from.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum AimSource {
    /// No picture yet.
    Starting,
    /// The streaming camera, now.
    Live,
    /// A bracket has the camera: the last picture before it.
    Paused,
    /// A DSLR (each frame fires the shutter): the newest capture's frame.
    #[serde(rename = "last shot")]
    LastShot,
}

/// The ball's clipped fraction at one planned stop.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct ClipAt {
    /// The stop, as the plan labels it (`1/200 s`, `2 s (10×1/5 s)`).
    pub label: String,
    /// The exposure of one of its frames (s): what was measured.
    pub exposure_s: f64,
    /// Fraction of the ball's samples (pixels × channels) at or over the
    /// clip level.
    pub clipped: f64,
}

/// The live preview's latest measurement: what `aim` answers and the
/// operator's page draws over the picture.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct Aim {
    /// Preview pictures since the daemon started (0: none yet).
    pub seq: u64,
    /// Where the picture comes from.
    pub source: AimSource,
    /// The full frame's size (px); the circle is in its pixels.
    pub width: u32,
    /// Height (px).
    pub height: u32,
    /// The picture's exposure (s).
    pub exposure_s: f64,
    /// The detected ball: centre x, y and radius (px).
    pub circle: Option<[f64; 3]>,
    /// Why there is no circle.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub circle_error: Option<String>,
    /// Variance of the Laplacian of the luma over the ball (codes as
    /// fractions of full scale): higher is sharper; it has no absolute
    /// scale, so focus for its peak.
    pub focus: Option<f64>,
    /// The ball's clip at the plan's shortest stop.
    pub shortest: Option<ClipAt>,
    /// The ball's clip at the plan's longest stop.
    pub longest: Option<ClipAt>,
    /// What the operator should fix (the sun clipped at the shortest stop:
    /// fit an ND filter).
    #[serde(default)]
    pub warnings: Vec<String>,
    /// Seconds since the picture was taken.
    pub age_s: f64,
}

impl Aim {
    /// No picture yet.
    pub fn starting() -> Aim {
        Aim {
            seq: 0,
            source: AimSource::Starting,
            width: 0,
            height: 0,
            exposure_s: 0.0,
            circle: None,
            circle_error: None,
            focus: None,
            shortest: None,
            longest: None,
            warnings: Vec::new(),
            age_s: 0.0,
        }
    }
}

/// A capture's stop has landed: its first frame is kept. On the wire its
/// fields sit beside `"id"` in a `progress` event; its thumbnail is
/// `GET /api/jobs/JOB/stops/STOP.jpg`.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct Landed {
    /// The stop's index (from 0).
    pub stop: usize,
    /// Stops in the bracket.
    pub stops: usize,
    /// Its label, e.g. `1/200 s`.
    pub label: String,
    /// Always `true`: tells a landed stop from a starting one.
    pub landed: bool,
    /// The frame's exposure (s).
    pub exposure_s: f64,
    /// Counts of the frame's samples (all channels) in 64 equal bins from
    /// code 0 to full scale.
    pub histogram: Vec<u32>,
    /// Fraction of samples (over the ball when it is known) clipped.
    pub clipped: f64,
    /// Fraction of samples under the noise floor.
    pub dark: f64,
    /// Settle attempts (1: settled at once; 2: after one retry).
    pub attempts: u32,
    /// The stop's warnings from the plan (clamped, stacked).
    #[serde(default)]
    pub warnings: Vec<String>,
}

/// Where a live calibration's board has been: board corners counted in a
/// `cols × rows` grid over the image, and where the next view is needed.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct Coverage {
    /// Grid columns.
    pub cols: u32,
    /// Grid rows.
    pub rows: u32,
    /// Corners seen in each cell, row-major, top row first.
    pub cells: Vec<u32>,
    /// The centre of the emptiest region, as fractions of width and height
    /// (none when every cell has corners).
    pub next: Option<[f64; 2]>,
}

impl Coverage {
    /// Grid size of a live calibration's coverage.
    pub const COLS: u32 = 8;
    /// Rows.
    pub const ROWS: u32 = 6;

    /// Counts `corners` (px) of an image `width × height` into the grid;
    /// `next` is the centre of the empty cell with the most empty cells
    /// around it (its 3 × 3 neighbourhood; ties to the first in row order).
    pub fn of(corners: impl IntoIterator<Item = [f64; 2]>, width: u32, height: u32) -> Coverage {
        let (cols, rows) = (Self::COLS, Self::ROWS);
        let mut cells = vec![0u32; (cols * rows) as usize];
        for [x, y] in corners {
            if !(x.is_finite() && y.is_finite()) || width == 0 || height == 0 {
                continue;
            }
            let i = ((x + 0.5) / width as f64 * cols as f64)
                .floor()
                .clamp(0.0, cols as f64 - 1.0) as u32;
            let j = ((y + 0.5) / height as f64 * rows as f64)
                .floor()
                .clamp(0.0, rows as f64 - 1.0) as u32;
            cells[(j * cols + i) as usize] += 1;
        }
        let empty = |i: i64, j: i64| {
            (0..cols as i64).contains(&i) && (0..rows as i64).contains(&j) && cells[(j * cols as i64 + i) as usize] == 0
        };
        let mut best: Option<(usize, [f64; 2])> = None;
        for j in 0..rows as i64 {
            for i in 0..cols as i64 {
                if !empty(i, j) {
                    continue;
                }
                let around = (-1..=1)
                    .flat_map(|dj| (-1..=1).map(move |di| (di, dj)))
                    .filter(|(di, dj)| empty(i + di, j + dj))
                    .count();
                if best.is_none_or(|(n, _)| around > n) {
                    let centre = [(i as f64 + 0.5) / cols as f64, (j as f64 + 0.5) / rows as f64];
                    best = Some((around, centre));
                }
            }
        }
        Coverage {
            cols,
            rows,
            cells,
            next: best.map(|(_, c)| c),
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn coverage_counts_corners_and_points_to_the_empty_side() {
        // Corners over the left half of a 640×480 image: the next view is
        // needed on the right, away from the covered edge.
        let corners = (0..40).flat_map(|i| (0..30).map(move |j| [i as f64 * 8.0, j as f64 * 16.0]));
        let c = Coverage::of(corners, 640, 480);
        assert_eq!(c.cells.len(), 48);
        assert_eq!(c.cells.iter().sum::<u32>(), 1200);
        for j in 0..6 {
            for i in 0..8 {
                let n = c.cells[j * 8 + i];
                assert_eq!(n > 0, i < 4, "cell ({i}, {j}) has {n}");
            }
        }
        let [x, y] = c.next.expect("the right half is empty");
        assert!(x > 0.6, "next view at x = {x}");
        assert!((0.0..1.0).contains(&y));
        // A cell with every neighbour empty wins over an edge cell.
        assert!(x > 0.62 && y > 0.0);
    }

    #[test]
    fn full_coverage_has_no_next_view_and_bad_corners_are_skipped() {
        let corners = (0..8).flat_map(|i| (0..6).map(move |j| [i as f64 * 80.0 + 40.0, j as f64 * 80.0 + 40.0]));
        let extra = [[f64::NAN, 1.0], [1e9, -1e9]];
        let c = Coverage::of(corners.chain(extra), 640, 480);
        assert!(c.cells.iter().all(|n| *n >= 1));
        assert_eq!(
            c.cells.iter().sum::<u32>(),
            49,
            "NaN dropped; the far point clamps into a corner cell"
        );
        assert_eq!(c.next, None);
        assert_eq!(Coverage::of([], 0, 0).cells.iter().sum::<u32>(), 0);
    }
}
