//! What a training step batches: the standardised windows of a split kept on the host
//! ([`HostSet`], residual targets for ridge-residual models), and the batched predictions of a
//! window set in absolute positions.

use burn::tensor::{Device, Tensor, TensorData};

use crate::baselines::Baseline;
use crate::data::{Standardizer, WindowSet};
use crate::error::Result;
use crate::models::Predictor;

/// Standardised tensors of a window set, kept on the host: what a training step batches.
#[derive(Debug, Clone)]
pub struct HostSet {
    /// Inputs `[n, w, d]`, row-major.
    pub x: Vec<f32>,
    /// Targets `[n, h, 3]` (residuals of the base prediction when there is one).
    pub y: Vec<f32>,
    /// Windows.
    pub n: usize,
    /// Window length.
    pub w: usize,
    /// Horizons.
    pub h: usize,
    /// Input features per step.
    pub d: usize,
}

/// The base prediction of every window in standardised target units, `[N, H, 3]` flattened.
fn base_standard(base: &Baseline, ws: &WindowSet, st: &Standardizer, dt: f64) -> Vec<f32> {
    let h = ws.horizon;
    let mut out = Vec::with_capacity(ws.len() * h * 3);
    for i in 0..ws.len() {
        let a = ws.anchor(i);
        for (k, p) in base.predict(ws.history(i), h, dt).into_iter().enumerate() {
            out.extend(st.to_standard(p, k, a).map(|v| v as f32));
        }
    }
    out
}

impl HostSet {
    /// Inputs and targets; with a base, targets are the residual `y − ŷ_base`.
    pub(crate) fn new(ws: &WindowSet, st: &Standardizer, base: Option<&Baseline>, dt: f64) -> Self {
        let mut y = st.targets(ws);
        if let Some(b) = base {
            for (t, z) in y.iter_mut().zip(base_standard(b, ws, st, dt)) {
                *t -= z;
            }
        }
        Self {
            x: st.inputs(ws),
            y,
            n: ws.len(),
            w: ws.window,
            h: ws.horizon,
            d: st.d_input(),
        }
    }

    /// The windows `idx` as `([len, w, d], [len, h, 3])` tensors on `device`.
    pub fn batch(&self, idx: &[usize], device: &Device) -> (Tensor<3>, Tensor<3>) {
        let (fx, fy) = (self.w * self.d, self.h * 3);
        let mut x = Vec::with_capacity(idx.len() * fx);
        let mut y = Vec::with_capacity(idx.len() * fy);
        for &i in idx {
            x.extend_from_slice(&self.x[i * fx..(i + 1) * fx]);
            y.extend_from_slice(&self.y[i * fy..(i + 1) * fy]);
        }
        let b = idx.len();
        (
            Tensor::from_data(TensorData::new(x, [b, self.w, self.d]), device),
            Tensor::from_data(TensorData::new(y, [b, self.h, 3]), device),
        )
    }
}

/// The raw network's absolute positions `[N][H]` (m) for all windows of `ws`, in batches,
/// without a residual base: right for pure models only. Prefer [`TrainedModel::predict`]
/// (one history) or [`TrainedModel::predict_windows`], which add the ridge base of `+ridge`
/// models.
pub fn predict_positions(
    model: &Predictor,
    ws: &WindowSet,
    st: &Standardizer,
    device: &Device,
    batch: usize,
) -> Result<Vec<[f64; 3]>> {
    predict_with_base(model, ws, st, None, 0.0, device, batch)
}

/// Absolute positions `[N][H]` (m) for all windows of `ws`, in batches; `base` (with period
/// `dt`) is added back for residual models.
pub(crate) fn predict_with_base(
    model: &Predictor,
    ws: &WindowSet,
    st: &Standardizer,
    base: Option<&Baseline>,
    dt: f64,
    device: &Device,
    batch: usize,
) -> Result<Vec<[f64; 3]>> {
    let hs = HostSet::new(ws, st, None, dt);
    let zb = base.map(|b| base_standard(b, ws, st, dt));
    let mut out = Vec::with_capacity(ws.len() * ws.horizon);
    let all: Vec<usize> = (0..ws.len()).collect();
    for chunk in all.chunks(batch.max(1)) {
        let (x, _) = hs.batch(chunk, device);
        let z = crate::kan::to_f64(model.forward(x).into_data())?;
        for (j, &i) in chunk.iter().enumerate() {
            let a = ws.anchor(i);
            for k in 0..ws.horizon {
                let o = (j * ws.horizon + k) * 3;
                let g = (i * ws.horizon + k) * 3;
                let add = |c: usize| zb.as_ref().map_or(0.0, |v| f64::from(v[g + c]));
                out.push(st.to_position(
                    [z[o] + add(0), z[o + 1] + add(1), z[o + 2] + add(2)],
                    k,
                    a,
                ));
            }
        }
    }
    Ok(out)
}
