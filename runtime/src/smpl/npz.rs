//! Reading numeric arrays out of NumPy `.npz` archives (`std`).
//!
//! A thin layer over `npyz` that accepts what real files contain: f32 or f64 floats,
//! signed or unsigned integers of any width, either byte order, C or Fortran order
//! (returned in C order), stored or deflated members. Errors name the file, the key,
//! what was expected and what was found.

use std::fs::File;
use std::io::{BufReader, Read, Seek};
use std::path::{Path, PathBuf};

use npyz::npz::NpzArchive;
use npyz::{DType, Order, TypeChar};

/// Why an array could not be read.
#[derive(Debug, thiserror::Error)]
pub enum NpzError {
    /// The member declares more elements than any body-model array has.
    #[error("{}: key `{key}` declares shape {shape:?} ({elements} elements), expected at most {max} (refused before reading)", path.display(), max = MAX_ARRAY_ELEMENTS)]
    TooLarge {
        /// The file.
        path: PathBuf,
        /// The key.
        key: String,
        /// The declared shape.
        shape: Vec<usize>,
        /// Its element count (saturated).
        elements: usize,
    },
    /// The file could not be opened or is not a zip archive.
    #[error("{}: cannot open as .npz", path.display())]
    Open {
        /// The file.
        path: PathBuf,
        /// The cause.
        #[source]
        source: std::io::Error,
    },
    /// The archive has no member for the key.
    #[error("{}: missing key `{key}`", path.display())]
    MissingKey {
        /// The file.
        path: PathBuf,
        /// The key asked for.
        key: String,
    },
    /// The member's dtype is not one this reader converts.
    #[error("{}: key `{key}` has dtype {found} (expected {expected})", path.display())]
    Dtype {
        /// The file.
        path: PathBuf,
        /// The key.
        key: String,
        /// What was accepted.
        expected: &'static str,
        /// The dtype descriptor found.
        found: String,
    },
    /// The member could not be read or decoded.
    #[error("{}: key `{key}`: cannot read the array", path.display())]
    Read {
        /// The file.
        path: PathBuf,
        /// The key.
        key: String,
        /// The cause.
        #[source]
        source: std::io::Error,
    },
    /// An integer does not fit an i64.
    #[error("{}: key `{key}`: integer {value} does not fit in i64", path.display())]
    IntRange {
        /// The file.
        path: PathBuf,
        /// The key.
        key: String,
        /// The value.
        value: u64,
    },
}

/// An array in C (row-major) order.
#[derive(Debug, Clone, PartialEq)]
pub struct Array<T> {
    /// The dimensions.
    pub shape: Vec<usize>,
    /// `shape.iter().product()` values, last index fastest.
    pub data: Vec<T>,
}

/// An open `.npz` archive (a file, or any seekable bytes: [`Npz::from_reader`]).
pub struct Npz<R: Read + Seek = BufReader<File>> {
    path: PathBuf,
    archive: NpzArchive<R>,
}

impl Npz {
    /// Opens `path`.
    pub fn open(path: &Path) -> Result<Self, NpzError> {
        let archive = NpzArchive::open(path).map_err(|source| NpzError::Open { path: path.to_path_buf(), source })?;
        Ok(Self { path: path.to_path_buf(), archive })
    }
}

impl<R: Read + Seek> Npz<R> {
    /// An archive read from `reader`; `path` names it in errors.
    pub fn from_reader(path: &Path, reader: R) -> Result<Self, NpzError> {
        let archive = NpzArchive::new(reader).map_err(|source| NpzError::Open { path: path.to_path_buf(), source })?;
        Ok(Self { path: path.to_path_buf(), archive })
    }

    /// The file's path.
    pub fn path(&self) -> &Path {
        &self.path
    }

    /// The array names in the archive.
    pub fn keys(&self) -> Vec<String> {
        self.archive.array_names().map(str::to_owned).collect()
    }

