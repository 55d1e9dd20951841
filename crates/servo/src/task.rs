//! The visual servoing task: stacked features and the control law (ViSP's `vpServo`, without its
//! hidden state).
//!
//! With the stacked features `s`, desired `s*`, error `e = s − s*` and interaction matrix `L̂`:
//!
//! `J = L̂ · c_J`   (`c_J = c_V_e · e_J_e`, the robot Jacobian in the camera frame; identity for a
//! free-flying camera, then the command is the camera twist `v_c`)
//!
//! `e₁ = J⁺ e`,  `v = −λ(e₁) e₁ − J⁺ ∂e/∂t`
//!
//! and, with Mansard's continuous start (Mansard & Chaumette, *Task sequencing for high-level
//! sensor-based control*, IEEE TRO 2007; ViSP's `computeControlLaw(t)`),
//! `v = −λ(e₁) e₁ + λ(e₁) e₁(0) e^(−μ t)`, so that `v(0) = 0`.
//!
//! `L̂` is, in ViSP's names: `Current` `L(s)`; `Desired` `L(s*)` (computed once, the default);
//! `Mean` `½(L(s) + L(s*))` (Malis 2004). `J⁺` is the SVD pseudo-inverse keeping
//! `σ_k > σ_0 · threshold` (ViSP's default 1e-6), or damped least squares
//! `Jᵀ(JJᵀ + μ²I)⁻¹`. The gain `λ` ([`Gain`]) is evaluated at `‖e₁‖∞`. The feed-forward term
//! compensates a moving target when the caller supplies `∂e/∂t` (feature units per second).
//! Rows of `J` beyond its rank are reported (`rank`, singular values), never hidden: a task with
//! too few features (one point: rank 2) yields the least-norm command, and its null space
//! ([`Workspace::null_space_projector`]) is free for a secondary task.
//!
//! The law is a function of its inputs: [`Task::compute`] takes the current features and a
//! [`LawInput`], writes scratch data into a [`Workspace`] and returns a [`LawOutput`].

use crate::error::{Error, Result};
use crate::features::Feature;
use crate::gain::Gain;
use crate::linalg::{Regularization, Svd6, jacobi_svd, jacobi_svd_warm, pseudo_inverse};
use nalgebra::{DMatrix, DVector, Matrix6, Vector6};
use serde::{Deserialize, Serialize};
use vservo_robot::math::check_finite;
use vservo_robot::math::{Jacobian, Twist};

/// Which interaction matrix the law inverts (ViSP's `vpServoIteractionMatrixType`).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, Hash, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum InteractionKind {
    /// `L(s)`, from the current features.
    Current,
    /// `L(s*)`, from the desired features, computed once (ViSP's default).
    #[default]
    Desired,
    /// `½(L(s) + L(s*))`.
    Mean,
}

/// How `J⁺` is computed.
#[derive(Debug, Clone, Copy, PartialEq, Default, Serialize, Deserialize)]
#[serde(tag = "kind", rename_all = "snake_case", deny_unknown_fields)]
pub enum Inversion {
    /// SVD pseudo-inverse keeping `σ_k > σ_0 · threshold` (ViSP's `PSEUDO_INVERSE`).
    #[default]
    PseudoInverse,
    /// Damped least squares `Jᵀ(JJᵀ + μ²I)⁻¹`.
    DampedLeastSquares {
        /// The damping `μ > 0` (units of `J`'s entries).
        damping: f64,
    },
}

/// Configuration of the law.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct LawConfig {
    /// Interaction matrix used. Default [`InteractionKind::Desired`].
    pub interaction: InteractionKind,
    /// Gain λ (1/s). Default constant 0.5.
    pub gain: Gain,
    /// Inversion. Default SVD pseudo-inverse.
    pub inversion: Inversion,
    /// Relative singular value threshold for the rank (and the truncated inverse), in (0, 1).
    /// Default 1e-6 (ViSP's).
    pub threshold: f64,
    /// `μ` (1/s) of the continuous start, `> 0`; `None` (default) for the classic law.
    pub continuous_mu: Option<f64>,
    /// Start each SVD from the previous step's right singular vectors (kept in the
    /// [`Workspace`]): in a loop `J` changes little per step, so fewer Jacobi sweeps converge
    /// (`crate::linalg::jacobi_svd_warm`); the result is the same decomposition to rounding.
    /// Default true.
    pub warm_start: bool,
}

