//! Board detection through OpenCV 4.6.
//!
//! - **Chessboard.** `findChessboardCornersSB` (Duda & Frese 2018: a
//!   localized Radon transform, sub-pixel by design), or the classic
//!   `findChessboardCorners` followed by `cornerSubPix`. `--detector auto`
//!   runs both and keeps, for a set of images, the one with the lower
//!   held-out error ([`super::choose`]); a lone image takes SB, falling back
//!   to classic. The
//!   sub-pixel window must stay inside the squares around a corner, or the
//!   neighbouring corners pull the estimate; OpenCV's `winSize` is a
//!   *half*-width (w gives a (2w+1)² window), so w is sized from the square's
//!   measured size s in pixels as w = round(SUBPIX_WINDOW_FRACTION · s),
//!   clamped to 2..=15.
//! - **ChArUco.** `aruco::detectMarkers` then `interpolateCornersCharuco`
//!   (contrib 4.6 names). Corner ids are row-major from the board origin.

use std::path::Path;
use std::time::Instant;

use glam::DVec2;
use opencv::core::{Mat, Point2f, Ptr, Size, TermCriteria, TermCriteria_Type, Vector};
use opencv::prelude::*;
use opencv::{aruco, calib3d, imgproc};

use super::board::Board;
use super::cv::{cv_err, from_points2f, gray_from_mat};
use crate::error::Error;
use crate::image::{Gray8, ImageTarget};

/// Sub-pixel half-window as a fraction of the square size (see module docs).
pub const SUBPIX_WINDOW_FRACTION: f64 = 0.2;

/// Which chessboard detector to use.
#[derive(Clone, Copy, Debug, PartialEq, Eq, serde::Serialize)]
#[serde(rename_all = "lowercase")]
pub enum Detector {
    /// Both detectors; a set of images takes the one with the lower held-out
    /// error ([`super::choose`]), a lone image SB, falling back to classic.
    Auto,
    /// `findChessboardCornersSB` only.
    Sb,
    /// `findChessboardCorners` + `cornerSubPix` only.
    Classic,
}

impl Detector {
    /// Parses `auto`, `sb` or `classic`.
    pub fn parse(s: &str) -> Result<Detector, Error> {
        match s {
            "auto" => Ok(Detector::Auto),
            "sb" => Ok(Detector::Sb),
            "classic" => Ok(Detector::Classic),
            _ => Err(Error::bad_input(
                "--detector",
                format!("unknown detector {s:?}; use auto, sb or classic"),
            )),
        }
    }
}

/// Corners found in one image.
#[derive(Clone, Debug, PartialEq)]
pub struct Detection {
    /// Pixel positions, OpenCV convention.
    pub corners: Vec<DVec2>,
    /// Index of each corner into [`Board::object_points`].
    pub ids: Vec<usize>,
    /// Which detector found them (`sb`, `classic`, `charuco`).
    pub method: &'static str,
    /// Detection time, seconds.
    pub seconds: f64,
}

/// Loads an image as 8-bit grey, with a clear error for unreadable files.
///
/// Decoded by the `image` crate, not `cv::imdecode`: Debian's
/// libopencv-imgcodecs pulls in GDAL, Poppler, HDF5 and a hundred more
/// libraries, whose loading and static initialisation cost every
/// `lightprobe` command ~70 ms. Colour is reduced to grey exactly as
/// `IMREAD_GRAYSCALE` does (BT.601 in 14-bit fixed point, rounded).
pub fn load_gray(path: &Path) -> Result<Gray8, Error> {
    let bytes = std::fs::read(path).map_err(|e| Error::io("cannot read image", path, e))?;
    let img = image::load_from_memory(&bytes).map_err(|e| {
        Error::bad_input(
            path,
            format!("not a decodable image ({e}); re-export it as PNG or JPEG"),
        )
    })?;
    let (width, height) = (img.width(), img.height());
    let pixels = match img {
        image::DynamicImage::ImageLuma8(g) => g.into_raw(),
        other => other
            .to_rgb8()
            .pixels()
            .map(|p| crate::image::luma601(p[0] as u32, p[1] as u32, p[2] as u32) as u8)
            .collect(),
    };
    Ok(Gray8 { width, height, pixels })
}

/// Median distance between neighbouring corners along rows: the square size in pixels.
pub fn square_px(corners: &[DVec2], cols: usize) -> f64 {
    let mut d: Vec<f64> = corners
        .chunks(cols)
        .flat_map(|row| row.windows(2).map(|w| (w[1] - w[0]).length()))
        .collect();
    if d.is_empty() {
        return 0.0;
    }
    d.sort_by(f64::total_cmp);
    d[d.len() / 2]
}

