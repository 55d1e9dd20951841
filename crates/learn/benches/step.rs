#![allow(missing_docs, clippy::unwrap_used, clippy::expect_used)]
//! Step time of BiLSTM-KAN / BiLSTM-MLP (batch 256, W = 10, hidden 64): one training step
//! (forward + MSE + backward + AdamW update) and single-window (batch 1) inference.
//!
//! The LSTM, TCN and transformer encoders' training step with the MLP head (`encoder_step`).
//! Each training step also as two data-parallel replicas (`NAME/2-replicas`, two
//! single-threaded pools whatever `RAYON_NUM_THREADS` says: compare it with the 2-thread row).
//!
//! Also all eight models' single-window inference, tensor path against `vservo_learn::host`.
//!
//! `RAYON_NUM_THREADS=1 cargo bench -p vservo-learn --bench step` (flex's matmuls use the
//! rayon pool, so this sets the thread count); compare with `tools/learn/torch_bench.sh`.

use std::hint::black_box;
use std::time::Duration;

use burn::nn::BiLstmConfig;
use burn::optim::{AdamWConfig, GradientsParams};
use burn::tensor::{Device, Distribution, Tensor};
use criterion::{Criterion, criterion_group, criterion_main};
use vservo_learn::fused;
use vservo_learn::host::HostPredictor;
use vservo_learn::models::{EncoderKind, HeadKind, ModelConfig};
use vservo_learn::train::{HostSet, TrainConfig, replica_pools, step_grads};

/// mimalloc, not glibc's malloc: glibc returns the training step's multi-MB tensors to the
/// kernel and faults them in again every step (workspace `Cargo.toml`).
#[global_allocator]
static ALLOCATOR: mimalloc::MiMalloc = mimalloc::MiMalloc;

const BATCH: usize = 256;
const WINDOW: usize = 10;
const HIDDEN: usize = 64;

fn config(head: HeadKind) -> ModelConfig {
    ModelConfig::new(EncoderKind::BiLstm, head)
        .with_window(WINDOW)
        .with_hidden(HIDDEN)
}

/// One training step (forward + MSE + backward + AdamW update) of `cfg` on random data.
fn bench_step(
    group: &mut criterion::BenchmarkGroup<'_, criterion::measurement::WallTime>,
    cfg: &ModelConfig,
) {
    let device = Device::default().autodiff();
    let model = cfg.init(&device).unwrap();
    eprintln!(
        "{}: {} trainable params (head {})",
        cfg.name(),
        model.trainable_params(),
        model.head_params()
    );
    let mut opt = AdamWConfig::new().with_weight_decay(1e-4).init();
    let x = Tensor::<3>::random([BATCH, WINDOW, 6], Distribution::Normal(0.0, 1.0), &device);
    let y = Tensor::<3>::random([BATCH, 10, 3], Distribution::Normal(0.0, 1.0), &device);
    let mut slot = Some(model);
    group.bench_function(cfg.name(), |b| {
        b.iter(|| {
            let m = slot.take().unwrap();
            let loss = (m.forward(x.clone()) - y.clone()).powi_scalar(2).mean();
            let grads = GradientsParams::from_grads(loss.backward(), &m);
            let m = opt.step(1e-3, m, grads);
            let l: f32 = loss.into_scalar();
            slot = Some(m);
            black_box(l)
        });
    });
}

fn train_step(c: &mut Criterion) {
    let mut group = c.benchmark_group("train_step_b256_w10_h64");
    group
        .sample_size(10)
        .warm_up_time(Duration::from_secs(2))
        .measurement_time(Duration::from_secs(8));
    for head in HeadKind::ALL {
        bench_step(&mut group, &config(head));
        bench_replicas(&mut group, &config(head), 2);
    }
    group.finish();
}

/// One training step as `vservo_learn::train` runs it with `replicas` data-parallel replicas
/// (`TrainConfig::replicas`): the batch split over single-threaded pools, whatever
/// `RAYON_NUM_THREADS` says.
fn bench_replicas(
    group: &mut criterion::BenchmarkGroup<'_, criterion::measurement::WallTime>,
    cfg: &ModelConfig,
    replicas: usize,
) {
    let device = Device::default().autodiff();
    let model = cfg.init(&device).unwrap();
    let mut opt = AdamWConfig::new().with_weight_decay(1e-4).init();
    let (w, h, d) = (cfg.window, cfg.horizon, cfg.d_input);
    let set = HostSet {
        x: (0..BATCH * w * d)
            .map(|i| ((i * 7919) % 97) as f32 / 48.0 - 1.0)
            .collect(),
        y: (0..BATCH * h * 3)
            .map(|i| ((i * 104_729) % 89) as f32 / 44.0 - 1.0)
            .collect(),
        n: BATCH,
        w,
        h,
        d,
    };
    let idx: Vec<usize> = (0..BATCH).collect();
    let tcfg = TrainConfig::default();
    let pools = replica_pools(replicas).unwrap();
    let mut slot = Some(model);
    group.bench_function(format!("{}/{replicas}-replicas", cfg.name()), |b| {
        b.iter(|| {
            let m = slot.take().unwrap();
            let (l, grads) = step_grads(&m, &set, &idx, &tcfg, &pools, &device);
            slot = Some(opt.step(1e-3, m, grads));
            black_box(l)
        });
    });
}

