//! The rectangular linear sum assignment problem, solved exactly: a port of scipy's
//! `scipy.optimize.linear_sum_assignment` (scipy/optimize/rectangular_lsap, P. M. Larsen's
//! implementation of the shortest augmenting path algorithm in D. F. Crouse, "On implementing
//! 2D rectangular assignment algorithms", IEEE Trans. Aerospace and Electronic Systems 52(4),
//! 2016, pp. 1685-1686), rewritten here from the published algorithm and checked against
//! scipy's outputs (`tools/detect/lsap_fixture.py`).
//!
//! Given a cost matrix `C` of `n_r × n_c`, find the injective map `σ` from the smaller side to
//! the larger that minimises `Σ_i C[i, σ(i)]` (or maximises it). Every decision that breaks
//! ties follows scipy, so DETR's matcher picks the same pairs as PyTorch's reference:
//!
//! - a tall matrix (`n_r > n_c`) is transposed and solved with the short side as rows;
//! - the matrix is shifted by its minimum so all entries are ≥ 0 (`C − min C`);
//! - rows are added one at a time (`0, 1, …`); for each, Dijkstra over the columns still
//!   unscanned, kept in a list that starts as `n_c − 1, …, 0` and loses scanned columns by
//!   swap-remove; the reduced cost `r = minVal + C[i, j] − u[i] − v[j]` relaxes a column only
//!   when strictly smaller; the next column is the first with the lowest cost in list order,
//!   or a later one with the same cost when it is unassigned (a sink), so a constant matrix
//!   gives the identity;
//! - duals are updated as Crouse's step 4 and the path is augmented back to the new row.
//!
//! `+∞` entries forbid a pair; NaN and `−∞` are errors, and so is a matrix with no finite
//! complete assignment. The output rows are sorted ascending (for a square or wide matrix they
//! are `0, 1, …, n_r − 1`).

use crate::error::{Error, Result};

/// An optimal assignment: `rows[k]` is assigned to `cols[k]`; `rows` is ascending and
/// `rows.len() == cols.len() == min(n_r, n_c)`.
#[derive(Debug, Clone, PartialEq, Eq, Default)]
pub struct Assignment {
    /// Row indices, ascending.
    pub rows: Vec<usize>,
    /// The column assigned to each row.
    pub cols: Vec<usize>,
}

impl Assignment {
    /// The total cost `Σ_k C[rows[k], cols[k]]` of this assignment on the row-major `cost`
    /// matrix with `n_cols` columns.
    #[must_use]
    pub fn cost(&self, cost: &[f64], n_cols: usize) -> f64 {
        self.rows
            .iter()
            .zip(&self.cols)
            .map(|(&i, &j)| cost[i * n_cols + j])
            .sum()
    }
}

/// Solves the linear sum assignment problem on the row-major `cost` matrix of `n_rows ×
/// n_cols`, minimising (or, with `maximize`, maximising) the total cost, exactly as scipy's
/// `linear_sum_assignment(cost, maximize)`.
///
/// # Errors
/// [`Error::Shape`] when `cost.len() != n_rows · n_cols`, [`Error::InvalidCost`] for a NaN or
/// `−∞` entry (`+∞` when maximising), [`Error::Infeasible`] when no complete assignment of
/// finite cost exists.
pub fn linear_sum_assignment(
    cost: &[f64],
    n_rows: usize,
    n_cols: usize,
    maximize: bool,
) -> Result<Assignment> {
    if n_rows.checked_mul(n_cols) != Some(cost.len()) {
        return Err(Error::Shape {
            what: "cost matrix".into(),
            expected: format!("{n_rows}×{n_cols} = {} entries", n_rows * n_cols),
            got: format!("{} entries", cost.len()),
        });
    }
    if n_rows == 0 || n_cols == 0 {
        return Ok(Assignment::default());
    }
    // The working matrix: transposed when tall, negated when maximising, shifted to ≥ 0.
    let transpose = n_cols < n_rows;
    let (nr, nc) = if transpose {
        (n_cols, n_rows)
    } else {
        (n_rows, n_cols)
    };
    let sign = if maximize { -1.0 } else { 1.0 };
    let mut c = vec![0.0; nr * nc];
    for i in 0..n_rows {
        for j in 0..n_cols {
            let k = if transpose { j * nc + i } else { i * nc + j };
            c[k] = sign * cost[i * n_cols + j];
        }
    }
    // NaN and −∞ (after the sign) would poison the shift by the minimum.
    let bad = |v: f64| v.is_nan() || sign * v == f64::NEG_INFINITY;
    if let Some(k) = cost.iter().position(|&v| bad(v)) {
        return Err(Error::InvalidCost {
            row: k / n_cols,
            col: k % n_cols,
            value: cost[k],
        });
    }
    let min = c.iter().copied().fold(f64::INFINITY, f64::min);
    if min == f64::INFINITY {
        return Err(Error::Infeasible {
            rows: n_rows,
            cols: n_cols,
            row: 0,
        });
    }
    for x in &mut c {
        *x -= min;
    }

    let mut solver = Solver::new(nr, nc);
    for cur_row in 0..nr {
        solver.add_row(&c, cur_row).ok_or(Error::Infeasible {
            rows: n_rows,
            cols: n_cols,
            row: cur_row,
        })?;
    }

    let col4row = solver.col4row;
    if transpose {
        // Working rows are input columns; sort the pairs by input row.
        let mut order: Vec<usize> = (0..nr).collect();
        order.sort_by_key(|&r| col4row[r]);
        Ok(Assignment {
            rows: order.iter().map(|&r| col4row[r]).collect(),
            cols: order,
        })
    } else {
        Ok(Assignment {
            rows: (0..nr).collect(),
            cols: col4row,
        })
    }
}

