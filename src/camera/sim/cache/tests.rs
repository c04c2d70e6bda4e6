//! The trace cache: one trace per key, a retrace for any change that enters
//! the trace, none for one that does not, and its bounds.

use std::sync::Arc;

use super::{TraceCache, TraceKey};
use crate::camera::sim::scene::RadianceImage;
use crate::camera::sim::{SimCamera, SimParams};
use crate::envmap::{Environment, LatLongMap, ProceduralSky};
use crate::image::Image;

fn small() -> SimParams {
    let mut p = SimParams {
        width: 64,
        height: 48,
        antialias: 1,
        ..SimParams::default()
    };
    p.lens.fx = 55.0;
    p.lens.fy = 55.0;
    p
}

fn sky() -> Environment {
    Environment::Procedural(ProceduralSky::default())
}

fn map(value: f32) -> Environment {
    let pixels = vec![[0.5f32, 0.25, value]; 32 * 16];
    Environment::LatLong(LatLongMap(Image::from_pixels(32, 16, pixels).expect("32 × 16 pixels")))
}

/// A stand-in trace of `n` pixels (the cache never looks inside).
fn image(n: usize) -> RadianceImage {
    RadianceImage {
        width: n as u32,
        height: 1,
        pixels: vec![[1.0; 3]; n],
        ball_coverage: vec![0.0; n],
    }
}

/// Opens `p` in `env` through `cache`; returns the trace.
fn open(cache: &TraceCache, p: &SimParams, env: &Environment) -> Arc<RadianceImage> {
    cache.get_or_trace(TraceKey::new(p, env), || image(4))
}

#[test]
fn the_same_params_trace_once_and_every_traced_key_retraces() {
    let cache = TraceCache::new(64, 1 << 20);
    let (base, env) = (small(), sky());
    let first = open(&cache, &base, &env);
    let again = open(&cache, &base, &env);
    assert_eq!(cache.traces(), 1);
    assert!(Arc::ptr_eq(&first, &again));
    let mut changes: Vec<(&str, SimParams)> = Vec::new();
    let mut change = |name, f: &dyn Fn(&mut SimParams)| {
        let mut p = small();
        f(&mut p);
        changes.push((name, p));
    };
    change("width", &|p| p.width = 80);
    change("height", &|p| p.height = 60);
    change("lens.fx", &|p| p.lens.fx = 56.0);
    change("lens.cx", &|p| p.lens.cx = Some(30.0));
    change("lens.distortion", &|p| p.lens.distortion[0] = -0.1);
    change("yaw_deg", &|p| p.yaw_deg = 10.0);
    change("pitch_deg", &|p| p.pitch_deg = -5.0);
    change("ball.radius_m", &|p| p.ball.radius_m = 0.04);
    change("ball.distance_m", &|p| p.ball.distance_m = 0.3);
    change("ball.offset_m", &|p| p.ball.offset_m = [0.01, 0.0]);
    change("ball.reflectance", &|p| p.ball.reflectance = [0.6; 3]);
    change("ball.camera_body_radius_m", &|p| p.ball.camera_body_radius_m = 0.0);
    change("ball.camera_body_radiance", &|p| p.ball.camera_body_radiance = [0.1; 3]);
    change("flat_radiance", &|p| p.flat_radiance = Some([1.0; 3]));
    change("antialias", &|p| p.antialias = 2);
    for (i, (name, p)) in changes.iter().enumerate() {
        let traced = open(&cache, p, &env);
        assert_eq!(cache.traces(), 2 + i as u64, "{name} must retrace");
        assert!(!Arc::ptr_eq(&traced, &first), "{name}");
    }
    // The environment, by content: a changed sky, a map, the same map read
    // again (a hit), a map with one texel changed.
    let mut brighter = ProceduralSky::default();
    brighter.zenith[0] *= 1.01;
    let before = cache.traces();
    open(&cache, &base, &Environment::Procedural(brighter));
    open(&cache, &base, &map(0.125));
    open(&cache, &base, &map(0.125));
    assert_eq!(
        cache.traces(),
        before + 2,
        "a changed sky retraces, the same map twice traces once"
    );
    let Environment::LatLong(mut edited) = map(0.125) else {
        unreachable!("map() builds a lat-long map")
    };
    edited.0.pixels[100][1] = 0.3;
    open(&cache, &base, &Environment::LatLong(edited));
    assert_eq!(cache.traces(), before + 3, "one texel changed retraces");
}

#[test]
fn what_the_trace_does_not_see_does_not_retrace() {
    let cache = TraceCache::new(8, 1 << 20);
    let env = sky();
    open(&cache, &small(), &env);
    let mut p = small();
    p.seed = 99;
    p.sensor.read_noise_e = 9.0;
    p.sensor.vignetting = 0.3;
    p.exposure_max_s = 0.1;
    p.flicker.mains_hz = 50.0;
    p.faults.drop_every = 7;
    p.realtime = true;
    p.environment = "elsewhere.exr".into();
    open(&cache, &p, &env);
    assert_eq!(cache.traces(), 1);
}

#[test]
fn the_cache_is_bounded_by_entries_and_bytes() {
    let env = sky();
    let with_width = |w: u32| SimParams { width: w, ..small() };
    let cache = TraceCache::new(2, 1 << 20);
    for w in [64, 65, 66] {
        open(&cache, &with_width(w), &env);
    }
    open(&cache, &with_width(66), &env);
    assert_eq!(cache.traces(), 3, "the newest is kept");
    open(&cache, &with_width(64), &env);
    assert_eq!(cache.traces(), 4, "the oldest of three went with two entries");
    // 16 bytes a pixel: two 30-pixel images fit in 1000 bytes, three do not.
    let cache = TraceCache::new(8, 1000);
    let big = |w| cache.get_or_trace(TraceKey::new(&with_width(w), &env), || image(30));
    for w in [64, 65, 66, 64] {
        big(w);
    }
    assert_eq!(cache.traces(), 4, "the oldest went over the byte bound");
    let huge = || cache.get_or_trace(TraceKey::new(&with_width(70), &env), || image(100));
    huge();
    huge();
    assert_eq!(cache.traces(), 6, "an image over the bound is not kept");
}

#[test]
fn opening_the_same_camera_twice_shares_one_trace() {
    let (p, env) = (small(), sky());
    let a = SimCamera::new(p.clone(), &env).unwrap();
    let b = SimCamera::new(p.clone(), &env).unwrap();
    assert!(Arc::ptr_eq(&a.truth().radiance, &b.truth().radiance));
    let c = SimCamera::new(SimParams { yaw_deg: 3.0, ..p }, &env).unwrap();
    assert!(!Arc::ptr_eq(&a.truth().radiance, &c.truth().radiance));
    // The cached trace is the trace: the same as tracing afresh.
    let camera = small().camera_model();
    let ball = small().ball;
    let pose = crate::camera::sim::scene::rig_pose(ball.distance_m, 0.0, 0.0);
    let fresh = crate::camera::sim::scene::Scene::of(&camera, pose, &ball, &env).render(1);
    assert_eq!(a.truth().radiance.pixels, fresh.pixels);
}
