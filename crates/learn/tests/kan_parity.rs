//! KanLinear against efficient-kan on the same weights: bases, forward, regularisation and
//! grid update.
//!
//! `fixtures/kan_efficient_torch.json` is efficient-kan's own `KANLinear` (Blealtan/efficient-kan
//! at 7b6ce1c, run in PyTorch float64 by `tools/learn/kan_efficient_torch.py`), on two layers it
//! initialised itself: one with its standalone `spline_scaler` and one without. Our grid update
//! deliberately differs in one point (crates/learn/src/kan.rs): efficient-kan refits
//! `spline_weight` to the scaled spline output and keeps `spline_scaler`, which scales each
//! edge's spline a second time; ours sets the scaler to 1 so the function is kept. Without a
//! scaler the two updates are the same and are compared as they are.
//!
//! `fixtures/kan_efficient.json` is the earlier numpy port of efficient-kan
//! (`tools/learn/kan_reference.py`), kept for its larger layer.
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
    let max = got
        .iter()
        .zip(want)
        .map(|(g, w)| (g - w).abs())
        .fold(0.0, f64::max);
    eprintln!("{what}: max |difference| {max:.2e} (tolerance {tol:.0e})");
    for (i, (g, w)) in got.iter().zip(want).enumerate() {
        assert!(
            (g - w).abs() <= tol * (1.0 + w.abs()),
            "{what}[{i}]: {g} vs {w}"
        );
    }
}

const TORCH: &str = include_str!("fixtures/kan_efficient_torch.json");

/// One layer of the torch fixture (`"scaled"` or `"unscaled"`; the latter has no scaler, i.e.
/// a scaler of 1).
fn torch_layer(fx: &Value, name: &str, device: &Device) -> KanLinear {
    let case = &fx[name];
    let d_in = fx["in_features"].as_u64().unwrap() as usize;
    let d_out = fx["out_features"].as_u64().unwrap() as usize;
    let scaler = match &case["spline_scaler"] {
        Value::Null => vec![1.0; d_in * d_out],
        v => f32s(v),
    };
    KanLinear::from_weights(
        [d_in, d_out],
        fx["grid_size"].as_u64().unwrap() as usize,
        fx["spline_order"].as_u64().unwrap() as usize,
        [
            f32s(&case["grid"]),
            f32s(&case["base_weight"]),
            f32s(&case["spline_weight"]),
            scaler,
        ],
        device,
    )
    .unwrap()
}

fn values<const D: usize>(t: Tensor<D>) -> Vec<f64> {
    to_f64(t.into_data()).unwrap()
}

#[test]
fn forward_matches_efficient_kan_in_torch() {
    let fx: Value = serde_json::from_str(TORCH).unwrap();
    let device = Device::default();
    let layer = torch_layer(&fx, "scaled", &device);
    let x = input(&fx, "x", layer.d_input(), &device);
    let case = &fx["scaled"];
    assert_close(
        &values(layer.b_splines(x.clone())),
        &flat(&case["bases"]),
        1e-5,
        "bases",
    );
    assert_close(
        &values(layer.forward(x.clone())),
        &flat(&case["y"]),
        1e-5,
        "forward",
    );
    let reg = values(layer.regularization_loss(1.0, 1.0));
    let want = case["regularization_loss"].as_f64().unwrap();
    assert!(
        (reg[0] - want).abs() < 1e-5 * want.abs(),
        "{} vs {want}",
        reg[0]
    );
    let plain = torch_layer(&fx, "unscaled", &device);
    assert_close(
        &values(plain.forward(x)),
        &flat(&fx["unscaled"]["y"]),
        1e-5,
        "forward without a scaler",
    );
}

#[test]
fn grid_update_matches_efficient_kan_in_torch() {
    let fx: Value = serde_json::from_str(TORCH).unwrap();
    let device = Device::default();
    let margin = fx["margin"].as_f64().unwrap();
    // Without a scaler efficient-kan's update and ours are the same: knots, refitted
    // coefficients and the forward after the update.
    let plain = torch_layer(&fx, "unscaled", &device);
    let x = input(&fx, "update_x", plain.d_input(), &device);
    let case = &fx["unscaled"];
    let up = plain.update_grid(x.clone(), margin).unwrap();
    assert_close(
        &values(up.grid.val()),
        &flat(&case["updated_grid"]),
        1e-5,
        "grid",
    );
    assert_close(
        &values(up.spline_weight.val()),
        &flat(&case["updated_spline_weight"]),
        1e-5,
        "spline_weight",
    );
    assert!(values(up.spline_scaler.val()).iter().all(|&s| s == 1.0));
    assert_close(
        &values(up.forward(x.clone())),
        &flat(&case["y_update_x_after"]),
        1e-5,
        "forward after the update",
    );
    // With a scaler: the same knots; our coefficients (scaler 1) are efficient-kan's
    // `spline_weight`, which it fits to the scaled spline output; efficient-kan keeps its
    // scaler, ours becomes 1, so ours is efficient-kan's layer with its scaler then set to 1.
    let layer = torch_layer(&fx, "scaled", &device);
    let case = &fx["scaled"];
    let before = values(layer.forward(x.clone()));
    let up = layer.update_grid(x.clone(), margin).unwrap();
    assert_close(
        &values(up.grid.val()),
        &flat(&case["updated_grid"]),
        1e-5,
        "grid",
    );
    assert_close(
        &values(up.scaled_spline_weight()),
        &flat(&case["updated_spline_weight"]),
        1e-5,
        "scaled spline_weight",
    );
    let scaler = values(up.spline_scaler.val());
    assert!(scaler.iter().all(|&s| s == 1.0), "spline_scaler {scaler:?}");
    assert_eq!(
        flat(&case["updated_spline_scaler"]),
        flat(&case["spline_scaler"]),
        "efficient-kan keeps its scaler"
    );
    let after = values(up.forward(x));
    assert_close(
        &after,
        &flat(&case["y_update_x_after_scaler_1"]),
        1e-5,
        "forward after the update",
    );
    // ours keeps the function (up to the refit on the new knots); efficient-kan's own
    // forward after its update lost most of each spline (scaled twice, |scaler| < 0.5 here)
    let change = |a: &[f64], b: &[f64]| {
        a.iter()
            .zip(b)
            .map(|(a, b)| (a - b).abs())
            .fold(0.0, f64::max)
    };
    let ours = change(&before, &after);
    let theirs = change(&before, &flat(&case["y_update_x_after"]));
    eprintln!("function change by the update: ours {ours:.2e}, efficient-kan's {theirs:.2e}");
    assert!(
        ours < 5e-3 && theirs > 0.05,
        "function change: ours {ours}, efficient-kan's {theirs}"
    );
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
fn forward_matches_the_numpy_port() {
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
fn grid_update_matches_the_numpy_port_and_keeps_the_function() {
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
