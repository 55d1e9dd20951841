//! Branch-free `f32` kernels on plain slices, shared by the batch-1 evaluator
//! ([`crate::host`]) and burn-flex's fused operations ([`crate::flex_ops`]): `axpy`, the
//! row-major `gemv` in the axpy form `y += x_i · W[i, :]` (vectorised with `pulp`: safe
//! run-time CPU dispatch, AVX2 + FMA or AVX-512 where present), and `exp` (Cephes' `expf`,
//! 2 ulp), `σ`, `tanh`, `erf` (Abramowitz & Stegun 7.1.26) and GELU as polynomials without
//! branches or library calls, so the loops over them vectorise. Written by hand because no
//! crate offers these as inlinable, vectorisable scalar functions.

/// `y += a · x` over equal lengths.
#[inline]
pub(crate) fn axpy(y: &mut [f32], a: f32, x: &[f32]) {
    for (y, x) in y.iter_mut().zip(x) {
        *y += a * x;
    }
}

/// `y = b + x W`, `W` `[x.len(), y.len()]` row-major, as `y += x_i · W[i, :]` with the
/// widest vectors and fused multiply-adds the CPU has (pulp's run-time dispatch: AVX2 + FMA
/// or AVX-512 where present, else the SSE2 baseline the binary is built for).
pub(crate) fn gemv(y: &mut [f32], b: &[f32], x: &[f32], w: &[f32]) {
    y.copy_from_slice(b);
    gemv_acc(y, x, w);
}

/// `y += x W` (see [`gemv`]).
pub(crate) fn gemv_acc(y: &mut [f32], x: &[f32], w: &[f32]) {
    struct Op<'a> {
        y: &'a mut [f32],
        x: &'a [f32],
        w: &'a [f32],
    }
    impl pulp::WithSimd for Op<'_> {
        type Output = ();
        #[inline(always)]
        fn with_simd<S: pulp::Simd>(self, simd: S) {
            let n = self.y.len();
            let (yv, yt) = S::as_mut_simd_f32s(self.y);
            for (xi, row) in self.x.iter().zip(self.w.chunks_exact(n)) {
                let a = simd.splat_f32s(*xi);
                let (rv, rt) = S::as_simd_f32s(row);
                for (y, r) in yv.iter_mut().zip(rv) {
                    *y = simd.mul_add_e_f32s(a, *r, *y);
                }
                for (y, r) in yt.iter_mut().zip(rt) {
                    *y += xi * r;
                }
            }
        }
    }
    pulp::Arch::new().dispatch(Op { y, x, w });
}

/// `eˣ` to 2 ulp without a library call, so loops over it vectorise: Cephes' `expf`
/// (`x = n ln 2 + r`, `|r| ≤ ln 2 / 2`, degree-7 polynomial, `2ⁿ` from the exponent bits);
/// `x` is clamped to `[−87, 88]`, where `2ⁿ` is a normal float.
#[inline(always)]
pub(crate) fn exp(x: f32) -> f32 {
    let x = x.clamp(-87.0, 88.0);
    // round to nearest by the 1.5·2²³ trick (|x·log₂e| < 2²²): t's bits are 0x4B40_0000 + n
    let t = x * std::f32::consts::LOG2_E + 12_582_912.0;
    let n = t - 12_582_912.0;
    let r = x - n * 0.693_359_4 + n * 2.121_944_4e-4;
    let mut p = 1.987_569_1e-4_f32;
    p = p * r + 1.398_199_9e-3;
    p = p * r + 8.333_452e-3;
    p = p * r + 4.166_579_6e-2;
    p = p * r + 1.666_666_5e-1;
    p = p * r + 0.5;
    let y = p * r * r + r + 1.0;
    // 2ⁿ = bits (n + 127) << 23, read from t's bits: integer lanes, where `n as i32` (a
    // saturating cast) compiles to one scalar conversion per element
    let scale = f32::from_bits(t.to_bits().wrapping_sub(0x4B40_0000 - 127) << 23);
    y * scale
}

#[inline(always)]
pub(crate) fn sigmoid(x: f32) -> f32 {
    1.0 / (1.0 + exp(-x))
}

