//! The small exact core: singular value decomposition and (damped) pseudo-inverse of an
//! `m × 6` matrix, allocation-free on caller-owned buffers.
//!
//! One-sided Jacobi (Hestenes 1958; Demmel & Veselić 1992): right-multiply `A` (`m × 6`) by plane
//! rotations until its columns are mutually orthogonal, `A V = U Σ`. For each pair `(p, q)` with
//! `α = ‖a_p‖²`, `β = ‖a_q‖²`, `γ = a_pᵀ a_q`, the rotation of angle `θ` with
//! `ζ = (β − α)/(2γ)`, `t = tan θ = sign(ζ) / (|ζ| + √(1 + ζ²))` zeroes `γ` (computed in a
//! division-light form, see `rotation`), and the norms become
//! `α − tγ`, `β + tγ`. Sweeps over the 15 pairs stop when every pair satisfies
//! `|γ| ≤ ε √(αβ)` (ε = [`JACOBI_EPS`]) or one of the two columns is numerically zero
//! (`‖a‖² ≤ ε² ‖A‖²_F`); singular values are the column norms, computed to high
//! relative accuracy, so thresholds on small ones are meaningful. It works for any `m`, also
//! `m < 6` (surplus columns fall to rounding level, σ ≤ ε‖A‖_F, and stop rotating).
//!
//! From scratch (no warm start), [`jacobi_svd`] first reduces `A` by a column-pivoted QR and a
//! second QR to a 6 × 6 triangle whose sweeps start near convergence (Drmač & Veselić 2008):
//! 4 sweeps instead of 7 on the servo benchmark's `L(s)`, each on 6 rows.
//!
//! Pseudo-inverse (ViSP's `vpMatrix::pseudoInverse`): with `σ_0` the largest singular value,
//! keep `σ_k > σ_0 · threshold` (the rank), `A⁺ = Σ_k v_k u_kᵀ / σ_k`. Damped least squares
//! (Nakamura & Hanafusa 1986; Wampler 1986): `A⁺_μ = Aᵀ(AAᵀ + μ²I)⁻¹ = Σ_k σ_k/(σ_k² + μ²) v_k u_kᵀ`
//! over all `σ_k > 0`.

use nalgebra::{DMatrix, Matrix6, Vector6};

/// Relative orthogonality tolerance of the Jacobi sweeps.
pub const JACOBI_EPS: f64 = 1e-15;
/// Sweeps allowed before giving up on further rotations (convergence takes 5 to 10 for `m × 6`
/// from scratch, 2 to 6 after the QR preconditioning or from a warm start).
pub const JACOBI_MAX_SWEEPS: usize = 60;

/// The singular value decomposition of an `m × 6` matrix, sorted by decreasing singular value.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Svd6 {
    /// Singular values `σ_0 ≥ … ≥ σ_5 ≥ 0`.
    pub singular_values: Vector6<f64>,
    /// Right singular vectors as columns, in the order of `singular_values`.
    pub v: Matrix6<f64>,
    /// `order[k]`: the column of the rotated matrix `A V = U Σ` that holds `σ_k u_k`.
    pub order: [usize; 6],
    /// Sweeps run.
    pub sweeps: usize,
}

impl Svd6 {
    /// Number of singular values above `σ_0 · threshold` (0 when `σ_0 = 0`).
    #[must_use]
    pub fn rank(&self, threshold: f64) -> usize {
        let bound = self.singular_values[0] * threshold;
        self.singular_values.iter().filter(|&&s| s > bound).count()
    }

    /// The projector `I − Σ_{k < rank} v_k v_kᵀ` onto the null space of `A`.
    #[must_use]
    pub fn null_space_projector(&self, rank: usize) -> Matrix6<f64> {
        let mut p = Matrix6::identity();
        for k in 0..rank.min(6) {
            let vk = self.v.column(k);
            p -= vk * vk.transpose();
        }
        p
    }
}

/// Decomposes `a` (`m × 6`, overwritten by `A V = U Σ`, columns in the order `Svd6::order`
/// indexes). For `6 ≤ m ≤` [`QR_MAX_ROWS`] it runs the QR-preconditioned sweeps of
/// [`jacobi_svd_qr`], otherwise [`jacobi_svd_plain`]; both give the same decomposition to rounding.
#[must_use]
pub fn jacobi_svd(a: &mut DMatrix<f64>) -> Svd6 {
    if (6..=QR_MAX_ROWS).contains(&a.nrows()) {
        jacobi_svd_qr(a)
    } else {
        jacobi_svd_plain(a)
    }
}

/// One-sided Jacobi directly on `A` (`V₀ = I`); `a` is overwritten by `A V = U Σ`.
#[must_use]
pub fn jacobi_svd_plain(a: &mut DMatrix<f64>) -> Svd6 {
    jacobi_from(a, Matrix6::identity())
}

/// Rows up to which [`jacobi_svd`] preconditions with a QR factorisation held on the stack
/// (24 point features); taller matrices take the plain sweeps.
pub const QR_MAX_ROWS: usize = 48;

