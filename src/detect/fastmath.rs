//! A cheaper branch-free e^x for x ≤ 0, for the inner loop of BOCPD's
//! log-sum-exp (the normaliser of paper eq 19, S = e^{max} Σ_l e^{a_l − max}).
//!
//! Method (table-driven, after Tang 1989, "Table-driven implementation of
//! the exponential function in IEEE floating-point arithmetic", ACM TOMS
//! 15(2)): with y = x · 256/ln 2 and k = round(y),
//! e^x = 2^{y/256} = 2^{⌊k/256⌋} · 2^{(k mod 256)/256} · 2^f, f = (y − k)/256,
//! |f| ≤ 1/512. The middle factor is a 256-entry table of 2^{j/256}
//! (correctly rounded, from 70-digit decimal arithmetic), 2^f is
//! 1 + f·q(f) with q of degree 3 the Chebyshev interpolant of (2^f − 1)/f
//! on [−1.0005/512, 1.0005/512] (monomial coefficients solved exactly in
//! rational arithmetic and rounded to f64: truncation error 4.8e−18
//! relative, eps/46), and 2^{⌊k/256⌋} is added straight into the exponent
//! bits. The script that produces the table and the coefficients is in
//! notes/perf.md.
//!
//! Accuracy: the one rounding of y = x·(256/ln 2) moves the result by up to
//! |x|·eps/2 relative, and the table entry, the polynomial and the last
//! multiply-add by about 1 ulp, so |exp_nonpos(x)/e^x − 1| ≤ eps·(1 + |x|)
//! (test below; measured worst 0.65 of that bound). In the log-sum-exp every
//! term is e^{a − max} ≤ 1 and the sum is ≥ 1, so the |x| part weighs at most
//! max_x |x| e^x = 1/e ulp per term: the normaliser is within a few ulp
//! times the number of terms, far below the 1e−9 the cross-check demands.
//!
//! Why this and not a plain polynomial: a degree-11 polynomial over
//! |r| ≤ ln 2 / 2 (the previous version, 24 multiply/adds per value) was
//! ≈ 55 % of BOCPD's time; the table brings the polynomial down to degree 4
//! (5 multiply/adds and one load) and the whole exponential from ≈ 3.6 ns to
//! ≈ 2.0 ns per value on this project's baseline x86-64 target (SSE2, no
//! FMA), measured in notes/perf.md. k is taken from the low mantissa bits of
//! y + 1.5·2^52 (no float→int conversion, which SSE2 cannot vectorise for
//! 64-bit integers). Inputs below −707 are clamped to −707 (e^{−707} ≈
//! 1e−307 instead of a subnormal or zero, so the exponent arithmetic stays
//! in the normal range; immaterial against a term equal to 1). Positive
//! inputs are not supported (wrong above 709). e^0 = 1 exactly (table entry
//! 0 is 1 and f = 0), so BOCPD's sum of exps is ≥ 1.

/// 1.5 · 2^52: adding it rounds to an integer held in the low mantissa bits.
const MAGIC: f64 = 6_755_399_441_055_744.0;

/// 256 / ln 2.
const SCALE: f64 = 256.0 * std::f64::consts::LOG2_E;

/// (2^f − 1)/f ≈ Q[0] + Q[1] f + Q[2] f² + Q[3] f³ on |f| ≤ 1/512 (the
/// Chebyshev fit described in the module docs).
const Q: [f64; 4] = [
    0.693_147_180_559_942_8,
    0.240_226_506_959_100_44,
    0.055_504_113_756_258_175,
    0.009_618_129_695_814_291,
];

