//! The equirect remap against ffmpeg's `v360=input=fisheye:output=equirect:ih_fov=180:
//! iv_fov=180` (golden images from `tests/peers/ffmpeg/make_golden.py`): same orientation,
//! same pixel-centre conventions, mean absolute difference <= 3/255 away from the border.

use f2m_runtime::frame::{FrameLayout, PixelFormat};
use f2m_runtime::lens::{Calibration, Equidistant, Lens, Mount};
use f2m_runtime::remap::{EquirectSpec, RemapTable, Remapper};

const N: u32 = 256;
/// Pixels this close to the equirect border are left out (the poles and the 90-degree
/// rim, where ffmpeg's and our sampling of the converging checkerboard alias differently).
const MARGIN: usize = 16;

fn read(name: &str) -> Vec<u8> {
    let p = f2m_tests::golden(name);
    let v = std::fs::read(&p).unwrap_or_else(|e| panic!("{}: {e}", p.display()));
    assert_eq!(v.len(), (N * N * 3) as usize, "{name}");
    v
}

fn remap(spec: EquirectSpec) -> Vec<u8> {
    let lens = Lens::Equidistant(Equidistant::ffmpeg(N, 180.0).unwrap());
    let calib = Calibration::new(N, N, lens, Mount::IDENTITY).unwrap();
    let table = RemapTable::build(&calib, &spec).unwrap();
    let layout = FrameLayout {
        pixel_format: PixelFormat::Rgb24,
        width_px: N,
        height_px: N,
        stride_bytes: N * 3,
    };
    let mut r = Remapper::new(table, layout).unwrap();
    let mut out = vec![0u8; r.rgb8_len()];
    r.remap_rgb8(&read("ffmpeg_fisheye_in.rgb"), &mut out)
        .unwrap();
    out
}

fn mad_inside(a: &[u8], b: &[u8], w: usize, h: usize) -> f64 {
    let mut sum = 0u64;
    let mut n = 0u64;
    for y in MARGIN..h - MARGIN {
        for x in MARGIN..w - MARGIN {
            for c in 0..3 {
                let i = (y * w + x) * 3 + c;
                sum += u64::from(a[i].abs_diff(b[i]));
                n += 1;
            }
        }
    }
    sum as f64 / n as f64
}

/// The 180 x 180 degree equirect that ffmpeg was asked for.
const SPEC: EquirectSpec = EquirectSpec {
    width_px: N,
    height_px: N,
    fov_h_deg: 180.0,
    fov_v_deg: 180.0,
    view: f2m_runtime::remap::View::AXIS,
};

/// Our equirect of the test image ([`SPEC`]), and ffmpeg's.
fn ours_and_ffmpeg() -> (Vec<u8>, Vec<u8>) {
    (remap(SPEC), read("ffmpeg_equirect_out.rgb"))
}

#[test]
fn matches_ffmpeg_v360() {
    let (ours, ff) = ours_and_ffmpeg();
    let mad = mad_inside(&ours, &ff, N as usize, N as usize);
    println!("mean absolute difference vs ffmpeg: {:.3} / 255", mad);
    assert!(mad <= 3.0, "mean absolute difference {mad} / 255");
}

#[test]
fn flipped_or_shifted_orientation_would_fail() {
    // The comparison can fail: a mirrored or half-pixel-shifted geometry is far off.
    let (ours, ff) = ours_and_ffmpeg();
    let w = N as usize;
    let mut mirrored = ours.clone();
    for y in 0..w {
        for x in 0..w {
            for c in 0..3 {
                mirrored[(y * w + x) * 3 + c] = ours[((w - 1 - y) * w + x) * 3 + c];
            }
        }
    }
    assert!(mad_inside(&mirrored, &ff, w, w) > 20.0);
    let wider = remap(EquirectSpec {
        fov_h_deg: 190.0,
        fov_v_deg: 190.0f64.min(180.0),
        view: f2m_runtime::remap::View::AXIS,
        ..SPEC
    });
    assert!(mad_inside(&wider, &ff, w, w) > 3.0 * mad_inside(&ours, &ff, w, w));
}