/// QR-preconditioned one-sided Jacobi (Drmač & Veselić 2008, "New fast and accurate Jacobi SVD
/// algorithm I", SIAM J. Matrix Anal. Appl. 29(4), §5): Householder QR with column pivoting
/// `A P = Q R`, a second, unpivoted QR of its transpose `Rᵀ = Q₂ R₂`, then the sweeps on the
/// 6 × 6 lower-triangular `X = R₂ᵀ`, accumulating the rotations: `X J = W = U_x Σ`. Since
/// `A P = Q R₂ᵀ Q₂ᵀ`,
///
/// `A = (Q U_x) Σ (P Q₂ J)ᵀ`: `V = P Q₂ J` (the rotations accumulated onto `Q₂`), `σ` the
/// column norms of `W`, and `U Σ = Q [W; 0]` (the reflectors applied to `W`: each column to
/// rounding of its own norm, as the plain sweeps give it; `A V` would be accurate only to
/// `ε ‖A‖`, which costs the small singular directions of the pseudo-inverse digits).
///
/// Each QR is one step of the QR algorithm on the Gram matrix (`R₂ R₂ᵀ` is `AᵀA` after two
/// steps, with the pivoting's grading), so the sweeps start close to diagonal and in their
/// quadratic regime, on 6 rows instead of `m`. Singular values keep the high relative accuracy
/// of one-sided Jacobi (Drmač & Veselić, §3), and `V` comes out orthogonal also for a
/// rank-deficient `A` (the rotations and reflectors are). Needs `6 ≤ m ≤` [`QR_MAX_ROWS`].
///
/// # Panics
/// If `a` is not `m × 6` with `6 ≤ m ≤ QR_MAX_ROWS`.
#[must_use]
pub fn jacobi_svd_qr(a: &mut DMatrix<f64>) -> Svd6 {
    let m = a.nrows();
    assert!(
        a.ncols() == 6 && (6..=QR_MAX_ROWS).contains(&m),
        "jacobi_svd_qr needs an m × 6 matrix with 6 ≤ m ≤ {QR_MAX_ROWS}"
    );
    let mut qr_buf = [0.0; 6 * QR_MAX_ROWS];
    let qr = &mut qr_buf[..6 * m];
    qr.copy_from_slice(a.as_slice());
    let frobenius2 = dot(qr, qr);
    let mut perm = [0, 1, 2, 3, 4, 5];
    let tau = householder_qr(qr, m, &mut perm);
    // Rᵀ (column i is row i of R) and its QR, `Rᵀ = Q₂ R₂` (nalgebra's fixed-size Householder).
    let r_t = Matrix6::from_fn(|i, j| if i >= j { qr[i * m + j] } else { 0.0 });
    let (q2, r2) = r_t.qr().unpack();
    // X = R₂ᵀ, one array per column; the rotations accumulate onto Q₂, giving Q₂ J.
    let mut x = r2.transpose().data.0;
    let mut q2_j = q2.data.0;
    let sweeps = sweep6(&mut x, &mut q2_j, frobenius2);
    // V = P Q₂ J: row i of Q₂ J belongs to column perm[i] of A.
    let mut v = Matrix6::zeros();
    for (j, col) in q2_j.iter().enumerate() {
        for i in 0..6 {
            v[(perm[i], j)] = col[i];
        }
    }
    let mut sigma = [0.0; 6];
    for (s, w) in sigma.iter_mut().zip(x.iter()) {
        *s = dot6(w, w).sqrt();
    }
    // U Σ = Q [W; 0]: the reflectors H_5, …, H_0 in turn, each on all six columns.
    let out = a.as_mut_slice();
    for (j, w) in x.iter().enumerate() {
        let col = &mut out[j * m..(j + 1) * m];
        col[..6].copy_from_slice(w);
        col[6..].fill(0.0);
    }
    for k in (0..6).rev() {
        if tau[k] == 0.0 {
            continue;
        }
        let u_tail = &qr[k * m + k + 1..(k + 1) * m];
        for col in out.chunks_exact_mut(m) {
            let s = tau[k] * (col[k] + dot(u_tail, &col[k + 1..]));
            col[k] -= s;
            for (yi, ui) in col[k + 1..].iter_mut().zip(u_tail) {
                *yi -= s * ui;
            }
        }
    }
    sorted(sigma, v, sweeps)
}

