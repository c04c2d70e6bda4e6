//! Writing one lat-long map in every format the renderer and the paper use:
//! `NAME.exr` (lat-long, canonical), `NAME_cube.exr` (horizontal cross,
//! faces in [`super::formats`]' orientation), `NAME_paraboloid.exr` (front
//! +Y | back −Y) and `NAME_sphere.exr` (the paper's sphere map).

use std::path::{Path, PathBuf};

use super::formats::{CubeMap, DiscMap, DiscProjection, DualParaboloid};
use crate::envmap::LatLongMap;
use crate::error::Error;
use crate::io::exr_map::write_map_exr;

/// Writes `map` as `dir/NAME{,_cube,_paraboloid,_sphere}.exr` at `size`
/// texels per face / half / disc; returns the paths.
pub fn write_all_formats(
    dir: &Path,
    name: &str,
    map: &LatLongMap,
    size: u32,
    description: &str,
) -> Result<Vec<PathBuf>, Error> {
    let mut out = Vec::new();
    let mut put = |suffix: &str, img: &LatLongMap, what: &str| -> Result<(), Error> {
        let p = dir.join(format!("{name}{suffix}.exr"));
        write_map_exr(&p, img, &format!("{description}; {what}"))?;
        out.push(p);
        Ok(())
    };
    put("", map, "lat-long")?;
    put(
        "_cube",
        &CubeMap::from_latlong(map, size)?.cross(),
        "cube cross: row 1 = -X +Z +X -Z, +Y above +Z",
    )?;
    put(
        "_paraboloid",
        &DualParaboloid::from_latlong(map, size)?.to_image(),
        "dual paraboloid: front +Y | back -Y",
    )?;
    put(
        "_sphere",
        &DiscMap::from_latlong(map, DiscProjection::Sphere, 2 * size)?.to_image(),
        "sphere map (OpenGL convention)",
    )?;
    Ok(out)
}
