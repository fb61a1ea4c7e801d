//! The UDP sink allocates nothing per frame after its first report: a counting global
//! allocator (per-thread counter, armed only while measuring) sees zero allocations over
//! 1,000 publications of a full report (every object slot filled) to a loopback receiver,
//! and the fan-out in front of it adds none.

mod common;

use common::count_allocations;
use icaps::Category;
use icaps::frame::DepthFrame;
use icaps::geometry::ObjectPose;
use icaps::sink::udp::PoseDatagram;
use icaps::sink::{
    FanOut, MAX_TRACKS, PoseReport, PoseSink, StageTimings, TrackState, TrackedObject, UdpSink,
};
use nalgebra::{UnitQuaternion, Vector3};
use std::net::UdpSocket;
use std::time::Duration;

const FRAMES: u64 = 1_000;

fn full_report() -> PoseReport {
    let mut frame = DepthFrame::new(1, 1);
    frame.set_name(format_args!("scene_1/0042"));
    let mut r = PoseReport::for_frame(&frame);
    for i in 0..MAX_TRACKS as u32 {
        r.objects
            .push(TrackedObject {
                track_id: i,
                category: Category::ALL[i as usize % Category::ALL.len()],
                camera_from_object: ObjectPose::new(
                    UnitQuaternion::from_euler_angles(0.1 * i as f32, 0.2, 0.3),
                    Vector3::new(0.1, -0.05, 0.7),
                    0.2,
                ),
                extents_m: [0.08, 0.16, 0.08],
                confidence: 0.9,
                state: TrackState::Tracking,
                initialised: false,
                starts: 1,
                refined: false,
                latent: heapless::Vec::from_slice(&[0.5; 64]).unwrap(),
                timings: StageTimings::default(),
                skipped_refinement: false,
                keyframe: None,
            })
            .unwrap();
    }
    r
}

#[test]
fn udp_publish_allocates_nothing_after_the_first_frame() {
    let rx = UdpSocket::bind("127.0.0.1:0").unwrap();
    rx.set_read_timeout(Some(Duration::from_secs(5))).unwrap();
    let sink = UdpSink::connect(&rx.local_addr().unwrap().to_string()).unwrap();
    let mut fan = FanOut::new(vec![Box::new(sink)]);
    let mut report = full_report();
    fan.publish(&report).unwrap();
    let mut buf = vec![0u8; 65_536];
    let n = rx.recv(&mut buf).unwrap();
    let first: PoseDatagram = serde_json::from_slice(&buf[..n]).unwrap();
    assert_eq!(first.objects.len(), MAX_TRACKS);
    let allocations = count_allocations(|| {
        for i in 1..=FRAMES {
            report.frame_index = i;
            report.timestamp_s = i as f64 / 30.0;
            fan.publish(&report).unwrap();
            // Drain as we go so the receive buffer never fills (a full one drops, which is
            // allowed but would weaken the check below).
            let n = rx.recv(&mut buf).unwrap();
            assert!(n > 0);
        }
    });
    assert_eq!(allocations, 0, "allocations over {FRAMES} frames");
    let n = {
        fan.publish(&report).unwrap();
        rx.recv(&mut buf).unwrap()
    };
    let last: PoseDatagram = serde_json::from_slice(&buf[..n]).unwrap();
    assert_eq!(last.frame_index, FRAMES);
}