/// Householder QR with column pivoting (Businger & Golub 1965) of `qr` (`m × 6`, column-major,
/// `m ≥ 6`) in place, LAPACK's layout: `R` on and above the diagonal, the tails of the
/// reflectors `u_k = (1, …)` below it; returns their `τ_k` (`H_k = I − τ_k u_k u_kᵀ`,
/// `Q = H_0 ⋯ H_5`). Step `k` brings forward the remaining
/// column of largest norm below row `k`, recomputed rather than downdated (at six columns
/// cheaper than guarding the downdate against cancellation), and records the column order in
/// `perm` (`A P = Q R`).
fn householder_qr(qr: &mut [f64], m: usize, perm: &mut [usize; 6]) -> [f64; 6] {
    let mut taus = [0.0; 6];
    for k in 0..6 {
        let mut best = (k, -1.0);
        for j in k..6 {
            let tail = &qr[j * m + k..(j + 1) * m];
            let n = dot(tail, tail);
            if n > best.1 {
                best = (j, n);
            }
        }
        if best.0 != k {
            let (head, rest) = qr.split_at_mut(best.0 * m);
            head[k * m..(k + 1) * m].swap_with_slice(&mut rest[..m]);
            perm.swap(k, best.0);
        }
        let (head, rest) = qr.split_at_mut((k + 1) * m);
        let x = &mut head[k * m + k..];
        let alpha = x[0];
        let tail2 = dot(&x[1..], &x[1..]);
        if tail2 == 0.0 {
            continue; // already triangular in this column: H_k = I
        }
        let beta = -(alpha * alpha + tail2).sqrt().copysign(alpha);
        let tau = (beta - alpha) / beta;
        taus[k] = tau;
        let scale = 1.0 / (alpha - beta);
        for xi in &mut x[1..] {
            *xi *= scale;
        }
        x[0] = beta;
        for j in 0..5 - k {
            let c = &mut rest[j * m + k..(j + 1) * m];
            let s = tau * (c[0] + dot(&x[1..], &c[1..]));
            c[0] -= s;
            for (ci, ui) in c[1..].iter_mut().zip(&x[1..]) {
                *ci -= s * ui;
            }
        }
    }
    taus
}

/// [`jacobi_svd`] warm-started from an orthogonal `v0`, typically the right singular vectors of
/// the previous, nearby matrix (a servo loop's Jacobian changes little between steps): the
/// sweeps run on `A V₀`, whose columns are then already nearly orthogonal, and `V = V₀ V'`.
/// Jacobi converges from any orthogonal start, so a poor `v0` costs sweeps, not accuracy.
/// `a` is overwritten by `A V = U Σ`.
#[must_use]
pub fn jacobi_svd_warm(a: &mut DMatrix<f64>, v0: &Matrix6<f64>) -> Svd6 {
    let m = a.nrows();
    debug_assert_eq!(a.ncols(), 6);
    mul_in_place(a.as_mut_slice(), m, v0);
    jacobi_from(a, *v0)
}

/// `A ← A V` for `A` (`m × 6`, column-major), row by row.
fn mul_in_place(data: &mut [f64], m: usize, v: &Matrix6<f64>) {
    let v = &v.data.0;
    for i in 0..m {
        let row: [f64; 6] = std::array::from_fn(|j| data[j * m + i]);
        for (j, col) in v.iter().enumerate() {
            data[j * m + i] = dot6(&row, col);
        }
    }
}

/// The sweeps on `a` (already `A V₀`), accumulating the rotations into `v` (starting at `V₀`).
fn jacobi_from(a: &mut DMatrix<f64>, mut v: Matrix6<f64>) -> Svd6 {
    let m = a.nrows();
    debug_assert_eq!(a.ncols(), 6);
    let data = a.as_mut_slice();
    let frobenius2 = dot(data, data);
    let sweeps = sweep(data, m, &mut v, frobenius2);
    let mut sigma = [0.0; 6];
    for (j, s) in sigma.iter_mut().enumerate() {
        let col = &data[j * m..(j + 1) * m];
        *s = dot(col, col).sqrt();
    }
    sorted(sigma, v, sweeps)
}

/// Sweeps over the column pairs of `data` (`m × 6`, column-major) until no pair rotates,
/// accumulating the rotations into `v`; returns the number of sweeps. Columns below
/// `ε ‖A‖_F` (`frobenius2 = ‖A‖²_F`) are numerically zero (rank-deficient `A`, or `m < 6`):
/// rotating them only shuffles rounding noise and would never meet the orthogonality test.
fn sweep(data: &mut [f64], m: usize, v: &mut Matrix6<f64>, frobenius2: f64) -> usize {
    let mut norms = [0.0; 6];
    let floor = JACOBI_EPS * JACOBI_EPS * frobenius2;
    let mut sweeps = 0;
    while sweeps < JACOBI_MAX_SWEEPS {
        sweeps += 1;
        for (j, n) in norms.iter_mut().enumerate() {
            let col = &data[j * m..(j + 1) * m];
            *n = dot(col, col);
        }
        let mut rotated = false;
        for round in &ROUND_ROBIN {
            for &(p, q) in round {
                rotated |= rotate_pair(data, m, v, &mut norms, floor, p, q);
            }
        }
        if !rotated {
            break;
        }
    }
    sweeps
}

/// Sorts the decomposition by decreasing singular value.
fn sorted(sigma: [f64; 6], v: Matrix6<f64>, sweeps: usize) -> Svd6 {
    // Insertion sort of six indices, by decreasing σ (stable).
    let mut order = [0, 1, 2, 3, 4, 5];
    for k in 1..6 {
        let mut i = k;
        while i > 0 && sigma[order[i - 1]].total_cmp(&sigma[order[i]]).is_lt() {
            order.swap(i - 1, i);
            i -= 1;
        }
    }
    let mut sorted_v = Matrix6::zeros();
    let mut singular_values = Vector6::zeros();
    for (k, &j) in order.iter().enumerate() {
        singular_values[k] = sigma[j];
        sorted_v.set_column(k, &v.column(j));
    }
    Svd6 {
        singular_values,
        v: sorted_v,
        order,
        sweeps,
    }
}