fn classic(m: &Mat, size: Size, cols: usize, half_window: Option<u32>) -> Result<Option<Vec<DVec2>>, Error> {
    let mut pts = Vector::<Point2f>::new();
    let flags = calib3d::CALIB_CB_ADAPTIVE_THRESH | calib3d::CALIB_CB_NORMALIZE_IMAGE | calib3d::CALIB_CB_FAST_CHECK;
    if !calib3d::find_chessboard_corners(m, size, &mut pts, flags).map_err(cv_err("findChessboardCorners"))? {
        return Ok(None);
    }
    let s = square_px(&from_points2f(&pts), cols);
    let w = half_window.map_or((SUBPIX_WINDOW_FRACTION * s).round().clamp(2.0, 15.0) as i32, |w| {
        w as i32
    });
    let crit = TermCriteria::new(
        (TermCriteria_Type::COUNT as i32) | (TermCriteria_Type::EPS as i32),
        100,
        1e-3,
    )
    .map_err(cv_err("TermCriteria"))?;
    imgproc::corner_sub_pix(m, &mut pts, Size::new(w, w), Size::new(-1, -1), crit).map_err(cv_err("cornerSubPix"))?;
    Ok(Some(from_points2f(&pts)))
}

fn sb(m: &Mat, size: Size) -> Result<Option<Vec<DVec2>>, Error> {
    let mut pts = Mat::default();
    let flags = calib3d::CALIB_CB_NORMALIZE_IMAGE | calib3d::CALIB_CB_ACCURACY;
    if !calib3d::find_chessboard_corners_sb(m, size, &mut pts, flags).map_err(cv_err("findChessboardCornersSB"))? {
        return Ok(None);
    }
    let mut out = Vec::with_capacity(pts.total());
    for i in 0..pts.total() as i32 {
        let p = pts.at::<Point2f>(i).map_err(cv_err("SB corners"))?;
        out.push(DVec2::new(p.x as f64, p.y as f64));
    }
    Ok(Some(out))
}

/// Finds the board in `img`. `None` when it is not (fully) visible.
pub fn detect(img: &Gray8, board: &Board, detector: Detector) -> Result<Option<Detection>, Error> {
    detect_with_window(img, board, detector, None)
}

/// Both chessboard detectors on one image, for `--detector auto`
/// ([`super::choose`]): the SB detection and the classic one. A ChArUco
/// board has one detector: its detection comes first, `None` second.
pub fn detect_both(
    img: &Gray8,
    board: &Board,
    half_window: Option<u32>,
) -> Result<(Option<Detection>, Option<Detection>), Error> {
    if let Board::Charuco { .. } = board {
        return Ok((detect_with_window(img, board, Detector::Auto, half_window)?, None));
    }
    Ok((
        detect_with_window(img, board, Detector::Sb, half_window)?,
        detect_with_window(img, board, Detector::Classic, half_window)?,
    ))
}

/// [`detect`], with the classic detector's `cornerSubPix` half-window fixed
/// at `half_window` instead of sized from the squares (OpenCV's sample
/// calibration uses 11, a 23 × 23 window).
pub fn detect_with_window(
    img: &Gray8,
    board: &Board,
    detector: Detector,
    half_window: Option<u32>,
) -> Result<Option<Detection>, Error> {
    let t0 = Instant::now();
    let m = super::cv::mat_from_gray(img)?;
    let done = |corners: Vec<DVec2>, ids: Vec<usize>, method| Detection {
        corners,
        ids,
        method,
        seconds: t0.elapsed().as_secs_f64(),
    };
    match board {
        Board::Chessboard { cols, rows, .. } => {
            let size = Size::new(*cols as i32, *rows as i32);
            let all = |c: &Vec<DVec2>| (0..c.len()).collect::<Vec<_>>();
            if detector != Detector::Classic {
                if let Some(c) = sb(&m, size)? {
                    let ids = all(&c);
                    return Ok(Some(done(c, ids, "sb")));
                }
                if detector == Detector::Sb {
                    return Ok(None);
                }
            }
            Ok(classic(&m, size, *cols as usize, half_window)?.map(|c| {
                let ids = all(&c);
                done(c, ids, "classic")
            }))
        }
        Board::Charuco { .. } => {
            let mut b = charuco_board(board)?;
            let dict = b.dictionary();
            let mut marker_corners = Vector::<Vector<Point2f>>::new();
            let mut marker_ids = Vector::<i32>::new();
            let mut rejected = Vector::<Vector<Point2f>>::new();
            let params = aruco::DetectorParameters::create().map_err(cv_err("DetectorParameters"))?;
            aruco::detect_markers(&m, &dict, &mut marker_corners, &mut marker_ids, &params, &mut rejected)
                .map_err(cv_err("detectMarkers"))?;
            if marker_ids.is_empty() {
                return Ok(None);
            }
            let mut corners = Vector::<Point2f>::new();
            let mut ids = Vector::<i32>::new();
            let n = aruco::interpolate_corners_charuco(
                &marker_corners,
                &marker_ids,
                &m,
                &b,
                &mut corners,
                &mut ids,
                &opencv::core::no_array(),
                &opencv::core::no_array(),
                2,
            )
            .map_err(cv_err("interpolateCornersCharuco"))?;
            // Fewer than 6 corners cannot constrain a view's pose and the intrinsics.
            if n < 6 {
                return Ok(None);
            }
            let ids: Vec<usize> = ids.iter().map(|i| i as usize).collect();
            Ok(Some(done(from_points2f(&corners), ids, "charuco")))
        }
    }
}

