use super::*;
use crate::io::png::read_png;

fn two_series() -> Plot {
    let curve = |f: fn(f64) -> f64| (0..=50).map(|i| i as f64 / 50.0).map(|x| (x, f(x))).collect();
    Plot {
        title: "Camera response".into(),
        x_label: "pixel value / 255".into(),
        y_label: "log exposure".into(),
        series: vec![
            Series::new("red", curve(|x| x.powf(2.2)), palette(3)),
            Series {
                dashed: true,
                ..Series::new("green", curve(|x| x.sqrt()), palette(2))
            },
        ],
        ..Plot::default()
    }
}

fn has_rgb(img: &crate::image::RgbImage, c: [u8; 3]) -> bool {
    img.pixels
        .chunks_exact(3)
        .any(|p| p == [c[0] as u16, c[1] as u16, c[2] as u16])
}

#[test]
fn two_series_write_a_png_of_the_requested_size_with_their_colours() {
    let dir = tempfile::tempdir().unwrap();
    let path = dir.path().join("plot.png");
    let plot = Plot {
        width: 640,
        height: 400,
        ..two_series()
    };
    plot.write_png(&path).unwrap();
    let img = read_png(&path).unwrap();
    assert_eq!((img.width, img.height, img.bit_depth), (640, 400, 8));
    let bg = &img.pixels[..3];
    assert_eq!(bg, [255, 255, 255]);
    let differing = img.pixels.chunks_exact(3).filter(|p| *p != bg).count();
    assert!(differing > 2000, "only {differing} non-background pixels");
    assert!(
        has_rgb(&img, palette(3)) && has_rgb(&img, palette(2)),
        "series colours missing"
    );
    assert!(
        img.pixels.chunks_exact(3).any(|p| p == [0, 0, 0]),
        "no black axis or text"
    );
}

#[test]
fn log_axes_skip_zero_and_negative_points() {
    let mut plot = Plot {
        x_scale: Scale::Log10,
        y_scale: Scale::Log10,
        series: vec![Series::new(
            "err",
            vec![
                (1e-3, 0.5),
                (0.0, 1.0),
                (1e-2, -2.0),
                (1e-1, 0.02),
                (f64::NAN, 1.0),
                (1.0, 3e-3),
            ],
            palette(0),
        )],
        ..Plot::default()
    };
    assert!(plot.to_png().unwrap().starts_with(b"\x89PNG"));
    // The skipped points break the line and do not stretch the axes.
    let runs = plot.runs().unwrap();
    let want = [
        vec![(-3.0, 0.5f64.log10())],
        vec![(-1.0, 0.02f64.log10())],
        vec![(0.0, 3e-3f64.log10())],
    ];
    assert_eq!(runs, [want.to_vec()]);
    plot.series[0].points = vec![(1e-3, 0.5), (1e-2, 0.1), (0.0, 5.0), (1e-1, 0.02)];
    assert_eq!(plot.runs().unwrap()[0].iter().map(Vec::len).collect::<Vec<_>>(), [2, 1]);
    // A single surviving point is still drawn.
    plot.series[0].points = vec![(-1.0, 1.0), (2.0, 5.0)];
    plot.to_png().unwrap();
}

#[test]
fn empty_input_is_a_clear_error() {
    let bad = |plot: &Plot, want: &str| match plot.to_png() {
        Err(e @ Error::Invalid { .. }) => assert!(e.to_string().contains(want), "{e}"),
        other => panic!("expected Invalid, got {other:?}"),
    };
    bad(&Plot::default(), "no series");
    let mut plot = two_series();
    plot.series[1].points.clear();
    bad(&plot, "series \"green\"");
    plot.y_scale = Scale::Log10;
    plot.series[1].points = vec![(0.5, 0.0), (0.6, -1.0), (f64::INFINITY, 1.0)];
    bad(&plot, "no drawable point (3 given");
    bad(
        &Plot {
            width: 10,
            ..two_series()
        },
        "160..=8192",
    );
    plot.y_scale = Scale::Linear;
    plot.series[1].points = vec![(0.5, f64::MAX), (0.6, 1.0), (0.7, -f64::MAX)];
    bad(&plot, "span more than an f64");
    // write_png names the file it was asked to write.
    let dir = tempfile::tempdir().unwrap();
    let path = dir.path().join("empty.png");
    let e = Plot::default().write_png(&path).unwrap_err().to_string();
    assert!(e.contains("empty.png") && !path.exists(), "{e}");
}

