//! The gain `λ` of the law `v = −λ L⁺ e`: constant, or ViSP's adaptive gain (`vpAdaptiveGain`).
//!
//! Adaptive: `λ(x) = a · e^(−b x) + c`, built from the gain at zero `λ0 = λ(0)`, the gain at
//! infinity `λ∞ = λ(∞)` and the slope at zero `λ'0 = −λ'(0)` as `a = λ0 − λ∞`,
//! `b = λ'0 / a` (0 when `|a| ≤ f64::EPSILON`), `c = λ∞`. ViSP evaluates it at
//! `x = ‖L⁺ e‖∞`, so the gain is high near convergence (fast final approach) and low far from it
//! (no velocity peak at the start). All gains are in 1/s.

use crate::error::{Error, Result};
use serde::{Deserialize, Serialize};

/// The gain of the law (1/s).
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(tag = "kind", rename_all = "snake_case", deny_unknown_fields)]
pub enum Gain {
    /// A constant `λ > 0`.
    Constant {
        /// The gain (1/s). Default 0.5.
        lambda: f64,
    },
    /// ViSP's `vpAdaptiveGain(λ0, λ∞, λ'0)` (module doc).
    Adaptive {
        /// `λ(0)` (1/s), `≥ at_infinity`.
        at_zero: f64,
        /// `λ(∞)` (1/s), `> 0`.
        at_infinity: f64,
        /// `−λ'(0)`, `≥ 0`.
        slope_at_zero: f64,
    },
}

impl Default for Gain {
    fn default() -> Self {
        Self::Constant { lambda: 0.5 }
    }
}

impl Gain {
    /// ViSP's `vpAdaptiveGain(at_zero, at_infinity, slope_at_zero)`.
    #[must_use]
    pub fn adaptive(at_zero: f64, at_infinity: f64, slope_at_zero: f64) -> Self {
        Self::Adaptive {
            at_zero,
            at_infinity,
            slope_at_zero,
        }
    }

    /// Checks every gain is finite and positive (the slope non-negative).
    pub fn validate(&self) -> Result<()> {
        let positive = |name, value: f64| {
            if value.is_finite() && value > 0.0 {
                Ok(())
            } else {
                Err(Error::InvalidParameter {
                    name,
                    value,
                    reason: "a gain must be finite and > 0 1/s",
                })
            }
        };
        match *self {
            Self::Constant { lambda } => positive("gain.lambda", lambda),
            Self::Adaptive {
                at_zero,
                at_infinity,
                slope_at_zero,
            } => {
                positive("gain.at_zero", at_zero)?;
                positive("gain.at_infinity", at_infinity)?;
                if !(slope_at_zero.is_finite() && slope_at_zero >= 0.0) {
                    return Err(Error::InvalidParameter {
                        name: "gain.slope_at_zero",
                        value: slope_at_zero,
                        reason: "the slope at zero must be finite and ≥ 0",
                    });
                }
                Ok(())
            }
        }
    }

    /// `(a, b, c)` of `λ(x) = a e^(−b x) + c`, computed as ViSP's `initStandard` does.
    #[must_use]
    pub fn coefficients(&self) -> (f64, f64, f64) {
        match *self {
            Self::Constant { lambda } => (0.0, 0.0, lambda),
            Self::Adaptive {
                at_zero,
                at_infinity,
                slope_at_zero,
            } => {
                let a = at_zero - at_infinity;
                let b = if a.abs() <= f64::EPSILON {
                    0.0
                } else {
                    slope_at_zero / a
                };
                (a, b, at_infinity)
            }
        }
    }

    /// `λ(x)` at `x ≥ 0` (ViSP passes `‖L⁺ e‖∞`).
    #[must_use]
    pub fn value(&self, x: f64) -> f64 {
        match *self {
            Self::Constant { lambda } => lambda,
            Self::Adaptive { .. } => {
                let (a, b, c) = self.coefficients();
                a * (-b * x).exp() + c
            }
        }
    }
}

#[cfg(test)]
#[allow(clippy::unwrap_used)]
mod tests {
    use super::*;
    use approx::assert_relative_eq;

    #[test]
    fn adaptive_gain_meets_its_definition() {
        let g = Gain::adaptive(4.0, 0.4, 30.0);
        g.validate().unwrap();
        assert_relative_eq!(g.value(0.0), 4.0, epsilon = 1e-15);
        assert_relative_eq!(g.value(1e6), 0.4, epsilon = 1e-15);
        let h = 1e-7;
        assert_relative_eq!((g.value(h) - g.value(0.0)) / h, -30.0, epsilon = 1e-4);
        // Degenerate: λ0 = λ∞ is a constant gain.
        assert_eq!(Gain::adaptive(1.0, 1.0, 5.0).value(3.0), 1.0);
        assert!(Gain::Constant { lambda: -1.0 }.validate().is_err());
        assert!(Gain::adaptive(1.0, 0.5, f64::NAN).validate().is_err());
    }
}
