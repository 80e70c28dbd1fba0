//! Remap benchmarks (divan): one camera frame -> the model's normalised `[3, 224, 224]`
//! f32 tensor through a precomputed table, per pixel format; plus building the table.
//!
//! `cargo bench -p f2m-runtime --bench remap`. Frames are synthetic (a deterministic
//! pattern; the MJPEG frame is that pattern encoded once at quality 85). Single thread.

use divan::{black_box, Bencher};
use f2m_runtime::frame::{FrameLayout, PixelFormat};
use f2m_runtime::lens::{Calibration, Equidistant, Lens, Mount};
use f2m_runtime::remap::{EquirectSpec, RemapTable, Remapper};

fn main() {
    divan::main();
}

const OUT: EquirectSpec = EquirectSpec {
    width_px: 224,
    height_px: 224,
    fov_h_deg: 180.0,
    fov_v_deg: 180.0,
    view: f2m_runtime::remap::View::AXIS,
};

/// A 190-degree equidistant lens whose image circle fills the sensor height.
fn calib(w: u32, h: u32) -> Calibration {
    let f = f64::from(h) * 0.5 / 95f64.to_radians();
    let lens = Lens::Equidistant(
        Equidistant::new(f, f64::from(w) * 0.5, f64::from(h) * 0.5, 190.0).unwrap(),
    );
    Calibration::new(w, h, lens, Mount::IDENTITY).unwrap()
}

fn pattern(w: u32, h: u32, bpp: u32) -> Vec<u8> {
    (0..w * h * bpp)
        .map(|i| ((i % 251) ^ (i / (w * bpp) * 7 % 256)) as u8)
        .collect()
}

fn remapper(format: PixelFormat, w: u32, h: u32) -> Remapper<Vec<f2m_runtime::remap::RemapEntry>> {
    let table = RemapTable::build(&calib(w, h), &OUT).unwrap();
    let stride = format.bytes_per_pixel().map_or(0, |b| b * w);
    Remapper::new(
        table,
        FrameLayout {
            pixel_format: format,
            width_px: w,
            height_px: h,
            stride_bytes: stride,
        },
    )
    .unwrap()
}

fn run(bencher: Bencher, format: PixelFormat, w: u32, h: u32, payload: Vec<u8>) {
    let mut r = remapper(format, w, h);
    let mut out = vec![0f32; r.tensor_len()];
    bencher.bench_local(|| {
        r.remap_tensor(black_box(&payload), black_box(&mut out))
            .unwrap();
    });
}

#[divan::bench]
fn yuyv_640x480_to_tensor(bencher: Bencher) {
    run(bencher, PixelFormat::Yuyv, 640, 480, pattern(640, 480, 2));
}

#[divan::bench]
fn grey_1280x1024_to_tensor(bencher: Bencher) {
    run(
        bencher,
        PixelFormat::Grey,
        1280,
        1024,
        pattern(1280, 1024, 1),
    );
}

#[divan::bench]
fn rgb24_1280x1024_to_tensor(bencher: Bencher) {
    run(
        bencher,
        PixelFormat::Rgb24,
        1280,
        1024,
        pattern(1280, 1024, 3),
    );
}

#[divan::bench]
fn mjpeg_1280x1024_decode_to_tensor(bencher: Bencher) {
    let rgb = pattern(1280, 1024, 3);
    let mut jpeg = Vec::new();
    image::codecs::jpeg::JpegEncoder::new_with_quality(&mut jpeg, 85)
        .encode(&rgb, 1280, 1024, image::ExtendedColorType::Rgb8)
        .unwrap();
    run(bencher, PixelFormat::Mjpeg, 1280, 1024, jpeg);
}

#[divan::bench]
fn yuyv_640x480_to_rgb8(bencher: Bencher) {
    let payload = pattern(640, 480, 2);
    let mut r = remapper(PixelFormat::Yuyv, 640, 480);
    let mut out = vec![0u8; r.rgb8_len()];
    bencher.bench_local(|| {
        r.remap_rgb8(black_box(&payload), black_box(&mut out))
            .unwrap();
    });
}

/// Translate time, for reference: building the 224x224 table from the lens.
#[divan::bench(sample_count = 10)]
fn build_table_224(bencher: Bencher) {
    let c = calib(640, 480);
    bencher.bench_local(|| RemapTable::build(black_box(&c), &OUT).unwrap());
}
