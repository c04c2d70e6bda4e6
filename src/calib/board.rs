//! Calibration targets: parsing a board spec, its object points, and its
//! reflectance for the simulator.
//!
//! Object points follow OpenCV: the board lies in its own z = 0 plane, corner
//! (i, j) at (i·s, j·s, 0) for i = 0..cols, j = 0..rows, listed row by row
//! (i fastest), which is the order `findChessboardCorners` returns.

use std::fmt;

use glam::DVec3;

use crate::error::Error;

/// A planar calibration target.
#[derive(Clone, Debug, PartialEq)]
pub enum Board {
    /// A chessboard, counted by inner corners.
    Chessboard {
        /// Inner corners along a row (OpenCV's `patternSize.width`).
        cols: u32,
        /// Inner corners along a column.
        rows: u32,
        /// Square side in metres.
        square: f64,
    },
    /// A ChArUco board (OpenCV contrib `aruco::CharucoBoard`), counted by squares.
    Charuco {
        /// Squares along x.
        squares_x: u32,
        /// Squares along y.
        squares_y: u32,
        /// Square side in metres.
        square: f64,
        /// Marker side in metres (< square).
        marker: f64,
        /// Predefined dictionary name, e.g. `DICT_4X4_50`.
        dictionary: String,
    },
}

const BOARD_HELP: &str = "expected chessboard:COLSxROWS:SQUARE_M (inner corners, e.g. chessboard:9x6:0.025) \
     or charuco:SQUARESXxSQUARESY:SQUARE_M:MARKER_M[:DICT] (e.g. charuco:7x5:0.04:0.03:DICT_4X4_50)";

fn grid(s: &str, spec: &str) -> Result<(u32, u32), Error> {
    let bad = || Error::invalid("--board", format!("bad grid {s:?} in {spec:?}; {BOARD_HELP}"));
    let (a, b) = s.split_once(['x', 'X']).ok_or_else(bad)?;
    Ok((a.parse().map_err(|_| bad())?, b.parse().map_err(|_| bad())?))
}

fn metres(s: &str, what: &str, spec: &str) -> Result<f64, Error> {
    match s.parse::<f64>() {
        Ok(v) if v > 0.0 && v.is_finite() && v < 10.0 => Ok(v),
        _ => Err(Error::bad_input(
            "--board",
            format!("{what} {s:?} in {spec:?} must be a length in metres in (0, 10); {BOARD_HELP}"),
        )),
    }
}

impl Board {
    /// Parses `chessboard:9x6:0.025` or `charuco:7x5:0.04:0.03[:DICT_4X4_50]`.
    pub fn parse(spec: &str) -> Result<Board, Error> {
        let parts: Vec<&str> = spec.split(':').collect();
        let bad = |d: &str| Error::invalid("--board", format!("{d} in {spec:?}; {BOARD_HELP}"));
        match parts.as_slice() {
            ["chessboard", g, sq] => {
                let (cols, rows) = grid(g, spec)?;
                if cols < 2 || rows < 2 || cols * rows > 10_000 {
                    return Err(bad("a chessboard needs at least 2x2 inner corners"));
                }
                if cols == rows {
                    return Err(bad(
                        "a square chessboard is ambiguous under 90° rotation; use one with COLS != ROWS",
                    ));
                }
                Ok(Board::Chessboard {
                    cols,
                    rows,
                    square: metres(sq, "square size", spec)?,
                })
            }
            ["charuco", g, sq, mk, rest @ ..] if rest.len() <= 1 => {
                let (squares_x, squares_y) = grid(g, spec)?;
                if squares_x < 3 || squares_y < 3 {
                    return Err(bad("a ChArUco board needs at least 3x3 squares"));
                }
                let square = metres(sq, "square size", spec)?;
                let marker = metres(mk, "marker size", spec)?;
                if marker >= square {
                    return Err(bad("the marker must be smaller than the square"));
                }
                let dictionary = rest.first().unwrap_or(&"DICT_4X4_50").to_string();
                if !dictionary.starts_with("DICT_") {
                    return Err(bad("the dictionary must be an OpenCV name such as DICT_4X4_50"));
                }
                Ok(Board::Charuco {
                    squares_x,
                    squares_y,
                    square,
                    marker,
                    dictionary,
                })
            }
            _ => Err(bad("unknown board")),
        }
    }

    /// Inner-corner grid (cols, rows).
    pub fn corner_grid(&self) -> (u32, u32) {
        match self {
            Board::Chessboard { cols, rows, .. } => (*cols, *rows),
            Board::Charuco {
                squares_x, squares_y, ..
            } => (squares_x - 1, squares_y - 1),
        }
    }

    /// Square side in metres.
    pub fn square(&self) -> f64 {
        match self {
            Board::Chessboard { square, .. } | Board::Charuco { square, .. } => *square,
        }
    }

