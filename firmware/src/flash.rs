//! Tables in flash: the lens's remap table and the model's EPE table, linked into the
//! binary by `firmware/build.rs` (`FISH2MESHD_TABLES`, default `models/edge/tables`),
//! and the compact joint decoder's blob (`FISH2MESHD_BODY`, default
//! `models/body/open_body.f2mj`). Tables are checked against the configured calibration
//! and model when the pipeline is built; a mismatch refuses to start, saying which of the
//! two differs.

use anyhow::{bail, Context, Result};
use f2m_runtime::pipeline::TableSource;
use f2m_runtime::smpl::{BodyModel, JointDecoder};

use crate::config::{BodySpec, TablesSpec};

/// Tables linked into this binary.
pub struct Tables {
    pub remap: &'static [u8],
    pub epe: &'static [u8],
    /// The directory they were built from (relative to the workspace when inside it).
    pub origin: &'static str,
}

include!(concat!(env!("OUT_DIR"), "/flash_tables.rs"));

/// The joint decoder for the configured `body`.
pub fn joint_decoder(spec: &BodySpec) -> Result<JointDecoder> {
    match spec {
        BodySpec::Flash => JointDecoder::from_blob(DECODER_BLOB.0)
            .with_context(|| format!("the joint decoder built in from {}", DECODER_BLOB.1)),
        BodySpec::Npz(p) => {
            let body = BodyModel::load(p).with_context(|| format!("loading the body model {}", p.display()))?;
            Ok(JointDecoder::from_body(&body))
        }
        BodySpec::Blob(p) => {
            let bytes = std::fs::read(p).with_context(|| format!("reading the joint decoder blob {}", p.display()))?;
            JointDecoder::from_blob(&bytes).with_context(|| format!("{}: not a joint decoder blob", p.display()))
        }
    }
}

/// The pipeline's table source for the configured `tables`.
pub fn table_source(spec: &TablesSpec) -> Result<TableSource> {
    Ok(match spec {
        TablesSpec::Build => TableSource::Build,
        TablesSpec::Dir(d) => TableSource::Dir(d.clone()),
        TablesSpec::Flash => match BUILT_IN {
            Some(t) => TableSource::Static { remap: t.remap, epe: Some(t.epe), origin: t.origin },
            None => bail!(
                "tables: this fish2meshd was built without tables (FISH2MESHD_TABLES=none); \
                 pass --tables <dir> (made by `f2m tables`) or --tables build"
            ),
        },
    })
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn built_in_tables_parse_and_are_aligned() {
        let t = BUILT_IN.expect("the default build links models/edge/tables");
        for bytes in [t.remap, t.epe] {
            assert_eq!(bytes.as_ptr() as usize % 64, 0, "include_table! keeps 64-byte alignment");
            f2m_runtime::table::Table::parse(bytes).expect("a built-in table parses");
        }
        let remap = f2m_runtime::table::Table::parse(t.remap).unwrap();
        assert!(remap.as_remap_entries().is_ok(), "remap entries view in place");
    }

    #[test]
    fn built_in_decoder_reads() {
        let d = joint_decoder(&BodySpec::Flash).expect("the built-in blob reads");
        assert_eq!(d.parents()[0], f2m_runtime::smpl::ROOT_PARENT, "the root has no parent");
        assert_eq!(d.parents()[15], 12, "head under neck (SMPL layout)");
    }

    #[test]
    fn specs_parse() {
        assert_eq!("flash".parse::<BodySpec>(), Ok(BodySpec::Flash));
        assert_eq!("a/b.npz".parse::<BodySpec>(), Ok(BodySpec::Npz("a/b.npz".into())));
        assert_eq!("a/b.f2mj".parse::<BodySpec>(), Ok(BodySpec::Blob("a/b.f2mj".into())));
        assert_eq!("flash".parse::<TablesSpec>(), Ok(TablesSpec::Flash));
        assert_eq!("build".parse::<TablesSpec>(), Ok(TablesSpec::Build));
        assert_eq!("/mnt/tables".parse::<TablesSpec>(), Ok(TablesSpec::Dir("/mnt/tables".into())));
        assert!("".parse::<TablesSpec>().is_err());
    }
}