impl Default for LawConfig {
    fn default() -> Self {
        Self {
            interaction: InteractionKind::Desired,
            gain: Gain::default(),
            inversion: Inversion::PseudoInverse,
            threshold: 1e-6,
            continuous_mu: None,
            warm_start: true,
        }
    }
}

impl LawConfig {
    /// How the law inverts `J`.
    fn regularization(&self) -> Regularization {
        match self.inversion {
            Inversion::PseudoInverse => Regularization::Truncated {
                threshold: self.threshold,
            },
            Inversion::DampedLeastSquares { damping } => Regularization::Damped { damping },
        }
    }
    /// Checks every parameter's range.
    pub fn validate(&self) -> Result<()> {
        self.gain.validate()?;
        if !(self.threshold > 0.0 && self.threshold < 1.0) {
            return Err(Error::InvalidParameter {
                name: "threshold",
                value: self.threshold,
                reason: "the relative singular value threshold must lie in (0, 1)",
            });
        }
        if let Inversion::DampedLeastSquares { damping } = self.inversion {
            crate::error::check_positive("inversion.damping", damping)?;
        }
        if let Some(mu) = self.continuous_mu {
            crate::error::check_positive("continuous_mu", mu)?;
        }
        Ok(())
    }
}

/// The per-call inputs of the law besides the features.
#[derive(Debug, Clone, Copy, Default)]
pub struct LawInput<'a> {
    /// Time since the task started (s), used by the continuous start. Default 0.
    pub t: f64,
    /// `e₁(0) = J⁺e` at the start, as returned in [`LawOutput::e1`] by the call at `t = 0`.
    /// `None` means "this call is the start": `e₁(0) = e₁` (so `v = 0` with the continuous start).
    /// Ignored by the classic law.
    pub e1_at_start: Option<Twist>,
    /// `∂e/∂t` of a moving target (feature units/s, one entry per row of the task), for the
    /// feed-forward term `−J⁺ ∂e/∂t`. `None` for a static target.
    pub de_dt: Option<&'a [f64]>,
    /// The robot Jacobian in the camera frame at the camera origin, `c_J = c_V_e e_J_e` (m/s and
    /// rad/s per rad/s). `None`: the camera itself is the robot and the command is its twist.
    pub c_j: Option<&'a Jacobian>,
}

/// What the law returns.
#[derive(Debug, Clone, Copy, PartialEq, Serialize)]
pub struct LawOutput {
    /// The command before any robot-side saturation: the camera twist `(v, ω)` (m/s, rad/s), or
    /// joint velocities (rad/s) when [`LawInput::c_j`] was given.
    pub v: Twist,
    /// `e₁ = J⁺ e`; keep the one of the first call for the continuous start.
    pub e1: Twist,
    /// The gain used, `λ(‖e₁‖∞)` (1/s).
    pub lambda: f64,
    /// `‖e‖₂`.
    pub norm_e: f64,
    /// Rank of `J` (singular values above `σ_0 · threshold`).
    pub rank: usize,
    /// Singular values of `J`, decreasing (zeros beyond the number of rows).
    pub singular_values: Vector6<f64>,
}

/// Scratch buffers of one task, reused across calls; after [`Task::compute`] they hold that
/// call's `s`, `e`, `L̂` and `J⁺`.
#[derive(Debug, Clone)]
pub struct Workspace {
    s: DVector<f64>,
    e: DVector<f64>,
    l: DMatrix<f64>,
    j: DMatrix<f64>,
    j_pinv: DMatrix<f64>,
    svd: Option<Svd6>,
    rank: usize,
}

