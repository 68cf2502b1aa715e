//! Grey-level model: a Gaussian mixture fitted to the histogram by EM, and the phase each
//! class stands for.
//!
//! **Fit.** The two *main* classes are the two highest peaks (prominence ≥
//! `min_peak_prominence` × height, at least 10 % of the grey range apart) of the histogram of the *pre-smoothed* volume (Gaussian
//! σ = `bubble_smoothing_sigma_vox`: the noise drops ≈ 5× for σ = 1 voxel, so the peaks are clear
//! even at SNR 2); with fewer clear peaks, a two-class EM of that histogram gives them. Weights
//! are then fitted by EM on the *raw* histogram with those means fixed and one shared noise
//! standard deviation measured from the half width at half maximum of the outer flank of the
//! majority (pore) peak, where no partial-volume voxels lie, so the data term describes the raw voxels. Sequential over bins,
//! deterministic.
//!
//! **Which class is ice (rule).** Snow in the supported range (≤ ~450 kg m⁻³) has an ice volume
//! fraction below 0.5, so **ice is the minority main class** and the pore filler the majority
//! ([`SampleKind::Auto`]). If the minority is the darker class, the pores are filled with a
//! brighter liquid: *impregnated*. If it is the brighter one, the pores hold air: *dry* (two
//! classes; reported as such). `sample_kind = impregnated | dry` overrides the rule (needed above
//! ~460 kg m⁻³).
//!
//! **Bubble class (impregnated only).** A third Gaussian below ice (mean free, started at the
//! 0.2 % quantile; ice and liquid means fixed; tied σ) is fitted by EM on the raw histogram and
//! kept if its weight is at least `min_bubble_weight` and its mean lies at least
//! `min_bubble_separation_std` σ below the ice mean; otherwise the model has no bubble class.

use serde::{Deserialize, Serialize};

use crate::grey::Histogram;
use crate::params::SampleKind;
use crate::SegmentError;

/// The phase a grey-level class stands for.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum ClassRole {
    /// Ice.
    Ice,
    /// Impregnation liquid filling the pores (phase 0).
    PoreLiquid,
    /// Air bubble trapped in the liquid (phase 2).
    AirBubble,
    /// Air filling the pores of a dry sample (phase 0).
    PoreAir,
}

/// One Gaussian class of the grey-level model (grey units of the input volume).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct GreyClass {
    /// What the class stands for.
    pub role: ClassRole,
    /// Mean grey value.
    pub mean: f64,
    /// Standard deviation (grey units).
    pub std: f64,
    /// Mixture weight (fraction of voxels).
    pub weight: f64,
}

/// The fitted grey-level model.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct GreyModel {
    /// Classes sorted by increasing mean.
    pub classes: Vec<GreyClass>,
    /// True when three classes (bubble, ice, liquid) were used; false for a dry two-class sample.
    pub impregnated: bool,
    /// Human-readable account of the class decision (e.g. "two classes detected: dry sample").
    pub decision: String,
    /// Mean log-likelihood per voxel of the chosen fit [nats].
    pub log_likelihood_per_voxel: f64,
    /// Log-likelihood gain per voxel of the three-class over the two-class fit [nats].
    pub three_class_gain_nats: f64,
    /// Tied standard deviation of the main classes in the *pre-smoothed* image (grey units);
    /// sets the bubble-core threshold.
    pub smoothed_std: f64,
}

#[derive(Debug, Clone, Copy)]
struct Comp {
    w: f64,
    mu: f64,
    sd: f64,
}

fn log_normal(x: f64, c: &Comp) -> f64 {
    let z = (x - c.mu) / c.sd;
    -0.5 * z * z - c.sd.ln() - 0.918_938_533_204_672_7
}

/// EM on a histogram from the given initial means; returns components sorted by mean and the
/// mean log-likelihood per voxel.
fn em(h: &Histogram, init: &[f64], max_iter: u32) -> (Vec<Comp>, f64) {
    em_impl(h, init, max_iter, false)
}

/// EM that keeps the means fixed (fits weights and the tied standard deviation only).
fn em_fixed_means(h: &Histogram, means: &[f64], max_iter: u32) -> (Vec<Comp>, f64) {
    em_impl(h, means, max_iter, true)
}

