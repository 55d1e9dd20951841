//! Single-image DETR inference on the CPU backend: the servo detector's shape at 320×240
//! (random weights; speed does not depend on them) and DETR-R50 at 640×480 and 800×1066.
//! Thread count: `RAYON_NUM_THREADS` (1 or 2 on this machine).
//! `cargo bench -p vservo-detect --bench detr`
#![allow(clippy::unwrap_used, clippy::expect_used, missing_docs)]

use burn::tensor::{Tensor, TensorData};
use criterion::{Criterion, criterion_group, criterion_main};
use vservo_detect::DetrConfig;
use vservo_detect::train::TrainConfig;

/// mimalloc, as the `vservo` binary uses (workspace `Cargo.toml`).
#[global_allocator]
static ALLOCATOR: mimalloc::MiMalloc = mimalloc::MiMalloc;

fn bench(c: &mut Criterion) {
    let device = vservo_detect::default_device();
    let servo = TrainConfig::default();
    let classes: Vec<String> = ["bottle", "box", "chair", "pottedplant", "tvmonitor"]
        .iter()
        .map(|s| (*s).to_owned())
        .collect();
    let cases: Vec<(&str, DetrConfig, usize, usize)> = vec![
        (
            "servo-r18n-320x240",
            servo.detr_config_for(&classes),
            240,
            320,
        ),
        ("detr-r50-640x480", DetrConfig::detr_resnet50(), 480, 640),
        ("detr-r50-800x1066", DetrConfig::detr_resnet50(), 800, 1066),
    ];
    let mut g = c.benchmark_group("detr_inference");
    g.sample_size(10);
    for (name, cfg, h, w) in cases {
        let model = cfg.init(&device).unwrap();
        let px = vec![0.1f32; 3 * h * w];
        g.bench_function(name, |b| {
            b.iter(|| {
                let x: Tensor<4> =
                    Tensor::from_data(TensorData::new(px.clone(), [1, 3, h, w]), &device);
                let out = model.forward(x, None, false).unwrap();
                out.last.logits.into_data()
            });
        });
    }
    g.finish();
}

criterion_group!(benches, bench);
criterion_main!(benches);