impl Workspace {
    /// Buffers for a task of `dim` rows.
    #[must_use]
    pub fn new(dim: usize) -> Self {
        Self {
            s: DVector::zeros(dim),
            e: DVector::zeros(dim),
            l: DMatrix::zeros(dim, 6),
            j: DMatrix::zeros(dim, 6),
            j_pinv: DMatrix::zeros(6, dim),
            svd: None,
            rank: 0,
        }
    }
    /// The current features `s` of the last call.
    #[must_use]
    pub fn features(&self) -> &[f64] {
        self.s.as_slice()
    }
    /// The error `e = s − s*` of the last call.
    #[must_use]
    pub fn error(&self) -> &[f64] {
        self.e.as_slice()
    }
    /// The interaction matrix `L̂` (`dim × 6`) the last call used.
    #[must_use]
    pub fn interaction(&self) -> &DMatrix<f64> {
        &self.l
    }
    /// `J⁺` (`6 × dim`) of the last call.
    #[must_use]
    pub fn pseudo_inverse(&self) -> &DMatrix<f64> {
        &self.j_pinv
    }
    /// The projector `I₆ − J⁺J` onto the null space of the last call's `J` (zero when the rank
    /// is 6): a secondary command `q̇₂` projected by it does not disturb the task to first order.
    #[must_use]
    pub fn null_space_projector(&self) -> Matrix6<f64> {
        match &self.svd {
            Some(svd) => svd.null_space_projector(self.rank),
            None => Matrix6::identity(),
        }
    }
    fn resize(&mut self, dim: usize) {
        if self.s.len() != dim {
            *self = Self::new(dim);
        }
    }
}

/// A stack of desired features and the law that drives the current ones onto them.
#[derive(Debug, Clone)]
pub struct Task {
    config: LawConfig,
    desired: Vec<Feature>,
    s_star: DVector<f64>,
    l_star: DMatrix<f64>,
    /// With `L̂ = L(s*)` and no robot Jacobian, `J` never changes: its SVD and `J⁺`, once.
    desired_inverse: Option<(Svd6, DMatrix<f64>)>,
}

impl Task {
    /// A task for the `desired` features (at least one). `L(s*)` is computed here, once.
    pub fn new(desired: Vec<Feature>, config: LawConfig) -> Result<Self> {
        config.validate()?;
        if desired.is_empty() {
            return Err(Error::EmptyTask);
        }
        let dim = desired.iter().map(Feature::dim).sum();
        let mut s_star = DVector::zeros(dim);
        let mut l_star = DMatrix::zeros(dim, 6);
        let mut row = 0;
        for f in &desired {
            f.write(s_star.as_mut_slice(), &mut l_star, row);
            row += f.dim();
        }
        check_finite("desired feature", s_star.as_slice())?;
        check_finite("desired interaction entry", l_star.as_slice())?;
        let desired_inverse = (config.interaction == InteractionKind::Desired).then(|| {
            let mut j = l_star.clone();
            let svd = jacobi_svd(&mut j);
            let mut j_pinv = DMatrix::zeros(6, dim);
            pseudo_inverse(&j, &svd, config.regularization(), &mut j_pinv);
            (svd, j_pinv)
        });
        Ok(Self {
            config,
            desired,
            s_star,
            l_star,
            desired_inverse,
        })
    }

    /// The configuration.
    #[must_use]
    pub fn config(&self) -> &LawConfig {
        &self.config
    }
    /// The desired features.
    #[must_use]
    pub fn desired(&self) -> &[Feature] {
        &self.desired
    }
    /// `s*`.
    #[must_use]
    pub fn desired_value(&self) -> &[f64] {
        self.s_star.as_slice()
    }
    /// `L(s*)` (`dim × 6`).
    #[must_use]
    pub fn desired_interaction(&self) -> &DMatrix<f64> {
        &self.l_star
    }
    /// Number of rows of `s`.
    #[must_use]
    pub fn dim(&self) -> usize {
        self.s_star.len()
    }
    /// Buffers sized for this task.
    #[must_use]
    pub fn workspace(&self) -> Workspace {
        Workspace::new(self.dim())
    }

    /// The interaction matrix `L̂` the law inverts for the `current` features (stages 1 and 3
    /// of [`Task::compute`]): `L(s)`, `L(s*)` or their mean, as `config.interaction` says. A
    /// feed-forward term `L̂_v (−ᶜv)` that `J⁺` must turn back into the camera's translation
    /// needs this very matrix.
    pub fn interaction_for(&self, current: &[Feature]) -> Result<DMatrix<f64>> {
        let dim = self.dim();
        let (mut s, mut l) = (vec![0.0; dim], DMatrix::zeros(dim, 6));
        self.write_current(current, &mut s, &mut l)?;
        self.blend_interaction(&mut l)?;
        Ok(l)
    }

