//! The whole pipeline scored end to end on the default simulated capture
//! (configs/sim.toml, 1280 × 960, with the ND 3.0 stop its sun needs)
//! against the simulator's truth ([`lightprobe::bench::score`]), each score
//! shown to fail on a perturbed input. The default capture places the probe
//! from the marker standing in the scene, so its maps and the ball's
//! position are in the marker's frame.

use std::path::Path;
use std::sync::OnceLock;

use glam::DMat3;
use lightprobe::bench::score::{diffuse_error_in, light_error_deg_in, score_capture, world_from_map, Score};
use lightprobe::envmap::{Environment, LatLongMap, ProceduralSky};

struct Scored {
    dir: tempfile::TempDir,
    capture: std::path::PathBuf,
    score: Score,
    /// World ← the frame the maps are in (the true marker's).
    frame: DMat3,
}

/// One default capture, scored once, shared by the tests below.
fn scored() -> &'static Scored {
    static S: OnceLock<Scored> = OnceLock::new();
    S.get_or_init(|| {
        let root = Path::new(env!("CARGO_MANIFEST_DIR"));
        let mut cfg = lightprobe::config::Config::load(&root.join("configs/sim.toml")).unwrap();
        // The paper's stops clip the sun: one stop through ND 3.0 holds it.
        cfg.bracket.nd_stops = vec![lightprobe::config::NdStop {
            exposure: "1/200".into(),
            od: 3.0,
        }];
        let dir = tempfile::tempdir().unwrap();
        let (s, truth) = crate::common::capture(&cfg, dir.path()).unwrap();
        let env = Environment::Procedural(ProceduralSky::default());
        let score = score_capture(&s.dir, &truth, &cfg.sim, &env).unwrap();
        println!("{score:?}");
        let m = lightprobe::manifest::Manifest::read(&s.dir.join("manifest.json")).unwrap();
        assert_eq!(m.probe.pose_source.as_deref(), Some("marker 0"));
        Scored {
            capture: s.dir.clone(),
            dir,
            score,
            frame: world_from_map(&m, &truth),
        }
    })
}

fn sky() -> Environment {
    Environment::Procedural(ProceduralSky::default())
}

fn read(s: &Scored, name: &str) -> LatLongMap {
    assert!(s.dir.path().exists());
    lightprobe::io::exr::read_latlong(&s.capture.join(name)).unwrap()
}

/// `map` turned by `deg` about the vertical: column i reads column i − shift.
fn turned(map: &LatLongMap, deg: f64) -> LatLongMap {
    let w = map.width as usize;
    let shift = (deg / 360.0 * w as f64).round() as usize;
    let mut out = map.clone();
    for (k, p) in out.pixels.iter_mut().enumerate() {
        let (i, j) = (k % w, k / w);
        *p = map.pixels[j * w + (i + w - shift) % w];
    }
    out
}

#[test]
fn the_written_diffuse_map_is_within_2_percent_of_the_true_irradiance() {
    let s = scored();
    println!("{:?}", s.score);
    assert!(s.score.diffuse_nrmse < 0.02, "{:?}", s.score);
    // Turned by 20° it is not: the score can fail.
    let wrong = turned(&read(s, "diffuse.exr"), 20.0);
    let e = diffuse_error_in(&wrong, &sky(), s.frame);
    assert!(e > 0.02, "a diffuse map turned by 20° scores {e}");
}

#[test]
fn the_dominant_light_is_within_a_degree_of_the_sun() {
    let s = scored();
    let deg = s.score.light_deg.expect("a light is found");
    assert!(deg < 1.0, "{:?}", s.score);
    let wrong = turned(&read(s, "env.exr"), 2.0);
    let e = light_error_deg_in(&wrong, &sky(), s.frame).unwrap();
    assert!(e > 1.0, "an environment turned by 2° scores {e}°");
}

#[test]
fn the_ball_is_found_within_half_a_pixel_and_placed_within_5_mm() {
    let s = scored();
    assert!(s.score.circle_px.expect("a circle") < 0.5, "{:?}", s.score);
    assert!(s.score.position_mm.expect("a calibrated camera") < 5.0, "{:?}", s.score);
    assert!(
        s.score.marker_position_mm.expect("placed from the marker") < 5.0,
        "{:?}",
        s.score
    );
    // The same capture with its circle 1 px off and its ball 1 cm off
    // scores outside both limits.
    let dir = tempfile::tempdir().unwrap();
    for f in ["diffuse.exr", "env.exr"] {
        std::fs::copy(s.capture.join(f), dir.path().join(f)).unwrap();
    }
    let mut m = lightprobe::manifest::Manifest::read(&s.capture.join("manifest.json")).unwrap();
    m.probe.ball_circle = m.probe.ball_circle.map(|[cx, cy, r]| [cx + 1.0, cy, r]);
    m.probe.ball_cam_m = m.probe.ball_cam_m.map(|[x, y, z]| [x, y, z + 0.01]);
    m.probe.position_m[2] += 0.01;
    m.write(dir.path()).unwrap();
    let root = Path::new(env!("CARGO_MANIFEST_DIR"));
    let cfg = lightprobe::config::Config::load(&root.join("configs/sim.toml")).unwrap();
    let truth = lightprobe::capture::open_camera(&cfg).unwrap().truth.unwrap();
    let wrong = score_capture(dir.path(), &truth, &cfg.sim, &sky()).unwrap();
    assert!(
        wrong.circle_px.unwrap() > 0.5 && wrong.position_mm.unwrap() > 5.0 && wrong.marker_position_mm.unwrap() > 5.0,
        "{wrong:?}"
    );
}

#[test]
fn the_papers_stops_clip_the_sun_and_the_capture_says_so() {
    let dir = tempfile::tempdir().unwrap();
    let cfg = crate::common::small_config("");
    let (s, _) = crate::common::capture(&cfg, dir.path()).unwrap();
    let m = lightprobe::manifest::Manifest::read(&s.dir.join("manifest.json")).unwrap();
    assert!(
        m.warnings
            .iter()
            .any(|w| w.contains("clip even at the shortest stop") && w.contains("nd_stops")),
        "{:?}",
        m.warnings
    );
    // With it, no such warning.
    let dir = tempfile::tempdir().unwrap();
    let nd = "[bracket]\nnd_stops = [{ exposure = \"1/200\", od = 3.0 }]\n";
    let (s, _) = crate::common::capture(&crate::common::small_config(nd), dir.path()).unwrap();
    let m = lightprobe::manifest::Manifest::read(&s.dir.join("manifest.json")).unwrap();
    assert!(!m.warnings.iter().any(|w| w.contains("clip even")), "{:?}", m.warnings);
}
