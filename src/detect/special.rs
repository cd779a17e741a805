//! Special functions the detectors need, written out here (no numerics crate):
//! ln Γ (Student-t predictive of BOCPD model B), the regularized incomplete
//! gamma functions P(a, x) and Q(a, x) = 1 − P(a, x), and the χ² upper-tail
//! quantile that sets the receiver's residual-test threshold (threshold.rs).
//!
//! Formulas (public, cited per function):
//! - ln Γ(x): Lanczos approximation with g = 7, n = 9 (Lanczos 1964; the
//!   coefficients are Godfrey's, as tabulated e.g. in Press et al.,
//!   *Numerical Recipes* 3rd ed. §6.1 and on Wikipedia "Lanczos
//!   approximation"); relative error below 1e-15 for x ≥ 0.5, and the
//!   reflection formula Γ(x)Γ(1−x) = π / sin(πx) below.
//! - P(a, x) by its power series x^a e^{−x} / Γ(a+1) · Σ x^n / ((a+1)…(a+n))
//!   for x < a + 1, and Q(a, x) by Legendre's continued fraction
//!   e^{−x} x^a / Γ(a) · 1/(x + 1 − a − 1·(1−a)/(x + 3 − a − …)) evaluated with
//!   the modified Lentz method otherwise (Numerical Recipes §6.2; Abramowitz &
//!   Stegun 6.5.29 and 6.5.31).
//! - The χ² quantile: χ²_k has CDF P(k/2, x/2), so the upper-tail quantile
//!   x with Pr(χ²_k > x) = p solves Q(k/2, x/2) = p; solved by bracketing and
//!   bisection (Q is strictly decreasing in x) to f64 resolution, then one
//!   Newton polish with dQ/dx = −x^{a−1} e^{−x} / Γ(a).

use std::f64::consts::PI;

/// Lanczos coefficients for g = 7, n = 9 (Godfrey).
const LANCZOS_G: f64 = 7.0;
const LANCZOS_COEF: [f64; 9] = [
    0.999_999_999_999_809_9,
    676.520_368_121_885_1,
    -1_259.139_216_722_402_8,
    771.323_428_777_653_1,
    -176.615_029_162_140_6,
    12.507_343_278_686_905,
    -0.138_571_095_265_720_12,
    9.984_369_578_019_572e-6,
    1.505_632_735_149_311_6e-7,
];

/// ln Γ(x) for x > 0 (and for negative non-integers, ln |Γ(x)|).
///
/// Returns +∞ at the poles (0, −1, −2, …) and NaN for NaN.
pub fn ln_gamma(x: f64) -> f64 {
    if x.is_nan() {
        return f64::NAN;
    }
    if x <= 0.0 && x == x.floor() {
        return f64::INFINITY;
    }
    if x < 0.5 {
        // Reflection: Γ(x) Γ(1 − x) = π / sin(π x).
        let s = (PI * x).sin().abs();
        return PI.ln() - s.ln() - ln_gamma(1.0 - x);
    }
    let z = x - 1.0;
    let mut sum = LANCZOS_COEF[0];
    for (i, c) in LANCZOS_COEF.iter().enumerate().skip(1) {
        sum += c / (z + i as f64);
    }
    let t = z + LANCZOS_G + 0.5;
    0.5 * (2.0 * PI).ln() + (z + 0.5) * t.ln() - t + sum.ln()
}

const EPS: f64 = 1e-16;
const MAX_ITER: usize = 10_000;
/// Smallest magnitude allowed in the Lentz recursion (avoids division by 0).
const TINY: f64 = 1e-300;

/// Series for P(a, x) (valid and fast for x < a + 1).
fn gamma_p_series(a: f64, x: f64) -> f64 {
    let mut ap = a;
    let mut term = 1.0 / a;
    let mut sum = term;
    for _ in 0..MAX_ITER {
        ap += 1.0;
        term *= x / ap;
        sum += term;
        if term.abs() < sum.abs() * EPS {
            break;
        }
    }
    (sum.ln() - x + a * x.ln() - ln_gamma(a)).exp()
}