/// EM for the weights only (means and the tied standard deviation fixed).
fn em_weights(h: &Histogram, means: &[f64], sd: f64, max_iter: u32) -> (Vec<Comp>, f64) {
    FIXED_SD.with(|f| f.set(Some(sd)));
    let r = em_impl(h, means, max_iter, true);
    FIXED_SD.with(|f| f.set(None));
    r
}

thread_local! {
    static FIXED_SD: std::cell::Cell<Option<f64>> = const { std::cell::Cell::new(None) };
}

/// Standard deviation of the class at `peak_x` from the half width at half maximum of the
/// smoothed histogram on the side `outward` (−1 darker, +1 brighter), corrected for the
/// histogram smoothing. Robust to the partial-volume voxels on the other side of the peak.
fn hwhm_std(h: &Histogram, peak_x: f64, outward: isize) -> f64 {
    let nb = h.counts.len();
    let sigma_bins = (nb as f64 / 256.0).max(1.0);
    let smooth = smooth_counts(h, sigma_bins);
    let b0 = h.bin_of(peak_x);
    let top = smooth[b0];
    let mut b = b0 as isize;
    while b + outward >= 0
        && ((b + outward) as usize) < nb
        && smooth[(b + outward) as usize] > 0.5 * top
    {
        b += outward;
    }
    let next = b + outward;
    let frac = if next >= 0 && (next as usize) < nb {
        let (a, c) = (smooth[b as usize], smooth[next as usize]);
        if a > c {
            ((a - 0.5 * top) / (a - c)).clamp(0.0, 1.0)
        } else {
            0.0
        }
    } else {
        0.0
    };
    let hw_bins = (b - b0 as isize).abs() as f64 + frac;
    let hw = hw_bins * h.width;
    let measured = hw / (2.0f64 * std::f64::consts::LN_2).sqrt();
    let smoothing = sigma_bins * h.width;
    (measured * measured - smoothing * smoothing)
        .max(0.0)
        .sqrt()
        .max(0.5 * h.width)
}

fn smooth_counts(h: &Histogram, sigma: f64) -> Vec<f64> {
    let nb = h.counts.len();
    let r = (3.0 * sigma).ceil() as isize;
    let kernel: Vec<f64> = (-r..=r)
        .map(|d| (-0.5 * (d as f64 / sigma).powi(2)).exp())
        .collect();
    let ks: f64 = kernel.iter().sum();
    (0..nb as isize)
        .map(|b| {
            let mut acc = 0.0;
            for (t, kv) in kernel.iter().enumerate() {
                let idx = b + t as isize - r;
                if idx >= 0 && (idx as usize) < nb {
                    acc += kv * h.counts[idx as usize] as f64;
                }
            }
            acc / ks
        })
        .collect()
}

fn em_impl(h: &Histogram, init: &[f64], max_iter: u32, fixed_means: bool) -> (Vec<Comp>, f64) {
    let fixed_sd = FIXED_SD.with(|f| f.get());
    let k = init.len();
    let range = h.width * h.counts.len() as f64;
    let sd_floor = (0.5 * h.width).max(1e-6 * range);
    let mut sorted = init.to_vec();
    sorted.sort_by(|a, b| a.total_cmp(b));
    let mut comps: Vec<Comp> = sorted
        .iter()
        .map(|&mu| Comp {
            w: 1.0 / k as f64,
            mu,
            sd: fixed_sd.unwrap_or((range / (4.0 * k as f64)).max(sd_floor)),
        })
        .collect();
    let total = h.total() as f64;
    let mut last_ll = f64::NEG_INFINITY;
    let mut ll = f64::NEG_INFINITY;
    let mut logp = vec![0.0; k];
    for _ in 0..max_iter {
        let mut n = vec![0.0; k];
        let mut s = vec![0.0; k];
        let mut ss = vec![0.0; k];
        ll = 0.0;
        for (b, &c) in h.counts.iter().enumerate() {
            if c == 0 {
                continue;
            }
            let x = h.centre(b);
            let mut m = f64::NEG_INFINITY;
            for (lp, comp) in logp.iter_mut().zip(&comps) {
                *lp = comp.w.max(1e-300).ln() + log_normal(x, comp);
                m = m.max(*lp);
            }
            let sum: f64 = logp.iter().map(|lp| (lp - m).exp()).sum();
            let lse = m + sum.ln();
            ll += c as f64 * lse;
            for j in 0..k {
                let r = c as f64 * (logp[j] - lse).exp();
                n[j] += r;
                s[j] += r * x;
                ss[j] += r * x * x;
            }
        }
        ll /= total;
        // Tied variance: one noise level for all classes (the classes differ by attenuation,
        // the noise is the scanner's); pooled within-class variance.
        let mut pooled = 0.0;
        for j in 0..k {
            comps[j].w = n[j] / total;
            if n[j] > 1e-9 * total {
                let mu = s[j] / n[j];
                pooled += (ss[j] - n[j] * mu * mu).max(0.0);
                if fixed_means {
                    pooled += n[j] * (mu - comps[j].mu).powi(2);
                } else {
                    comps[j].mu = mu;
                }
            }
        }
        let sd = fixed_sd.unwrap_or((pooled / total).sqrt().max(sd_floor));
        for c in comps.iter_mut() {
            c.sd = sd;
        }
        if (ll - last_ll).abs() <= 1e-10 * ll.abs().max(1.0) {
            break;
        }
        last_ll = ll;
    }
    comps.sort_by(|a, b| a.mu.total_cmp(&b.mu));
    (comps, ll)
}

