//! Training tensors straight from the renderer: every frame's equirect RGB8 input (made
//! by the caller with the runtime's `Remapper`, as `f2m replay` does) and its labels, in
//! the layout `models/fish2mesh/data.py` caches (`build()` there):
//!
//! - `DIR/images.npy`: uint8 `[N, H, W, 3]`, written frame by frame;
//! - `DIR/labels.npz` (stored zip of `.npy`, as `np.savez` writes): `rotmats` f32
//!   `[N,24,3,3]` (from the axis-angle pose, joint 0 the global orientation in the camera
//!   frame), `betas` f32 `[N,10]`, `cam_t_m` f32 `[N,3]` (= `transl_m`), `joints_in_cam_m`
//!   f32 `[N,24,3]`, `joints_2d_px` f32 `[N,24,2]` (NaN where the lens has no pixel),
//!   `in_image`, `visible`, `subject_id` int64 `[N]`, `lens` f32 `[N,8]` (fx fy cx cy
//!   k1..k4; equidistant is Kannala-Brandt with k = 0), `fisheye_wh` f32 `[N,2]`;
//! - `DIR/meta.json`: the caller's description of the run ([`TensorWriter::finish`]).
//!
//! Every file is written to a temporary name in `DIR` and renamed when complete, so a
//! reader never sees half a file. No allocation per frame: the label arrays are reserved
//! for `N` frames up front.

use std::fs::File;
use std::io::{BufWriter, Write};
use std::path::{Path, PathBuf};

use f2m_runtime::lens::Lens;
use f2m_runtime::recording::GroundTruth;

/// Why the training tensors cannot be written.
#[derive(Debug, thiserror::Error)]
pub enum TensorError {
    #[error("{path}: {source}")]
    Io {
        path: PathBuf,
        source: std::io::Error,
    },
    #[error("frame {frame}: equirect image of {found} bytes, expected {expected} (H x W x 3)")]
    ImageLen {
        frame: usize,
        expected: usize,
        found: usize,
    },
    #[error("meta.json: {0}")]
    Json(#[from] serde_json::Error),
    #[error("{what}: expected {expected} frames, found {found}")]
    Count {
        what: &'static str,
        expected: usize,
        found: usize,
    },
    #[error(
        "lens model `{0}`: labels.npz's `lens` holds equidistant or Kannala-Brandt parameters only (as data.py's lens_vector); use such a lens for --train-tensors"
    )]
    Lens(&'static str),
    #[error("labels.npz: array `{0}` is over 4 GiB (no zip64 here); write fewer frames per directory")]
    TooLarge(&'static str),
}

fn io(path: &Path) -> impl FnOnce(std::io::Error) -> TensorError + '_ {
    move |source| TensorError::Io {
        path: path.to_path_buf(),
        source,
    }
}

/// `fx fy cx cy k1..k4` of a lens, as `data.py`'s `lens_vector`.
pub fn lens_vector(lens: &Lens) -> Result<[f32; 8], TensorError> {
    match lens {
        Lens::Equidistant(l) => Ok([
            l.f_px as f32,
            l.f_px as f32,
            l.cx_px as f32,
            l.cy_px as f32,
            0.0,
            0.0,
            0.0,
            0.0,
        ]),
        Lens::KannalaBrandt(l) => Ok([
            l.fx_px as f32,
            l.fy_px as f32,
            l.cx_px as f32,
            l.cy_px as f32,
            l.k[0] as f32,
            l.k[1] as f32,
            l.k[2] as f32,
            l.k[3] as f32,
        ]),
        other => Err(TensorError::Lens(other.model_name())),
    }
}

