//! The one walk over a lat-long map's texels, shared by every kernel that
//! sums or samples over them (the SH projection, the brute-force
//! references, the glossy reference, the lights, the error budget).
//!
//! In: a [`LatLongMap`]. Out: each texel as a [`Texel`]: its column and row
//! (i, j), its row-major index, its centre direction ω, its exact solid
//! angle Δω and its value.
//!
//! The maths, all from the crate's lat-long convention (module docs of
//! [`crate::envmap`]): texel (i, j) has its centre at (u, v) =
//! [`texel_center_uv`]; its direction is [`latlong_uv_to_dir`] there,
//! ω = (sin θ sin φ, cos θ, −sin θ cos φ) with φ = 2π(u − ½) and θ = πv, and
//! its solid angle is [`LatLongMap::texel_solid_angle`],
//! Δω_j = (2π/W)(cos θ_j − cos θ_{j+1}) with θ_j = πj/H the row's upper
//! edge, which sums to exactly 4π over the sphere. The direction factorises
//! into a row part (sin θ, cos θ) and a column part (sin φ, cos φ), so the
//! walk tabulates H + W of each once and forms each direction as their
//! product, the same operations [`latlong_uv_to_dir`] performs: the
//! directions are bit for bit the same.
//!
//! Order. The serial forms ([`Texels::for_each`], [`Texels::rows`],
//! [`Texels::reduce_rows`]) go row by row from the top (j = 0, +Y), each row
//! left to right. The parallel forms hand rows to rayon in the manner of
//! Filament's `CubemapUtils::process` (a closure per scanline with a state
//! of its own, then a reduction), except that the state is per row rather
//! than per thread and the reduction runs over the rows top to bottom:
//! rayon's own fold/reduce splits adaptively, so its order of summation
//! varies from run to run. [`Texels::par_reduce_rows`] therefore gives what
//! [`Texels::reduce_rows`] gives, bit for bit, on any number of threads.

use std::ops::Range;

use glam::DVec3;
use rayon::prelude::*;

use super::{azimuth_sin_cos, dir_from_sin_cos, polar_angle, polar_sin_cos, texel_center_uv, LatLongMap};

#[cfg(doc)]
use super::latlong_uv_to_dir;

/// One texel of a lat-long map, as the walk hands it over.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Texel {
    /// Column, 0 at u = 0.
    pub i: u32,
    /// Row, 0 at the top (v = 0, +Y).
    pub j: u32,
    /// Row-major index j·W + i into the map's `pixels`.
    pub k: usize,
    /// Unit direction of the texel's centre.
    pub dir: DVec3,
    /// Exact solid angle of the texel (sr).
    pub solid_angle: f64,
    /// The texel's radiance.
    pub value: [f32; 3],
}

/// A column's share of the tabulated geometry: its index (so the walk does
/// no per-texel index arithmetic) and (sin φ, cos φ) of its centre.
#[derive(Clone, Copy, Debug)]
struct Column {
    i: u32,
    sin_cos: (f64, f64),
}

/// A row's share of the tabulated geometry.
#[derive(Clone, Copy, Debug)]
struct RowGeometry {
    theta: f64,
    sin_cos: (f64, f64),
    solid_angle: f64,
}

/// The walk over a map's texels: the map and its geometry, tabulated once
/// (see the module docs). Make one per map and reuse it across passes.
#[derive(Clone, Debug)]
pub struct Texels<'a> {
    map: &'a LatLongMap,
    rows: Vec<RowGeometry>,
    cols: Vec<Column>,
}

/// One row of the walk: its geometry and its texels.
#[derive(Clone, Copy, Debug)]
pub struct Row<'a> {
    /// Row index, 0 at the top.
    pub j: u32,
    /// Polar angle θ = acos(y) of the row's centre.
    pub theta: f64,
    /// Solid angle of each of the row's texels (sr).
    pub solid_angle: f64,
    sin_cos: (f64, f64),
    values: &'a [[f32; 3]],
    cols: &'a [Column],
}

impl<'a> Row<'a> {
    /// The row's texels, left to right.
    #[inline]
    pub fn iter(&self) -> impl Iterator<Item = Texel> + 'a {
        self.span(0..self.values.len() as u32)
    }

    /// The texels of columns `cols`, left to right.
    #[inline]
    pub fn span(&self, cols: Range<u32>) -> impl Iterator<Item = Texel> + 'a {
        let row = *self;
        let (a, b) = (cols.start as usize, cols.end as usize);
        let base = row.j as usize * row.values.len();
        // Two slices zipped and nothing else, so the loop is a plain counted
        // one; the column index is read from the table, and k cannot
        // overflow (it indexes `pixels`).
        row.values[a..b]
            .iter()
            .zip(&row.cols[a..b])
            .map(move |(&value, col)| Texel {
                i: col.i,
                j: row.j,
                k: base.wrapping_add(col.i as usize),
                dir: dir_from_sin_cos(col.sin_cos, row.sin_cos),
                solid_angle: row.solid_angle,
                value,
            })
    }
}

