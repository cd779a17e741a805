//! Row-major f32 GEMM on plain slices: `C ← α·op(A)·op(B) + β·C`.
//!
//! This is the one matrix-multiply entry point of [`crate::nn`] (the MLPs here
//! and the LSTM autoencoder in `detect` both call it). The workspace forbids
//! `unsafe`, and `matrixmultiply::sgemm` is an `unsafe fn`, so the call goes
//! through nalgebra's strided matrix views: for `f32` matrices with every
//! dimension above 5, nalgebra's `gemm` forwards the views' pointers and
//! strides straight to `matrixmultiply::sgemm` (nalgebra 0.33
//! `base/blas_uninit.rs`). Shapes with a dimension ≤ 5 (the actor's 3-wide
//! output, the critic's 1-wide one) use a plain triple loop here instead:
//! nalgebra's own small-matrix fallback mis-handles strided views. Either way
//! the result is a deterministic function of the inputs on a given machine
//! (matrixmultiply's threading feature is off).
//!
//! Layout: every matrix is a dense row-major slice. A transposed operand is
//! the same slice viewed with swapped strides; nothing is copied.

use nalgebra::{DMatrixView, DMatrixViewMut, Dyn};

use super::NnError;

/// Whether an operand enters the product as stored or transposed.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Op {
    /// Use the matrix as stored.
    N,
    /// Use its transpose.
    T,
}

/// `C ← α·op(A)·op(B) + β·C` with `op(A)` of shape `m × k`, `op(B)` of shape
/// `k × n` and `C` of shape `m × n`, all row-major.
///
/// `a` holds A as stored: `m × k` for [`Op::N`], `k × m` for [`Op::T`];
/// likewise `b` holds `k × n` or `n × k`. With `β = 0` the old contents of `c`
/// are ignored (they may be anything, NaN included).
///
/// # Errors
/// [`NnError::Shape`] if a slice length does not match its stated shape.
#[allow(clippy::too_many_arguments)]
pub fn gemm(
    m: usize,
    k: usize,
    n: usize,
    alpha: f32,
    a: &[f32],
    op_a: Op,
    b: &[f32],
    op_b: Op,
    beta: f32,
    c: &mut [f32],
) -> Result<(), NnError> {
    check_len("gemm A", a.len(), m * k)?;
    check_len("gemm B", b.len(), k * n)?;
    check_len("gemm C", c.len(), m * n)?;
    if m == 0 || n == 0 {
        return Ok(());
    }
    if k == 0 {
        // Empty inner dimension: the product is zero.
        for x in c.iter_mut() {
            *x = if beta == 0.0 { 0.0 } else { beta * *x };
        }
        return Ok(());
    }
    if m <= SMALL_DIM || k <= SMALL_DIM || n <= SMALL_DIM {
        small_gemm(m, k, n, alpha, a, op_a, b, op_b, beta, c);
        return Ok(());
    }
    if beta == 0.0 {
        // nalgebra documents that C is not read when β = 0, but make it so
        // explicitly for NaN-filled scratch.
        c.fill(0.0);
    }
    // Row-major (rows, cols) has strides (cols, 1); its transpose (cols, rows)
    // has strides (1, cols).
    let av = match op_a {
        Op::N => view(a, m, k, k, 1),
        Op::T => view(a, m, k, 1, m),
    };
    let bv = match op_b {
        Op::N => view(b, k, n, n, 1),
        Op::T => view(b, k, n, 1, k),
    };
    let mut cv: DMatrixViewMut<'_, f32, Dyn, Dyn> =
        DMatrixViewMut::from_slice_with_strides_generic(c, Dyn(m), Dyn(n), Dyn(n), Dyn(1));
    cv.gemm(alpha, &av, &bv, beta);
    Ok(())
}

/// nalgebra hands a product to matrixmultiply only when every dimension
/// exceeds this (its `SMALL_DIM`).
const SMALL_DIM: usize = 5;