/// A peak of the smoothed histogram.
#[derive(Debug, Clone, Copy)]
struct Peak {
    /// Position (grey units, parabolic sub-bin interpolation).
    x: f64,
    /// Smoothed height (counts).
    height: f64,
    /// Topographic prominence (counts): height above the higher of the two lowest points
    /// separating it from a higher peak (or the histogram end).
    prominence: f64,
}

/// Local maxima of the histogram smoothed with a Gaussian of `nb/256` bins (at least 1), with
/// their prominence; highest first.
fn peaks(h: &Histogram) -> Vec<Peak> {
    let nb = h.counts.len();
    let sigma = (nb as f64 / 256.0).max(1.0);
    let r = (3.0 * sigma).ceil() as isize;
    let kernel: Vec<f64> = (-r..=r)
        .map(|d| (-0.5 * (d as f64 / sigma).powi(2)).exp())
        .collect();
    let smooth: Vec<f64> = (0..nb as isize)
        .map(|b| {
            let mut acc = 0.0;
            for (t, kv) in kernel.iter().enumerate() {
                let idx = b + t as isize - r;
                if idx >= 0 && (idx as usize) < nb {
                    acc += kv * h.counts[idx as usize] as f64;
                }
            }
            acc
        })
        .collect();
    let mut out: Vec<Peak> = Vec::new();
    for b in 0..nb {
        let left = if b == 0 { -1.0 } else { smooth[b - 1] };
        let right = if b + 1 == nb { -1.0 } else { smooth[b + 1] };
        let hb = smooth[b];
        if !(hb > left && hb >= right && hb > 0.0) {
            continue;
        }
        // Lowest point on each side before a higher bin; a side that reaches the histogram end
        // without a higher bin does not bound the prominence.
        let side = |range: &mut dyn Iterator<Item = usize>| -> Option<f64> {
            let mut base = hb;
            for i in range {
                if smooth[i] > hb {
                    return Some(base);
                }
                base = base.min(smooth[i]);
            }
            None
        };
        let base_l = side(&mut (0..b).rev());
        let base_r = side(&mut (b + 1..nb));
        let prominence = match (base_l, base_r) {
            (Some(l), Some(r)) => hb - l.max(r),
            (Some(x), None) | (None, Some(x)) => hb - x,
            (None, None) => hb,
        };
        let offset = if b > 0 && b + 1 < nb {
            let (a, c) = (smooth[b - 1], smooth[b + 1]);
            let den = a - 2.0 * hb + c;
            if den < 0.0 {
                (0.5 * (a - c) / den).clamp(-0.5, 0.5)
            } else {
                0.0
            }
        } else {
            0.0
        };
        out.push(Peak {
            x: h.centre(b) + offset * h.width,
            height: hb,
            prominence,
        });
    }
    out.sort_by(|a, b| b.height.total_cmp(&a.height).then(a.x.total_cmp(&b.x)));
    out
}