/// The named predefined ArUco dictionary.
pub fn dictionary(name: &str) -> Result<Ptr<aruco::Dictionary>, Error> {
    use aruco::PREDEFINED_DICTIONARY_NAME as D;
    let d = match name {
        "DICT_4X4_50" => D::DICT_4X4_50,
        "DICT_4X4_100" => D::DICT_4X4_100,
        "DICT_4X4_250" => D::DICT_4X4_250,
        "DICT_5X5_50" => D::DICT_5X5_50,
        "DICT_5X5_100" => D::DICT_5X5_100,
        "DICT_6X6_50" => D::DICT_6X6_50,
        "DICT_6X6_250" => D::DICT_6X6_250,
        "DICT_ARUCO_ORIGINAL" => D::DICT_ARUCO_ORIGINAL,
        _ => {
            return Err(Error::bad_input(
                "--board",
                format!(
                    "unknown ArUco dictionary {name:?}; use one of DICT_4X4_50, DICT_4X4_100, DICT_4X4_250, \
                     DICT_5X5_50, DICT_5X5_100, DICT_6X6_50, DICT_6X6_250, DICT_ARUCO_ORIGINAL"
                ),
            ))
        }
    };
    aruco::get_predefined_dictionary(d).map_err(cv_err("getPredefinedDictionary"))
}

/// OpenCV's ChArUco board for our spec.
pub fn charuco_board(board: &Board) -> Result<Ptr<aruco::CharucoBoard>, Error> {
    let Board::Charuco {
        squares_x,
        squares_y,
        square,
        marker,
        dictionary: name,
    } = board
    else {
        return Err(Error::invalid("--board", "not a ChArUco board"));
    };
    let dict = dictionary(name)?;
    aruco::CharucoBoard::create(
        *squares_x as i32,
        *squares_y as i32,
        *square as f32,
        *marker as f32,
        &dict,
    )
    .map_err(cv_err("CharucoBoard::create"))
}

/// The printed texture of a ChArUco board, for the simulator, laid so that
/// OpenCV's own corner ids land on [`Board::object_points`]. The mapping
/// from board metres to texture pixels is not documented in 4.6, so it is
/// measured: the drawn board is detected in its own image and an axis-aligned
/// affine map (scale and offset per axis, sign included) fitted.
pub fn charuco_texture(board: &Board, px_per_square: u32) -> Result<ImageTarget, Error> {
    let (sx, sy) = match board {
        Board::Charuco {
            squares_x, squares_y, ..
        } => (*squares_x, *squares_y),
        _ => return Err(Error::invalid("--board", "not a ChArUco board")),
    };
    let mut b = charuco_board(board)?;
    let margin = px_per_square as i32;
    let size = Size::new(
        (sx * px_per_square) as i32 + 2 * margin,
        (sy * px_per_square) as i32 + 2 * margin,
    );
    let mut img = Mat::default();
    b.draw(size, &mut img, margin, 1)
        .map_err(cv_err("CharucoBoard::draw"))?;
    let gray = gray_from_mat(&img)?;
    let det = detect(&gray, board, Detector::Auto)?.ok_or_else(|| {
        Error::invalid(
            "the ChArUco board",
            "OpenCV did not find its own drawn board; check the board spec",
        )
    })?;
    let obj = board.object_points();
    // Fit px = a·X + c (and likewise y) by least squares over the detected ids.
    let fit = |get_o: &dyn Fn(usize) -> f64, get_p: &dyn Fn(usize) -> f64| {
        let n = det.ids.len() as f64;
        let (mut so, mut sp, mut soo, mut sop) = (0.0, 0.0, 0.0, 0.0);
        for (k, &id) in det.ids.iter().enumerate() {
            let (o, p) = (get_o(id), get_p(k));
            so += o;
            sp += p;
            soo += o * o;
            sop += o * p;
        }
        let a = (n * sop - so * sp) / (n * soo - so * so);
        (a, (sp - a * so) / n)
    };
    // Corner positions are pixel-centre coordinates; texture cells start at −0.5.
    let (ax, cx) = fit(&|id| obj[id].x, &|k| det.corners[k].x + 0.5);
    let (ay, cy) = fit(&|id| obj[id].y, &|k| det.corners[k].y + 0.5);
    Ok(ImageTarget {
        image: gray,
        px_per_metre: DVec2::new(ax, ay),
        offset_px: DVec2::new(cx, cy),
        black_white: (super::board::BLACK, super::board::WHITE),
    })
}