/// The parallel (round-robin) ordering of the 15 column pairs: five rounds of three disjoint
/// pairs. Rotations within a round are independent, so the processor overlaps their latency;
/// the ordering is convergent like the cyclic one (Luk & Park 1989).
const ROUND_ROBIN: [[(usize, usize); 3]; 5] = [
    [(0, 5), (1, 4), (2, 3)],
    [(0, 4), (3, 5), (1, 2)],
    [(0, 3), (2, 4), (1, 5)],
    [(0, 2), (1, 3), (4, 5)],
    [(0, 1), (2, 5), (3, 4)],
];

/// `xᵀy` with four accumulators (shorter dependency chain than a sequential sum).
#[inline]
fn dot(x: &[f64], y: &[f64]) -> f64 {
    let mut acc = [0.0; 4];
    let (cx, cy) = (x.chunks_exact(4), y.chunks_exact(4));
    let tail: f64 = cx
        .remainder()
        .iter()
        .zip(cy.remainder())
        .map(|(a, b)| a * b)
        .sum();
    for (a, b) in cx.zip(cy) {
        for i in 0..4 {
            acc[i] += a[i] * b[i];
        }
    }
    (acc[0] + acc[1]) + (acc[2] + acc[3]) + tail
}

/// The rotation `(c, s, t = tan θ)` that zeroes `γ` for squared norms `α`, `β`. With
/// `d = β − α` and `h = √(d² + 4γ²)`, `t = sign(ζ)/(|ζ| + √(1 + ζ²))` (`ζ = d/2γ`) is
/// `t = 2γ sign(d)/(|d| + h)`, and `1 + t² = 2h/(|d| + h)`, so `c = √((|d| + h)/2h)` and
/// `s = c t`: no cancellation (every term is non-negative), and a dependency chain of one
/// square root, one division and one square root instead of three divisions and two roots.
///
/// Late in the sweeps `γ` is tiny against `d`: when `4γ² ≤ 2.5·10⁻¹⁷ d²` (below 2⁻⁵⁵ d², under
/// half an ulp of `d²` whatever its mantissa), `d² + 4γ²` rounds to
/// `d²` (whose square root is `|d|` exactly), so the formula gives `t = γ/d` and `c = 1`
/// bit for bit; that case takes one division.
#[inline]
fn rotation(alpha: f64, beta: f64, gamma: f64) -> (f64, f64, f64) {
    let d = beta - alpha;
    if 4.0 * gamma * gamma <= 2.5e-17 * (d * d) {
        let t = gamma / d;
        return (1.0, t, t);
    }
    let dd = d.abs();
    let h = (d * d + 4.0 * gamma * gamma).sqrt();
    let t = 2.0 * gamma * d.signum() / (dd + h);
    let c = ((dd + h) / (2.0 * h)).sqrt();
    (c, c * t, t)
}

/// The sweeps' stopping test for one pair: `|γ| ≤ ε √(αβ)` (or `γ = 0`).
#[inline]
fn orthogonal(alpha: f64, beta: f64, gamma: f64) -> bool {
    gamma == 0.0 || gamma * gamma <= JACOBI_EPS * JACOBI_EPS * alpha * beta
}

/// `xᵀy` for six entries, in three independent pairs.
#[inline]
fn dot6(x: &[f64; 6], y: &[f64; 6]) -> f64 {
    (x[0] * y[0] + x[1] * y[1]) + (x[2] * y[2] + x[3] * y[3]) + (x[4] * y[4] + x[5] * y[5])
}

/// `(x, y) ← (c x − s y, s x + c y)` on six entries.
#[inline]
fn rotate6(x: &mut [f64; 6], y: &mut [f64; 6], c: f64, s: f64) {
    for i in 0..6 {
        let (xi, yi) = (x[i], y[i]);
        x[i] = c * xi - s * yi;
        y[i] = s * xi + c * yi;
    }
}

/// [`sweep`] for a 6 × 6 matrix held as fixed-size columns (the QR-preconditioned path): the
/// same rotations, with every length known to the compiler, so the loops unroll into straight
/// vector code.
fn sweep6(x: &mut [[f64; 6]; 6], v: &mut [[f64; 6]; 6], frobenius2: f64) -> usize {
    let floor = JACOBI_EPS * JACOBI_EPS * frobenius2;
    let mut norms = [0.0; 6];
    let mut sweeps = 0;
    while sweeps < JACOBI_MAX_SWEEPS {
        sweeps += 1;
        for (n, col) in norms.iter_mut().zip(x.iter()) {
            *n = dot6(col, col);
        }
        let mut rotated = false;
        for round in &ROUND_ROBIN {
            for &(p, q) in round {
                let (alpha, beta) = (norms[p], norms[q]);
                if alpha <= floor || beta <= floor {
                    continue;
                }
                let gamma = dot6(&x[p], &x[q]);
                if orthogonal(alpha, beta, gamma) {
                    continue;
                }
                let (c, s, t) = rotation(alpha, beta, gamma);
                let (lo, hi) = x.split_at_mut(q);
                rotate6(&mut lo[p], &mut hi[0], c, s);
                let (lo, hi) = v.split_at_mut(q);
                rotate6(&mut lo[p], &mut hi[0], c, s);
                norms[p] = alpha - t * gamma;
                norms[q] = beta + t * gamma;
                rotated = true;
            }
        }
        if !rotated {
            break;
        }
    }
    sweeps
}

