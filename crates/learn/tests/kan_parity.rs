//! KanLinear against efficient-kan (numpy port, `tools/learn/kan_reference.py`) on the same
//! weights: bases, forward, regularisation and grid update.
#![allow(clippy::unwrap_used, clippy::expect_used)]

use burn::tensor::{Device, Tensor, TensorData};
use serde_json::Value;
use vservo_learn::kan::{KanLinear, to_f64};

fn flat(v: &Value) -> Vec<f64> {
    match v {
        Value::Array(a) => a.iter().flat_map(flat).collect(),
        Value::Number(n) => vec![n.as_f64().unwrap()],
        _ => panic!("not numeric"),
    }
}

fn f32s(v: &Value) -> Vec<f32> {
    flat(v).into_iter().map(|x| x as f32).collect()
}

fn assert_close(got: &[f64], want: &[f64], tol: f64, what: &str) {
    assert_eq!(got.len(), want.len(), "{what}: length");
    for (i, (g, w)) in got.iter().zip(want).enumerate() {
        assert!(
            (g - w).abs() <= tol * (1.0 + w.abs()),
            "{what}[{i}]: {g} vs {w}"
        );
    }
}

fn load() -> (Value, KanLinear, Device) {
    let text = include_str!("fixtures/kan_efficient.json");
    let fx: Value = serde_json::from_str(text).unwrap();
    let d_in = fx["in_features"].as_u64().unwrap() as usize;
    let d_out = fx["out_features"].as_u64().unwrap() as usize;
    let device = Device::default();
    let layer = KanLinear::from_weights(
        [d_in, d_out],
        fx["grid_size"].as_u64().unwrap() as usize,
        fx["spline_order"].as_u64().unwrap() as usize,
        [
            f32s(&fx["grid"]),
            f32s(&fx["base_weight"]),
            f32s(&fx["spline_weight"]),
            f32s(&fx["spline_scaler"]),
        ],
        &device,
    )
    .unwrap();
    (fx, layer, device)
}

fn input(fx: &Value, key: &str, d_in: usize, device: &Device) -> Tensor<2> {
    let x = f32s(&fx[key]);
    let b = x.len() / d_in;
    Tensor::<2>::from_data(TensorData::new(x, [b, d_in]), device)
}

#[test]
fn forward_matches_efficient_kan() {
    let (fx, layer, device) = load();
    let x = input(&fx, "x", layer.d_input(), &device);
    let bases = to_f64(layer.b_splines(x.clone()).into_data()).unwrap();
    assert_close(&bases, &flat(&fx["bases"]), 1e-5, "bases");
    let y = to_f64(layer.forward(x).into_data()).unwrap();
    assert_close(&y, &flat(&fx["y"]), 1e-5, "forward");
    let reg = to_f64(layer.regularization_loss(1.0, 1.0).into_data()).unwrap();
    let want = fx["regularization_loss"].as_f64().unwrap();
    assert!(
        (reg[0] - want).abs() < 1e-5 * want.abs(),
        "{} vs {want}",
        reg[0]
    );
}

#[test]
fn grid_update_matches_efficient_kan_and_keeps_the_function() {
    let (fx, layer, device) = load();
    let x = input(&fx, "update_x", layer.d_input(), &device);
    let before = to_f64(layer.forward(x.clone()).into_data()).unwrap();
    let updated = layer.update_grid(x.clone(), 0.01).unwrap();
    let grid = to_f64(updated.grid.val().into_data()).unwrap();
    assert_close(&grid, &flat(&fx["updated_grid"]), 1e-6, "grid");
    // efficient-kan stores the least-squares solution in spline_weight; so do we (and reset
    // the scaler to 1, where efficient-kan keeps it).
    let w = to_f64(updated.spline_weight.val().into_data()).unwrap();
    assert_close(
        &w,
        &flat(&fx["updated_spline_weight"]),
        1e-4,
        "spline_weight",
    );
    let after = to_f64(updated.forward(x).into_data()).unwrap();
    let max = before
        .iter()
        .zip(&after)
        .map(|(a, b)| (a - b).abs())
        .fold(0.0, f64::max);
    assert!(max < 0.05, "grid update changed the function by {max}");
}