/// The rotation matrix of an axis-angle vector, computed as SciPy's
/// `Rotation.from_rotvec(...).as_matrix()` does (quaternion in f64, Taylor series of
/// `sin(a/2)/a` for small angles), rounded to f32 (row-major).
pub fn rotvec_to_matrix(v: [f32; 3]) -> [f32; 9] {
    let v = [f64::from(v[0]), f64::from(v[1]), f64::from(v[2])];
    let a = (v[0] * v[0] + v[1] * v[1] + v[2] * v[2]).sqrt();
    let scale = if a <= 1e-3 {
        let a2 = a * a;
        0.5 - a2 / 48.0 + a2 * a2 / 3840.0
    } else {
        (a / 2.0).sin() / a
    };
    let (x, y, z, w) = (v[0] * scale, v[1] * scale, v[2] * scale, (a / 2.0).cos());
    // SciPy normalises the quaternion before the matrix.
    let n = (x * x + y * y + z * z + w * w).sqrt();
    let (x, y, z, w) = (x / n, y / n, z / n, w / n);
    let m = [
        x * x - y * y - z * z + w * w,
        2.0 * (x * y - z * w),
        2.0 * (x * z + y * w),
        2.0 * (x * y + z * w),
        -x * x + y * y - z * z + w * w,
        2.0 * (y * z - x * w),
        2.0 * (x * z - y * w),
        2.0 * (y * z + x * w),
        -x * x - y * y + z * z + w * w,
    ];
    m.map(|e| e as f32)
}

/// A `.npy` (version 1.0) header for `descr` and `shape`, padded to 64 bytes.
pub fn npy_header(descr: &str, shape: &[usize]) -> Vec<u8> {
    let dims: Vec<String> = shape.iter().map(|d| d.to_string()).collect();
    let shape = if dims.len() == 1 {
        format!("({},)", dims[0])
    } else {
        format!("({})", dims.join(", "))
    };
    let mut dict = format!("{{'descr': '{descr}', 'fortran_order': False, 'shape': {shape}, }}");
    let unpadded = 10 + dict.len() + 1;
    dict.push_str(&" ".repeat((64 - unpadded % 64) % 64));
    dict.push('\n');
    let mut h = Vec::with_capacity(10 + dict.len());
    h.extend_from_slice(b"\x93NUMPY\x01\x00");
    h.extend_from_slice(&(dict.len() as u16).to_le_bytes());
    h.extend_from_slice(dict.as_bytes());
    h
}

/// One array of `labels.npz`.
enum Column {
    F32(Vec<f32>),
    I64(Vec<i64>),
}

/// CRC-32 (ISO-HDLC, zip's): the runtime's.
use f2m_runtime::checksum::crc32;

