//! The backbone's batch-norm with batch statistics against PyTorch's `BatchNorm2d` in training
//! mode (`fixtures/batch_norm_torch.json`, made by `tools/detect/batch_norm_fixture.py`): two
//! steps, with momentum 0.1 and with the cumulative average (`momentum=None`, what the
//! precise-batch-norm pass sets as `1/(i + 1)`), comparing the outputs (normalised by the
//! biased batch variance) and the running statistics (PyTorch keeps the unbiased variance).
#![allow(clippy::unwrap_used, clippy::expect_used)]

use burn::tensor::{Device, Tensor, TensorData};
use serde_json::Value;
use vservo_detect::model::backbone::FrozenBatchNorm;

fn flat(v: &Value, out: &mut Vec<f32>) {
    match v {
        Value::Array(a) => a.iter().for_each(|u| flat(u, out)),
        v => out.push(v.as_f64().unwrap() as f32),
    }
}

fn values(v: &Value) -> Vec<f32> {
    let mut out = Vec::new();
    flat(v, &mut out);
    out
}

fn close(got: &[f32], want: &[f32], what: &str) {
    assert_eq!(got.len(), want.len(), "{what}: length");
    for (i, (g, w)) in got.iter().zip(want).enumerate() {
        assert!(
            (g - w).abs() <= 1e-5 * (1.0 + w.abs()),
            "{what}[{i}]: {g} vs {w} (all: {got:?} vs {want:?})"
        );
    }
}

fn read(t: Tensor<1>) -> Vec<f32> {
    t.into_data().try_to_vec::<f32>().unwrap()
}

#[test]
fn batch_statistics_match_pytorchs_batch_norm() {
    let fx: Value = serde_json::from_str(include_str!("fixtures/batch_norm_torch.json")).unwrap();
    let shape: Vec<usize> = fx["shape"]
        .as_array()
        .unwrap()
        .iter()
        .map(|v| v.as_u64().unwrap() as usize)
        .collect();
    let [b, c, h, w] = [shape[0], shape[1], shape[2], shape[3]];
    // batch statistics are used on an autodiff device only
    let dev = Device::default().autodiff();
    for case in ["momentum_0.1", "momentum_none"] {
        let mut bn = FrozenBatchNorm::new(c, 1.0, &dev);
        bn.batch_statistics = true;
        let steps = fx[case]["steps"].as_array().unwrap();
        let inputs = fx["inputs"].as_array().unwrap();
        assert_eq!(steps.len(), 2);
        for (i, (input, step)) in inputs.iter().zip(steps).enumerate() {
            bn.stats_momentum = fx[case]["momentum"]
                .as_f64()
                .unwrap_or(1.0 / (i as f64 + 1.0));
            let x: Tensor<4> =
                Tensor::from_data(TensorData::new(values(input), [b, c, h, w]), &dev);
            let y = bn.forward(x).into_data().try_to_vec::<f32>().unwrap();
            let what = format!("{case}, step {i}");
            close(&y, &values(&step["output"]), &format!("{what}: output"));
            close(
                &read(bn.running_mean.value_sync()),
                &values(&step["running_mean"]),
                &format!("{what}: running_mean"),
            );
            close(
                &read(bn.running_var.value_sync()),
                &values(&step["running_var"]),
                &format!("{what}: running_var"),
            );
        }
    }
}
