#![allow(missing_docs, clippy::expect_used)] // criterion_group! generates undocumented items

//! One 640×480 RGB-D frame of the default scene from each camera.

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

criterion_group! {
    name = benches;
    config = Criterion::default().sample_size(30);
    targets = render
}
criterion_main!(benches);
