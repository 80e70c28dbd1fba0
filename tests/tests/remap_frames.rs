//! Per-frame remap: every pixel format gives the same equirect image as remapping its RGB8
//! conversion, the tensor is the ImageNet normalisation of that image, frames that disagree
//! with the calibration are errors naming expected and found, and the raw-format hot
//! path allocates nothing (counting allocator, per thread).


use f2m_runtime::frame::{to_rgb8, FrameLayout, PixelFormat};
use f2m_runtime::lens::{Calibration, Equidistant, Lens, Mount};
use f2m_runtime::remap::{
    EquirectSpec, RemapFrameError, RemapEntry, RemapTable, Remapper, IMAGENET_MEAN, IMAGENET_STD,
};

#[global_allocator]
static GLOBAL: f2m_tests::alloc::Counting = f2m_tests::alloc::Counting;

const SPEC: EquirectSpec = EquirectSpec {
    width_px: 40,
    height_px: 36,
    fov_h_deg: 180.0,
    fov_v_deg: 170.0,
    view: f2m_runtime::remap::View::AXIS,
};

/// Wider than the 190-degree lens: the sides of the equirect get the fill colour.
const WIDE: EquirectSpec = EquirectSpec {
    width_px: 60,
    height_px: 30,
    fov_h_deg: 300.0,
    fov_v_deg: 170.0,
    view: f2m_runtime::remap::View::AXIS,
};

fn table_for(w: u32, h: u32, spec: &EquirectSpec) -> RemapTable<Vec<RemapEntry>> {
    let f = f64::from(h) * 0.5 / 95f64.to_radians();
    let lens = Lens::Equidistant(
        Equidistant::new(f, f64::from(w) * 0.5, f64::from(h) * 0.5, 190.0).unwrap(),
    );
    RemapTable::build(
        &Calibration::new(w, h, lens, Mount::IDENTITY).unwrap(),
        spec,
    )
    .unwrap()
}

fn table(w: u32, h: u32) -> RemapTable<Vec<RemapEntry>> {
    table_for(w, h, &SPEC)
}

fn layout(f: PixelFormat, w: u32, h: u32, stride: u32) -> FrameLayout {
    FrameLayout {
        pixel_format: f,
        width_px: w,
        height_px: h,
        stride_bytes: stride,
    }
}

/// Smooth test content (no clamping in YUV -> RGB), `stride` >= row bytes.
fn yuyv_frame(w: u32, h: u32, stride: u32) -> Vec<u8> {
    let mut v = vec![0xEEu8; (stride * (h - 1) + w * 2) as usize];
    for y in 0..h {
        for x in 0..w {
            let i = (y * stride + x * 2) as usize;
            v[i] = (60 + (x * 3 + y * 2) % 120) as u8;
            v[i + 1] = if x % 2 == 0 {
                (110 + (y * 5) % 40) as u8
            } else {
                (115 + (x * 2) % 30) as u8
            };
        }
    }
    v
}

fn rgb_of(l: &FrameLayout, payload: &[u8]) -> Vec<u8> {
    let mut out = vec![0u8; l.rgb8_len()];
    to_rgb8(l, payload, &mut out).unwrap();
    out
}

fn remap_rgb8(t: RemapTable<Vec<RemapEntry>>, l: FrameLayout, payload: &[u8]) -> Vec<u8> {
    let mut r = Remapper::new(t, l).unwrap();
    let mut out = vec![0u8; r.rgb8_len()];
    r.remap_rgb8(payload, &mut out).unwrap();
    out
}

fn max_diff(a: &[u8], b: &[u8]) -> u8 {
    a.iter()
        .zip(b)
        .map(|(x, y)| x.abs_diff(*y))
        .max()
        .unwrap_or(0)
}

#[test]
fn yuyv_with_padding_equals_remapping_its_rgb() {
    let (w, h, stride) = (64u32, 48u32, 64 * 2 + 6);
    let yuyv = yuyv_frame(w, h, stride);
    let ly = layout(PixelFormat::Yuyv, w, h, stride);
    let rgb = rgb_of(&ly, &yuyv);
    let via_yuyv = remap_rgb8(table(w, h), ly, &yuyv);
    let via_rgb = remap_rgb8(table(w, h), layout(PixelFormat::Rgb24, w, h, w * 3), &rgb);
    // Interpolate-then-convert vs convert-then-interpolate: equal up to rounding.
    assert!(
        max_diff(&via_yuyv, &via_rgb) <= 2,
        "max diff {}",
        max_diff(&via_yuyv, &via_rgb)
    );
}

#[test]
fn grey_equals_its_rgb() {
    let (w, h) = (50u32, 40u32);
    let grey: Vec<u8> = (0..w * h).map(|i| (i * 7 % 256) as u8).collect();
    let rgb: Vec<u8> = grey.iter().flat_map(|&g| [g, g, g]).collect();
    let a = remap_rgb8(table(w, h), layout(PixelFormat::Grey, w, h, w), &grey);
    let b = remap_rgb8(table(w, h), layout(PixelFormat::Rgb24, w, h, w * 3), &rgb);
    assert_eq!(a, b);
}

