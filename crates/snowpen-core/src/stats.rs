//! Ensemble statistics: the Student t distribution and the mean of a few realisations with its
//! confidence interval (what `snowpen study` reports over seeds).

/// ln Γ(x) for x > 0 (Lanczos approximation, g = 7, 9 terms; relative error below 1e-14 on the
/// half-integers and integers the t distribution needs).
fn ln_gamma(x: f64) -> f64 {
    const G: f64 = 7.0;
    const C: [f64; 9] = [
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
    if x < 0.5 {
        // Reflection: Γ(x) Γ(1 − x) = π / sin(πx).
        let pi = std::f64::consts::PI;
        return (pi / (pi * x).sin()).ln() - ln_gamma(1.0 - x);
    }
    let x = x - 1.0;
    let mut a = C[0];
    let t = x + G + 0.5;
    for (i, c) in C.iter().enumerate().skip(1) {
        a += c / (x + i as f64);
    }
    0.5 * (2.0 * std::f64::consts::PI).ln() + (x + 0.5) * t.ln() - t + a.ln()
}

/// Continued fraction of the regularised incomplete beta function (modified Lentz), valid for
/// x < (a + 1)/(a + b + 2).
fn beta_fraction(a: f64, b: f64, x: f64) -> f64 {
    const TINY: f64 = 1e-300;
    let mut c = 1.0;
    let mut d = 1.0 - (a + b) * x / (a + 1.0);
    if d.abs() < TINY {
        d = TINY;
    }
    d = 1.0 / d;
    let mut h = d;
    for m in 1..=500 {
        let m = m as f64;
        // Even step.
        let num = m * (b - m) * x / ((a + 2.0 * m - 1.0) * (a + 2.0 * m));
        d = 1.0 + num * d;
        d = if d.abs() < TINY { 1.0 / TINY } else { 1.0 / d };
        c = 1.0 + num / c;
        if c.abs() < TINY {
            c = TINY;
        }
        h *= d * c;
        // Odd step.
        let num = -(a + m) * (a + b + m) * x / ((a + 2.0 * m) * (a + 2.0 * m + 1.0));
        d = 1.0 + num * d;
        d = if d.abs() < TINY { 1.0 / TINY } else { 1.0 / d };
        c = 1.0 + num / c;
        if c.abs() < TINY {
            c = TINY;
        }
        let step = d * c;
        h *= step;
        if (step - 1.0).abs() < 1e-16 {
            break;
        }
    }
    h
}

/// Regularised incomplete beta function I_x(a, b), for a, b > 0 and x in [0, 1].
fn incomplete_beta(a: f64, b: f64, x: f64) -> f64 {
    if x <= 0.0 {
        return 0.0;
    }
    if x >= 1.0 {
        return 1.0;
    }
    let front =
        (ln_gamma(a + b) - ln_gamma(a) - ln_gamma(b) + a * x.ln() + b * (1.0 - x).ln()).exp();
    if x < (a + 1.0) / (a + b + 2.0) {
        front * beta_fraction(a, b, x) / a
    } else {
        1.0 - front * beta_fraction(b, a, 1.0 - x) / b
    }
}

/// Cumulative distribution function of Student's t distribution with `df` > 0 degrees of
/// freedom at `t`.
pub fn student_t_cdf(t: f64, df: f64) -> f64 {
    let tail = 0.5 * incomplete_beta(0.5 * df, 0.5, df / (df + t * t));
    if t >= 0.0 {
        1.0 - tail
    } else {
        tail
    }
}

/// Quantile of Student's t distribution: the `t` with `student_t_cdf(t, df) = p`, for p in
/// (0, 1) and df > 0 (bisection to the last bit). `None` outside that domain.
pub fn student_t_quantile(p: f64, df: f64) -> Option<f64> {
    if !(p > 0.0 && p < 1.0 && df > 0.0 && df.is_finite()) {
        return None;
    }
    if p < 0.5 {
        return student_t_quantile(1.0 - p, df).map(|t| -t);
    }
    let (mut lo, mut hi) = (0.0_f64, 1.0_f64);
    while student_t_cdf(hi, df) < p {
        hi *= 2.0;
        if hi > 1e300 {
            return None;
        }
    }
    for _ in 0..2000 {
        let mid = 0.5 * (lo + hi);
        if mid <= lo || mid >= hi {
            break;
        }
        if student_t_cdf(mid, df) < p {
            lo = mid;
        } else {
            hi = mid;
        }
    }
    Some(0.5 * (lo + hi))
}

/// The mean of a few realisations and its two-sided confidence interval.
#[derive(Debug, Clone, Copy, PartialEq, serde::Serialize, serde::Deserialize)]
pub struct MeanCi {
    /// Realisations.
    pub n: usize,
    /// Their mean.
    pub mean: f64,
    /// Their sample standard deviation (n − 1 in the denominator).
    pub std: f64,
    /// Half width of the interval: t_{(1+c)/2, n−1} · std / √n, c the confidence level.
    pub half_width: f64,
}

/// Mean ± the `confidence` (e.g. 0.95) Student-t interval of `values`. `None` with fewer than
/// two values, a non-finite value, or a confidence outside (0, 1).
pub fn mean_ci(values: &[f64], confidence: f64) -> Option<MeanCi> {
    let n = values.len();
    if n < 2 || values.iter().any(|v| !v.is_finite()) {
        return None;
    }
    let mean = values.iter().sum::<f64>() / n as f64;
    let var = values.iter().map(|v| (v - mean).powi(2)).sum::<f64>() / (n - 1) as f64;
    let std = var.sqrt();
    let t = student_t_quantile(0.5 * (1.0 + confidence), (n - 1) as f64)?;
    Some(MeanCi {
        n,
        mean,
        std,
        half_width: t * std / (n as f64).sqrt(),
    })
}

#[cfg(test)]
mod tests {
    use super::*;

    /// Quantiles t_{0.975, df} from scipy 1.x (`scipy.stats.t.ppf(0.975, df)`, run once for
    /// this test; scipy is not a dependency).
    const SCIPY_T975: [(f64, f64); 9] = [
        (1.0, 12.706204736174694),
        (2.0, 4.302652729749462),
        (3.0, 3.1824463052837078),
        (4.0, 2.7764451051977934),
        (5.0, 2.5705818356363146),
        (9.0, 2.262157162798205),
        (29.0, 2.045229642132703),
        (100.0, 1.9839715185235518),
        (1000.0, 1.9623390808264083),
    ];

    #[test]
    fn t_quantiles_match_scipy() {
        for (df, want) in SCIPY_T975 {
            let got = student_t_quantile(0.975, df).unwrap();
            assert!(
                (got - want).abs() < 1e-10 * want,
                "df {df}: {got} vs {want}"
            );
            let low = student_t_quantile(0.025, df).unwrap();
            assert!((low + want).abs() < 1e-10 * want, "df {df}: {low}");
        }
        // scipy.stats.t.cdf(1.5, 3), t.cdf(-0.7, 7), t.cdf(3.0, 1).
        for (t, df, want) in [
            (1.5, 3.0, 0.8847080673775886),
            (-0.7, 7.0, 0.2532587760978),
            (3.0, 1.0, 0.8975836176504333),
        ] {
            let got = student_t_cdf(t, df);
            assert!(
                (got - want).abs() < 1e-12,
                "cdf({t}, {df}) = {got} vs {want}"
            );
        }
    }

    #[test]
    fn t_quantiles_match_the_closed_forms_of_one_and_two_degrees_of_freedom() {
        // df = 1 (Cauchy): tan(π(p − ½)); df = 2: (2p − 1) √(2 / (4p(1 − p))).
        for p in [0.6, 0.9, 0.975, 0.995] {
            let cauchy = (std::f64::consts::PI * (p - 0.5)).tan();
            let two = (2.0 * p - 1.0) * (2.0 / (4.0 * p * (1.0 - p))).sqrt();
            let g1 = student_t_quantile(p, 1.0).unwrap();
            let g2 = student_t_quantile(p, 2.0).unwrap();
            assert!(
                (g1 - cauchy).abs() < 1e-11 * cauchy,
                "p {p}: {g1} vs {cauchy}"
            );
            assert!((g2 - two).abs() < 1e-11 * two, "p {p}: {g2} vs {two}");
        }
        // Large df tends to the normal quantile 1.959963984540054.
        let big = student_t_quantile(0.975, 1e7).unwrap();
        assert!((big - 1.959963984540054).abs() < 1e-6, "{big}");
        assert_eq!(student_t_quantile(1.0, 3.0), None);
        assert_eq!(student_t_quantile(0.5, 0.0), None);
        assert_eq!(student_t_quantile(0.5, 4.0), Some(0.0));
    }

    #[test]
    fn mean_ci_matches_scipy_t_interval() {
        // x = [0.12, -0.03, 0.08, 0.21, 0.05]: numpy mean, std(ddof=1) and half the width of
        // scipy.stats.t.interval(0.95, 4, loc=mean, scale=sem(x)).
        let c = mean_ci(&[0.12, -0.03, 0.08, 0.21, 0.05], 0.95).unwrap();
        assert_eq!(c.n, 5);
        assert!((c.mean - 0.086).abs() < 1e-15);
        assert!((c.std - 0.08848728722251574).abs() < 1e-14);
        assert!((c.half_width - 0.10987147884291373).abs() < 1e-12, "{c:?}");
        assert_eq!(mean_ci(&[1.0], 0.95), None);
        assert_eq!(mean_ci(&[1.0, f64::NAN], 0.95), None);
        // Identical values: zero width, not NaN.
        let z = mean_ci(&[2.0, 2.0, 2.0], 0.95).unwrap();
        assert_eq!((z.mean, z.std, z.half_width), (2.0, 0.0, 0.0));
    }
}
