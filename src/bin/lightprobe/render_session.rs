//! What the `render` and `view` reports share: the timing statistics and
//! the probe and live-capture parts of the line they print. The session
//! itself is the library's (`lightprobe::render::session`).

use lightprobe::render::session::Session;

/// Sorts `v` and returns its median and 95th percentile.
pub fn stats(v: &mut [f64]) -> (f64, f64) {
    v.sort_by(f64::total_cmp);
    (v[v.len() / 2], v[((v.len() - 1) as f64 * 0.95) as usize])
}

/// "; new captures swapped in at frames [12, 40] (those frames 31.0,
/// 29.5 ms)", or nothing without a live feed; `times` are the frames'
/// times in order.
pub fn swap_report(s: &Session, times: &[f64]) -> String {
    if !s.is_live() {
        return String::new();
    }
    let at: Vec<String> = s
        .swaps
        .iter()
        .filter_map(|&f| times.get(f as usize).map(|t| format!("{t:.1}")))
        .collect();
    format!(
        "; new captures swapped in at frames {:?} (those frames {} ms)",
        s.swaps,
        at.join(", ")
    )
}

/// "from frame 0: A; from frame 5: B".
pub fn probe_report(s: &Session) -> String {
    let v: Vec<String> = s.chosen.iter().map(|(f, d)| format!("from frame {f}: {d}")).collect();
    v.join("; ")
}