/// The triple loop for thin shapes (lengths already checked).
#[allow(clippy::too_many_arguments)]
fn small_gemm(
    m: usize,
    k: usize,
    n: usize,
    alpha: f32,
    a: &[f32],
    op_a: Op,
    b: &[f32],
    op_b: Op,
    beta: f32,
    c: &mut [f32],
) {
    for i in 0..m {
        for j in 0..n {
            let mut s = 0.0f32;
            for l in 0..k {
                let x = match op_a {
                    Op::N => a[i * k + l],
                    Op::T => a[l * m + i],
                };
                let y = match op_b {
                    Op::N => b[l * n + j],
                    Op::T => b[j * k + l],
                };
                s += x * y;
            }
            let cij = &mut c[i * n + j];
            *cij = if beta == 0.0 {
                alpha * s
            } else {
                alpha * s + beta * *cij
            };
        }
    }
}

fn view(
    data: &[f32],
    rows: usize,
    cols: usize,
    rs: usize,
    cs: usize,
) -> DMatrixView<'_, f32, Dyn, Dyn> {
    DMatrixView::from_slice_with_strides_generic(data, Dyn(rows), Dyn(cols), Dyn(rs), Dyn(cs))
}

pub(crate) fn check_len(what: &'static str, got: usize, want: usize) -> Result<(), NnError> {
    if got == want {
        Ok(())
    } else {
        Err(NnError::Shape { what, got, want })
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn naive(m: usize, k: usize, n: usize, a: &[f32], op_a: Op, b: &[f32], op_b: Op) -> Vec<f32> {
        let mut c = vec![0.0f32; m * n];
        for i in 0..m {
            for j in 0..n {
                let mut s = 0.0f64;
                for l in 0..k {
                    let x = match op_a {
                        Op::N => a[i * k + l],
                        Op::T => a[l * m + i],
                    };
                    let y = match op_b {
                        Op::N => b[l * n + j],
                        Op::T => b[j * k + l],
                    };
                    s += f64::from(x) * f64::from(y);
                }
                c[i * n + j] = s as f32;
            }
        }
        c
    }

    #[test]
    fn matches_naive_for_all_transposes_and_sizes() {
        let mut rng = driftguard_sitl::rng::seeded(5);
        for &(m, k, n) in &[(7, 9, 11), (64, 12, 64), (3, 8, 2), (1, 64, 1), (16, 6, 3)] {
            for op_a in [Op::N, Op::T] {
                for op_b in [Op::N, Op::T] {
                    let a: Vec<f32> = (0..m * k)
                        .map(|_| driftguard_sitl::rng::gaussian(&mut rng) as f32)
                        .collect();
                    let b: Vec<f32> = (0..k * n)
                        .map(|_| driftguard_sitl::rng::gaussian(&mut rng) as f32)
                        .collect();
                    let want = naive(m, k, n, &a, op_a, &b, op_b);
                    let mut c = vec![f32::NAN; m * n];
                    gemm(m, k, n, 1.0, &a, op_a, &b, op_b, 0.0, &mut c).unwrap();
                    for (x, y) in c.iter().zip(&want) {
                        assert!(
                            (x - y).abs() < 1e-4 * (1.0 + y.abs()),
                            "{m}x{k}x{n} {op_a:?}{op_b:?}: {x} vs {y}"
                        );
                    }
                    // Accumulate: C ← 2·AB + 0.5·C.
                    gemm(m, k, n, 2.0, &a, op_a, &b, op_b, 0.5, &mut c).unwrap();
                    for (x, y) in c.iter().zip(&want) {
                        assert!((x - 2.5 * y).abs() < 1e-3 * (1.0 + y.abs()));
                    }
                }
            }
        }
    }

    #[test]
    fn wrong_length_is_a_shape_error() {
        let a = [0.0; 6];
        let b = [0.0; 6];
        let mut c = [0.0; 4];
        let err = gemm(2, 3, 2, 1.0, &a[..5], Op::N, &b, Op::N, 0.0, &mut c).unwrap_err();
        assert!(matches!(
            err,
            NnError::Shape {
                what: "gemm A",
                got: 5,
                want: 6
            }
        ));
    }
}