    /// Whether `key` is present.
    pub fn contains(&self, key: &str) -> bool {
        self.archive.array_names().any(|k| k == key)
    }

    /// A float array (f32 or f64 on disk) as f64; `None` if the key is absent.
    pub fn f64_opt(&mut self, key: &str) -> Result<Option<Array<f64>>, NpzError> {
        self.typed_opt(key)
    }

    /// [`Self::f64_opt`], the key required.
    pub fn f64(&mut self, key: &str) -> Result<Array<f64>, NpzError> {
        self.f64_opt(key)?.ok_or_else(|| self.missing(key))
    }

    /// An integer array (any width, signed or unsigned) as i64; `None` if absent.
    pub fn i64_opt(&mut self, key: &str) -> Result<Option<Array<i64>>, NpzError> {
        self.typed_opt(key)
    }

    /// Array `key` read as `T` (size-checked, its dtype one `T` accepts), C order.
    fn typed_opt<T: Element>(&mut self, key: &str) -> Result<Option<Array<T>>, NpzError> {
        let Npz { path, archive } = self;
        let path: &Path = path;
        let file = match archive.by_name(key) {
            Ok(Some(f)) => f,
            Ok(None) => return Ok(None),
            Err(source) => return Err(NpzError::Read { path: path.to_path_buf(), key: key.to_owned(), source }),
        };
        check_size(path, key, &file)?;
        let (shape, order) = (shape_of(&file), file.order());
        let ts = plain_type(path, key, &file.dtype(), T::EXPECTED)?;
        let data = T::decode(path, key, &ts, file)?;
        Ok(Some(to_c_order(data, shape, order)))
    }

    /// [`Self::i64_opt`], the key required.
    pub fn i64(&mut self, key: &str) -> Result<Array<i64>, NpzError> {
        self.i64_opt(key)?.ok_or_else(|| self.missing(key))
    }

    fn missing(&self, key: &str) -> NpzError {
        NpzError::MissingKey { path: self.path.clone(), key: key.to_owned() }
    }
}

/// The element types arrays are read as, and how each on-disk dtype becomes one.
trait Element: Sized + Copy {
    /// What the error says was expected.
    const EXPECTED: &'static str;
    fn decode(path: &Path, key: &str, ts: &npyz::TypeStr, file: npyz::NpyFile<impl std::io::Read>) -> Result<Vec<Self>, NpzError>;
}

impl Element for f64 {
    const EXPECTED: &'static str = "a float array (f4 or f8)";
    fn decode(path: &Path, key: &str, ts: &npyz::TypeStr, file: npyz::NpyFile<impl std::io::Read>) -> Result<Vec<f64>, NpzError> {
        Ok(match (ts.type_char(), ts.size_field()) {
            (TypeChar::Float, 8) => collect::<f64, f64>(path, key, file, |v| v)?,
            (TypeChar::Float, 4) => collect::<f32, f64>(path, key, file, f64::from)?,
            _ => return Err(dtype_error(path, key, Self::EXPECTED, &ts.to_string())),
        })
    }
}

impl Element for i64 {
    const EXPECTED: &'static str = "an integer array (i1..i8 or u1..u8)";
    fn decode(path: &Path, key: &str, ts: &npyz::TypeStr, file: npyz::NpyFile<impl std::io::Read>) -> Result<Vec<i64>, NpzError> {
        Ok(match (ts.type_char(), ts.size_field()) {
            (TypeChar::Int, 8) => collect::<i64, i64>(path, key, file, |v| v)?,
            (TypeChar::Int, 4) => collect::<i32, i64>(path, key, file, i64::from)?,
            (TypeChar::Int, 2) => collect::<i16, i64>(path, key, file, i64::from)?,
            (TypeChar::Int, 1) => collect::<i8, i64>(path, key, file, i64::from)?,
            (TypeChar::Uint, 8) => {
                let raw = collect::<u64, u64>(path, key, file, |v| v)?;
                let mut out = Vec::with_capacity(raw.len());
                for value in raw {
                    let v = i64::try_from(value)
                        .map_err(|_| NpzError::IntRange { path: path.to_path_buf(), key: key.to_owned(), value })?;
                    out.push(v);
                }
                out
            }
            (TypeChar::Uint, 4) => collect::<u32, i64>(path, key, file, i64::from)?,
            (TypeChar::Uint, 2) => collect::<u16, i64>(path, key, file, i64::from)?,
            (TypeChar::Uint, 1) => collect::<u8, i64>(path, key, file, i64::from)?,
            _ => return Err(dtype_error(path, key, Self::EXPECTED, &ts.to_string())),
        })
    }
}