/// One Jacobi rotation of columns `p < q` of `data` (`m` rows, column-major) and of `v`
/// (none if either column's squared norm is at most `floor`); returns whether it rotated.
#[inline]
fn rotate_pair(
    data: &mut [f64],
    m: usize,
    v: &mut Matrix6<f64>,
    norms: &mut [f64; 6],
    floor: f64,
    p: usize,
    q: usize,
) -> bool {
    let (alpha, beta) = (norms[p], norms[q]);
    if alpha <= floor || beta <= floor {
        return false;
    }
    let (head, tail) = data.split_at_mut(q * m);
    let ap = &mut head[p * m..(p + 1) * m];
    let aq = &mut tail[..m];
    let gamma = dot(ap, aq);
    if orthogonal(alpha, beta, gamma) {
        return false;
    }
    let (c, s, t) = rotation(alpha, beta, gamma);
    for (x, y) in ap.iter_mut().zip(aq.iter_mut()) {
        let (xp, yq) = (*x, *y);
        *x = c * xp - s * yq;
        *y = s * xp + c * yq;
    }
    let (vh, vt) = v.as_mut_slice().split_at_mut(q * 6);
    for (x, y) in vh[p * 6..(p + 1) * 6].iter_mut().zip(vt[..6].iter_mut()) {
        let (xp, yq) = (*x, *y);
        *x = c * xp - s * yq;
        *y = s * xp + c * yq;
    }
    norms[p] = alpha - t * gamma;
    norms[q] = beta + t * gamma;
    true
}

/// How [`pseudo_inverse`] inverts.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum Regularization {
    /// Truncated SVD: keep `σ_k > σ_0 · threshold`.
    Truncated {
        /// Relative threshold (ViSP's default 1e-6).
        threshold: f64,
    },
    /// Damped least squares with damping `μ` (same units as the matrix entries).
    Damped {
        /// The damping `μ > 0`.
        damping: f64,
    },
}

/// Writes the pseudo-inverse (`6 × m`) of the matrix whose rotated form `u_sigma = A V` (`m × 6`)
/// and SVD were returned by [`jacobi_svd`] into `out` (resized if needed).
pub fn pseudo_inverse(
    u_sigma: &DMatrix<f64>,
    svd: &Svd6,
    regularization: Regularization,
    out: &mut DMatrix<f64>,
) {
    let m = u_sigma.nrows();
    if out.shape() != (6, m) {
        *out = DMatrix::zeros(6, m);
    } else {
        out.fill(0.0);
    }
    let data = u_sigma.as_slice();
    let sigma0 = svd.singular_values[0];
    for k in 0..6 {
        let s = svd.singular_values[k];
        // A⁺ = Σ f(σ_k) v_k u_kᵀ with u_k = (A V)_k / σ_k: coefficient f(σ_k)/σ_k on v_k (A V)_kᵀ.
        let coeff = match regularization {
            Regularization::Truncated { threshold } => {
                if s > sigma0 * threshold && s > 0.0 {
                    1.0 / (s * s)
                } else {
                    continue;
                }
            }
            Regularization::Damped { damping } => {
                if s > 0.0 {
                    1.0 / (s * s + damping * damping)
                } else {
                    continue;
                }
            }
        };
        let col = &data[svd.order[k] * m..(svd.order[k] + 1) * m];
        for (j, &uj) in col.iter().enumerate() {
            let w = coeff * uj;
            for i in 0..6 {
                out[(i, j)] += svd.v[(i, k)] * w;
            }
        }
    }
}

#[cfg(test)]
#[allow(clippy::unwrap_used, clippy::needless_range_loop)]
mod tests {
    use super::*;
    use approx::assert_relative_eq;

    fn sample(m: usize, seed: f64) -> DMatrix<f64> {
        DMatrix::from_fn(m, 6, |i, j| {
            ((i as f64 + 1.3) * (j as f64 + 0.7) * seed).sin() + 0.1 * (i + j) as f64
        })
    }