/// Continued fraction for Q(a, x) (valid and fast for x ≥ a + 1).
fn gamma_q_cf(a: f64, x: f64) -> f64 {
    let mut b = x + 1.0 - a;
    let mut c = 1.0 / TINY;
    let mut d = 1.0 / b;
    let mut h = d;
    for i in 1..MAX_ITER {
        let an = -(i as f64) * (i as f64 - a);
        b += 2.0;
        d = an * d + b;
        if d.abs() < TINY {
            d = TINY;
        }
        c = b + an / c;
        if c.abs() < TINY {
            c = TINY;
        }
        d = 1.0 / d;
        let del = d * c;
        h *= del;
        if (del - 1.0).abs() < EPS {
            break;
        }
    }
    (-x + a * x.ln() - ln_gamma(a)).exp() * h
}

/// Regularized lower incomplete gamma P(a, x) = γ(a, x) / Γ(a), for a > 0,
/// x ≥ 0. NaN outside that domain.
pub fn gamma_p(a: f64, x: f64) -> f64 {
    if a.is_nan() || x.is_nan() || a <= 0.0 || x < 0.0 {
        return f64::NAN;
    }
    if x == 0.0 {
        return 0.0;
    }
    if x.is_infinite() {
        return 1.0;
    }
    if x < a + 1.0 {
        gamma_p_series(a, x)
    } else {
        1.0 - gamma_q_cf(a, x)
    }
}

/// Regularized upper incomplete gamma Q(a, x) = 1 − P(a, x), computed
/// directly in the upper tail (no cancellation), for a > 0, x ≥ 0.
pub fn gamma_q(a: f64, x: f64) -> f64 {
    if a.is_nan() || x.is_nan() || a <= 0.0 || x < 0.0 {
        return f64::NAN;
    }
    if x == 0.0 {
        return 1.0;
    }
    if x.is_infinite() {
        return 0.0;
    }
    if x < a + 1.0 {
        1.0 - gamma_p_series(a, x)
    } else {
        gamma_q_cf(a, x)
    }
}

/// Survival function of χ² with `dof` degrees of freedom: Pr(χ²_dof > x).
pub fn chi2_sf(x: f64, dof: f64) -> f64 {
    if x <= 0.0 {
        return 1.0;
    }
    gamma_q(0.5 * dof, 0.5 * x)
}

/// The upper-tail χ² quantile: the x with Pr(χ²_dof > x) = `p_upper`.
///
/// This is the residual-test threshold at false-alarm probability
/// `p_upper`. Returns `None` unless `dof > 0` and `0 < p_upper < 1`.
pub fn chi2_isf(p_upper: f64, dof: f64) -> Option<f64> {
    if !(dof > 0.0 && dof.is_finite() && p_upper > 0.0 && p_upper < 1.0) {
        return None;
    }
    let a = 0.5 * dof;
    // Solve Q(a, y) = p for y = x / 2. Bracket: Q(a, 0) = 1 > p; grow hi.
    let mut lo = 0.0_f64;
    let mut hi = a.max(1.0);
    let mut grow = 0;
    while gamma_q(a, hi) > p_upper {
        lo = hi;
        hi *= 2.0;
        grow += 1;
        if grow > 2_000 {
            return None;
        }
    }
    for _ in 0..200 {
        let mid = 0.5 * (lo + hi);
        if mid <= lo || mid >= hi {
            break;
        }
        if gamma_q(a, mid) > p_upper {
            lo = mid;
        } else {
            hi = mid;
        }
    }
    let mut y = 0.5 * (lo + hi);
    // One Newton step on Q(a, y) − p; dQ/dy = −y^{a−1} e^{−y} / Γ(a).
    let dq = -((a - 1.0) * y.ln() - y - ln_gamma(a)).exp();
    if dq.is_finite() && dq != 0.0 {
        let step = (gamma_q(a, y) - p_upper) / dq;
        let y_new = y - step;
        if y_new > lo && y_new < hi {
            y = y_new;
        }
    }
    Some(2.0 * y)
}

