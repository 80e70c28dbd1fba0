//! The daemon's configuration file (`fish2meshd --config`, documented in
//! `firmware/fish2meshd.example.toml`): its schema and a bounded reader. Every field is
//! optional; the daemon applies its command line on top and checks the values
//! (`firmware/src/config.rs`). Unknown keys are refused by name, so a typo is never
//! silently ignored.

use std::path::{Path, PathBuf};

use serde::Deserialize;

/// The largest configuration file read (the example is about 3 KiB); a larger one is
/// refused before it is read.
pub const MAX_CONFIG_BYTES: u64 = 64 * 1024;

/// Why a configuration file is refused.
#[derive(Debug, thiserror::Error)]
pub enum ConfigFileError {
    /// It could not be read.
    #[error("reading {}: {source}", path.display())]
    Read {
        /// The file.
        path: PathBuf,
        /// The cause.
        #[source]
        source: std::io::Error,
    },
    /// It is larger than [`MAX_CONFIG_BYTES`].
    #[error("{}: {len} bytes, expected a configuration file of at most {max} bytes", path.display(), max = MAX_CONFIG_BYTES)]
    TooLarge {
        /// The file.
        path: PathBuf,
        /// Its size.
        len: u64,
    },
    /// It is not valid TOML for this schema (the message names the key and line).
    #[error("{name}: invalid configuration: {msg}")]
    Parse {
        /// The file.
        name: String,
        /// The TOML parser's words.
        msg: String,
    },
}

#[derive(Debug, Default, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct FileConfig {
    pub source: Option<String>,
    pub link: Option<String>,
    pub model: Option<PathBuf>,
    pub calib: Option<PathBuf>,
    pub body: Option<String>,
    pub tables: Option<String>,
    pub frames: Option<u64>,
    pub heartbeat_ms: Option<u64>,
    pub pace: Option<bool>,
    pub slow_ms: Option<u64>,
    pub threads: Option<u16>,
    pub workers: Option<u16>,
    pub camera: Option<CameraFile>,
    pub allow_remote_osc: Option<bool>,
    /// The pre-shared link key file (`f2m keygen`).
    pub key: Option<PathBuf>,
    /// Send the joints link unsealed (bring-up only).
    pub plaintext: Option<bool>,
    pub filter: Option<FilterFile>,
    pub vrchat: Option<VrChatFile>,
    pub vmc: Option<VmcFile>,
}

/// `[filter]`: the One Euro filter (`f2m_runtime::filter`) on the joints and rotations
/// sent; on by default for the OSC links, off for the project's own link.
#[derive(Debug, Default, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct FilterFile {
    pub enabled: Option<bool>,
    pub joints_min_cutoff_hz: Option<f32>,
    pub joints_beta: Option<f32>,
    pub rotations_min_cutoff_hz: Option<f32>,
    pub rotations_beta: Option<f32>,
    pub d_cutoff_hz: Option<f32>,
}

#[derive(Debug, Default, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct VrChatFile {
    /// `part=N,...` (`f2m_runtime::link::avatar::TrackerMap::parse`).
    pub trackers: Option<String>,
}

#[derive(Debug, Default, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct VmcFile {
    pub root_height_m: Option<f32>,
}

#[derive(Debug, Default, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct CameraFile {
    pub format: Option<String>,
    pub width_px: Option<u32>,
    pub height_px: Option<u32>,
    pub fps: Option<u32>,
    pub buffers: Option<u32>,
    pub timeout_ms: Option<u64>,
}


impl FileConfig {
    /// Parses the text of a configuration file; `name` names it in errors.
    pub fn parse(text: &str, name: &str) -> Result<Self, ConfigFileError> {
        toml::from_str(text).map_err(|e| ConfigFileError::Parse { name: name.to_owned(), msg: e.to_string() })
    }

    /// Reads and parses `path`, refusing a file over [`MAX_CONFIG_BYTES`] before reading it.
    pub fn read(path: &Path) -> Result<Self, ConfigFileError> {
        use std::io::Read;
        let read_err = |source| ConfigFileError::Read { path: path.to_path_buf(), source };
        let f = std::fs::File::open(path).map_err(read_err)?;
        let len = f.metadata().map_err(read_err)?.len();
        if len > MAX_CONFIG_BYTES {
            return Err(ConfigFileError::TooLarge { path: path.to_path_buf(), len });
        }
        let mut text = String::with_capacity(len as usize);
        // `take`: a file that grows while it is read is still bounded.
        f.take(MAX_CONFIG_BYTES + 1).read_to_string(&mut text).map_err(read_err)?;
        if text.len() as u64 > MAX_CONFIG_BYTES {
            return Err(ConfigFileError::TooLarge { path: path.to_path_buf(), len: text.len() as u64 });
        }
        Self::parse(&text, &path.display().to_string())
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn unknown_keys_are_named() {
        let e = FileConfig::parse("sourse = \"v4l:/dev/video0\"\n", "d.toml").unwrap_err().to_string();
        assert!(e.contains("d.toml") && e.contains("sourse"), "{e}");
    }

    #[test]
    fn the_example_parses() {
        let p = Path::new(env!("CARGO_MANIFEST_DIR")).join("../firmware/fish2meshd.example.toml");
        let c = FileConfig::read(&p).unwrap();
        assert!(c.source.is_some() || c.link.is_some() || c.model.is_some());
    }

    #[test]
    fn a_large_file_is_refused_unread() {
        let d = std::env::temp_dir().join(format!("f2m-config-big-{}", std::process::id()));
        std::fs::write(&d, vec![b'#'; (MAX_CONFIG_BYTES + 1) as usize]).unwrap();
        let e = FileConfig::read(&d).unwrap_err();
        std::fs::remove_file(&d).ok();
        assert!(matches!(e, ConfigFileError::TooLarge { .. }), "{e}");
    }
}
