//! The per-pose avatar path allocates nothing in steady state: the One Euro filter on
//! joints and rotations, the Unity-frame conversion, the VMC and VRChat OSC encoders and
//! the UDP sends (counted with a global allocator, 1000 poses each, after a warm-up).

use std::net::UdpSocket;

use f2m_runtime::filter::{FilterParams, PoseFilter};
use f2m_runtime::link::osc::{OscLink, OscOptions, OscProtocol};
use f2m_runtime::link::LinkPose;
use glam::{EulerRot, Quat};

#[global_allocator]
static GLOBAL: f2m_tests::alloc::Counting = f2m_tests::alloc::Counting;

fn pose(i: u64) -> LinkPose {
    let t = i as f32 * 0.033;
    LinkPose {
        ts_capture_ns: i * 33_333_333,
        confidence: 0.5,
        joints_in_head_m: core::array::from_fn(|j| [0.1 * (t + j as f32).sin(), -0.5, 0.3]),
        rotations: Some(core::array::from_fn(|j| {
            Quat::from_euler(EulerRot::XYZ, 0.3 * (t + j as f32).sin(), 0.2 * t.cos(), 0.1).to_array()
        })),
        betas: None,
        root_relative: false,
        in_view_mask: Some(0x00ff_ffff),
    }
}

// One test in this binary, so no other test thread allocates while counting.
#[test]
fn filter_and_osc_links_allocate_nothing_per_pose() {
    let rx = UdpSocket::bind("127.0.0.1:0").unwrap();
    rx.set_nonblocking(true).unwrap();
    let addr = rx.local_addr().unwrap().to_string();
    let mut buf = [0u8; 4096];
    for protocol in [OscProtocol::Vmc, OscProtocol::VrChat] {
        let mut link = OscLink::connect(protocol, &addr, OscOptions::default()).unwrap();
        let mut filter = PoseFilter::new(FilterParams::DEFAULT).unwrap();
        let mut poses: Vec<LinkPose> = (0..1010).map(pose).collect();
        // Warm-up: the first encode sizes nothing (the buffer is reserved at start), but
        // the socket's first send may set things up in the kernel.
        for p in poses.iter_mut().take(10) {
            filter.apply_link_pose(p);
            link.send_pose(p, 0.0).unwrap();
        }
        let before = f2m_tests::alloc::this_thread();
        let mut received = 0u64;
        for (i, p) in poses.iter_mut().enumerate().skip(10) {
            filter.apply_link_pose(p);
            let _ = link.send_pose(p, i as f32 * 0.033);
            if i % 50 == 0 {
                let _ = link.send_status(i % 100 == 0, 0.0);
            }
            while let Ok(n) = rx.recv(&mut buf) {
                received += n as u64;
            }
        }
        let n = f2m_tests::alloc::this_thread() - before;
        assert_eq!(n, 0, "{protocol:?}: {n} allocations in 1000 poses");
        assert!(received > 0);
        println!("{protocol:?}: 0 allocations in 1000 poses, {} datagrams sent", link.stats().datagrams_sent);
    }
}
