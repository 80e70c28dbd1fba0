//! PA-MPJPE against the 4D-Humans similarity transform (numpy), golden vectors made by
//! `tests/peers/procrustes/make_golden.py`.

use f2m_runtime::metrics::{mpjpe, pa_mpjpe, similarity_transform};
use glam::Vec3;

fn pts(v: &serde_json::Value) -> Vec<Vec3> {
    v.as_array()
        .unwrap()
        .iter()
        .map(|p| {
            let a = p.as_array().unwrap();
            Vec3::new(a[0].as_f64().unwrap() as f32, a[1].as_f64().unwrap() as f32, a[2].as_f64().unwrap() as f32)
        })
        .collect()
}

#[test]
fn procrustes_matches_4d_humans_formula() {
    let text = std::fs::read_to_string(f2m_tests::golden("procrustes.json")).unwrap();
    let doc: serde_json::Value = serde_json::from_str(&text).unwrap();
    let cases = doc["cases"].as_array().unwrap();
    assert!(cases.len() >= 50);
    let mut worst_pt = 0.0f64;
    let mut worst_metric = 0.0f64;
    for c in cases {
        let pred = pts(&c["pred"]);
        let gt = pts(&c["gt"]);
        let aligned = pts(&c["aligned"]);
        let t = similarity_transform(&pred, &gt);
        for (p, a) in pred.iter().zip(&aligned) {
            let d = (t.apply(p.as_dvec3()) - a.as_dvec3()).length();
            worst_pt = worst_pt.max(d);
        }
        worst_metric = worst_metric.max((pa_mpjpe(&pred, &gt) - c["pa_mpjpe"].as_f64().unwrap()).abs());
        worst_metric = worst_metric.max((mpjpe(&pred, &gt) - c["mpjpe"].as_f64().unwrap()).abs());
        assert!((t.scale - c["scale"].as_f64().unwrap()).abs() < 1e-6, "scale");
    }
    // Aligned points are compared against f64 results computed from the same f32 inputs.
    assert!(worst_pt < 1e-6, "largest aligned-point difference {worst_pt}");
    assert!(worst_metric < 1e-6, "largest metric difference {worst_metric}");
}