    /// Stage 1: `s` and `L(s)` of `current` (checked to pair with the desired ones), into
    /// buffers of `dim` rows.
    fn write_current(
        &self,
        current: &[Feature],
        s: &mut [f64],
        l: &mut DMatrix<f64>,
    ) -> Result<()> {
        if current.len() != self.desired.len() {
            return Err(Error::DimensionMismatch {
                what: "current features",
                expected: self.desired.len(),
                found: current.len(),
            });
        }
        let mut row = 0;
        for (i, (c, d)) in current.iter().zip(&self.desired).enumerate() {
            if std::mem::discriminant(c) != std::mem::discriminant(d) {
                return Err(Error::FeatureMismatch {
                    index: i,
                    current: c.kind(),
                    desired: d.kind(),
                });
            }
            c.write(s, l, row);
            row += c.dim();
        }
        Ok(())
    }

    /// Stage 3: `l` from `L(s)` to the `L̂` of `config.interaction`, checked finite.
    fn blend_interaction(&self, l: &mut DMatrix<f64>) -> Result<()> {
        match self.config.interaction {
            InteractionKind::Current => {}
            InteractionKind::Desired => l.copy_from(&self.l_star),
            InteractionKind::Mean => {
                *l += &self.l_star;
                *l *= 0.5;
            }
        }
        check_finite("interaction entry", l.as_slice())?;
        Ok(())
    }

    /// Applies the law (module doc) to the `current` features, paired in order with the desired
    /// ones. Errors when the features do not pair up, a number is not finite, or `de_dt` has the
    /// wrong length; a rank-deficient `J` is reported in the output, not an error.
    pub fn compute(
        &self,
        current: &[Feature],
        input: &LawInput<'_>,
        ws: &mut Workspace,
    ) -> Result<LawOutput> {
        let dim = self.dim();
        // Stage 1: current features and their interaction matrix.
        ws.resize(dim);
        self.write_current(current, ws.s.as_mut_slice(), &mut ws.l)?;
        // Stage 2: error.
        ws.e.copy_from(&ws.s);
        ws.e -= &self.s_star;
        check_finite("feature error", ws.e.as_slice())?;
        // Stage 3: the interaction matrix to invert and the task Jacobian J = L̂ c_J.
        self.blend_interaction(&mut ws.l)?;
        match input.c_j {
            None => ws.j.copy_from(&ws.l),
            Some(c_j) => {
                check_finite("robot Jacobian entry", c_j.as_slice())?;
                ws.l.mul_to(c_j, &mut ws.j);
            }
        }
        // Stage 4: SVD and pseudo-inverse (computed once in `new` when J = L(s*)).
        let svd = match (&self.desired_inverse, input.c_j) {
            (Some((svd, j_pinv)), None) => {
                ws.j_pinv.copy_from(j_pinv);
                *svd
            }
            _ => {
                let svd = match (&ws.svd, self.config.warm_start) {
                    (Some(prev), true) => jacobi_svd_warm(&mut ws.j, &prev.v),
                    _ => jacobi_svd(&mut ws.j),
                };
                pseudo_inverse(&ws.j, &svd, self.config.regularization(), &mut ws.j_pinv);
                svd
            }
        };
        let rank = svd.rank(self.config.threshold);
        ws.svd = Some(svd);
        ws.rank = rank;
        // Stage 5: the law.
        let e1 = Twist::from_iterator((0..6).map(|i| ws.j_pinv.row(i).dot(&ws.e.transpose())));
        let lambda = self.config.gain.value(e1.amax());
        let mut v = -lambda * e1;
        if let Some(mu) = self.config.continuous_mu {
            let e1_0 = input.e1_at_start.unwrap_or(e1);
            v += lambda * e1_0 * (-mu * input.t).exp();
        }
        if let Some(de_dt) = input.de_dt {
            if de_dt.len() != dim {
                return Err(Error::DimensionMismatch {
                    what: "de/dt",
                    expected: dim,
                    found: de_dt.len(),
                });
            }
            check_finite("de/dt", de_dt)?;
            for i in 0..6 {
                let ff: f64 = (0..dim).map(|j| ws.j_pinv[(i, j)] * de_dt[j]).sum();
                v[i] -= ff;
            }
        }
        check_finite("command", v.as_slice())?;
        Ok(LawOutput {
            v,
            e1,
            lambda,
            norm_e: ws.e.norm(),
            rank,
            singular_values: svd.singular_values,
        })
    }
}

