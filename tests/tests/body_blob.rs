//! The joint decoder blob linked into fish2meshd (`models/body/open_body.f2mj`) is the one
//! derived from the shipped body model, byte for byte: regenerate it with
//! `f2m smpl blob --body models/body/open_body.npz --out models/body/open_body.f2mj`
//! whenever the body model changes.

use f2m_runtime::smpl::{BodyModel, JointDecoder};

#[test]
fn committed_blob_matches_the_body_model() {
    let body = BodyModel::load(&f2m_tests::models("body/open_body.npz")).unwrap();
    let decoder = JointDecoder::from_body(&body);
    let mut bytes = [0u8; JointDecoder::BLOB_LEN];
    let n = decoder.to_blob(&mut bytes).unwrap();
    let committed = std::fs::read(f2m_tests::models("body/open_body.f2mj")).unwrap();
    assert_eq!(&committed[..], &bytes[..n], "models/body/open_body.f2mj is stale: regenerate it (see this file)");
    let back = JointDecoder::from_blob(&committed).unwrap();
    assert_eq!(back.rest_joints_m(), decoder.rest_joints_m());
    assert_eq!(back.joint_shape_dirs_m(), decoder.joint_shape_dirs_m());
    assert_eq!(back.parents(), decoder.parents());
}
