//! Grey-level model: a Gaussian mixture fitted to the histogram by EM, and the phase each
//! class stands for.
//!
//! **Fit.** EM on the histogram counts (deterministic, sequential over bins), from several
//! starts — the highest peaks of the smoothed histogram (completed by quantiles when fewer peaks
//! exist) and fixed quantile sets — keeping the start with the largest likelihood.
//!
//! **Two or three classes (rule).** With [`SampleKind::Auto`] a three-class fit is accepted when
//! (a) every class holds at least `min_class_weight` of the voxels, (b) neighbouring class means
//! are at least `min_separation_std` × the larger of their standard deviations apart, and (c) the
//! log-likelihood per voxel exceeds the two-class fit's by `min_gain_nats`. Otherwise the sample
//! is reported as dry (two classes). Partial-volume voxels of a dry sample tend to make a broad,
//! overlapping third component, which (b) rejects.
//!
//! **Which class is ice (rule, [`IceGreyLevel`]).** Three classes: `Auto`/`Middle` → the class
//! with the middle mean (impregnated samples: bubble < ice < liquid); `Brightest`/`Darkest` as
//! named. The two non-ice classes are bubble (the darker: air attenuates least) and liquid.
//! Two classes: `Auto`/`Brightest` → the brighter class is ice (ice attenuates more than air),
//! `Darkest` → the darker; `Middle` is an error.

use serde::{Deserialize, Serialize};

use crate::grey::Histogram;
use crate::params::{IceGreyLevel, SampleKind};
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
            sd: (range / (4.0 * k as f64)).max(sd_floor),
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
        for j in 0..k {
            if n[j] > 1e-9 * total {
                let mu = s[j] / n[j];
                let var = (ss[j] / n[j] - mu * mu).max(0.0);
                comps[j] = Comp {
                    w: n[j] / total,
                    mu,
                    sd: var.sqrt().max(sd_floor),
                };
            } else {
                comps[j].w = n[j] / total;
            }
        }
        if (ll - last_ll).abs() <= 1e-10 * ll.abs().max(1.0) {
            break;
        }
        last_ll = ll;
    }
    comps.sort_by(|a, b| a.mu.total_cmp(&b.mu));
    (comps, ll)
}

/// Peaks of the smoothed histogram, highest first, at least `min_sep` grey units apart.
fn peaks(h: &Histogram, min_sep: f64) -> Vec<f64> {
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
    let mut cand: Vec<(f64, usize)> = (0..nb)
        .filter(|&b| {
            let left = if b == 0 { -1.0 } else { smooth[b - 1] };
            let right = if b + 1 == nb { -1.0 } else { smooth[b + 1] };
            smooth[b] > left && smooth[b] >= right && smooth[b] > 0.0
        })
        .map(|b| (smooth[b], b))
        .collect();
    cand.sort_by(|a, b| b.0.total_cmp(&a.0).then(a.1.cmp(&b.1)));
    let mut out: Vec<f64> = Vec::new();
    for (_, b) in cand {
        let x = h.centre(b);
        if out.iter().all(|&y| (y - x).abs() >= min_sep) {
            out.push(x);
        }
    }
    out
}