/// Best EM fit with `k` classes over the deterministic list of starts.
fn fit_k(h: &Histogram, k: usize, max_iter: u32) -> (Vec<Comp>, f64) {
    let range = h.width * h.counts.len() as f64;
    let mut starts: Vec<Vec<f64>> = Vec::new();
    let mut from_peaks: Vec<f64> = peaks(h).iter().map(|p| p.x).collect();
    from_peaks.truncate(k);
    let fill = [0.5, 0.02, 0.98, 0.1, 0.9, 0.25, 0.75];
    for q in fill {
        if from_peaks.len() >= k {
            break;
        }
        let x = h.quantile(q);
        if from_peaks.iter().all(|&y| (y - x).abs() >= 0.02 * range) {
            from_peaks.push(x);
        }
    }
    if from_peaks.len() == k {
        starts.push(from_peaks);
    }
    // Fixed quantile starts; the extreme ones (0.2 %, 99.8 %) catch a small class such as
    // bubbles (~1 % of the voxels), whose histogram peak is often hidden by partial volume.
    let quantile_sets: &[&[f64]] = if k == 2 {
        &[&[0.15, 0.85], &[0.05, 0.6], &[0.4, 0.95]]
    } else {
        &[
            &[0.05, 0.5, 0.95],
            &[0.02, 0.3, 0.8],
            &[0.2, 0.7, 0.98],
            &[0.002, 0.3, 0.8],
            &[0.002, 0.2, 0.7],
            &[0.2, 0.7, 0.998],
        ]
    };
    for qs in quantile_sets {
        starts.push(qs.iter().map(|&q| h.quantile(q)).collect());
    }
    let mut best: Option<(Vec<Comp>, f64)> = None;
    for s in starts {
        let mut distinct = s.clone();
        distinct.sort_by(|a, b| a.total_cmp(b));
        distinct.dedup();
        if distinct.len() < k {
            continue;
        }
        let fit = em(h, &s, max_iter);
        if best.as_ref().is_none_or(|b| fit.1 > b.1) {
            best = Some(fit);
        }
    }
    best.unwrap_or_else(|| {
        // All starts collapsed (e.g. two-valued volume): spread the starts over the range.
        let init: Vec<f64> = (0..k)
            .map(|j| h.lo + range * (j as f64 + 0.5) / k as f64)
            .collect();
        em(h, &init, max_iter)
    })
}

/// Settings of the grey-level model fit (see the module docs).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct ClassDecision {
    /// A peak of the smoothed histogram counts as a class when its prominence is at least this
    /// fraction of its height (a clear dip separates it from higher peaks). Default 0.2.
    pub min_peak_prominence: f64,
    /// Smallest weight (fraction of voxels) of an accepted bubble class. Default 0.001.
    pub min_bubble_weight: f64,
    /// Smallest distance of the bubble mean below the ice mean, in noise standard deviations,
    /// for the bubble class to be accepted. Default 2.0.
    pub min_bubble_separation_std: f64,
    /// EM iteration cap. Default 300.
    pub em_max_iterations: u32,
}

impl Default for ClassDecision {
    fn default() -> Self {
        Self {
            min_peak_prominence: 0.2,
            min_bubble_weight: 0.001,
            min_bubble_separation_std: 2.0,
            em_max_iterations: 300,
        }
    }
}

fn with_roles(comps: &[Comp], roles: &[ClassRole]) -> Vec<GreyClass> {
    comps
        .iter()
        .zip(roles)
        .map(|(c, &role)| GreyClass {
            role,
            mean: c.mu,
            std: c.sd,
            weight: c.w,
        })
        .collect()
}