/// The state of the shortest augmenting path solver on an `nr × nc` (`nr ≤ nc`) matrix.
struct Solver {
    nc: usize,
    /// Row duals.
    u: Vec<f64>,
    /// Column duals.
    v: Vec<f64>,
    /// Shortest reduced path cost to each column in the current search.
    spc: Vec<f64>,
    /// Predecessor row of each column on the current shortest path tree.
    path: Vec<usize>,
    /// Column assigned to each row (`usize::MAX`: none yet).
    col4row: Vec<usize>,
    /// Row assigned to each column (`usize::MAX`: none).
    row4col: Vec<usize>,
    /// Rows scanned in the current search.
    sr: Vec<bool>,
    /// Columns scanned in the current search.
    sc: Vec<bool>,
    /// Unscanned columns, in scan-list order.
    remaining: Vec<usize>,
}

const NONE: usize = usize::MAX;

impl Solver {
    fn new(nr: usize, nc: usize) -> Self {
        Self {
            nc,
            u: vec![0.0; nr],
            v: vec![0.0; nc],
            spc: vec![f64::INFINITY; nc],
            path: vec![NONE; nc],
            col4row: vec![NONE; nr],
            row4col: vec![NONE; nc],
            sr: vec![false; nr],
            sc: vec![false; nc],
            remaining: Vec::with_capacity(nc),
        }
    }

    /// Finds the shortest augmenting path from the free row `start`, returning its sink
    /// column and length, or `None` when every remaining column is at infinite cost.
    fn shortest_path(&mut self, c: &[f64], start: usize) -> Option<(usize, f64)> {
        let nc = self.nc;
        self.remaining.clear();
        self.remaining.extend((0..nc).rev());
        self.sr.fill(false);
        self.sc.fill(false);
        self.spc.fill(f64::INFINITY);
        let mut min_val = 0.0;
        let mut i = start;
        loop {
            self.sr[i] = true;
            let mut index = NONE;
            let mut lowest = f64::INFINITY;
            for (it, &j) in self.remaining.iter().enumerate() {
                let r = min_val + c[i * nc + j] - self.u[i] - self.v[j];
                if r < self.spc[j] {
                    self.path[j] = i;
                    self.spc[j] = r;
                }
                if self.spc[j] < lowest || (self.spc[j] == lowest && self.row4col[j] == NONE) {
                    lowest = self.spc[j];
                    index = it;
                }
            }
            min_val = lowest;
            if min_val == f64::INFINITY || index == NONE {
                return None;
            }
            let j = self.remaining[index];
            self.sc[j] = true;
            self.remaining.swap_remove(index);
            if self.row4col[j] == NONE {
                return Some((j, min_val));
            }
            i = self.row4col[j];
        }
    }

    /// Adds row `cur_row` to the assignment; `None` when it cannot be assigned.
    fn add_row(&mut self, c: &[f64], cur_row: usize) -> Option<()> {
        let (sink, min_val) = self.shortest_path(c, cur_row)?;
        self.u[cur_row] += min_val;
        for i in 0..self.u.len() {
            if self.sr[i] && i != cur_row {
                self.u[i] += min_val - self.spc[self.col4row[i]];
            }
        }
        for j in 0..self.nc {
            if self.sc[j] {
                self.v[j] -= min_val - self.spc[j];
            }
        }
        let mut j = sink;
        loop {
            let i = self.path[j];
            self.row4col[j] = i;
            std::mem::swap(&mut self.col4row[i], &mut j);
            if i == cur_row {
                return Some(());
            }
        }
    }
}

#[cfg(test)]
mod tests {
    #![allow(clippy::unwrap_used, clippy::expect_used)]
    use super::*;

