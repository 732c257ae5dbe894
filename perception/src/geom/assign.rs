//! Optimal rectangular assignment: the minimum-total-cost matching of rows to columns.
//!
//! Shortest augmenting paths with row and column potentials (the Hungarian method in the
//! Jonker-Volgenant formulation), `O(n^2 m)` for `n <= m`. No crate on the registry fitted:
//! `pathfinding::kuhn_munkres` wants integer (`Ord`) weights, and scaling `f64` costs to integers
//! loses ties and precision. Ties resolve to the lowest column index, so the result is a pure
//! function of the matrix.

/// Errors of [`min_cost_assignment`].
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum AssignError {
    /// The cost slice does not hold `rows * cols` entries.
    #[error("cost matrix has {len} entries, expected {rows} x {cols}")]
    Shape {
        /// Entries given.
        len: usize,
        /// Rows asked for.
        rows: usize,
        /// Columns asked for.
        cols: usize,
    },
    /// A cost is NaN or infinite (forbid a pair with a large finite cost instead).
    #[error("cost at row {row}, column {col} is not finite: {value}")]
    NonFinite {
        /// Row of the entry.
        row: usize,
        /// Column of the entry.
        col: usize,
        /// The entry.
        value: f64,
    },
}

/// Assigns rows to columns so that the summed cost is minimal; `cost` is row-major `rows x cols`.
///
/// Returns, per row, its column. When `rows <= cols` every row gets a column; otherwise every
/// column gets a row and the remaining rows get `None`. Callers gate afterwards: an entry they
/// consider infeasible should carry a cost that makes leaving it out no worse (see the tracker).
pub fn min_cost_assignment(
    cost: &[f64],
    rows: usize,
    cols: usize,
) -> Result<Vec<Option<usize>>, AssignError> {
    if cost.len() != rows * cols {
        return Err(AssignError::Shape {
            len: cost.len(),
            rows,
            cols,
        });
    }
    if let Some(k) = cost.iter().position(|c| !c.is_finite()) {
        return Err(AssignError::NonFinite {
            row: k / cols,
            col: k % cols,
            value: cost[k],
        });
    }
    if rows == 0 || cols == 0 {
        return Ok(vec![None; rows]);
    }
    if rows <= cols {
        Ok(solve_wide(|i, j| cost[i * cols + j], rows, cols))
    } else {
        let col_to_row = solve_wide(|i, j| cost[j * cols + i], cols, rows);
        let mut row_to_col = vec![None; rows];
        for (c, r) in col_to_row.into_iter().enumerate() {
            if let Some(r) = r {
                row_to_col[r] = Some(c);
            }
        }
        Ok(row_to_col)
    }
}

/// The solver proper for `n <= m`; indices below are 1-based with 0 as the virtual start column.
fn solve_wide(a: impl Fn(usize, usize) -> f64, n: usize, m: usize) -> Vec<Option<usize>> {
    let mut u = vec![0.0f64; n + 1];
    let mut v = vec![0.0f64; m + 1];
    // p[j]: the row (1-based, 0 = none) assigned to column j; way[j]: previous column on the path.
    let mut p = vec![0usize; m + 1];
    let mut way = vec![0usize; m + 1];
    let mut minv = vec![0.0f64; m + 1];
    let mut used = vec![false; m + 1];
    for i in 1..=n {
        p[0] = i;
        let mut j0 = 0usize;
        minv.fill(f64::INFINITY);
        used.fill(false);
        loop {
            used[j0] = true;
            let i0 = p[j0];
            let mut delta = f64::INFINITY;
            let mut j1 = 0usize;
            for j in 1..=m {
                if used[j] {
                    continue;
                }
                let reduced = a(i0 - 1, j - 1) - u[i0] - v[j];
                if reduced < minv[j] {
                    minv[j] = reduced;
                    way[j] = j0;
                }
                if minv[j] < delta {
                    delta = minv[j];
                    j1 = j;
                }
            }
            if j1 == 0 {
                // Unreachable with finite costs and n <= m; bail out rather than loop.
                break;
            }
            for j in 0..=m {
                if used[j] {
                    u[p[j]] += delta;
                    v[j] -= delta;
                } else {
                    minv[j] -= delta;
                }
            }
            j0 = j1;
            if p[j0] == 0 {
                break;
            }
        }
        // Flip the augmenting path.
        while j0 != 0 {
            let j1 = way[j0];
            p[j0] = p[j1];
            j0 = j1;
        }
    }
    let mut row_to_col = vec![None; n];
    for j in 1..=m {
        if p[j] != 0 {
            row_to_col[p[j] - 1] = Some(j - 1);
        }
    }
    row_to_col
}