    /// All corners in the board frame, OpenCV's order (ChArUco: corner id order).
    pub fn object_points(&self) -> Vec<DVec3> {
        let (c, r) = self.corner_grid();
        let s = self.square();
        // A ChArUco board's corner 0 is at (s, s): its origin is the board's
        // outer corner (OpenCV contrib 4.6, `CharucoBoard::create`).
        let o = match self {
            Board::Chessboard { .. } => 0.0,
            Board::Charuco { .. } => s,
        };
        (0..r)
            .flat_map(|j| (0..c).map(move |i| DVec3::new(o + i as f64 * s, o + j as f64 * s, 0.0)))
            .collect()
    }

    /// The board's printed extent in its frame, (min, max) of x and y, white
    /// margin excluded.
    pub fn extent(&self) -> ((f64, f64), (f64, f64)) {
        let s = self.square();
        match self {
            Board::Chessboard { cols, rows, .. } => ((-s, *cols as f64 * s), (-s, *rows as f64 * s)),
            Board::Charuco {
                squares_x, squares_y, ..
            } => ((0.0, *squares_x as f64 * s), (0.0, *squares_y as f64 * s)),
        }
    }

    /// The extent with the one-square white margin the detectors need around
    /// the pattern (the simulator keeps all of it inside the image).
    pub fn printed_extent(&self) -> ((f64, f64), (f64, f64)) {
        let ((x0, x1), (y0, y1)) = self.extent();
        let s = self.square();
        ((x0 - s, x1 + s), (y0 - s, y1 + s))
    }

    /// Reflectance of a chessboard at board point (x, y): 0.05 black, 0.9
    /// white, white margin of one square around the pattern, `None` off the
    /// board. ChArUco boards need their marker bits, so the simulator takes
    /// their texture from OpenCV (`calib::detect::charuco_texture`).
    pub fn chessboard_reflectance(&self, x: f64, y: f64) -> Option<f32> {
        let ((x0, x1), (y0, y1)) = self.extent();
        let s = self.square();
        if x < x0 - s || x > x1 + s || y < y0 - s || y > y1 + s {
            return None;
        }
        if x < x0 || x > x1 || y < y0 || y > y1 {
            return Some(WHITE);
        }
        let parity = ((x / s).floor() as i64 + (y / s).floor() as i64).rem_euclid(2);
        Some(if parity == 0 { BLACK } else { WHITE })
    }
}

impl crate::image::Target for Board {
    fn reflectance(&self, x: f64, y: f64) -> Option<f32> {
        self.chessboard_reflectance(x, y)
    }
}

/// Reflectance of a board's black squares.
pub const BLACK: f32 = 0.05;
/// Reflectance of a board's white squares and margin.
pub const WHITE: f32 = 0.9;

impl fmt::Display for Board {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        match self {
            Board::Chessboard { cols, rows, square } => write!(f, "chessboard:{cols}x{rows}:{square}"),
            Board::Charuco {
                squares_x,
                squares_y,
                square,
                marker,
                dictionary,
            } => write!(f, "charuco:{squares_x}x{squares_y}:{square}:{marker}:{dictionary}"),
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn parses_and_prints_round_trip() {
        for s in ["chessboard:9x6:0.025", "charuco:7x5:0.04:0.03:DICT_4X4_50"] {
            assert_eq!(Board::parse(s).unwrap().to_string(), s);
        }
        let b = Board::parse("chessboard:9x6:0.025").unwrap();
        let p = b.object_points();
        assert_eq!(p.len(), 54);
        assert_eq!(p[1], DVec3::new(0.025, 0.0, 0.0));
        assert!((p[9] - DVec3::new(0.0, 0.025, 0.0)).length() < 1e-15);
    }

    #[test]
    fn bad_specs_name_the_problem() {
        for (s, needle) in [
            ("chessboard:9x6", "unknown board"),
            ("chessboard:9y6:0.025", "bad grid"),
            ("chessboard:9x6:-1", "square size"),
            ("chessboard:6x6:0.025", "ambiguous"),
            ("charuco:7x5:0.04:0.05", "smaller"),
            ("chessboard:1x6:0.025", "at least"),
        ] {
            let e = Board::parse(s).unwrap_err().to_string();
            assert!(e.contains(needle), "{s}: {e}");
        }
    }

    #[test]
    fn reflectance_alternates_with_corners_between_squares() {
        let b = Board::parse("chessboard:9x6:0.025").unwrap();
        let s = 0.025;
        // Around each inner corner the four squares alternate.
        let a = b.chessboard_reflectance(s * 0.5, s * 0.5).unwrap();
        let c = b.chessboard_reflectance(-s * 0.5, s * 0.5).unwrap();
        assert_ne!(a, c);
        assert_eq!(b.chessboard_reflectance(-1.5 * s, 0.0), Some(WHITE));
        assert_eq!(b.chessboard_reflectance(1.0, 1.0), None);
    }
}
