//! The table container end to end: the committed tables under `tests/fixtures/tables_tiny/`
//! (written by `f2m tables --calib calib/default.toml --model
//! tests/fixtures/tiny_sphere.onnx --out tests/fixtures/tables_tiny`) embed aligned with
//! `include_table!`, map with `TableFile`, equal a fresh build byte for byte, and refuse
//! the wrong calibration or model.

use f2m_runtime::epe::{self, EpeIndex};
use f2m_runtime::lens::file;
use f2m_runtime::model::meta::ModelMeta;
use f2m_runtime::remap::{RemapTable, INVALID_COORD};
use f2m_runtime::table::{Table, TableError, TableFile, TableKind};

static REMAP: &[u8] = f2m_runtime::include_table!("../fixtures/tables_tiny/remap.f2mt");
static EPE_INDEX: &[u8] = f2m_runtime::include_table!("../fixtures/tables_tiny/epe_index.f2mt");
static EPE: &[u8] = f2m_runtime::include_table!("../fixtures/tables_tiny/epe.f2mt");

fn inputs() -> (f2m_runtime::lens::Calibration, ModelMeta) {
    let root = f2m_tests::workspace_root();
    let calib = file::load(root.join("calib/default.toml")).unwrap();
    let meta = ModelMeta::from_onnx(root.join("tests/fixtures/tiny_sphere.onnx")).unwrap();
    (calib, meta)
}

#[test]
fn included_tables_are_aligned_and_checked() {
    for bytes in [REMAP, EPE_INDEX, EPE] {
        assert_eq!(bytes.as_ptr() as usize % 64, 0);
    }
    let (calib, meta) = inputs();
    let remap = Table::parse(REMAP).unwrap();
    remap.expect_kind(TableKind::REMAP).unwrap();
    remap.expect_calibration(calib.fingerprint()).unwrap();
    remap.expect_model(meta.input_id).unwrap();
    let view = RemapTable::from_table(&remap).unwrap();
    assert_eq!(view.src_size(), (256, 256));
    assert_eq!(view.out_size(), (32, 32));
    assert!(
        view.entries().iter().all(|e| e.x != INVALID_COORD),
        "a 190-degree lens sees the whole hemisphere"
    );
    let idx = Table::parse(EPE_INDEX).unwrap();
    assert_eq!(epe::index_from_table(&idx).unwrap().len(), 16);
    let t = Table::parse(EPE).unwrap();
    assert_eq!(epe::tensor_from_table(&t, 16, 8).unwrap().len(), 128);
    assert_eq!(
        t.header().calibration,
        0,
        "EPE tables do not depend on the lens"
    );
}

#[test]
fn committed_tables_equal_a_fresh_build() {
    let (calib, meta) = inputs();
    let spec = meta.equirect_spec();
    let remap = RemapTable::build(&calib, &spec)
        .unwrap()
        .to_table_bytes(&spec, calib.fingerprint(), meta.input_id)
        .unwrap();
    assert!(
        remap == REMAP,
        "remap.f2mt differs from a fresh build: regenerate it with `f2m tables`"
    );
    let index = EpeIndex::build(&meta.epe_spec()).unwrap();
    assert!(index.to_table_bytes(meta.input_id).unwrap() == EPE_INDEX);
    let tensor = index.gather(&meta.epe_table, 8).unwrap();
    assert!(epe::tensor_table_bytes(&meta.epe_spec(), &tensor, 8, meta.input_id).unwrap() == EPE);
}

#[test]
fn mapped_tables_refuse_another_calibration() {
    let root = f2m_tests::workspace_root();
    let mapped = TableFile::open(root.join("tests/fixtures/tables_tiny/remap.f2mt")).unwrap();
    let t = mapped.table();
    assert_eq!(t.payload().as_ptr() as usize % 64, 0);
    assert!(RemapTable::from_table(&t).is_ok());
    let other = file::load(root.join("calib/kannala_brandt_example.toml")).unwrap();
    let e = t.expect_calibration(other.fingerprint()).unwrap_err();
    assert!(
        matches!(
            e,
            TableError::Mismatch {
                field: "calibration",
                ..
            }
        ),
        "{e}"
    );
    assert!(e.to_string().contains("calibration"));
    // A damaged file is an error naming it.
    let dir = std::env::temp_dir().join(format!("f2m-tables-{}", std::process::id()));
    std::fs::create_dir_all(&dir).unwrap();
    let bad = dir.join("remap.f2mt");
    let mut bytes = REMAP.to_vec();
    bytes[200] ^= 0x10;
    std::fs::write(&bad, &bytes).unwrap();
    let e = TableFile::open(&bad).err().unwrap().to_string();
    assert!(e.contains("remap.f2mt") && e.contains("checksum"), "{e}");
    std::fs::write(&bad, &bytes[..1000]).unwrap();
    let e = TableFile::open(&bad).err().unwrap().to_string();
    assert!(e.contains("truncated"), "{e}");
}