#[cfg(test)]
mod tests {
    use super::*;

    fn rel(a: f64, b: f64) -> f64 {
        ((a - b) / b).abs()
    }

    #[test]
    fn ln_gamma_known_values() {
        // Γ(n) = (n − 1)! and Γ(1/2) = √π.
        let mut fact = 1.0_f64;
        for n in 1..30 {
            if n > 1 {
                fact *= (n - 1) as f64;
            }
            assert!(rel(ln_gamma(n as f64).exp(), fact) < 1e-13, "n = {n}");
        }
        assert!((ln_gamma(0.5) - 0.5 * PI.ln()).abs() < 1e-14);
        // Γ(0.1) = 9.513507698668732 (A&S table 6.1 / DLMF).
        assert!(rel(ln_gamma(0.1).exp(), 9.513_507_698_668_732) < 1e-13);
        // ln Γ(100.5), from ln Γ(100) + the ratio identity checked elsewhere:
        // ln Γ(x + 1) = ln x + ln Γ(x).
        for &x in &[0.3, 1.7, 12.25, 100.5, 1e4 + 0.5] {
            assert!(
                (ln_gamma(x + 1.0) - x.ln() - ln_gamma(x)).abs()
                    < 1e-11 * ln_gamma(x).abs().max(1.0)
            );
        }
        assert_eq!(ln_gamma(0.0), f64::INFINITY);
    }

    #[test]
    fn incomplete_gamma_known_values() {
        // P(1, x) = 1 − e^{−x}.
        for &x in &[0.01, 0.5, 1.0, 3.0, 10.0, 40.0] {
            assert!((gamma_p(1.0, x) - (1.0 - (-x).exp())).abs() < 1e-14);
            assert!(rel(gamma_q(1.0, x), (-x).exp()) < 1e-12);
        }
        // P(1/2, x) = erf(√x): erf(1) = 0.8427007929497149.
        assert!((gamma_p(0.5, 1.0) - 0.842_700_792_949_714_9).abs() < 1e-14);
        // Q(a, x) for integer a: e^{−x} Σ_{k<a} x^k / k!.
        let (a, x) = (5.0_f64, 7.5_f64);
        let mut s = 0.0;
        let mut term = 1.0;
        for k in 0..5 {
            if k > 0 {
                term *= x / k as f64;
            }
            s += term;
        }
        assert!(rel(gamma_q(a, x), (-x).exp() * s) < 1e-13);
        assert!(gamma_p(-1.0, 1.0).is_nan());
    }

    #[test]
    fn chi2_quantiles_match_tables() {
        // Upper-tail critical values (NIST/SEMATECH e-Handbook table 1.3.6.7.4).
        let table = [
            (0.05, 1.0, 3.841),
            (0.01, 1.0, 6.635),
            (0.05, 4.0, 9.488),
            (0.001, 4.0, 18.467),
            (0.01, 10.0, 23.209),
            (0.05, 30.0, 43.773),
        ];
        for (p, k, x) in table {
            let q = chi2_isf(p, k).unwrap();
            assert!((q - x).abs() < 1e-3, "p={p} k={k}: {q} vs {x}");
            assert!((chi2_sf(q, k) - p).abs() < 1e-13 * p.max(1e-3) * 1e3);
        }
        // Deep tail: Pr(χ²_1 > x) = erfc(√(x/2)); at P_fa = 1e-7, x = 28.37399...
        let q = chi2_isf(1e-7, 1.0).unwrap();
        assert!(rel(chi2_sf(q, 1.0), 1e-7) < 1e-9);
        assert!(chi2_isf(0.0, 3.0).is_none());
        assert!(chi2_isf(0.1, 0.0).is_none());
    }
}