/// Fits the grey-level model and assigns roles (rules in the module docs).
///
/// `h_smoothed`: histogram of the pre-smoothed volume (noise several times lower: clear peaks);
/// `h_raw`: histogram of the input (the data term describes raw voxels).
pub fn fit_grey_model(
    h_smoothed: &Histogram,
    h_raw: &Histogram,
    kind: SampleKind,
    decision: &ClassDecision,
) -> Result<GreyModel, SegmentError> {
    let iters = decision.em_max_iterations;
    // Significant peaks, highest first, at least 10 % of the central 99.8 % grey range apart.
    let spread = h_smoothed.quantile(0.999) - h_smoothed.quantile(0.001);
    let mut significant: Vec<Peak> = Vec::new();
    for p in peaks(h_smoothed) {
        if p.prominence >= decision.min_peak_prominence * p.height
            && significant
                .iter()
                .all(|q| (q.x - p.x).abs() >= 0.1 * spread)
        {
            significant.push(p);
        }
    }
    let (mut main, source) = if significant.len() >= 2 {
        (
            vec![significant[0].x, significant[1].x],
            "the two highest peaks of the smoothed histogram",
        )
    } else {
        (
            fit_k(h_smoothed, 2, iters).0.iter().map(|c| c.mu).collect(),
            "a two-class EM fit of the smoothed histogram (fewer than two clear peaks)",
        )
    };
    main.sort_by(|a, b| a.total_cmp(b));
    // Noise level from the outer flank of the majority (pore) peak: no partial-volume voxels
    // there (impregnated: the bright side of the liquid peak; dry: the dark side of the air peak).
    let provisional = em_fixed_means(h_raw, &main, iters).0;
    let (pore_x, outward) = if provisional[0].w > provisional[1].w {
        (main[0], -1)
    } else {
        (main[1], 1)
    };
    let smoothed_std = hwhm_std(h_smoothed, pore_x, outward);
    let raw_std = hwhm_std(h_raw, pore_x, outward);
    let (two, ll2) = em_weights(h_raw, &main, raw_std, iters);
    let darker_is_minority = two[0].w <= two[1].w;
    let impregnated = match kind {
        SampleKind::Impregnated => true,
        SampleKind::Dry => false,
        SampleKind::Auto => darker_is_minority,
    };
    let orientation = match kind {
        SampleKind::Auto if impregnated => {
            "the darker main class is the minority (weight ≤ 0.5), so it is ice and the brighter \
             majority is impregnation liquid: impregnated sample"
        }
        SampleKind::Auto => {
            "the brighter main class is the minority, so it is ice and the darker majority is \
             pore air: two classes detected, dry sample"
        }
        SampleKind::Impregnated => "sample_kind = impregnated (user): ice is the darker main class",
        SampleKind::Dry => "sample_kind = dry (user): ice is the brighter main class, two classes",
    };
    if !impregnated {
        return Ok(GreyModel {
            classes: with_roles(&two, &[ClassRole::PoreAir, ClassRole::Ice]),
            impregnated: false,
            decision: format!("main classes from {source}; {orientation}"),
            log_likelihood_per_voxel: ll2,
            three_class_gain_nats: 0.0,
            smoothed_std,
        });
    }
    // Bubble class: third component below ice, mean free, ice and liquid means fixed.
    let start = h_raw.quantile(0.002).min(main[0] - 3.0 * two[0].sd);
    let (three, ll3) = em_bubble(h_raw, start, main[0], main[1], raw_std, iters);
    let bubble = three[0];
    let ok = bubble.w >= decision.min_bubble_weight
        && bubble.mu <= main[0] - decision.min_bubble_separation_std * bubble.sd;
    let bubble_text = format!(
        "bubble class: mean {:.1}, weight {:.4} ({:.2} std below ice){}",
        bubble.mu,
        bubble.w,
        (main[0] - bubble.mu) / bubble.sd,
        if ok {
            ""
        } else {
            " — rejected, no bubble class"
        }
    );
    let decision_text = format!("main classes from {source}; {orientation}; {bubble_text}");
    if ok {
        Ok(GreyModel {
            classes: with_roles(
                &three,
                &[ClassRole::AirBubble, ClassRole::Ice, ClassRole::PoreLiquid],
            ),
            impregnated: true,
            decision: decision_text,
            log_likelihood_per_voxel: ll3,
            three_class_gain_nats: ll3 - ll2,
            smoothed_std,
        })
    } else {
        Ok(GreyModel {
            classes: with_roles(&two, &[ClassRole::Ice, ClassRole::PoreLiquid]),
            impregnated: true,
            decision: decision_text,
            log_likelihood_per_voxel: ll2,
            three_class_gain_nats: 0.0,
            smoothed_std,
        })
    }
}