/// The other encoders' training step (MLP head), the same batch: what the full bench pays.
fn encoder_step(c: &mut Criterion) {
    let mut group = c.benchmark_group("encoder_step_b256_w10_h64");
    group
        .sample_size(10)
        .warm_up_time(Duration::from_secs(2))
        .measurement_time(Duration::from_secs(8));
    for enc in [
        EncoderKind::Lstm,
        EncoderKind::Tcn,
        EncoderKind::Transformer,
    ] {
        let cfg = ModelConfig::new(enc, HeadKind::Mlp)
            .with_window(WINDOW)
            .with_hidden(HIDDEN);
        bench_step(&mut group, &cfg);
        bench_replicas(&mut group, &cfg, 2);
    }
    group.finish();
}

fn inference(c: &mut Criterion) {
    let device = Device::default();
    let mut group = c.benchmark_group("infer_b1_w10_h64");
    group
        .sample_size(10)
        .warm_up_time(Duration::from_secs(1))
        .measurement_time(Duration::from_secs(3));
    for head in HeadKind::ALL {
        let cfg = config(head);
        let model = cfg.init(&device).unwrap();
        let x = Tensor::<3>::random([1, WINDOW, 6], Distribution::Normal(0.0, 1.0), &device);
        group.bench_function(cfg.name(), |b| {
            b.iter(|| black_box(model.forward(x.clone()).into_data()));
        });
    }
    group.finish();
}

/// burn's `nn::BiLstm` against the fused pass on the same parameters (`vservo_learn::fused`):
/// forward + backward at batch 256, and forward alone on one window.
fn fused_encoder(c: &mut Criterion) {
    let mut group = c.benchmark_group("bilstm_encoder_w10_h64");
    group
        .sample_size(10)
        .warm_up_time(Duration::from_secs(1))
        .measurement_time(Duration::from_secs(4));
    for (dev, batch, what) in [
        (Device::default().autodiff(), BATCH, "train_b256"),
        (Device::default(), 1, "infer_b1"),
    ] {
        let l = BiLstmConfig::new(6, HIDDEN, true).init(&dev);
        let x = Tensor::<3>::random([batch, WINDOW, 6], Distribution::Normal(0.0, 1.0), &dev);
        let train = batch > 1;
        let run = |h: Tensor<2>| {
            if train {
                let g = h.powi_scalar(2).sum().backward();
                black_box(l.forward.input_gate.input_transform.weight.grad(&g));
            } else {
                black_box(h.into_data());
            }
        };
        group.bench_function(format!("{what}/burn_nn"), |b| {
            b.iter(|| {
                let hid = l.forward(x.clone(), None).1.hidden;
                run(hid.swap_dims(0, 1).reshape([batch, 2 * HIDDEN]));
            });
        });
        group.bench_function(format!("{what}/fused"), |b| {
            b.iter(|| {
                run(fused::final_hidden(
                    &[&l.forward, &l.reverse],
                    &[false, true],
                    x.clone(),
                ));
            });
        });
    }
    group.finish();
}

/// Single-window inference of all eight models (default sizes, W = 10): the tensor path
/// (`Predictor::forward` + readback) against the plain-f32 evaluator on the same parameters
/// (`vservo_learn::host`).
fn host_inference(c: &mut Criterion) {
    let device = Device::default();
    let mut group = c.benchmark_group("infer_b1_w10_all");
    group
        .sample_size(10)
        .warm_up_time(Duration::from_secs(1))
        .measurement_time(Duration::from_secs(2));
    for cfg in ModelConfig::all() {
        let model = cfg.init(&device).unwrap();
        let host = HostPredictor::new(&model, cfg.window, cfg.d_input).unwrap();
        let x = Tensor::<3>::random([1, WINDOW, 6], Distribution::Normal(0.0, 1.0), &device);
        let xs: Vec<f32> = x.clone().into_data().try_to_vec().unwrap();
        group.bench_function(format!("{}/burn", cfg.name()), |b| {
            b.iter(|| black_box(model.forward(x.clone()).into_data()));
        });
        group.bench_function(format!("{}/host", cfg.name()), |b| {
            b.iter(|| black_box(host.forward(black_box(&xs)).unwrap()));
        });
    }
    group.finish();
}

criterion_group!(
    benches,
    train_step,
    encoder_step,
    inference,
    fused_encoder,
    host_inference
);
criterion_main!(benches);