    /// Brute force over all injective maps (small matrices only).
    fn brute(cost: &[f64], nr: usize, nc: usize) -> f64 {
        fn rec(c: &[f64], nr: usize, nc: usize, i: usize, used: &mut Vec<bool>) -> f64 {
            if i == nr {
                return 0.0;
            }
            let mut best = f64::INFINITY;
            for j in 0..nc {
                if !used[j] {
                    used[j] = true;
                    best = best.min(c[i * nc + j] + rec(c, nr, nc, i + 1, used));
                    used[j] = false;
                }
            }
            best
        }
        if nr <= nc {
            rec(cost, nr, nc, 0, &mut vec![false; nc])
        } else {
            let mut t = vec![0.0; nr * nc];
            for i in 0..nr {
                for j in 0..nc {
                    t[j * nr + i] = cost[i * nc + j];
                }
            }
            rec(&t, nc, nr, 0, &mut vec![false; nr])
        }
    }

    #[test]
    fn scipy_docstring_example() {
        let c = [4.0, 1.0, 3.0, 2.0, 0.0, 5.0, 3.0, 2.0, 2.0];
        let a = linear_sum_assignment(&c, 3, 3, false).unwrap();
        assert_eq!(a.rows, vec![0, 1, 2]);
        assert_eq!(a.cols, vec![1, 0, 2]);
        assert_eq!(a.cost(&c, 3), 5.0);
    }

    #[test]
    fn constant_matrix_gives_identity() {
        let c = vec![1.0; 16];
        let a = linear_sum_assignment(&c, 4, 4, false).unwrap();
        assert_eq!(a.cols, vec![0, 1, 2, 3]);
    }

    #[test]
    fn tall_matrix_rows_sorted() {
        // 3 rows, 2 columns: rows 2 and 0 are the cheap ones.
        let c = [1.0, 9.0, 9.0, 9.0, 9.0, 0.0];
        let a = linear_sum_assignment(&c, 3, 2, false).unwrap();
        assert_eq!(a.rows, vec![0, 2]);
        assert_eq!(a.cols, vec![0, 1]);
    }

    #[test]
    fn maximize_negates() {
        let c = [4.0, 1.0, 3.0, 2.0, 0.0, 5.0, 3.0, 2.0, 2.0];
        let a = linear_sum_assignment(&c, 3, 3, true).unwrap();
        assert_eq!(a.cost(&c, 3), 11.0);
    }

    #[test]
    fn random_matrices_are_optimal() {
        // A small LCG: no dependency needed for uniform test data.
        let mut s: u64 = 12345;
        let mut next = || {
            s = s
                .wrapping_mul(6364136223846793005)
                .wrapping_add(1442695040888963407);
            (s >> 33) as f64 / f64::from(1u32 << 31)
        };
        for nr in 1..=5 {
            for nc in 1..=5 {
                for _ in 0..20 {
                    let c: Vec<f64> = (0..nr * nc).map(|_| (next() * 10.0).floor()).collect();
                    let a = linear_sum_assignment(&c, nr, nc, false).unwrap();
                    assert_eq!(a.rows.len(), nr.min(nc));
                    assert!(a.rows.windows(2).all(|w| w[0] < w[1]));
                    let mut cols = a.cols.clone();
                    cols.sort_unstable();
                    cols.dedup();
                    assert_eq!(cols.len(), a.cols.len(), "columns used twice");
                    assert_eq!(a.cost(&c, nc), brute(&c, nr, nc), "{nr}×{nc} {c:?}");
                }
            }
        }
    }

    #[test]
    fn empty_and_bad_inputs() {
        assert_eq!(
            linear_sum_assignment(&[], 0, 3, false).unwrap(),
            Assignment::default()
        );
        assert!(matches!(
            linear_sum_assignment(&[1.0, 2.0], 2, 2, false),
            Err(Error::Shape { .. })
        ));
        let e = linear_sum_assignment(&[1.0, f64::NAN, 2.0, 3.0], 2, 2, false).unwrap_err();
        assert!(
            matches!(e, Error::InvalidCost { row: 0, col: 1, .. }),
            "{e}"
        );
        let e =
            linear_sum_assignment(&[1.0, 2.0, f64::NEG_INFINITY, 3.0], 2, 2, false).unwrap_err();
        assert!(
            matches!(e, Error::InvalidCost { row: 1, col: 0, .. }),
            "{e}"
        );
        let e = linear_sum_assignment(&[1.0, 2.0, f64::INFINITY, 3.0], 2, 2, true).unwrap_err();
        assert!(
            matches!(e, Error::InvalidCost { row: 1, col: 0, .. }),
            "{e}"
        );
        let inf = f64::INFINITY;
        let e = linear_sum_assignment(&[1.0, inf, 2.0, inf], 2, 2, false).unwrap_err();
        assert!(matches!(e, Error::Infeasible { .. }), "{e}");
        // +∞ forbids a pair but a finite assignment exists.
        let a = linear_sum_assignment(&[inf, 1.0, 2.0, inf], 2, 2, false).unwrap();
        assert_eq!(a.cols, vec![1, 0]);
    }
}
