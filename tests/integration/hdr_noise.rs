//! The merge's noise model measured from a capture's repeated stops
//! (photon transfer), against the simulator's sensor (truth for scoring
//! only: the pipeline sees the frames).

use lightprobe::manifest::Manifest;

use crate::common::{capture, small_config};

/// The capture's noise record.
fn hdr_of(extra: &str) -> lightprobe::manifest::HdrRecord {
    let dir = tempfile::tempdir().unwrap();
    let (s, _) = capture(&small_config(extra), dir.path()).unwrap();
    let m = Manifest::read(&s.dir.join("manifest.json")).unwrap();
    m.hdr.expect("a capture records how it merged")
}

/// Electrons at the ADC's full scale: the sensor's 98% of its well.
fn truth_full_scale(full_well_e: f64) -> f64 {
    0.98 * full_well_e
}

#[test]
fn repeated_stops_measure_the_default_sensor() {
    let h = hdr_of("[bracket]\nframes_per_stop = 3\n");
    println!("{h:?}");
    assert_eq!(h.noise_source, "measured", "{}", h.noise);
    let (w, se) = (h.full_well_e.unwrap(), h.full_well_se.unwrap());
    let truth = truth_full_scale(12_000.0);
    // Within 3 standard errors of the truth, and the error bar itself
    // meaningful (under 5%).
    assert!((w - truth).abs() < 3.0 * se + 0.01 * truth, "{w} ± {se} vs {truth}");
    assert!(se < 0.05 * truth, "{se}");
}

#[test]
fn a_deep_linear_sensor_is_measured_not_assumed() {
    let h = hdr_of(
        "[bracket]\nframes_per_stop = 3\n[sim.sensor]\nfull_well_e = 40000.0\nread_noise_e = 12.0\noutput_bits = 16\nresponse = { kind = \"linear\" }\n[profile]\nresponse = \"linear\"\n",
    );
    println!("{h:?}");
    assert_eq!(h.noise_source, "measured", "{}", h.noise);
    let (w, se) = (h.full_well_e.unwrap(), h.full_well_se.unwrap());
    let truth = truth_full_scale(40_000.0);
    assert!((w - truth).abs() < 3.0 * se + 0.01 * truth, "{w} ± {se} vs {truth}");
    let (r, rse) = (h.read_noise_e.unwrap(), h.read_noise_se.unwrap());
    assert!((r - 12.0).abs() < 3.0 * rse + 0.5, "read noise {r} ± {rse} vs 12");
}

#[test]
fn one_frame_a_stop_assumes_the_default_and_says_how_to_measure() {
    // Stops the simulated webcam reaches in one frame each (it stacks
    // frames for stops past its longest exposure).
    let h = hdr_of("[bracket]\nstops = [\"1/200\", \"1/100\", \"1/30\"]\n");
    assert_eq!(h.noise_source, "assumed", "{}", h.noise);
    assert_eq!(h.full_well_e, Some(11_760.0));
    assert!(h.noise.contains("frames_per_stop"), "{}", h.noise);
}

#[test]
fn the_camera_profiles_noise_model_is_used_as_given() {
    let h = hdr_of("[bracket]\nframes_per_stop = 2\n[profile]\nfull_well_e = 9000.0\nread_noise_e = 6.0\n");
    assert_eq!(h.noise_source, "profile", "{}", h.noise);
    assert_eq!((h.full_well_e, h.read_noise_e), (Some(9000.0), Some(6.0)));
}
