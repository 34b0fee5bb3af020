//! Linear least squares by Householder QR, for the cost model's fits (a few coefficients over
//! tens of measurements): `x` minimising `‖A·x − b‖₂`.

/// The least-squares solution of `a(i, j)·x[j] ≈ b(i)` for `rows ≥ cols`. Columns that are
/// linearly dependent give non-finite coefficients (the fits' callers check for those).
pub fn solve(rows: usize, cols: usize, a: impl Fn(usize, usize) -> f64, b: impl Fn(usize) -> f64) -> Vec<f64> {
    // Column-major copy: the reflections work down columns.
    let mut m: Vec<Vec<f64>> = (0..cols).map(|j| (0..rows).map(|i| a(i, j)).collect()).collect();
    let mut y: Vec<f64> = (0..rows).map(b).collect();
    for j in 0..cols.min(rows) {
        // The reflection that maps column j below the diagonal onto its first entry.
        let norm = m[j][j..].iter().map(|v| v * v).sum::<f64>().sqrt();
        if norm == 0.0 {
            continue;
        }
        let alpha = if m[j][j] > 0.0 { -norm } else { norm };
        let mut v: Vec<f64> = m[j][j..].to_vec();
        v[0] -= alpha;
        let vv: f64 = v.iter().map(|x| x * x).sum();
        let reflect = |col: &mut [f64]| {
            let s = 2.0 * v.iter().zip(col.iter()).map(|(p, q)| p * q).sum::<f64>() / vv;
            for (c, p) in col.iter_mut().zip(&v) {
                *c -= s * p;
            }
        };
        for col in m.iter_mut().skip(j) {
            reflect(&mut col[j..]);
        }
        reflect(&mut y[j..]);
    }
    // Back substitution on the upper triangle R·x = (Qᵀ·b)[..cols].
    let mut x = vec![0.0; cols];
    for j in (0..cols).rev() {
        let known: f64 = (j + 1..cols).map(|l| m[l][j] * x[l]).sum();
        x[j] = (y[j] - known) / m[j][j];
    }
    x
}

#[cfg(test)]
mod tests {
    use super::solve;

    #[test]
    fn an_exact_system_is_solved_exactly() {
        // y = 2 + 3t at t = 0..5.
        let x = solve(6, 2, |i, j| if j == 0 { 1.0 } else { i as f64 }, |i| 2.0 + 3.0 * i as f64);
        assert!((x[0] - 2.0).abs() < 1e-12 && (x[1] - 3.0).abs() < 1e-12, "{x:?}");
    }

    #[test]
    fn an_overdetermined_system_gives_the_normal_equations_solution() {
        // The mean of 1, 2, 6 is the least-squares constant.
        let b = [1.0, 2.0, 6.0];
        let x = solve(3, 1, |_, _| 1.0, |i| b[i]);
        assert!((x[0] - 3.0).abs() < 1e-12, "{x:?}");
        // A line through (0,0), (1,1), (2,3): slope 1.5, intercept −1/6.
        let b = [0.0, 1.0, 3.0];
        let x = solve(3, 2, |i, j| if j == 0 { 1.0 } else { i as f64 }, |i| b[i]);
        assert!((x[0] + 1.0 / 6.0).abs() < 1e-12 && (x[1] - 1.5).abs() < 1e-12, "{x:?}");
    }
}