/// EM for (bubble, ice, liquid) with the ice and liquid means fixed, the bubble mean free
/// (kept below the ice mean) and a tied standard deviation.
fn em_bubble(
    h: &Histogram,
    bubble_start: f64,
    ice: f64,
    liquid: f64,
    sd: f64,
    max_iter: u32,
) -> (Vec<Comp>, f64) {
    let mut comps = [
        Comp {
            w: 0.01,
            mu: bubble_start,
            sd,
        },
        Comp {
            w: 0.33,
            mu: ice,
            sd,
        },
        Comp {
            w: 0.66,
            mu: liquid,
            sd,
        },
    ];
    let total = h.total() as f64;
    let mut last = f64::NEG_INFINITY;
    let mut ll = f64::NEG_INFINITY;
    for _ in 0..max_iter {
        let mut n = [0.0; 3];
        let mut s0 = 0.0;
        ll = 0.0;
        for (b, &c) in h.counts.iter().enumerate() {
            if c == 0 {
                continue;
            }
            let x = h.centre(b);
            let lp: Vec<f64> = comps
                .iter()
                .map(|k| k.w.max(1e-300).ln() + log_normal(x, k))
                .collect();
            let m = lp.iter().cloned().fold(f64::NEG_INFINITY, f64::max);
            let lse = m + lp.iter().map(|l| (l - m).exp()).sum::<f64>().ln();
            ll += c as f64 * lse;
            for j in 0..3 {
                let r = c as f64 * (lp[j] - lse).exp();
                n[j] += r;
                if j == 0 {
                    s0 += r * x;
                }
            }
        }
        ll /= total;
        for j in 0..3 {
            comps[j].w = n[j] / total;
        }
        if n[0] > 1e-12 * total {
            comps[0].mu = (s0 / n[0]).min(ice);
        }
        if (ll - last).abs() <= 1e-10 * ll.abs().max(1.0) {
            break;
        }
        last = ll;
    }
    (comps.to_vec(), ll)
}

