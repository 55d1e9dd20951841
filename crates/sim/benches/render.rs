#![allow(missing_docs, clippy::expect_used)] // criterion_group! generates undocumented items

//! One 640×480 RGB-D frame of the default scene from each camera, and the loop's refinement
//! stage (`vservo_vision::segment::segment_box`) on it: the most visible object's box, from a
//! prior 3 px loose on every edge.

use criterion::{Criterion, criterion_group, criterion_main};
use vservo_sim::{CameraId, World};
use vservo_vision::render::Frame;

fn render(c: &mut Criterion) {
    let mut world = World::default_world(None).expect("default scene");
    for cam in [CameraId::Hand, CameraId::Side] {
        let mut frame = Frame::new(&world.intrinsics(cam).expect("camera"));
        c.bench_function(&format!("render_default_{cam:?}").to_lowercase(), |b| {
            b.iter(|| world.render(cam, &mut frame).expect("render"))
        });
    }
}

fn segment(c: &mut Criterion) {
    use vservo_vision::segment::{SegmentConfig, segment_box};
    let mut world = World::default_world(None).expect("default scene");
    for cam in [CameraId::Hand, CameraId::Side] {
        let mut frame = Frame::new(&world.intrinsics(cam).expect("camera"));
        world.render(cam, &mut frame).expect("render");
        let truth = world.truth(cam, &frame).expect("truth");
        let Some(b) = truth
            .iter()
            .filter(|t| t.bbox.is_some())
            .max_by_key(|t| t.pixels)
            .and_then(|t| t.bbox)
        else {
            continue;
        };
        let prior = [
            b[0] as f64 - 3.0,
            b[1] as f64 - 3.0,
            b[2] as f64 + 4.0,
            b[3] as f64 + 4.0,
        ];
        let cfg = SegmentConfig::default();
        c.bench_function(&format!("segment_default_{cam:?}").to_lowercase(), |bch| {
            bch.iter(|| segment_box(&frame.depth, frame.width, frame.height, &prior, &cfg))
        });
    }
}

criterion_group! {
    name = benches;
    config = Criterion::default().sample_size(30);
    targets = render, segment
}
criterion_main!(benches);