/// The most elements one array may declare: twice SMPL's largest (`posedirs`, 6890 x 3 x
/// 207 = 4.3 M). A header is read before any data, so a file that declares more (a
/// compressed zip of zeros can declare gigabytes in kilobytes) is refused in bounded
/// memory and time.
pub const MAX_ARRAY_ELEMENTS: usize = 8 << 20;

fn check_size<R: std::io::Read>(path: &Path, key: &str, file: &npyz::NpyFile<R>) -> Result<(), NpzError> {
    let shape = shape_of(file);
    let elements = shape.iter().try_fold(1usize, |a, &d| a.checked_mul(d)).unwrap_or(usize::MAX);
    if elements > MAX_ARRAY_ELEMENTS {
        return Err(NpzError::TooLarge { path: path.to_path_buf(), key: key.to_owned(), shape, elements });
    }
    Ok(())
}

fn shape_of<R: std::io::Read>(file: &npyz::NpyFile<R>) -> Vec<usize> {
    file.shape().iter().map(|&d| d as usize).collect()
}

fn dtype_error(path: &Path, key: &str, expected: &'static str, found: &str) -> NpzError {
    NpzError::Dtype { path: path.to_path_buf(), key: key.to_owned(), expected, found: found.to_owned() }
}

fn plain_type(path: &Path, key: &str, dtype: &DType, expected: &'static str) -> Result<npyz::TypeStr, NpzError> {
    match dtype {
        DType::Plain(ts) => Ok(ts.clone()),
        other => Err(dtype_error(path, key, expected, &other.descr())),
    }
}

fn collect<S: npyz::Deserialize, T>(
    path: &Path,
    key: &str,
    file: npyz::NpyFile<impl std::io::Read>,
    f: impl Fn(S) -> T,
) -> Result<Vec<T>, NpzError> {
    let read_err = |source| NpzError::Read { path: path.to_path_buf(), key: key.to_owned(), source };
    let reader = file
        .data::<S>()
        .map_err(|e| read_err(std::io::Error::new(std::io::ErrorKind::InvalidData, e.to_string())))?;
    // The header's length is untrusted: cap the up-front reservation.
    let mut out = Vec::with_capacity((reader.len() as usize).min(1 << 24));
    for v in reader {
        out.push(f(v.map_err(read_err)?));
    }
    Ok(out)
}

fn to_c_order<T: Copy>(data: Vec<T>, shape: Vec<usize>, order: Order) -> Array<T> {
    if order == Order::C || shape.len() < 2 {
        return Array { shape, data };
    }
    // Fortran: element (i0, .., in) sits at i0 + d0 * (i1 + d1 * (..)).
    let n = data.len();
    let mut out = Vec::with_capacity(n);
    let mut idx = vec![0usize; shape.len()];
    for _ in 0..n {
        let mut off = 0usize;
        for (&i, &d) in idx.iter().zip(shape.iter()).rev() {
            off = off * d + i;
        }
        if let Some(&v) = data.get(off) {
            out.push(v);
        }
        // Advance the C-order multi-index (last fastest).
        for (i, &d) in idx.iter_mut().zip(shape.iter()).rev() {
            *i += 1;
            if *i < d {
                break;
            }
            *i = 0;
        }
    }
    Array { shape, data: out }
}