    #[test]
    fn warm_start_gives_the_same_decomposition_in_fewer_sweeps() {
        for (m, seed) in [(8, 1.0), (6, 0.3), (12, 2.1), (4, 1.7)] {
            let a = sample(m, seed);
            let mut w = a.clone();
            let cold = jacobi_svd(&mut w);
            // A nearby matrix, started from the first one's V.
            let b = &a + DMatrix::from_fn(m, 6, |i, j| 1e-3 * ((i * 7 + j) as f64).cos());
            let mut wb = b.clone();
            let cold_b = jacobi_svd_plain(&mut wb);
            let mut ww = b.clone();
            let warm_b = jacobi_svd_warm(&mut ww, &cold.v);
            // Zero singular values (m < 6) agree at the rounding level of σ₀.
            assert_relative_eq!(
                warm_b.singular_values,
                cold_b.singular_values,
                epsilon = 1e-14 * cold_b.singular_values[0],
                max_relative = 1e-13
            );
            assert!(
                warm_b.sweeps < cold_b.sweeps,
                "{} vs {}",
                warm_b.sweeps,
                cold_b.sweeps
            );
            // V orthogonal and A V = U Σ.
            assert_relative_eq!(
                warm_b.v.transpose() * warm_b.v,
                Matrix6::identity(),
                epsilon = 1e-13
            );
            let mut sorted = DMatrix::zeros(m, 6);
            for k in 0..6 {
                sorted.set_column(k, &ww.column(warm_b.order[k]));
            }
            let bv = &b * DMatrix::from_column_slice(6, 6, warm_b.v.as_slice());
            assert_relative_eq!(bv, sorted, epsilon = 1e-12);
            // The same pseudo-inverse.
            let reg = Regularization::Truncated { threshold: 1e-6 };
            let (mut p_cold, mut p_warm) = (DMatrix::zeros(6, m), DMatrix::zeros(6, m));
            pseudo_inverse(&wb, &cold_b, reg, &mut p_cold);
            pseudo_inverse(&ww, &warm_b, reg, &mut p_warm);
            assert_relative_eq!(p_cold, p_warm, epsilon = 1e-11);
        }
        // Any orthogonal start works, even a bad one.
        let a = sample(8, 1.0);
        let mut w = a.clone();
        let cold = jacobi_svd(&mut w);
        let flip = Matrix6::from_fn(|i, j| if i + j == 5 { 1.0 } else { 0.0 });
        let mut w2 = a.clone();
        let warm = jacobi_svd_warm(&mut w2, &flip);
        assert_relative_eq!(
            warm.singular_values,
            cold.singular_values,
            max_relative = 1e-13
        );
    }

    /// The truncated pseudo-inverse (threshold 1e-6) of `a` from its decomposition `w`, `svd`,
    /// checked against the Penrose conditions `A P A = A` and `P A P = P` (to 1e-11).
    fn assert_penrose(a: &DMatrix<f64>, w: &DMatrix<f64>, svd: &Svd6) -> DMatrix<f64> {
        let mut p = DMatrix::zeros(0, 0);
        pseudo_inverse(
            w,
            svd,
            Regularization::Truncated { threshold: 1e-6 },
            &mut p,
        );
        assert_relative_eq!(a * &p * a, *a, epsilon = 1e-11);
        assert_relative_eq!(&p * a * &p, p, epsilon = 1e-11);
        p
    }

    /// `A V = U Σ` (columns by `order`), `V` orthogonal, `U Σ` columns orthogonal with norms σ.
    fn assert_decomposes(a: &DMatrix<f64>, w: &DMatrix<f64>, svd: &Svd6, tol: f64) {
        assert_relative_eq!(
            svd.v.transpose() * svd.v,
            Matrix6::identity(),
            epsilon = 1e-13
        );
        let av = a * DMatrix::from_column_slice(6, 6, svd.v.as_slice());
        for k in 0..6 {
            let col = w.column(svd.order[k]);
            assert_relative_eq!(av.column(k), col, epsilon = tol * svd.singular_values[0]);
            assert_relative_eq!(
                col.norm(),
                svd.singular_values[k],
                epsilon = tol * svd.singular_values[0]
            );
        }
    }

    #[test]
    fn qr_preconditioning_gives_the_plain_decomposition() {
        for (m, seed) in [(8, 1.0), (6, 0.3), (12, 2.1), (9, 1.7), (48, 0.45)] {
            let a = sample(m, seed);
            let (mut wp, mut wq) = (a.clone(), a.clone());
            let plain = jacobi_svd_plain(&mut wp);
            let qr = jacobi_svd_qr(&mut wq);
            assert_relative_eq!(
                qr.singular_values,
                plain.singular_values,
                max_relative = 1e-13
            );
            assert_decomposes(&a, &wq, &qr, 1e-13);
            let reg = Regularization::Truncated { threshold: 1e-6 };
            let (mut p_plain, mut p_qr) = (DMatrix::zeros(6, m), DMatrix::zeros(6, m));
            pseudo_inverse(&wp, &plain, reg, &mut p_plain);
            pseudo_inverse(&wq, &qr, reg, &mut p_qr);
            // Both are backward stable: they agree to ε κ ‖A⁺‖ (κ ≈ 680 for m = 6).
            assert_relative_eq!(p_qr, p_plain, epsilon = 1e-11);
            assert_relative_eq!(&a * &p_qr * &a, a, epsilon = 1e-13);
        }
        // The dispatch: QR from 6 to QR_MAX_ROWS rows, plain outside.
        for (m, qr_expected) in [
            (4, false),
            (6, true),
            (QR_MAX_ROWS, true),
            (QR_MAX_ROWS + 2, false),
        ] {
            let a = sample(m, 0.8);
            let (mut w, mut wq) = (a.clone(), a.clone());
            let svd = jacobi_svd(&mut w);
            let reference = if qr_expected {
                jacobi_svd_qr(&mut wq)
            } else {
                jacobi_svd_plain(&mut wq)
            };
            assert_eq!(svd, reference);
            assert_eq!(w, wq);
        }
    }