/// Best EM fit with `k` classes over the deterministic list of starts.
fn fit_k(h: &Histogram, k: usize, max_iter: u32) -> (Vec<Comp>, f64) {
    let range = h.width * h.counts.len() as f64;
    let mut starts: Vec<Vec<f64>> = Vec::new();
    let mut from_peaks = peaks(h, 0.05 * range);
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
    let quantile_sets: &[&[f64]] = if k == 2 {
        &[&[0.15, 0.85], &[0.05, 0.6], &[0.4, 0.95]]
    } else {
        &[&[0.05, 0.5, 0.95], &[0.02, 0.3, 0.8], &[0.2, 0.7, 0.98]]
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

/// Settings of the class-count decision (see the module docs).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct ClassDecision {
    /// Smallest mixture weight of an accepted class. Default 0.002.
    pub min_class_weight: f64,
    /// Smallest distance of neighbouring means, in units of the larger std. Default 1.0.
    pub min_separation_std: f64,
    /// Smallest log-likelihood gain per voxel of three over two classes [nats]. Default 0.02.
    pub min_gain_nats: f64,
    /// EM iteration cap. Default 500.
    pub em_max_iterations: u32,
}

impl Default for ClassDecision {
    fn default() -> Self {
        Self {
            min_class_weight: 0.002,
            min_separation_std: 1.0,
            min_gain_nats: 0.02,
            em_max_iterations: 500,
        }
    }
}

/// Fits the grey-level model to a histogram and assigns roles (rules in the module docs).
pub fn fit_grey_model(
    h: &Histogram,
    kind: SampleKind,
    ice: IceGreyLevel,
    decision: &ClassDecision,
) -> Result<GreyModel, SegmentError> {
    let (two, ll2) = fit_k(h, 2, decision.em_max_iterations);
    let (three, ll3) = fit_k(h, 3, decision.em_max_iterations);
    let gain = ll3 - ll2;
    let min_w = three.iter().map(|c| c.w).fold(f64::INFINITY, f64::min);
    let min_sep = three
        .windows(2)
        .map(|p| (p[1].mu - p[0].mu) / p[0].sd.max(p[1].sd))
        .fold(f64::INFINITY, f64::min);
    let three_ok = min_w >= decision.min_class_weight
        && min_sep >= decision.min_separation_std
        && gain >= decision.min_gain_nats;
    let use_three = match kind {
        SampleKind::Impregnated => true,
        SampleKind::Dry => false,
        SampleKind::Auto => three_ok,
    };
    let why = format!(
        "three-class fit: smallest weight {min_w:.4}, smallest mean separation {min_sep:.2} std, \
         gain {gain:.4} nats/voxel over two classes"
    );
    let decision_text = match (kind, use_three) {
        (SampleKind::Auto, true) => format!("three classes detected (impregnated sample); {why}"),
        (SampleKind::Auto, false) => {
            format!("two classes detected: dry sample (no liquid/bubble split); {why}")
        }
        (_, true) => format!("three classes (sample_kind = impregnated, set by the user); {why}"),
        (_, false) => format!("two classes (sample_kind = dry, set by the user); {why}"),
    };
    let (comps, ll) = if use_three { (three, ll3) } else { (two, ll2) };
    let roles: Vec<ClassRole> = if use_three {
        let ice_idx = match ice {
            IceGreyLevel::Auto | IceGreyLevel::Middle => 1,
            IceGreyLevel::Brightest => 2,
            IceGreyLevel::Darkest => 0,
        };
        let mut others = [ClassRole::AirBubble, ClassRole::PoreLiquid].into_iter();
        (0..3)
            .map(|j| {
                if j == ice_idx {
                    ClassRole::Ice
                } else {
                    others.next().unwrap_or(ClassRole::PoreLiquid)
                }
            })
            .collect()
    } else {
        match ice {
            IceGreyLevel::Middle => return Err(SegmentError::MiddleNeedsThreeClasses),
            IceGreyLevel::Auto | IceGreyLevel::Brightest => vec![ClassRole::PoreAir, ClassRole::Ice],
            IceGreyLevel::Darkest => vec![ClassRole::Ice, ClassRole::PoreAir],
        }
    };
    Ok(GreyModel {
        classes: comps
            .iter()
            .zip(roles)
            .map(|(c, role)| GreyClass {
                role,
                mean: c.mu,
                std: c.sd,
                weight: c.w,
            })
            .collect(),
        impregnated: use_three,
        decision: decision_text,
        log_likelihood_per_voxel: ll,
        three_class_gain_nats: gain,
    })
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
    /// `D(ice) = −ln(π_ice N_ice(x))` and `D(pore) = −ln Σ_pore classes π_k N_k(x)`
    /// (computed in the log domain: finite for every finite `x`). Negative means "looks like ice".
    pub fn ice_cost(&self, x: f64) -> f64 {
        let mut ice = f64::NEG_INFINITY;
        let mut pore: Vec<f64> = Vec::with_capacity(2);
        for (role, l) in self.log_terms(x) {
            if role == ClassRole::Ice {
                ice = l;
            } else {
                pore.push(l);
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
