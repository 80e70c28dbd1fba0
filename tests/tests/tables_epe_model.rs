//! Model metadata and the EPE tables: the Rust EPE index equals the training code's
//! (`models/fish2mesh/epe.py`, committed golden indices) bit for bit, the learned table is
//! gathered per token, and the tables are bound to the model they were made for.

use f2m_runtime::epe::{self, EpeIndex, EpeSpec};
use f2m_runtime::model::meta::{EpeKind, ModelMeta};
use f2m_runtime::remap::EquirectSpec;
use f2m_runtime::table::{Fnv1a64, Table, TableError, TableKind};

fn fixture(name: &str) -> std::path::PathBuf {
    f2m_tests::workspace_root()
        .join("tests")
        .join("fixtures")
        .join(name)
}

/// A `.npy` of little-endian u32 (format 1.0 or 2.0), as numpy writes it.
fn npy_u32(path: &std::path::Path) -> Vec<u32> {
    let b = std::fs::read(path).unwrap_or_else(|e| panic!("{}: {e}", path.display()));
    assert_eq!(&b[..6], b"\x93NUMPY");
    let (hlen, start) = if b[6] == 1 {
        (u16::from_le_bytes([b[8], b[9]]) as usize, 10)
    } else {
        (u32::from_le_bytes([b[8], b[9], b[10], b[11]]) as usize, 12)
    };
    let header = std::str::from_utf8(&b[start..start + hlen]).unwrap();
    assert!(
        header.contains("'<u4'") && header.contains("False"),
        "{header}"
    );
    b[start + hlen..]
        .chunks_exact(4)
        .map(|c| u32::from_le_bytes([c[0], c[1], c[2], c[3]]))
        .collect()
}

#[test]
fn index_matches_the_training_code_bit_for_bit() {
    for (variant, size, patch) in [("edge", 128, 4), ("paper", 224, 2)] {
        let golden = npy_u32(&f2m_tests::models(&format!(
            "fish2mesh/golden/epe_index_{variant}.npy"
        )));
        let spec = EpeSpec {
            equirect: EquirectSpec {
                width_px: size,
                height_px: size,
                fov_h_deg: 180.0,
                fov_v_deg: 180.0,
                view: f2m_runtime::remap::View::AXIS,
            },
            patch_px: patch,
            bins: 16,
        };
        let ours = EpeIndex::build(&spec).unwrap();
        assert_eq!(ours.index.len(), golden.len(), "{variant}");
        let differ = ours
            .index
            .iter()
            .zip(&golden)
            .filter(|(a, b)| u32::from(**a) != **b)
            .count();
        assert_eq!(
            differ, 0,
            "{variant}: {differ} tokens differ from models/fish2mesh/epe.py"
        );
    }
}

#[test]
fn tiny_sphere_model_meta_and_tables() {
    let m = ModelMeta::from_onnx(fixture("tiny_sphere.onnx")).unwrap();
    assert_eq!(
        (m.input_h, m.input_w, m.patch, m.fov_h_deg, m.fov_v_deg),
        (32, 32, 8, 180.0, 180.0)
    );
    assert_eq!((m.epe, m.epe_bins, m.epe_dim), (EpeKind::Sphere, 4, 8));
    assert_eq!(
        m.inputs.iter().map(|i| i.name.as_str()).collect::<Vec<_>>(),
        ["image", "epe"]
    );
    assert_eq!(m.outputs[0].shape, vec![Some(1), Some(157)]);
    // The table as tests/fixtures/make_tiny_onnx.py writes it.
    for (k, &x) in m.epe_table.iter().enumerate() {
        let want = ((0.37 * k as f64).sin() * 0.5 + 0.01 * k as f64) as f32;
        assert!(
            (x - want).abs() <= 1e-6,
            "table[{k}] = {x}, expected {want}"
        );
    }
    // The model id as docs/tables.md defines it.
    let mut h = Fnv1a64::new();
    h.bytes(b"f2m.model.v1");
    for (k, v) in [
        ("fish2mesh.format", "1"),
        ("fish2mesh.variant", "tiny-sphere"),
        ("fish2mesh.input_hw", "32,32"),
        ("fish2mesh.patch", "8"),
        ("fish2mesh.fov_deg", "180,180"),
        ("fish2mesh.epe", "sphere"),
        ("fish2mesh.epe_bins", "4"),
        ("fish2mesh.epe_dim", "8"),
    ] {
        h.bytes(k.as_bytes());
        h.bytes(&[0]);
        h.bytes(v.as_bytes());
        h.bytes(&[0]);
    }
    h.u64(64);
    h.u64(8);
    for x in &m.epe_table {
        h.bytes(&x.to_le_bytes());
    }
    assert_eq!(m.input_id, h.finish());

    let index = EpeIndex::build(&m.epe_spec()).unwrap();
    let tensor = index.gather(&m.epe_table, 8).unwrap();
    assert_eq!(tensor.len(), 16 * 8);
    for (t, &i) in index.index.iter().enumerate() {
        assert_eq!(
            &tensor[t * 8..t * 8 + 8],
            &m.epe_table[usize::from(i) * 8..usize::from(i) * 8 + 8]
        );
    }
    let bytes = epe::tensor_table_bytes(&m.epe_spec(), &tensor, 8, m.input_id).unwrap();
    let table = Table::parse(&bytes).unwrap();
    assert_eq!(epe::tensor_from_table(&table, 16, 8).unwrap(), &tensor[..]);
    table.expect_model(m.input_id).unwrap();
    let other = ModelMeta::from_onnx(fixture("tiny_learned2d.onnx")).unwrap();
    assert_eq!(
        table.expect_model(other.input_id),
        Err(TableError::Mismatch {
            field: "model",
            expected: other.input_id,
            found: m.input_id
        })
    );
    let ibytes = index.to_table_bytes(m.input_id).unwrap();
    let it = Table::parse(&ibytes).unwrap();
    assert_eq!(it.kind(), TableKind::EPE_INDEX);
    assert_eq!(epe::index_from_table(&it).unwrap(), &index.index[..]);
    assert_eq!(it.header().params[..4], [4, 8, 4, 4]);
    assert!(matches!(
        epe::index_from_table(&table),
        Err(epe::EpeError::Table(TableError::WrongKind { .. }))
    ));
}

#[test]
fn learned2d_model_reads_float_data() {
    let m = ModelMeta::from_onnx(fixture("tiny_learned2d.onnx")).unwrap();
    assert_eq!(m.epe, EpeKind::Learned2d);
    assert_eq!(m.epe_table_dims, vec![16, 8]);
    assert!((m.epe_table[9] - ((0.37f64 * 9.0).sin() * 0.5 + 0.09) as f32).abs() < 1e-6);
}

#[test]
fn shipped_edge_fixture_gathers_its_table() {
    let path = fixture("random_edge.onnx");
    if !path.exists() {
        eprintln!("skipping: {} not present", path.display());
        return;
    }
    let m = ModelMeta::from_onnx(&path).unwrap();
    assert_eq!(m.epe_table_dims, vec![16 * 16 * 16, m.epe_dim as usize]);
    let index = EpeIndex::build(&m.epe_spec()).unwrap();
    assert_eq!(index.index.len(), m.tokens());
    let tensor = index.gather(&m.epe_table, m.epe_dim as usize).unwrap();
    assert_eq!(tensor.len(), m.tokens() * m.epe_dim as usize);
}