    #[test]
    fn qr_preconditioning_saves_sweeps_on_a_servo_interaction_matrix() {
        // L(s) of four points at ViSP tutorial-ibvs-4pts' start pose: σ in three pairs, a decade
        // apart (2.9, 0.28, 0.029); plain sweeps take 7, QR-preconditioned ones 4.
        use crate::features::{PointFeature, square_points};
        use vservo_robot::math::{Vec3, pose_from_tu};
        let c_m_o = pose_from_tu(
            Vec3::new(0.15, -0.1, 1.0),
            Vec3::new(10f64.to_radians(), -10f64.to_radians(), 50f64.to_radians()),
        );
        let mut l = DMatrix::<f64>::zeros(8, 6);
        for (k, p) in square_points(0.1).iter().enumerate() {
            let f = PointFeature::from_camera_point(&(c_m_o * nalgebra::Point3::from(*p)).coords)
                .unwrap();
            l.view_mut((2 * k, 0), (2, 6)).copy_from(&f.interaction());
        }
        let (mut wp, mut wq) = (l.clone(), l.clone());
        let plain = jacobi_svd_plain(&mut wp);
        let qr = jacobi_svd_qr(&mut wq);
        assert!(
            qr.sweeps + 2 <= plain.sweeps,
            "{} vs {}",
            qr.sweeps,
            plain.sweeps
        );
        assert_relative_eq!(
            qr.singular_values,
            plain.singular_values,
            max_relative = 1e-13
        );
        assert_decomposes(&l, &wq, &qr, 1e-14);
    }

    #[test]
    fn qr_preconditioning_keeps_relative_accuracy_of_small_singular_values() {
        // A = B D with well-conditioned B and column scales over 12 decades: σ spans them, and
        // one-sided Jacobi determines each to a few ulps of itself (Demmel & Veselić 1992).
        let b = sample(8, 1.3) + DMatrix::identity(8, 6) * 2.0;
        let scales = [1.0, 1e-2, 1e-4, 1e-6, 1e-9, 1e-12];
        let a = DMatrix::from_fn(8, 6, |i, j| b[(i, j)] * scales[j]);
        let (mut wp, mut wq) = (a.clone(), a.clone());
        let plain = jacobi_svd_plain(&mut wp);
        let qr = jacobi_svd_qr(&mut wq);
        for k in 0..6 {
            assert_relative_eq!(
                qr.singular_values[k],
                plain.singular_values[k],
                max_relative = 1e-12
            );
        }
        assert!(qr.singular_values[5] < 1e-11 && qr.singular_values[5] > 1e-13);
        assert_decomposes(&a, &wq, &qr, 1e-13);
    }

    #[test]
    fn qr_preconditioning_keeps_v_orthogonal_for_rank_deficient_matrices() {
        let mut a = sample(8, 1.0);
        let c0 = a.column(0).into_owned();
        a.set_column(3, &(c0 * 2.0));
        a.set_column(5, &DMatrix::zeros(8, 1).column(0));
        let mut w = a.clone();
        let svd = jacobi_svd_qr(&mut w);
        assert_eq!(svd.rank(1e-6), 4);
        assert_decomposes(&a, &w, &svd, 1e-13);
        let proj = svd.null_space_projector(4);
        let proj_d = DMatrix::from_column_slice(6, 6, proj.as_slice());
        assert_relative_eq!(&a * &proj_d, DMatrix::zeros(8, 6), epsilon = 1e-12);
        assert_penrose(&a, &w, &svd);
        // All zero: σ = 0, V still orthogonal.
        let zero = DMatrix::zeros(8, 6);
        let mut w = zero.clone();
        let svd = jacobi_svd_qr(&mut w);
        assert_eq!(svd.rank(1e-6), 0);
        assert_relative_eq!(
            svd.v.transpose() * svd.v,
            Matrix6::identity(),
            epsilon = 1e-15
        );
    }

    #[test]
    fn singular_values_match_nalgebra() {
        for (m, seed) in [(8, 1.0), (6, 0.3), (12, 2.1), (2, 0.9), (4, 1.7)] {
            let a = sample(m, seed);
            let mut w = a.clone();
            let svd = jacobi_svd(&mut w);
            let mut reference: Vec<f64> = a
                .clone()
                .svd(false, false)
                .singular_values
                .as_slice()
                .to_vec();
            reference.sort_by(|x, y| y.total_cmp(x));
            reference.resize(6, 0.0);
            for k in 0..6 {
                assert_relative_eq!(svd.singular_values[k], reference[k], epsilon = 1e-12);
            }
            // V is orthogonal and A V = U Σ has orthogonal columns.
            assert_relative_eq!(
                svd.v.transpose() * svd.v,
                Matrix6::identity(),
                epsilon = 1e-13
            );
            let av = &a * nalgebra::DMatrix::from_column_slice(6, 6, svd.v.as_slice());
            for k in 0..6 {
                assert_relative_eq!(av.column(k).norm(), svd.singular_values[k], epsilon = 1e-12);
            }
        }
    }