/// A stored (uncompressed) zip of `.npy` members, as `np.savez` writes.
fn write_npz(path: &Path, members: &[(&'static str, Vec<usize>, &Column)]) -> Result<(), TensorError> {
    let f = File::create(path).map_err(io(path))?;
    let mut out = BufWriter::new(f);
    let mut central = Vec::new();
    let mut offset: u64 = 0;
    // 1980-01-01 00:00 in MS-DOS form (zip has no earlier date); no clock in the output.
    let (dos_time, dos_date) = (0u16, (1 << 5) | 1u16);
    for (name, shape, col) in members {
        let fname = format!("{name}.npy");
        let (descr, body): (&str, Vec<u8>) = match col {
            Column::F32(v) => ("<f4", v.iter().flat_map(|x| x.to_le_bytes()).collect()),
            Column::I64(v) => ("<i8", v.iter().flat_map(|x| x.to_le_bytes()).collect()),
        };
        let mut data = npy_header(descr, shape);
        data.extend_from_slice(&body);
        let size = u32::try_from(data.len()).map_err(|_| TensorError::TooLarge(name))?;
        let off32 = u32::try_from(offset).map_err(|_| TensorError::TooLarge(name))?;
        let crc = crc32(&data);
        let mut local = Vec::with_capacity(30 + fname.len());
        local.extend_from_slice(&0x0403_4b50u32.to_le_bytes());
        local.extend_from_slice(&20u16.to_le_bytes()); // version needed
        local.extend_from_slice(&0u16.to_le_bytes()); // flags
        local.extend_from_slice(&0u16.to_le_bytes()); // stored
        local.extend_from_slice(&dos_time.to_le_bytes());
        local.extend_from_slice(&dos_date.to_le_bytes());
        local.extend_from_slice(&crc.to_le_bytes());
        local.extend_from_slice(&size.to_le_bytes());
        local.extend_from_slice(&size.to_le_bytes());
        local.extend_from_slice(&(fname.len() as u16).to_le_bytes());
        local.extend_from_slice(&0u16.to_le_bytes());
        local.extend_from_slice(fname.as_bytes());
        out.write_all(&local).map_err(io(path))?;
        out.write_all(&data).map_err(io(path))?;
        central.extend_from_slice(&0x0201_4b50u32.to_le_bytes());
        central.extend_from_slice(&20u16.to_le_bytes()); // made by
        central.extend_from_slice(&20u16.to_le_bytes()); // needed
        central.extend_from_slice(&0u16.to_le_bytes());
        central.extend_from_slice(&0u16.to_le_bytes());
        central.extend_from_slice(&dos_time.to_le_bytes());
        central.extend_from_slice(&dos_date.to_le_bytes());
        central.extend_from_slice(&crc.to_le_bytes());
        central.extend_from_slice(&size.to_le_bytes());
        central.extend_from_slice(&size.to_le_bytes());
        central.extend_from_slice(&(fname.len() as u16).to_le_bytes());
        central.extend_from_slice(&[0u8; 8]); // extra, comment, disk, internal attrs
        central.extend_from_slice(&0u32.to_le_bytes()); // external attrs
        central.extend_from_slice(&off32.to_le_bytes());
        central.extend_from_slice(fname.as_bytes());
        offset += local.len() as u64 + data.len() as u64;
    }
    let cd_off = u32::try_from(offset).map_err(|_| TensorError::TooLarge("central directory"))?;
    out.write_all(&central).map_err(io(path))?;
    let n = members.len() as u16;
    let mut end = Vec::with_capacity(22);
    end.extend_from_slice(&0x0605_4b50u32.to_le_bytes());
    end.extend_from_slice(&[0u8; 4]);
    end.extend_from_slice(&n.to_le_bytes());
    end.extend_from_slice(&n.to_le_bytes());
    end.extend_from_slice(&(central.len() as u32).to_le_bytes());
    end.extend_from_slice(&cd_off.to_le_bytes());
    end.extend_from_slice(&0u16.to_le_bytes());
    out.write_all(&end).map_err(io(path))?;
    out.into_inner()
        .map_err(|e| TensorError::Io {
            path: path.to_path_buf(),
            source: e.into_error(),
        })?
        .sync_all()
        .map_err(io(path))
}

/// Writes one directory of training tensors, frame by frame.
pub struct TensorWriter {
    dir: PathBuf,
    images_tmp: PathBuf,
    images: BufWriter<File>,
    expected: usize,
    n: usize,
    image_len: usize,
    lens: [f32; 8],
    fisheye_wh: [f32; 2],
    rotmats: Vec<f32>,
    betas: Vec<f32>,
    cam_t_m: Vec<f32>,
    joints_in_cam_m: Vec<f32>,
    joints_2d_px: Vec<f32>,
    in_image: Vec<i64>,
    visible: Vec<i64>,
    subject_id: Vec<i64>,
    activity: Vec<i64>,
}

impl TensorWriter {
    /// Start writing `frames` equirect images of `out_h x out_w` into `dir`, labels for
    /// frames of a `fisheye_wh` sensor seen through `lens`.
    pub fn create(
        dir: &Path,
        frames: u64,
        out_h: u32,
        out_w: u32,
        lens: &Lens,
        fisheye_wh: (u32, u32),
    ) -> Result<Self, TensorError> {
        let lens = lens_vector(lens)?;
        let frames = frames as usize;
        std::fs::create_dir_all(dir).map_err(io(dir))?;
        let (oh, ow) = (out_h as usize, out_w as usize);
        let images_tmp = dir.join(".images.npy.tmp");
        let f = File::create(&images_tmp).map_err(io(&images_tmp))?;
        let mut images = BufWriter::with_capacity(1 << 20, f);
        images
            .write_all(&npy_header("|u1", &[frames, oh, ow, 3]))
            .map_err(io(&images_tmp))?;
        Ok(Self {
            dir: dir.to_path_buf(),
            images_tmp,
            images,
            expected: frames,
            n: 0,
            image_len: oh * ow * 3,
            lens,
            fisheye_wh: [fisheye_wh.0 as f32, fisheye_wh.1 as f32],
            rotmats: Vec::with_capacity(frames * 24 * 9),
            betas: Vec::with_capacity(frames * 10),
            cam_t_m: Vec::with_capacity(frames * 3),
            joints_in_cam_m: Vec::with_capacity(frames * 72),
            joints_2d_px: Vec::with_capacity(frames * 48),
            in_image: Vec::with_capacity(frames),
            visible: Vec::with_capacity(frames),
            subject_id: Vec::with_capacity(frames),
            activity: Vec::with_capacity(frames),
        })
    }

    /// Store one frame: its equirect RGB8 image (`H x W x 3`) and its labels.
    pub fn push(&mut self, equirect_rgb8: &[u8], gt: &GroundTruth) -> Result<(), TensorError> {
        if self.n >= self.expected {
            return Err(TensorError::Count {
                what: "images.npy",
                expected: self.expected,
                found: self.n + 1,
            });
        }
        if equirect_rgb8.len() != self.image_len {
            return Err(TensorError::ImageLen {
                frame: self.n,
                expected: self.image_len,
                found: equirect_rgb8.len(),
            });
        }
        self.images
            .write_all(equirect_rgb8)
            .map_err(io(&self.images_tmp))?;
        for aa in &gt.pose_axis_angle {
            self.rotmats.extend_from_slice(&rotvec_to_matrix(*aa));
        }
        self.betas.extend_from_slice(&gt.betas);
        self.cam_t_m.extend_from_slice(&gt.transl_m);
        for j in &gt.joints_in_cam_m {
            self.joints_in_cam_m.extend_from_slice(j);
        }
        for j in &gt.joints_2d_px {
            self.joints_2d_px.extend_from_slice(j);
        }
        self.in_image.push(i64::from(gt.in_image));
        self.visible.push(i64::from(gt.visible));
        self.subject_id.push(i64::from(gt.subject_id));
        self.n += 1;
        Ok(())
    }

    /// The activity code (an index into `meta.json`'s `activities`) of the frame last
    /// pushed; `labels.npz` gets an `activity` array when every frame has one.
    pub fn set_activity(&mut self, code: u8) {
        if self.activity.len() + 1 == self.n {
            self.activity.push(i64::from(code));
        }
    }

    /// Close `images.npy`, write `labels.npz` and `meta.json` (each renamed into place);
    /// returns the directory.
    pub fn finish(self, meta: &serde_json::Value) -> Result<PathBuf, TensorError> {
        if self.n != self.expected {
            return Err(TensorError::Count {
                what: "images.npy",
                expected: self.expected,
                found: self.n,
            });
        }
        let images_path = self.dir.join("images.npy");
        let f = self.images.into_inner().map_err(|e| TensorError::Io {
            path: self.images_tmp.clone(),
            source: e.into_error(),
        })?;
        f.sync_all().map_err(io(&self.images_tmp))?;
        drop(f);
        std::fs::rename(&self.images_tmp, &images_path).map_err(io(&images_path))?;

        let n = self.n;
        let lens = Column::F32(self.lens.iter().copied().cycle().take(n * 8).collect());
        let wh = Column::F32(self.fisheye_wh.iter().copied().cycle().take(n * 2).collect());
        let (rot, betas, cam_t, j3, j2) = (
            Column::F32(self.rotmats),
            Column::F32(self.betas),
            Column::F32(self.cam_t_m),
            Column::F32(self.joints_in_cam_m),
            Column::F32(self.joints_2d_px),
        );
        let (ini, vis, sid) = (
            Column::I64(self.in_image),
            Column::I64(self.visible),
            Column::I64(self.subject_id),
        );
        let act = Column::I64(self.activity);
        let has_activity = matches!(&act, Column::I64(a) if a.len() == n);
        let labels_tmp = self.dir.join(".labels.npz.tmp");
        let mut arrays: Vec<(&'static str, Vec<usize>, &Column)> = vec![
                ("rotmats", vec![n, 24, 3, 3], &rot),
                ("betas", vec![n, 10], &betas),
                ("cam_t_m", vec![n, 3], &cam_t),
                ("joints_in_cam_m", vec![n, 24, 3], &j3),
                ("joints_2d_px", vec![n, 24, 2], &j2),
                ("in_image", vec![n], &ini),
                ("visible", vec![n], &vis),
                ("subject_id", vec![n], &sid),
                ("lens", vec![n, 8], &lens),
                ("fisheye_wh", vec![n, 2], &wh),
        ];
        if has_activity {
            arrays.push(("activity", vec![n], &act));
        }
        write_npz(&labels_tmp, &arrays)?;
        let labels = self.dir.join("labels.npz");
        std::fs::rename(&labels_tmp, &labels).map_err(io(&labels))?;
        let text = serde_json::to_vec_pretty(meta)?;
        write_atomic(&self.dir, "meta.json", &text)?;
        Ok(self.dir)
    }
}

/// Write `text` to `dir/name` through a temporary file and a rename.
pub fn write_atomic(dir: &Path, name: &str, text: &[u8]) -> Result<PathBuf, TensorError> {
    let tmp = dir.join(format!(".{name}.tmp"));
    std::fs::write(&tmp, text).map_err(io(&tmp))?;
    let path = dir.join(name);
    std::fs::rename(&tmp, &path).map_err(io(&path))?;
    Ok(path)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn npy_header_is_aligned_and_parseable() {
        for shape in [vec![3usize], vec![2, 24, 3, 3], vec![100000, 128, 128, 3]] {
            let h = npy_header("<f4", &shape);
            assert_eq!(h.len() % 64, 0);
            assert_eq!(&h[..8], b"\x93NUMPY\x01\x00");
            assert_eq!(*h.last().unwrap(), b'\n');
            let text = std::str::from_utf8(&h[10..]).unwrap();
            assert!(text.contains("'descr': '<f4'"));
            assert_eq!(u16::from_le_bytes([h[8], h[9]]) as usize, h.len() - 10);
        }
        assert!(std::str::from_utf8(&npy_header("|u1", &[5])[10..]).unwrap().contains("(5,)"));
    }

    #[test]
    fn rotvec_matrix_is_a_rotation_about_the_axis() {
        let m = rotvec_to_matrix([0.0, 0.0, core::f32::consts::FRAC_PI_2]);
        // 90 degrees about z: x -> y.
        let expect = [0.0, -1.0, 0.0, 1.0, 0.0, 0.0, 0.0, 0.0, 1.0];
        for (a, b) in m.iter().zip(expect.iter()) {
            assert!((a - b).abs() < 1e-7, "{m:?}");
        }
        assert_eq!(rotvec_to_matrix([0.0; 3]), [1.0, 0.0, 0.0, 0.0, 1.0, 0.0, 0.0, 0.0, 1.0]);
        let m = rotvec_to_matrix([1e-4, -2e-4, 3e-5]);
        assert!((m[1] + 3e-5).abs() < 1e-8 && (m[2] + 2e-4).abs() < 1e-8, "{m:?}");
    }
}
