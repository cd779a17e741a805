//! A cheaper branch-free e^x for x ≤ 0, for the inner loop of BOCPD's
//! log-sum-exp (the normaliser of paper eq 19, S = e^{max} Σ_l e^{a_l − max}).
//!
//! Method: Cody–Waite range reduction (Cody & Waite 1980, "Software Manual
//! for the Elementary Functions"): x = k ln 2 + r with k = round(x / ln 2),
//! |r| ≤ ln 2 / 2, ln 2 split into fdlibm's two constants so that k·ln2_hi is
//! exact; then e^r ≈ 1 + r + r² q(r) with q of degree 9 the Chebyshev
//! interpolant (near-minimax; Trefethen, "Approximation Theory and
//! Approximation Practice", ch. 4 and 16) of (e^r − 1 − r)/r² on
//! [−1.0005·ln 2/2, 1.0005·ln 2/2], its monomial coefficients solved exactly
//! (rational arithmetic, 60-digit e^r) and rounded to f64 — the script is in
//! notes/perf.md. Truncation error of the f64-rounded polynomial ≤ 1.7e−17
//! relative (eps/13), so the result is within ~1 ulp of e^x (test below: ≤ 2
//! eps against `f64::exp`). The leading two coefficients are exactly 1, so
//! e^0 = 1 exactly (BOCPD's sum of exps is ≥ 1 because of that).
//!
//! Degree 11 in total against the degree-13 Taylor series this replaced: 24
//! multiply/adds per value by Estrin's scheme instead of 29, same accuracy class. 2^k is assembled in the
//! exponent bits via the 1.5·2^52 rounding trick (no float→int conversion,
//! which SSE2 cannot vectorise for 64-bit integers), so a loop over a slice
//! autovectorises. Inputs below −708 are clamped to −708 (e^{−708} ≈ 3e−308
//! instead of a subnormal or zero; immaterial against a term equal to 1).
//! Positive inputs are not supported (wrong above 709).

/// fdlibm's ln 2 split: ln2_hi has 32 trailing zero bits, so k·ln2_hi is exact.
const LN2_HI: f64 = f64::from_bits(0x3fe6_2e42_fee0_0000);
const LN2_LO: f64 = f64::from_bits(0x3dea_39ef_3579_3c76);
/// 1.5 · 2^52: adding it rounds to an integer held in the low mantissa bits.
const MAGIC: f64 = 6_755_399_441_055_744.0;

/// e^r ≈ Σ C[n] r^n on |r| ≤ ln 2 / 2 (C[0] = C[1] = 1, the rest the
/// Chebyshev fit described in the module docs).
const C: [f64; 12] = [
    1.0,
    1.0,
    0.500_000_000_000_000_1,
    0.166_666_666_666_666_69,
    0.041_666_666_666_623_99,
    0.008_333_333_333_330_051,
    0.001_388_888_891_728_179_4,
    0.000_198_412_698_631_059_68,
    2.480_152_119_021_773e-5,
    2.755_726_837_868_419_2e-6,
    2.762_013_871_973_399_4e-7,
    2.510_042_415_700_506_7e-8,
];

/// e^x for x ≤ 0 (see the module docs for the method and its accuracy).
#[inline(always)]
pub fn exp_nonpos(x: f64) -> f64 {
    let x = x.max(-708.0);
    let t = x * std::f64::consts::LOG2_E + MAGIC;
    let k = t - MAGIC;
    let r = (x - k * LN2_HI) - k * LN2_LO;
    // Estrin: pairs, then r², r⁴.
    let r2 = r * r;
    let r4 = r2 * r2;
    let p01 = C[0] + C[1] * r;
    let p23 = C[2] + C[3] * r;
    let p45 = C[4] + C[5] * r;
    let p67 = C[6] + C[7] * r;
    let p89 = C[8] + C[9] * r;
    let p1011 = C[10] + C[11] * r;
    let p0_3 = p01 + r2 * p23;
    let p4_7 = p45 + r2 * p67;
    let p8_11 = p89 + r2 * p1011;
    let p = p0_3 + r4 * (p4_7 + r4 * p8_11);
    // The low 12 bits of t's bits hold k (two's complement); k + 1023 ∈ [2, 1023].
    let scale = f64::from_bits(t.to_bits().wrapping_add(1023) << 52);
    p * scale
}

/// Σ e^{a − m} over `v` (every a ≤ m) by [`exp_nonpos`], in eight
/// independent accumulators so the exponentials pipeline and vectorise.
pub fn sum_exp_below(v: &[f64], m: f64) -> f64 {
    let mut acc = [0.0_f64; 8];
    let (chunks, rest) = v.as_chunks::<8>();
    for ch in chunks {
        for (s, a) in acc.iter_mut().zip(ch) {
            *s += exp_nonpos(a - m);
        }
    }
    let mut sum = acc.iter().sum::<f64>();
    for a in rest {
        sum += exp_nonpos(a - m);
    }
    sum
}

#[cfg(test)]
mod tests {
    use super::*;
    use driftguard_sitl::rng;

    #[test]
    fn within_two_ulp_of_libm() {
        let mut r = rng::seeded(7);
        let mut xs: Vec<f64> = (0..200_000).map(|_| -rng::uniform(&mut r) * 40.0).collect();
        xs.extend((0..50_000).map(|_| -rng::uniform(&mut r) * 708.0));
        xs.extend([
            0.0,
            -0.0,
            -1e-300,
            -0.5 * std::f64::consts::LN_2,
            -707.9,
            -708.0,
        ]);
        let mut worst = 0.0_f64;
        for x in xs {
            let want = x.exp();
            worst = worst.max(((exp_nonpos(x) - want) / want).abs());
        }
        assert!(worst < 2.0 * f64::EPSILON, "worst relative error {worst:e}");
    }

    #[test]
    fn exact_at_zero_clamped_below_minus_708_and_sums() {
        assert_eq!(exp_nonpos(0.0), 1.0);
        assert_eq!(exp_nonpos(-1e6), exp_nonpos(-708.0));
        assert!(exp_nonpos(-708.0) > 0.0);
        let v: Vec<f64> = (0..21).map(|i| -(i as f64) * 0.37).collect();
        let want: f64 = v.iter().map(|a| (a + 0.5).exp()).sum();
        let got = sum_exp_below(&v, -0.5);
        assert!(((got - want) / want).abs() < 1e-15, "{got} vs {want}");
    }
}