    #[test]
    fn pseudo_inverse_satisfies_penrose() {
        for (m, seed) in [(8, 1.0), (2, 0.9), (10, 0.4)] {
            let a = sample(m, seed);
            let mut w = a.clone();
            let svd = jacobi_svd(&mut w);
            let p = assert_penrose(&a, &w, &svd);
            let reference = a.clone().pseudo_inverse(1e-9).unwrap();
            assert_relative_eq!(p, reference, epsilon = 1e-10);
            // Null-space projector: A P = 0, P² = P.
            let rank = svd.rank(1e-6);
            assert_eq!(rank, m.min(6));
            let proj = svd.null_space_projector(rank);
            let proj_d = DMatrix::from_column_slice(6, 6, proj.as_slice());
            assert_relative_eq!(&a * &proj_d, DMatrix::zeros(m, 6), epsilon = 1e-12);
            assert_relative_eq!(proj * proj, proj, epsilon = 1e-12);
        }
    }

    #[test]
    fn damped_inverse_matches_its_formula() {
        let a = sample(8, 1.3);
        let mut w = a.clone();
        let svd = jacobi_svd(&mut w);
        let mut p = DMatrix::zeros(0, 0);
        pseudo_inverse(&w, &svd, Regularization::Damped { damping: 0.1 }, &mut p);
        let g = &a * a.transpose() + DMatrix::identity(8, 8) * 0.01;
        let reference = a.transpose() * g.try_inverse().unwrap();
        assert_relative_eq!(p, reference, epsilon = 1e-11);
    }

    #[test]
    fn the_rotation_shortcut_is_the_full_formula_bit_for_bit() {
        let full = |alpha: f64, beta: f64, gamma: f64| {
            let d: f64 = beta - alpha;
            let h = (d * d + 4.0 * gamma * gamma).sqrt();
            let t = 2.0 * gamma * d.signum() / (d.abs() + h);
            let c = ((d.abs() + h) / (2.0 * h)).sqrt();
            (c, c * t, t)
        };
        let mut shortcuts = 0;
        for i in 0..20_000u32 {
            let u = f64::from(i);
            let alpha = 1.0 + (u * 0.37).sin().abs() * 10f64.powi((i % 7) as i32 - 3);
            let beta = 1.0 + (u * 0.11).cos().abs() * 10f64.powi((i % 5) as i32 - 2);
            // γ from 1e-12 to 10 of √(αβ), both signs.
            let gamma = (u * 0.73).sin()
                * (alpha * beta).sqrt()
                * 10f64.powf(-12.0 + 13.0 * ((u * 0.29).sin() * 0.5 + 0.5));
            let d = beta - alpha;
            if 4.0 * gamma * gamma <= 2.5e-17 * (d * d) {
                shortcuts += 1;
            }
            let (c, s, t) = rotation(alpha, beta, gamma);
            let (c0, s0, t0) = full(alpha, beta, gamma);
            assert_eq!(
                (c.to_bits(), s.to_bits(), t.to_bits()),
                (c0.to_bits(), s0.to_bits(), t0.to_bits()),
                "α {alpha} β {beta} γ {gamma}"
            );
            // The rotation zeroes γ: the new inner product (c² − s²)γ + cs(α − β) vanishes.
            let new_gamma = (c * c - s * s) * gamma + c * s * (alpha - beta);
            assert!(
                new_gamma.abs() <= 1e-14 * (alpha * beta).sqrt(),
                "{new_gamma}"
            );
        }
        assert!(shortcuts > 1000, "{shortcuts}");
    }

    #[test]
    fn round_robin_covers_every_pair_once() {
        let mut seen = std::collections::HashSet::new();
        for round in &ROUND_ROBIN {
            let mut cols = std::collections::HashSet::new();
            for &(p, q) in round {
                assert!(p < q);
                assert!(
                    cols.insert(p) && cols.insert(q),
                    "pairs of a round are disjoint"
                );
                assert!(seen.insert((p, q)));
            }
        }
        assert_eq!(seen.len(), 15);
    }

    #[test]
    fn rank_drop_is_reported() {
        let mut a = sample(8, 1.0);
        let c0 = a.column(0).into_owned();
        a.set_column(3, &(c0 * 2.0));
        let mut w = a.clone();
        let svd = jacobi_svd(&mut w);
        assert_eq!(svd.rank(1e-6), 5);
        let zero = DMatrix::zeros(8, 6);
        let mut w = zero.clone();
        let svd = jacobi_svd(&mut w);
        assert_eq!(svd.rank(1e-6), 0);
        let mut p = DMatrix::zeros(0, 0);
        pseudo_inverse(
            &w,
            &svd,
            Regularization::Truncated { threshold: 1e-6 },
            &mut p,
        );
        assert!(p.iter().all(|x| *x == 0.0));
    }
}