/// 2^{j/256}, j = 0..256, each correctly rounded.
#[allow(
    clippy::excessive_precision,
    clippy::unreadable_literal,
    clippy::approx_constant // entry 128 is √2, correctly rounded like the rest
)]
#[rustfmt::skip]
const TABLE: [f64; 256] = [
    1.0, 1.0027112750502025, 1.0054299011128027, 1.0081558981184175,
    1.0108892860517005, 1.0136300849514894, 1.016378314910953, 1.019133996077738,
    1.0218971486541166, 1.0246677928971357, 1.0274459491187637, 1.030231637686041,
    1.0330248790212284, 1.0358256936019572, 1.0386341019613787, 1.041450124688316,
    1.0442737824274138, 1.0471050958792898, 1.0499440858006872, 1.0527907730046264,
    1.0556451783605572, 1.0585073227945128, 1.061377227289262, 1.0642549128844645,
    1.0671404006768237, 1.0700337118202419, 1.0729348675259756, 1.075843889062791,
    1.0787607977571199, 1.0816856149932152, 1.0846183622133092, 1.0875590609177697,
    1.0905077326652577, 1.0934643990728858, 1.0964290818163769, 1.099401802630222,
    1.102382583307841, 1.1053714457017412, 1.1083684117236787, 1.1113735033448175,
    1.1143867425958924, 1.1174081515673693, 1.1204377524096067, 1.12347556733302,
    1.1265216186082418, 1.129575928566288, 1.1326385195987192, 1.1357094141578055,
    1.1387886347566916, 1.1418762039695616, 1.1449721444318042, 1.148076478840179,
    1.1511892299529827, 1.154310420590216, 1.1574400736337511, 1.1605782120274988,
    1.1637248587775775, 1.1668800369524817, 1.1700437696832502, 1.1732160801636373,
    1.1763969916502812, 1.1795865274628758, 1.182784710984341, 1.1859915656609938,
    1.189207115002721, 1.1924313825831512, 1.1956643920398273, 1.1989061670743806,
    1.202156731452703, 1.2054161090051239, 1.2086843236265816, 1.2119613992768012,
    1.215247359980469, 1.2185422298274085, 1.2218460329727576, 1.2251587936371455,
    1.22848053610687, 1.2318112847340759, 1.2351510639369334, 1.2384998981998165,
    1.241857812073484, 1.245224830175258, 1.2486009771892048, 1.2519862778663162,
    1.255380757024691, 1.2587844395497165, 1.2621973503942507, 1.2656195145788063,
    1.2690509571917332, 1.2724917033894028, 1.275941778396392, 1.2794012075056693,
    1.2828700160787783, 1.2863482295460256, 1.2898358734066657, 1.2933329732290895,
    1.2968395546510096, 1.3003556433796506, 1.3038812651919358, 1.3074164459346773,
    1.3109612115247644, 1.3145155879493546, 1.318079601266064, 1.3216532776031575,
    1.3252366431597413, 1.3288297242059544, 1.3324325470831615, 1.3360451382041458,
    1.339667524053303, 1.3432997311868353, 1.3469417862329458, 1.3505937158920345,
    1.3542555469368927, 1.3579273062129011, 1.3616090206382248, 1.365300717204012,
    1.3690024229745905, 1.3727141650876684, 1.3764359707545302, 1.380167867260238,
    1.383909881963832, 1.387662042298529, 1.3914243757719262, 1.3951969099662003,
    1.3989796725383112, 1.4027726912202048, 1.4065759938190154, 1.4103896082172707,
    1.4142135623730951, 1.4180478843204152, 1.4218926021691656, 1.4257477441054942,
    1.42961333839197, 1.433489413367789, 1.4373759974489824, 1.4412731191286257,
    1.4451808069770467, 1.449099089642035, 1.4530279958490526, 1.4569675544014438,
    1.460917794180647, 1.4648787441464057, 1.4688504333369818, 1.4728328908693675,
    1.4768261459394993, 1.4808302278224719, 1.4848451658727524, 1.488870989524397,
    1.4929077282912648, 1.4969554117672355, 1.5010140696264256, 1.5050837316234065,
    1.5091644275934228, 1.5132561874526098, 1.5173590411982147, 1.5214730189088146,
    1.5255981507445384, 1.529734466947287, 1.533881997840956, 1.5380407738316568,
    1.5422108254079407, 1.5463921831410214, 1.550584877685, 1.5547889397770887,
    1.559004400237837, 1.5632312899713576, 1.567469639965553, 1.5717194812923414,
    1.5759808451078865, 1.5802537626528246, 1.5845382652524937, 1.588834384317164,
    1.593142151342267, 1.597461597908627, 1.6017927556826934, 1.606135656416771,
    1.6104903319492543, 1.6148568142048607, 1.6192351351948637, 1.6236253270173289,
    1.6280274218573478, 1.632441451987275, 1.6368674497669644, 1.6413054476440063,
    1.645755478153965, 1.6502175739206177, 1.6546917676561943, 1.6591780921616162,
    1.6636765803267364, 1.6681872651305825, 1.6727101796415966, 1.6772453570178785,
    1.681792830507429, 1.6863526334483934, 1.6909247992693053, 1.6955093614893326,
    1.7001063537185235, 1.7047158096580513, 1.709337763100463, 1.713972247929926,
    1.718619298122478, 1.723278947746274, 1.7279512309618377, 1.732636182022311,
    1.7373338352737062, 1.7420442251551564, 1.746767386199169, 1.7515033530318782,
    1.7562521603732995, 1.761013843037584, 1.7657884359332727, 1.7705759740635547,
    1.7753764925265212, 1.7801900265154245, 1.785016611318935, 1.789856282321401,
    1.7947090750031072, 1.7995750249405351, 1.804454167806624, 1.809346539371032,
    1.8142521755003989, 1.8191711121586085, 1.8241033854070534, 1.8290490314048973,
    1.8340080864093424, 1.8389805867758937, 1.843966568958626, 1.8489660695104508,
    1.8539791250833855, 1.8590057724288205, 1.864046048397789, 1.8690999899412386,
    1.8741676341103, 1.8792490180565602, 1.8843441790323345, 1.8894531543909392,
    1.8945759815869656, 1.8997126981765553, 1.9048633418176741, 1.9100279502703899,
    1.9152065613971474, 1.9203992131630474, 1.925605943636125, 1.930826790987627,
    1.9360617934922943, 1.9413109895286405, 1.9465744175792332, 1.9518521162309783,
    1.9571441241754002, 1.9624504802089273, 1.9677712232331759, 1.9731063922552343,
    1.978456026387951, 1.9838201648502194, 1.9891988469672663, 1.9945921121709402,
];

