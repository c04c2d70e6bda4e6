//! Tests of the EXIF writer and reader: rationals, JPEG/PNG round trips,
//! and clear errors for missing or truncated EXIF.

use super::*;

fn record(exposure: Duration) -> ExifRecord {
    let (dt, ss) = exif_datetime(SystemTime::UNIX_EPOCH + Duration::from_millis(1_700_000_000_123));
    ExifRecord {
        make: "lightprobe".into(),
        model: "sim".into(),
        exposure,
        f_number: Some(5.6),
        iso: Some(100),
        date_time_original: Some(dt),
        sub_sec: Some(ss),
    }
}

#[test]
fn rationals_read_like_a_photographer() {
    assert_eq!(exposure_rational(Duration::from_millis(5)), (1, 200));
    assert_eq!(exposure_rational(Duration::from_secs(2)), (2, 1));
    assert_eq!(exposure_rational(Duration::from_secs_f64(1.0 / 30.0)), (1, 30));
    assert_eq!(exposure_rational(Duration::from_micros(125)), (1, 8000));
    assert_eq!(exposure_rational(Duration::from_millis(300)), (3, 10));
    assert_eq!(
        exposure_rational(Duration::from_micros(1_234_567)),
        (1_234_567, 1_000_000)
    );
    assert_eq!(
        exif_datetime(SystemTime::UNIX_EPOCH + Duration::from_secs(951_782_400)).0,
        "2000:02:29 00:00:00"
    );
}

fn image_bytes(jpeg: bool, rec: &ExifRecord) -> Vec<u8> {
    let tiff = build_exif(rec);
    let rgb: Vec<u16> = (0..3 * 4 * 2).map(|i| (i * 10) as u16).collect();
    if !jpeg {
        return encode_png_with_exif(4, 2, 8, &rgb, &tiff).expect("png");
    }
    let px: Vec<u8> = rgb.iter().map(|&v| v as u8).collect();
    let mut out = Vec::new();
    image::codecs::jpeg::JpegEncoder::new_with_quality(&mut out, 90)
        .encode(&px, 4, 2, image::ExtendedColorType::Rgb8)
        .expect("jpeg");
    embed_in_jpeg(&out, &tiff).expect("embed")
}

#[test]
fn round_trip_jpeg_and_png() {
    for jpeg in [false, true] {
        for exposure in [
            Duration::from_millis(5),
            Duration::from_secs(2),
            Duration::from_micros(71_234),
        ] {
            let bytes = image_bytes(jpeg, &record(exposure));
            let r = read_exposure_from_bytes(&bytes, Path::new("x")).expect("read");
            assert_eq!(r.exposure, exposure, "jpeg={jpeg}");
            assert_eq!(r.f_number, Some(5.6));
            assert_eq!(r.iso, Some(100));
            // The image still decodes.
            let img = image::load_from_memory(&bytes).expect("decodes");
            assert_eq!((img.width(), img.height()), (4, 2));
        }
    }
    let exif = exif::Reader::new()
        .read_from_container(&mut std::io::Cursor::new(image_bytes(
            true,
            &record(Duration::from_millis(5)),
        )))
        .expect("parse");
    let dt = exif
        .get_field(exif::Tag::DateTimeOriginal, exif::In::PRIMARY)
        .expect("date");
    assert_eq!(dt.display_value().to_string(), "2023-11-14 22:13:20");
}

#[test]
fn missing_exif_and_missing_exposure_are_clear_errors() {
    let dir = tempfile::tempdir().expect("tempdir");
    let p = dir.path().join("plain.png");
    let img = image::RgbImage::new(2, 2);
    img.save(&p).expect("save");
    let e = read_exposure(&p).expect_err("no exif").to_string();
    assert!(e.contains("plain.png") && e.contains("no EXIF"), "{e}");
    // EXIF present but without ExposureTime: hand-built IFD0 only.
    let tiff = [&b"II\x2a\x00\x08\x00\x00\x00"[..], &ifd(vec![ascii(0x010F, "x")], 8)].concat();
    let bytes = encode_png_with_exif(1, 1, 8, &[0, 0, 0], &tiff).expect("png");
    let e = read_exposure_from_bytes(&bytes, Path::new("noexp.png")).expect_err("no exposure");
    assert!(
        e.to_string().contains("noexp.png") && e.to_string().contains("ExposureTime"),
        "{e}"
    );
}

#[test]
fn truncated_files_are_errors_not_panics() {
    let tiff = build_exif(&record(Duration::from_millis(5)));
    assert!(embed_in_jpeg(&[0xFF, 0xD8, 0xFF, 0xE1, 0, 0, 1, 2], &tiff).is_ok());
    assert!(embed_in_jpeg(b"GIF89a", &tiff).is_err());
    for jpeg in [false, true] {
        let bytes = image_bytes(jpeg, &record(Duration::from_millis(5)));
        for cut in [0, 3, 10, 30, 60, 100] {
            let r = read_exposure_from_bytes(&bytes[..cut.min(bytes.len())], Path::new("cut.img"));
            if let Err(e) = r {
                assert!(e.to_string().contains("cut.img"), "{e}");
            } else {
                assert!(cut > 60, "jpeg={jpeg} cut={cut} read EXIF from a stub");
            }
        }
    }
}