#[cfg(test)]
#[allow(clippy::unwrap_used)]
mod tests {
    use super::*;
    use crate::features::{PointFeature, square_points};
    use approx::assert_relative_eq;
    use vservo_robot::math::Vec3;

    fn points(offset: Vec3) -> Vec<Feature> {
        square_points(0.1)
            .iter()
            .map(|p| Feature::Point(PointFeature::from_camera_point(&(p + offset)).unwrap()))
            .collect()
    }

    #[test]
    fn the_once_computed_desired_inverse_equals_the_per_call_one() {
        let desired = points(Vec3::new(0.0, 0.0, 0.75));
        let current = points(Vec3::new(0.05, -0.03, 0.9));
        for inversion in [
            Inversion::PseudoInverse,
            Inversion::DampedLeastSquares { damping: 0.1 },
        ] {
            let config = LawConfig {
                interaction: InteractionKind::Desired,
                inversion,
                ..LawConfig::default()
            };
            let task = Task::new(desired.clone(), config).unwrap();
            assert!(task.desired_inverse.is_some());
            let (mut ws_once, mut ws_each) = (task.workspace(), task.workspace());
            // J = L(s*) I₆ goes through the per-call SVD (warm-started on the second call, so
            // equal to rounding: ‖J⁺‖ ≈ 14 here).
            let identity = Jacobian::identity();
            let each = LawInput {
                c_j: Some(&identity),
                ..LawInput::default()
            };
            for _ in 0..2 {
                let a = task
                    .compute(&current, &LawInput::default(), &mut ws_once)
                    .unwrap();
                let b = task.compute(&current, &each, &mut ws_each).unwrap();
                assert_relative_eq!(a.v, b.v, epsilon = 1e-14);
                assert_eq!(a.rank, b.rank);
                assert_relative_eq!(a.singular_values, b.singular_values, epsilon = 1e-14);
                assert_relative_eq!(
                    ws_once.pseudo_inverse(),
                    ws_each.pseudo_inverse(),
                    epsilon = 1e-12
                );
                assert_relative_eq!(
                    ws_once.null_space_projector(),
                    ws_each.null_space_projector(),
                    epsilon = 1e-14
                );
            }
        }
        // Other interactions compute per call.
        let config = LawConfig {
            interaction: InteractionKind::Current,
            ..LawConfig::default()
        };
        let task = Task::new(desired, config).unwrap();
        assert!(task.desired_inverse.is_none());
    }

    /// `interaction_for` is the `L̂` the law inverts: the workspace's matrix after `compute`,
    /// bit for bit, for each interaction kind; `L(s)`, `L(s*)` and their mean as named.
    #[test]
    fn interaction_for_is_the_matrix_the_law_inverts() {
        let desired = points(Vec3::new(0.0, 0.0, 0.75));
        let current = points(Vec3::new(0.05, -0.03, 0.9));
        let mut ls = Vec::new();
        for interaction in [
            InteractionKind::Current,
            InteractionKind::Desired,
            InteractionKind::Mean,
        ] {
            let config = LawConfig {
                interaction,
                ..LawConfig::default()
            };
            let task = Task::new(desired.clone(), config).unwrap();
            let mut ws = task.workspace();
            task.compute(&current, &LawInput::default(), &mut ws)
                .unwrap();
            let l = task.interaction_for(&current).unwrap();
            assert_eq!(&l, ws.interaction(), "{interaction:?}");
            ls.push(l);
        }
        let task = Task::new(desired.clone(), LawConfig::default()).unwrap();
        assert_eq!(&ls[1], task.desired_interaction());
        assert_eq!(ls[2], (&ls[0] + &ls[1]) * 0.5);
        assert_ne!(ls[0], ls[1]);
        // features that do not pair up are refused as by `compute`
        assert!(task.interaction_for(&current[..3]).is_err());
    }
}