#[test]
fn mjpeg_equals_remapping_the_decoded_image() {
    let jpg = std::fs::read(f2m_tests::golden("recording_mjpeg_48x32.jpg")).unwrap();
    let lj = layout(PixelFormat::Mjpeg, 48, 32, 0);
    let rgb = rgb_of(&lj, &jpg);
    let a = remap_rgb8(table(48, 32), lj, &jpg);
    let b = remap_rgb8(
        table(48, 32),
        layout(PixelFormat::Rgb24, 48, 32, 48 * 3),
        &rgb,
    );
    assert_eq!(a, b);
    // A JPEG of another size than the calibration's is an error naming both sizes.
    let lbig = layout(PixelFormat::Mjpeg, 48, 40, 0);
    let t = table(48, 40);
    let mut r = Remapper::new(t, lbig).unwrap();
    let mut out = vec![0u8; r.rgb8_len()];
    let e = r.remap_rgb8(&jpg, &mut out).unwrap_err().to_string();
    assert!(e.contains("48 x 40") && e.contains("48 x 32"), "{e}");
}

#[test]
fn tensor_is_the_normalised_image() {
    let (w, h) = (64u32, 48u32);
    let yuyv = yuyv_frame(w, h, w * 2);
    let l = layout(PixelFormat::Yuyv, w, h, w * 2);
    let mut r = Remapper::new(table_for(w, h, &WIDE), l)
        .unwrap()
        .with_fill_rgb([255, 0, 128]);
    let mut rgb8 = vec![0u8; r.rgb8_len()];
    r.remap_rgb8(&yuyv, &mut rgb8).unwrap();
    let mut tensor = vec![0f32; r.tensor_len()];
    r.remap_tensor(&yuyv, &mut tensor).unwrap();
    let n = WIDE.len();
    let mut filled = 0;
    for (p, e) in r.table().entries().iter().enumerate() {
        for c in 0..3 {
            let x = tensor[c * n + p];
            let want = if e.is_invalid() {
                (f32::from([255u8, 0, 128][c]) / 255.0 - IMAGENET_MEAN[c]) / IMAGENET_STD[c]
            } else {
                (f32::from(rgb8[p * 3 + c]) / 255.0 - IMAGENET_MEAN[c]) / IMAGENET_STD[c]
            };
            // rgb8 is rounded to whole levels: half a level of slack.
            assert!(
                (x - want).abs() <= 0.5 / 255.0 / IMAGENET_STD[c] + 1e-5,
                "pixel {p} channel {c}: {x} vs {want}"
            );
        }
        filled += usize::from(e.is_invalid());
    }
    assert!(filled > 0 && filled < n / 2, "{filled} fill pixels");
}

#[test]
fn disagreeing_frames_are_errors_naming_expected_and_found() {
    let t = table(64, 48);
    let e = Remapper::new(t.clone(), layout(PixelFormat::Yuyv, 640, 480, 1280))
        .err()
        .unwrap()
        .to_string();
    assert!(e.contains("64 x 48") && e.contains("640 x 480"), "{e}");
    let mut r = Remapper::new(t, layout(PixelFormat::Yuyv, 64, 48, 128)).unwrap();
    let mut out = vec![0f32; r.tensor_len()];
    let e = r.remap_tensor(&vec![0u8; 128 * 47], &mut out).unwrap_err();
    assert!(matches!(e, RemapFrameError::Layout(_)), "{e}");
    let s = e.to_string();
    assert!(
        s.contains(&(128 * 48).to_string()) && s.contains(&(128 * 47).to_string()),
        "{s}"
    );
    let e = r
        .check_layout(&layout(PixelFormat::Grey, 64, 48, 64))
        .unwrap_err()
        .to_string();
    assert!(e.contains("YUYV") && e.contains("GREY"), "{e}");
    let e = r
        .remap_tensor(&vec![0u8; 128 * 48], &mut out[1..])
        .unwrap_err()
        .to_string();
    assert!(e.contains(&(3 * SPEC.len()).to_string()), "{e}");
}

#[test]
fn raw_formats_allocate_nothing_per_frame() {
    let (w, h) = (64u32, 48u32);
    let frames = [
        (PixelFormat::Yuyv, w * 2, yuyv_frame(w, h, w * 2)),
        (PixelFormat::Grey, w, vec![77u8; (w * h) as usize]),
        (PixelFormat::Rgb24, w * 3, vec![99u8; (w * h * 3) as usize]),
    ];
    for (format, stride, payload) in frames {
        let mut r = Remapper::new(table(w, h), layout(format, w, h, stride)).unwrap();
        let mut tensor = vec![0f32; r.tensor_len()];
        let mut rgb = vec![0u8; r.rgb8_len()];
        let before = f2m_tests::alloc::this_thread();
        for _ in 0..50 {
            r.remap_tensor(&payload, &mut tensor).unwrap();
            r.remap_rgb8(&payload, &mut rgb).unwrap();
        }
        let after = f2m_tests::alloc::this_thread();
        assert_eq!(
            after - before,
            0,
            "{format}: {} allocations in 100 frames",
            after - before
        );
    }
}