impl LatLongMap {
    /// The walk over this map's texels ([`Texels::new`]).
    pub fn texels(&self) -> Texels<'_> {
        Texels::new(self)
    }

    /// A `width × height` map computed texel by texel, in parallel over rows:
    /// texel (i, j) is `f` of that texel of the walk over a black map (so
    /// `f` sees the texel's place, direction and solid angle; its value is 0).
    pub fn from_texels(width: u32, height: u32, f: impl Fn(Texel) -> [f32; 3] + Sync + Send) -> LatLongMap {
        let black = LatLongMap::new(width, height, vec![[0.0; 3]; width as usize * height as usize]);
        let data = black.texels().par_map(f);
        LatLongMap::new(width, height, data)
    }
}

impl<'a> Texels<'a> {
    /// Tabulates `map`'s geometry. Panics if `map.pixels` does not hold
    /// width × height texels.
    pub fn new(map: &'a LatLongMap) -> Self {
        let (w, h) = (map.width, map.height);
        assert_eq!(
            map.pixels.len(),
            w as usize * h as usize,
            "a {w}×{h} lat-long map must hold {w}×{h} texels"
        );
        let rows = (0..h)
            .map(|j| {
                let v = texel_center_uv(0, j, w, h).1;
                RowGeometry {
                    theta: polar_angle(v),
                    sin_cos: polar_sin_cos(v),
                    solid_angle: map.texel_solid_angle(j),
                }
            })
            .collect();
        let cols = (0..w)
            .map(|i| Column {
                i,
                sin_cos: azimuth_sin_cos(texel_center_uv(i, 0, w, h).0),
            })
            .collect();
        Texels { map, rows, cols }
    }

    /// The map walked.
    pub fn map(&self) -> &'a LatLongMap {
        self.map
    }

    /// Number of texels.
    pub fn len(&self) -> usize {
        self.map.pixels.len()
    }

    /// Whether the map has no texels.
    pub fn is_empty(&self) -> bool {
        self.map.pixels.is_empty()
    }

    /// Row `j`.
    #[inline]
    pub fn row(&self, j: u32) -> Row<'_> {
        let g = self.rows[j as usize];
        let w = self.cols.len();
        Row {
            j,
            theta: g.theta,
            solid_angle: g.solid_angle,
            sin_cos: g.sin_cos,
            values: &self.map.pixels[j as usize * w..(j as usize + 1) * w],
            cols: &self.cols,
        }
    }

    /// Texel (i, j).
    #[inline]
    pub fn texel(&self, i: u32, j: u32) -> Texel {
        let w = self.cols.len();
        let (g, k) = (self.rows[j as usize], j as usize * w + i as usize);
        Texel {
            i,
            j,
            k,
            dir: dir_from_sin_cos(self.cols[i as usize].sin_cos, g.sin_cos),
            solid_angle: g.solid_angle,
            value: self.map.pixels[k],
        }
    }

    /// The texel at row-major index `k`.
    #[inline]
    pub fn at(&self, k: usize) -> Texel {
        let w = self.cols.len();
        self.texel((k % w) as u32, (k / w) as u32)
    }

    /// The rows, top to bottom.
    pub fn rows(&self) -> impl DoubleEndedIterator<Item = Row<'_>> + ExactSizeIterator {
        (0..self.map.height).map(|j| self.row(j))
    }

    /// The rows as a rayon iterator (indexed, so `collect` keeps their order).
    pub fn par_rows(&self) -> impl IndexedParallelIterator<Item = Row<'_>> {
        (0..self.map.height).into_par_iter().map(|j| self.row(j))
    }

    /// Every texel as an indexed rayon iterator in row-major order.
    pub fn par_iter(&self) -> impl IndexedParallelIterator<Item = Texel> + '_ {
        (0..self.len()).into_par_iter().map(|k| self.at(k))
    }

    /// Calls `f` on every texel, row by row from the top, left to right.
    #[inline]
    pub fn for_each(&self, mut f: impl FnMut(Texel)) {
        for row in self.rows() {
            row.iter().for_each(&mut f);
        }
    }

    /// `f` of every texel, in row-major order, computed in parallel over rows.
    pub fn par_map<T: Send>(&self, f: impl Fn(Texel) -> T + Sync + Send) -> Vec<T> {
        self.par_rows().flat_map_iter(|row| row.iter().map(&f)).collect()
    }

    /// Runs `row` on each row, top to bottom, and folds each result into
    /// `acc` with `reduce` as it comes.
    pub fn reduce_rows<S, A>(&self, mut row: impl FnMut(Row<'_>) -> S, acc: A, mut reduce: impl FnMut(A, S) -> A) -> A {
        self.rows().fold(acc, |a, r| reduce(a, row(r)))
    }

    /// [`reduce_rows`](Self::reduce_rows) with `row` run on the rows in
    /// parallel; the results are folded into `acc` top to bottom, so the
    /// outcome is the serial one, bit for bit.
    pub fn par_reduce_rows<S: Send, A>(
        &self,
        row: impl Fn(Row<'_>) -> S + Sync + Send,
        acc: A,
        reduce: impl FnMut(A, S) -> A,
    ) -> A {
        let states: Vec<S> = self.par_rows().map(row).collect();
        states.into_iter().fold(acc, reduce)
    }
}

#[cfg(test)]
mod tests;