impl GreyModel {
    fn log_terms(&self, x: f64) -> impl Iterator<Item = (ClassRole, f64)> + '_ {
        self.classes.iter().map(move |c| {
            let comp = Comp {
                w: c.weight,
                mu: c.mean,
                sd: c.std,
            };
            (c.role, c.weight.max(1e-300).ln() + log_normal(x, &comp))
        })
    }

    /// Data-cost difference `D(ice) − D(pore)` [nats] at grey value `x`, with
    /// `D(ice) = −ln N_ice(x)` and `D(pore) = −ln Σ_pore classes π'_k N_k(x)` where `π'` are the
    /// mixture weights renormalised *within* the pore classes (liquid and bubble). Ice and pore
    /// get equal prior weight: the area term is the spatial prior, and the global phase
    /// proportions would shift every blurred interface towards the majority phase by
    /// `σ² ln(π_pore/π_ice)/Δμ`. Computed in the log domain: finite for every finite `x`.
    /// Negative means "looks like ice".
    pub fn ice_cost(&self, x: f64) -> f64 {
        let pore_w: f64 = self
            .classes
            .iter()
            .filter(|c| c.role != ClassRole::Ice)
            .map(|c| c.weight)
            .sum::<f64>()
            .max(1e-300);
        let mut ice = f64::NEG_INFINITY;
        let mut pore: Vec<f64> = Vec::with_capacity(2);
        for c in &self.classes {
            let comp = Comp {
                w: 1.0,
                mu: c.mean,
                sd: c.std,
            };
            if c.role == ClassRole::Ice {
                ice = log_normal(x, &comp);
            } else {
                pore.push((c.weight / pore_w).max(1e-300).ln() + log_normal(x, &comp));
            }
        }
        let m = pore.iter().cloned().fold(f64::NEG_INFINITY, f64::max);
        let pore_l = m + pore.iter().map(|l| (l - m).exp()).sum::<f64>().ln();
        pore_l - ice
    }

    /// The most probable class role at grey value `x` (ties: the darker class).
    pub fn most_probable(&self, x: f64) -> ClassRole {
        let mut best = (ClassRole::Ice, f64::NEG_INFINITY);
        for (role, l) in self.log_terms(x) {
            if l > best.1 {
                best = (role, l);
            }
        }
        best.0
    }

    /// The class with a role, if present.
    pub fn class(&self, role: ClassRole) -> Option<&GreyClass> {
        self.classes.iter().find(|c| c.role == role)
    }

    /// Typical data contrast ΔD per voxel [nats]: the mean of `−ice_cost(μ_ice)` and
    /// `ice_cost(μ_pore)` with `μ_pore` the mean of the heaviest pore class (liquid, or air when
    /// dry). Used to turn the effective resolution into β (science.md §1.2).
    pub fn typical_contrast_nats(&self) -> f64 {
        let ice = self.class(ClassRole::Ice).map(|c| c.mean).unwrap_or(0.0);
        let pore = self
            .classes
            .iter()
            .filter(|c| c.role != ClassRole::Ice)
            .max_by(|a, b| a.weight.total_cmp(&b.weight))
            .map(|c| c.mean)
            .unwrap_or(0.0);
        (0.5 * (self.ice_cost(pore) - self.ice_cost(ice))).max(1e-3)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// Histogram of an exact mixture (expected counts per bin, 1e7 voxels).
    fn mixture_histogram(classes: &[(f64, f64, f64)], lo: f64, hi: f64, bins: usize) -> Histogram {
        let width = (hi - lo) / bins as f64;
        let counts = (0..bins)
            .map(|b| {
                let x = lo + (b as f64 + 0.5) * width;
                let d: f64 = classes
                    .iter()
                    .map(|&(w, mu, sd)| {
                        w * (-0.5 * ((x - mu) / sd).powi(2)).exp()
                            / (sd * (2.0 * std::f64::consts::PI).sqrt())
                    })
                    .sum();
                (1e7 * d * width).round() as u64
            })
            .collect();
        Histogram { lo, width, counts }
    }

    #[test]
    fn recovers_means_weights_and_noise_of_an_impregnated_mixture() {
        let truth = [
            (0.01, 8000.0, 1500.0),
            (0.33, 25000.0, 1500.0),
            (0.66, 40000.0, 1500.0),
        ];
        let h = mixture_histogram(&truth, 0.0, 50000.0, 1024);
        let m = fit_grey_model(&h, &h, SampleKind::Auto, &ClassDecision::default()).unwrap();
        assert!(m.impregnated, "{}", m.decision);
        let roles = [ClassRole::AirBubble, ClassRole::Ice, ClassRole::PoreLiquid];
        for ((w, mu, sd), role) in truth.iter().zip(roles) {
            let c = m.class(role).unwrap();
            assert!(
                (c.mean - mu).abs() < 0.01 * 15000.0,
                "{role:?} mean {} vs {mu}",
                c.mean
            );
            assert!(
                (c.weight - w).abs() < 0.1 * w + 1e-3,
                "{role:?} weight {} vs {w}",
                c.weight
            );
            assert!(
                (c.std - sd).abs() < 0.05 * sd,
                "{role:?} std {} vs {sd}",
                c.std
            );
        }
        // Cost is negative at the ice mean, positive at the liquid and bubble means, and zero
        // halfway between ice and liquid (equal priors, tied σ).
        assert!(m.ice_cost(25000.0) < 0.0);
        assert!(m.ice_cost(40000.0) > 0.0 && m.ice_cost(8000.0) > 0.0);
        assert!(m.ice_cost(32500.0).abs() < 0.05, "{}", m.ice_cost(32500.0));
    }

    #[test]
    fn dry_mixture_is_two_classes_with_ice_brighter() {
        let truth = [(0.7, 10000.0, 2000.0), (0.3, 30000.0, 2000.0)];
        let h = mixture_histogram(&truth, 0.0, 40000.0, 1024);
        let m = fit_grey_model(&h, &h, SampleKind::Auto, &ClassDecision::default()).unwrap();
        assert!(!m.impregnated);
        assert!(m.decision.contains("dry"), "{}", m.decision);
        assert!((m.class(ClassRole::Ice).unwrap().mean - 30000.0).abs() < 200.0);
        assert!(m.class(ClassRole::AirBubble).is_none());
    }
}