#[inline(always)]
pub(crate) fn tanh(x: f32) -> f32 {
    1.0 - 2.0 / (exp(2.0 * x) + 1.0)
}

/// `erf` by Abramowitz & Stegun 7.1.26 (absolute error ≤ 1.5e-7, below f32's resolution
/// of the GELU it feeds).
#[inline(always)]
pub(crate) fn erf(x: f32) -> f32 {
    let a = x.abs();
    let t = 1.0 / (1.0 + 0.327_591_1 * a);
    let p = ((((1.061_405_4 * t - 1.453_152_1) * t + 1.421_413_8) * t - 0.284_496_74) * t
        + 0.254_829_6)
        * t;
    (1.0 - p * exp(-a * a)).copysign(x)
}

#[inline(always)]
pub(crate) fn gelu(x: f32) -> f32 {
    0.5 * x * (1.0 + erf(x / std::f32::consts::SQRT_2))
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn elementary_functions_are_accurate() {
        for i in -4000..=4000 {
            let x = i as f32 / 100.0;
            let e = f64::from(x).exp();
            assert!((f64::from(exp(x)) / e - 1.0).abs() < 4e-7, "exp {x}");
            let t = f64::from(x).tanh();
            assert!((f64::from(tanh(x)) - t).abs() < 3e-7, "tanh {x}");
            let s = 1.0 / (1.0 + (-f64::from(x)).exp());
            assert!((f64::from(sigmoid(x)) - s).abs() < 2e-7, "sigmoid {x}");
        }
        for (x, want) in [
            (0.5, 0.520_499_877_8),
            (1.0, 0.842_700_792_9),
            (2.0, 0.995_322_265_0),
            (-0.3, -0.328_626_759_5),
            (0.0, 0.0),
        ] {
            assert!((f64::from(erf(x)) - want).abs() < 3e-7, "erf {x}");
        }
        assert!(exp(-200.0) >= 0.0 && exp(200.0).is_finite());
    }

    /// Distance in units in the last place between two positive finite floats.
    fn ulps(a: f32, b: f32) -> u32 {
        a.to_bits().abs_diff(b.to_bits())
    }

    /// `exp` is within 2 ulp of `f64::exp` rounded to `f32` over the whole clamp range
    /// `[−87, 88]` (a sweep, the edges, and either side of every `x = (k + ½) ln 2` where the
    /// rounding of `n = round(x log₂e)` changes), and outside it is the value at the edge.
    #[test]
    fn exp_is_within_2_ulp_on_the_clamp_range_and_clamped_outside() {
        let worst = std::cell::Cell::new((0, 0.0f32));
        let check = |x: f32| {
            let (got, want) = (exp(x), f64::from(x).exp() as f32);
            let d = ulps(got, want);
            assert!(d <= 2, "exp({x:e}) = {got:e}, f64: {want:e} ({d} ulp)");
            if d > worst.get().0 {
                worst.set((d, x));
            }
        };
        let steps = 1_750_000;
        for i in 0..=steps {
            check((-87.0 + 175.0 * f64::from(i) / f64::from(steps)) as f32);
        }
        for k in -126..=127 {
            let x = ((f64::from(k) + 0.5) * std::f64::consts::LN_2) as f32;
            for x in [x.next_down(), x, x.next_up()] {
                if (-87.0..=88.0).contains(&x) {
                    check(x);
                }
            }
        }
        for x in [-87.0, (-87.0f32).next_up(), 88.0f32.next_down(), 88.0] {
            check(x);
        }
        // 2ⁿ stays a normal float at both edges
        assert!(exp(-87.0).is_normal() && exp(88.0).is_normal());
        for x in [
            (-87.0f32).next_down(),
            -88.0,
            -104.0,
            -1e30,
            f32::NEG_INFINITY,
        ] {
            assert_eq!(exp(x), exp(-87.0), "{x}");
        }
        for x in [88.0f32.next_up(), 89.0, 1e30, f32::INFINITY] {
            assert_eq!(exp(x), exp(88.0), "{x}");
        }
        eprintln!("exp: worst {} ulp at {:e}", worst.get().0, worst.get().1);
    }
}
