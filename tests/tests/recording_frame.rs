//! `f2m_runtime::frame::to_rgb8` against OpenCV golden vectors
//! (`tests/peers/recording/make_golden.py`).

use f2m_runtime::frame::{jpeg_size, to_rgb8, ConvertError, FrameLayout, PixelFormat};

fn golden(name: &str) -> Vec<u8> {
    let p = f2m_tests::golden(name);
    std::fs::read(&p).unwrap_or_else(|e| panic!("{}: {e}", p.display()))
}

#[test]
fn yuyv_matches_opencv_bit_for_bit() {
    let yuyv = golden("recording_yuyv_64x16.yuyv");
    let want = golden("recording_yuyv_64x16.rgb");
    let layout = FrameLayout {
        pixel_format: PixelFormat::Yuyv,
        width_px: 64,
        height_px: 16,
        stride_bytes: 128,
    };
    let mut out = vec![0u8; layout.rgb8_len()];
    to_rgb8(&layout, &yuyv, &mut out).unwrap();
    let diffs = out.iter().zip(&want).filter(|(a, b)| a != b).count();
    assert_eq!(
        diffs,
        0,
        "{diffs} of {} bytes differ from cv2.COLOR_YUV2RGB_YUYV",
        want.len()
    );
}

#[test]
fn yuyv_with_row_padding_matches_the_packed_result() {
    let yuyv = golden("recording_yuyv_64x16.yuyv");
    let want = golden("recording_yuyv_64x16.rgb");
    // Same image with 10 bytes of padding per row (V4L2 bytesperline > width * 2).
    let mut padded = Vec::new();
    for row in yuyv.chunks_exact(128) {
        padded.extend_from_slice(row);
        padded.extend_from_slice(&[0xEE; 10]);
    }
    padded.truncate(padded.len() - 10); // the last row needs no padding
    let layout = FrameLayout {
        pixel_format: PixelFormat::Yuyv,
        width_px: 64,
        height_px: 16,
        stride_bytes: 138,
    };
    let mut out = vec![0u8; layout.rgb8_len()];
    to_rgb8(&layout, &padded, &mut out).unwrap();
    assert_eq!(out, want);
}

#[test]
fn mjpeg_decodes_close_to_libjpeg_turbo() {
    let jpg = golden("recording_mjpeg_48x32.jpg");
    let want = golden("recording_mjpeg_48x32.rgb");
    assert_eq!(jpeg_size(&jpg).unwrap(), (48, 32));
    let layout = FrameLayout {
        pixel_format: PixelFormat::Mjpeg,
        width_px: 48,
        height_px: 32,
        stride_bytes: 0,
    };
    let mut out = vec![0u8; layout.rgb8_len()];
    to_rgb8(&layout, &jpg, &mut out).unwrap();
    // Two JPEG decoders differ in IDCT and chroma upsampling rounding, not more.
    let diff: Vec<i32> = out
        .iter()
        .zip(&want)
        .map(|(&a, &b)| (i32::from(a) - i32::from(b)).abs())
        .collect();
    let max = diff.iter().copied().max().unwrap();
    let mean = diff.iter().sum::<i32>() as f64 / diff.len() as f64;
    eprintln!("zune-jpeg vs libjpeg-turbo on recording_mjpeg_48x32.jpg: max {max}, mean {mean:.3}");
    assert!(
        max <= 6 && mean < 1.0,
        "zune-jpeg vs libjpeg-turbo: max {max}, mean {mean:.3}"
    );
    // A wrong size is an error, not a silent resample.
    let wrong = FrameLayout {
        width_px: 32,
        ..layout
    };
    let mut out = vec![0u8; wrong.rgb8_len()];
    assert!(matches!(
        to_rgb8(&wrong, &jpg, &mut out),
        Err(ConvertError::JpegSize {
            found_w: 48,
            found_h: 32,
            ..
        })
    ));
    // Garbage is an error, not a panic.
    let mut bad = jpg.clone();
    bad.truncate(100);
    let mut out = vec![0u8; layout.rgb8_len()];
    let _ = to_rgb8(&layout, &bad, &mut out);
    assert!(to_rgb8(&layout, &[0xFF, 0xD8, 0x00], &mut out).is_err());
}