/// e^x for x ≤ 0 (see the module docs for the method and its accuracy).
#[inline(always)]
pub fn exp_nonpos(x: f64) -> f64 {
    // Written as a compare, not `f64::max`, so it is one `maxpd` (NaN is
    // not an input here: BOCPD refuses a step whose joint is not finite).
    let x = if x < -707.0 { -707.0 } else { x };
    let y = x * SCALE;
    let t = y + MAGIC;
    let k = t - MAGIC;
    let f = (y - k) * (1.0 / 256.0);
    // The low 52 bits of t's bits hold 2^51 + k; bits 0..8 are k mod 256,
    // bits 8..20 are ⌊k/256⌋ mod 2^12 (two's complement).
    let bits = t.to_bits();
    let tj = TABLE[(bits & 255) as usize];
    let f2 = f * f;
    let q = f2 * (Q[2] + f * Q[3]) + (Q[0] + f * Q[1]);
    let p = tj + (f * tj) * q;
    f64::from_bits(p.to_bits().wrapping_add((bits >> 8) << 52))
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
    fn within_the_documented_bound_of_libm() {
        let mut r = rng::seeded(7);
        let mut xs: Vec<f64> = (0..200_000).map(|_| -rng::uniform(&mut r) * 40.0).collect();
        xs.extend((0..50_000).map(|_| -rng::uniform(&mut r) * 707.0));
        // Every table entry and both ends of its interval.
        for j in 0..=256 * 4 {
            let x = -(j as f64) * std::f64::consts::LN_2 / 256.0;
            xs.extend([x, x + 1.0 / 512.0 * std::f64::consts::LN_2, x - 1e-12]);
        }
        xs.extend([
            0.0,
            -0.0,
            -1e-300,
            -0.5 * std::f64::consts::LN_2,
            -706.9,
            -707.0,
        ]);
        let mut worst = 0.0_f64;
        for x in xs.into_iter().filter(|x| *x <= 0.0) {
            let want = x.exp();
            let rel = ((exp_nonpos(x) - want) / want).abs();
            worst = worst.max(rel / (f64::EPSILON * (1.0 + x.abs())));
        }
        assert!(worst <= 1.0, "worst error {worst} × eps (1 + |x|)");
        // Near 0, where the terms that matter live: within 2 ulp.
        for i in 0..100_000 {
            let x = -(i as f64) * 1e-5;
            let rel = ((exp_nonpos(x) - x.exp()) / x.exp()).abs();
            assert!(rel < 2.0 * f64::EPSILON, "x {x}: {rel:e}");
        }
    }

    #[test]
    fn table_is_two_to_the_j_over_256() {
        for (j, t) in TABLE.iter().enumerate() {
            let want = (j as f64 / 256.0).exp2();
            assert!(((t - want) / want).abs() <= f64::EPSILON, "entry {j}");
        }
    }

    #[test]
    fn exact_at_zero_clamped_below_minus_707_and_sums() {
        assert_eq!(exp_nonpos(0.0), 1.0);
        assert_eq!(exp_nonpos(-0.0), 1.0);
        assert_eq!(exp_nonpos(-1e6), exp_nonpos(-707.0));
        assert_eq!(exp_nonpos(f64::NEG_INFINITY), exp_nonpos(-707.0));
        assert!(exp_nonpos(-707.0).is_normal());
        let v: Vec<f64> = (0..21).map(|i| -(i as f64) * 0.37).collect();
        let want: f64 = v.iter().map(|a| (a + 0.5).exp()).sum();
        let got = sum_exp_below(&v, -0.5);
        assert!(((got - want) / want).abs() < 1e-15, "{got} vs {want}");
    }
}