#[test]
fn odd_shapes_and_sizes_draw_or_fail_cleanly() {
    let mut plot = two_series();
    plot.series.push(Series::new("one point", vec![(0.5, 0.5)], palette(4)));
    plot.series
        .push(Series::new("flat", vec![(0.2, 0.3), (0.8, 0.3)], palette(5)));
    plot.to_png().unwrap();
    let flat = Plot {
        series: vec![Series::new("c", vec![(1.0, 7.0); 3], palette(0))],
        ..Plot::default()
    };
    flat.to_png().unwrap();
    for (w, h) in [(160, 160), (160, 3000), (3000, 160), (8192, 200)] {
        match (Plot {
            width: w,
            height: h,
            ..plot.clone()
        })
        .to_png()
        {
            Ok(png) => assert!(png.starts_with(b"\x89PNG")),
            Err(e @ Error::Invalid { .. }) => assert!(e.to_string().contains("too small"), "{e}"),
            Err(e) => panic!("{w}×{h}: {e}"),
        }
    }
}

#[test]
fn ticks_are_round_and_labels_short() {
    let (t, step) = nice_ticks(0.0, 1.0);
    assert_eq!(step, 0.2);
    assert_eq!(t.len(), 6);
    assert_eq!(fmt_tick(0.6000000000000001, 0.2), "0.6");
    assert_eq!(fmt_tick(-1e-17, 0.2), "0");
    assert_eq!(fmt_tick(250000.0, 50000.0), "2.5e5");
    assert_eq!(fmt_tick(1e-4, 1e-4), "1e-4");
    let a = make_axis(Scale::Log10, -3.0, 0.0);
    assert_eq!(a.labels, ["0.001", "0.01", "0.1", "1"]);
    let narrow = make_axis(Scale::Log10, 0.1, 0.3);
    assert!(narrow.ticks.len() >= 2 && narrow.ticks.iter().all(|t| (narrow.lo..=narrow.hi).contains(t)));
    let flat = make_axis(Scale::Linear, 5.0, 5.0);
    assert!(flat.lo < 5.0 && flat.hi > 5.0 && !flat.ticks.is_empty());
    assert_ne!(palette(0), palette(1));
    assert_eq!(palette(0), palette(10));
}

/// Log–log axes with a dashed series, and a small plot: each draws every
/// series in its colour at the requested size. `LIGHTPROBE_PLOT_EXAMPLES=DIR`
/// keeps the images there for a person to look at.
#[test]
fn log_axes_dashed_and_small_plots_draw_every_series() {
    let times: [f64; 8] = [0.05, 0.1, 0.2, 0.5, 1.0, 2.0, 5.0, 10.0];
    let err = |k: f64| times.iter().map(|&t| (t, k / t.sqrt() + 0.002)).collect();
    let plot = Plot {
        title: "HDR merge error against capture time".into(),
        x_label: "capture time (s)".into(),
        y_label: "relative RMS error".into(),
        x_scale: Scale::Log10,
        y_scale: Scale::Log10,
        series: vec![
            Series::new("3 stops", err(0.05), palette(0)),
            Series::new("5 stops", err(0.03), palette(1)),
            Series {
                dashed: true,
                ..Series::new("7 stops (simulated)", err(0.02), palette(2))
            },
        ],
        ..Plot::default()
    };
    let small = Plot {
        width: 240,
        height: 180,
        ..two_series()
    };
    let tmp = tempfile::tempdir().unwrap();
    let dir = std::env::var_os("LIGHTPROBE_PLOT_EXAMPLES").map_or(tmp.path().to_path_buf(), Into::into);
    for (name, p, colours) in [
        ("plot-example.png", &plot, &[0, 1, 2][..]),
        ("plot-example-small.png", &small, &[2, 3][..]),
    ] {
        let path = dir.join(name);
        p.write_png(&path).unwrap();
        let img = read_png(&path).unwrap();
        assert_eq!((img.width, img.height), (p.width, p.height), "{name}");
        for &c in colours {
            assert!(has_rgb(&img, palette(c)), "{name}: series colour {c} missing");
        }
    }
}