#[cfg(test)]
mod tests {
    use super::*;
    use rand::{Rng, SeedableRng};
    use rand_chacha::ChaCha8Rng;

    /// Seed of the random matrices of the brute-force differential test.
    const ASSIGN_ORACLE_SEED: u64 = 0xa55_1947;

    /// Minimal total cost over every injective assignment of the smaller side, by enumeration.
    fn brute_force(cost: &[f64], rows: usize, cols: usize) -> f64 {
        fn go(cost: &[f64], rows: usize, cols: usize, r: usize, used: &mut Vec<bool>) -> f64 {
            if r == rows {
                return 0.0;
            }
            let mut best = f64::INFINITY;
            for c in 0..cols {
                if !used[c] {
                    used[c] = true;
                    best = best.min(cost[r * cols + c] + go(cost, rows, cols, r + 1, used));
                    used[c] = false;
                }
            }
            best
        }
        if rows <= cols {
            go(cost, rows, cols, 0, &mut vec![false; cols])
        } else {
            let t: Vec<f64> = (0..cols)
                .flat_map(|c| (0..rows).map(move |r| (r, c)))
                .map(|(r, c)| cost[r * cols + c])
                .collect();
            go(&t, cols, rows, 0, &mut vec![false; rows])
        }
    }

    fn total(cost: &[f64], cols: usize, asg: &[Option<usize>]) -> f64 {
        asg.iter()
            .enumerate()
            .filter_map(|(r, c)| c.map(|c| cost[r * cols + c]))
            .sum()
    }

    #[test]
    fn matches_brute_force_on_random_small_matrices() {
        let mut rng = ChaCha8Rng::seed_from_u64(ASSIGN_ORACLE_SEED);
        for trial in 0..600 {
            let rows = rng.gen_range(1..=6);
            let cols = rng.gen_range(1..=6);
            // Every third matrix has small integer costs, so ties are frequent.
            let cost: Vec<f64> = (0..rows * cols)
                .map(|_| {
                    if trial % 3 == 0 {
                        f64::from(rng.gen_range(-2i32..3))
                    } else {
                        rng.gen_range(-5.0..5.0)
                    }
                })
                .collect();
            let asg = min_cost_assignment(&cost, rows, cols).unwrap();
            assert_eq!(asg.len(), rows);
            let assigned: Vec<usize> = asg.iter().flatten().copied().collect();
            assert_eq!(assigned.len(), rows.min(cols), "not a full assignment");
            let mut distinct = assigned.clone();
            distinct.sort_unstable();
            distinct.dedup();
            assert_eq!(distinct.len(), assigned.len(), "column used twice");
            let oracle = brute_force(&cost, rows, cols);
            let got = total(&cost, cols, &asg);
            assert!(
                (got - oracle).abs() < 1e-9,
                "trial {trial}: {rows}x{cols} got {got}, optimum {oracle}: {cost:?}"
            );
        }
    }

    #[test]
    fn picks_the_anti_diagonal_when_greedy_would_fail() {
        // Greedy takes (0, 0) = 1 and is left with (1, 1) = 10; the optimum is 2 + 2.
        let cost = [1.0, 2.0, 2.0, 10.0];
        assert_eq!(
            min_cost_assignment(&cost, 2, 2).unwrap(),
            [Some(1), Some(0)]
        );
    }

    #[test]
    fn tall_matrix_leaves_extra_rows_unassigned() {
        let cost = [5.0, 1.0, 0.0];
        assert_eq!(
            min_cost_assignment(&cost, 3, 1).unwrap(),
            [None, None, Some(0)]
        );
        assert_eq!(min_cost_assignment(&[], 2, 0).unwrap(), [None, None]);
    }

    #[test]
    fn rejects_wrong_shape_and_non_finite_costs() {
        assert!(matches!(
            min_cost_assignment(&[1.0; 5], 2, 3),
            Err(AssignError::Shape { len: 5, .. })
        ));
        assert!(matches!(
            min_cost_assignment(&[1.0, f64::NAN, 0.0, 0.0], 2, 2),
            Err(AssignError::NonFinite { row: 0, col: 1, .. })
        ));
    }
}
