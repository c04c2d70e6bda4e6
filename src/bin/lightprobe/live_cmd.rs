//! The live see-through commands: `sim-hmd` (the simulated HMD's
//! calibration set) and `render --live` / `view --live`.

use std::path::Path;

use anyhow::Result;

/// `lightprobe sim-hmd`.
pub fn sim_hmd(profile: &Path, out: &Path, views: usize, board: &str, stops: usize) -> Result<()> {
    let (sim, scene) = lightprobe::render::hmd::HmdProfile::read_sim(profile)?;
    let hmd = lightprobe::capture::sim_hmd(&sim, scene.as_deref())?;
    let board = lightprobe::calib::board::Board::parse(board)?;
    let globs = lightprobe::bench::hmdset::write_board_pairs(&hmd, &board, views, &out.join("boards"))?;
    let lists = lightprobe::bench::hmdset::write_brackets(&hmd, stops, &out.join("bracket"))?;
    println!("board pairs: --left '{}' --right '{}'", globs[0], globs[1]);
    println!("brackets: {} {}", lists[0].display(), lists[1].display());
    Ok(())
}
