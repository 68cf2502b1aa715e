//! Surface and ground of a measured profile without a `.ini` beside it, found by the rules SMP
//! users apply through snowmicropyn (`snowmicropyn.detection`, version 1.4.0: `detect_surface`
//! with its default method and `detect_ground`), re-implemented from their description:
//!
//! - **Surface**: windows of 2 mm with 50 % overlap (centres 1 mm apart from the first
//!   distance, samples `centre − 1 ≤ z < centre + 1`, as the shot-noise windows); the surface is
//!   the centre of the first window whose mean force exceeds the previous window's by more than
//!   1 mN. None when no window does (snowmicropyn then answers 0).
//! - **Ground**: only when the force reaches the sensor's overload (the probe hit the ground
//!   or a crust it could not pass); otherwise the last distance. From the first sample of
//!   maximum force, step back 10 samples at a time while the force exceeds mean + 5 SD
//!   (population SD) of the forces recorded before 20 mm above that maximum; the ground is the
//!   distance reached.
//!
//! Both rules compare sums of floats; they match snowmicropyn's answers except where a window
//! mean lies within rounding (≈ 1e-15 N) of a threshold.
//!
//! **Sustained surface** ([`detect_surface_sustained`], ours, not snowmicropyn's): snowmicropyn's
//! rising window is the candidate, kept only if the snow it announces lasts: each of the next 10
//! windows (centred 1–10 mm after it) has a mean force above the air level by more than the air
//! band. The air level
//! is the median of the means of the windows centred within the first 10 mm of the record, the
//! band 10 % of it (at least 1 mN, snowmicropyn's rise). The 10 mm of air at the start, the
//! ±10 % band and the 10 consecutive non-air millimetres that make the surface are Satyawali et
//! al. (2009, Cold Reg. Sci. Technol. 55, "Preliminary characterization of Alpine snow using
//! SnowMicroPen")'s air criterion, as summarised in the README of M. Tedesche's
//! SMP-Remove-Air-Ground MATLAB scripts (the paper itself was not at hand), here on the mean
//! force only and above the air only: snow
//! pushes on the tip, so a force at or below the air reading is not snow. A force excursion in
//! air, negative or positive, shorter than 10 mm is not taken for the surface; snowmicropyn's
//! rule fires on the recovery from a negative one (SnowEx 2020 profile S19M1257: a −6 N
//! excursion at 95–102 mm, surface 101 mm instead of 172 mm, docs/validation-snowex.md). Where
//! the snow after snowmicropyn's surface stays above the band for 10 mm the two rules agree. The
//! rule assumes the record starts with 10 mm of air (the SMP starts above the snow).

use crate::error::{Result, SmpError};
use crate::shotnoise::windows;

/// Window of the surface search [mm].
pub const SURFACE_WINDOW_MM: f64 = 2.0;
/// Rise of the window mean force that marks the surface [N].
pub const SURFACE_RISE_N: f64 = 0.001;
/// Distance above the force maximum where the ground search's reference forces end [mm].
pub const GROUND_REFERENCE_GAP_MM: f64 = 20.0;
/// Samples stepped back per iteration of the ground search.
pub const GROUND_STEP_SAMPLES: usize = 10;

fn check(distance_mm: &[f64], force_n: &[f64], what: &str) -> Result<()> {
    if distance_mm.len() != force_n.len() || distance_mm.is_empty() {
        return Err(SmpError::BadSignal {
            what: what.into(),
            message: format!(
                "need one force per distance and at least one sample, got {} distances and {} forces",
                distance_mm.len(),
                force_n.len()
            ),
        });
    }
    if let Some(i) = force_n.iter().position(|f| !f.is_finite()) {
        return Err(SmpError::BadSignal {
            what: what.into(),
            message: format!("force of sample {i} is {}", force_n[i]),
        });
    }
    Ok(())
}

/// The surface [mm of recorded distance] by the rule of the module docs, `None` if no window
/// rises by more than [`SURFACE_RISE_N`]. `distance_mm` sorted.
pub fn detect_surface(distance_mm: &[f64], force_n: &[f64]) -> Result<Option<f64>> {
    check(distance_mm, force_n, "surface detection")?;
    let mut previous: Option<f64> = None;
    for (centre, i0, i1) in windows(distance_mm, SURFACE_WINDOW_MM, 50.0)? {
        let f = &force_n[i0..i1];
        // An empty window has no mean (NaN): it and the window after it cannot mark the surface.
        let mean = f.iter().sum::<f64>() / f.len() as f64;
        if let Some(k0) = previous {
            if mean - k0 > SURFACE_RISE_N {
                return Ok(Some(centre));
            }
        }
        previous = Some(mean);
    }
    Ok(None)
}

/// Start of the record taken as air by [`detect_surface_sustained`] [mm].
pub const AIR_START_MM: f64 = 10.0;
/// Air band of [`detect_surface_sustained`]: this fraction of the air level ...
pub const AIR_BAND_FRACTION: f64 = 0.1;
/// ... and at least this [N].
pub const AIR_BAND_MIN_N: f64 = 0.001;
/// Windows after the candidate that must all be above the air band (1 mm apart: 10 mm).
pub const SNOW_RUN_WINDOWS: usize = 10;

/// The surface [mm of recorded distance] by the sustained rule of the module docs
/// (snowmicropyn's candidate, kept if the next [`SNOW_RUN_WINDOWS`] windows are all above the air
/// band), `None` if no candidate qualifies or the record has no window within its first
/// [`AIR_START_MM`]. `distance_mm` sorted.
pub fn detect_surface_sustained(distance_mm: &[f64], force_n: &[f64]) -> Result<Option<f64>> {
    check(distance_mm, force_n, "surface detection")?;
    let means: Vec<(f64, f64)> = windows(distance_mm, SURFACE_WINDOW_MM, 50.0)?
        .into_iter()
        .map(|(centre, i0, i1)| {
            let f = &force_n[i0..i1];
            (centre, f.iter().sum::<f64>() / f.len() as f64)
        })
        .collect();
    let mut air: Vec<f64> = means
        .iter()
        .filter(|(c, m)| *c <= distance_mm[0] + AIR_START_MM && m.is_finite())
        .map(|&(_, m)| m)
        .collect();
    if air.is_empty() {
        return Ok(None);
    }
    air.sort_by(f64::total_cmp);
    let n = air.len();
    let air = if n % 2 == 1 {
        air[n / 2]
    } else {
        0.5 * (air[n / 2 - 1] + air[n / 2])
    };
    let above = air + (AIR_BAND_FRACTION * air.abs()).max(AIR_BAND_MIN_N);
    for k in 1..means.len() {
        let (centre, mean) = means[k];
        if mean - means[k - 1].1 > SURFACE_RISE_N {
            let next = &means[k + 1..means.len().min(k + 1 + SNOW_RUN_WINDOWS)];
            if next.len() == SNOW_RUN_WINDOWS && next.iter().all(|&(_, m)| m > above) {
                return Ok(Some(centre));
            }
        }
    }
    Ok(None)
}

/// The ground [mm of recorded distance] by the rule of the module docs; `overload_n` is the
/// sensor's overload force (the `.pnt` header's). Error when the force never falls below the
/// threshold within the profile's start (the rule would run off the first sample).
pub fn detect_ground(distance_mm: &[f64], force_n: &[f64], overload_n: f64) -> Result<f64> {
    check(distance_mm, force_n, "ground detection")?;
    let last = *distance_mm.last().expect("checked non-empty");
    let (mut i, max) =
        force_n
            .iter()
            .enumerate()
            .fold((0, f64::NEG_INFINITY), |(bi, bf), (i, &f)| {
                if f > bf {
                    (i, f)
                } else {
                    (bi, bf)
                }
            });
    if max < overload_n {
        return Ok(last);
    }
    let end = distance_mm.partition_point(|&d| d < distance_mm[i] - GROUND_REFERENCE_GAP_MM);
    let reference = &force_n[..end];
    if reference.is_empty() {
        // No reference forces: the threshold is undefined and the search does not move.
        return Ok(distance_mm[i]);
    }
    let n = reference.len() as f64;
    let mean = reference.iter().sum::<f64>() / n;
    let sd = (reference.iter().map(|f| (f - mean).powi(2)).sum::<f64>() / n).sqrt();
    let threshold = mean + 5.0 * sd;
    while force_n[i] > threshold {
        if i < GROUND_STEP_SAMPLES {
            return Err(SmpError::BadSignal {
                what: "ground detection".into(),
                message: format!(
                    "the force stays above {threshold:.4} N (mean + 5 SD of the first {end} samples) back to the start of the profile"
                ),
            });
        }
        i -= GROUND_STEP_SAMPLES;
    }
    Ok(distance_mm[i])
}

#[cfg(test)]
mod tests {
    use super::*;

    fn axis(n: usize, spacing: f64) -> Vec<f64> {
        (0..n).map(|i| i as f64 * spacing).collect()
    }

    #[test]
    fn surface_is_the_centre_of_the_first_window_whose_mean_rises() {
        // 0.01 mm spacing; zero force in the air, 0.5 N from 30.25 mm on. Windows centred at
        // k mm hold [k − 1, k + 1): the window at 30 mm is the first whose mean rises
        // (0.5 N × 75 of its 200 samples = 0.1875 N), so the surface is 30 mm.
        let d = axis(6000, 0.01);
        let f: Vec<f64> = d
            .iter()
            .map(|&z| if z >= 30.25 { 0.5 } else { 0.0 })
            .collect();
        assert_eq!(detect_surface(&d, &f).unwrap(), Some(30.0));
        // A rise of 1 mN or less is not a surface; a constant signal has none.
        let small: Vec<f64> = d
            .iter()
            .map(|&z| if z >= 30.0 { 0.000_9 } else { 0.0 })
            .collect();
        assert_eq!(detect_surface(&d, &small).unwrap(), None);
        assert_eq!(detect_surface(&d, &vec![0.2; d.len()]).unwrap(), None);
    }

    #[test]
    fn the_sustained_rule_is_not_fooled_by_excursions_in_air() {
        // 0.01 mm spacing; air at 0.05 N (air band 0.05 ± 5 mN), an excursion to -6 N over
        // 95.0-102.0 mm, the air offset 2 mN higher after it (0.052 N), a 5 mm spike to 0.3 N
        // at 120-125 mm, snow (0.5 N) from 172.25 mm. snowmicropyn's rule fires on the first
        // window after the excursion whose mean rises: the window at 102 mm ([101, 103))
        // holds 100 samples at -6 N and 100 at 0.052 N, mean -2.974 N, 3.026 N above the one
        // at 101 mm (all -6 N). That candidate and the rises into the spike (120 and 121 mm) are
        // followed by windows at the air level within 10 mm; the rise at 172 mm is followed by
        // 10 windows of snow (0.5 N from 173 mm on).
        let d = axis(30_000, 0.01);
        let signal = |z: f64, excursions: bool| match z {
            z if z >= 172.25 => 0.5,
            z if excursions && (95.0..102.0).contains(&z) => -6.0,
            z if excursions && (120.0..125.0).contains(&z) => 0.3,
            z if excursions && z >= 102.0 => 0.052,
            _ => 0.05,
        };
        let f: Vec<f64> = d.iter().map(|&z| signal(z, true)).collect();
        assert_eq!(detect_surface(&d, &f).unwrap(), Some(102.0));
        assert_eq!(detect_surface_sustained(&d, &f).unwrap(), Some(172.0));
        let clean: Vec<f64> = d.iter().map(|&z| signal(z, false)).collect();
        assert_eq!(detect_surface(&d, &clean).unwrap(), Some(172.0));
        assert_eq!(detect_surface_sustained(&d, &clean).unwrap(), Some(172.0));
        // The step signal of the test above (air 0 N: the band's 1 mN floor); no surface on a
        // constant signal, nor where the snow lasts less than 10 mm to the end of the record.
        let d = axis(6000, 0.01);
        let step: Vec<f64> = d
            .iter()
            .map(|&z| if z >= 30.25 { 0.5 } else { 0.0 })
            .collect();
        assert_eq!(detect_surface_sustained(&d, &step).unwrap(), Some(30.0));
        assert_eq!(
            detect_surface_sustained(&d, &vec![0.2; d.len()]).unwrap(),
            None
        );
        let late: Vec<f64> = d
            .iter()
            .map(|&z| if z >= 52.25 { 0.5 } else { 0.0 })
            .collect();
        assert_eq!(detect_surface(&d, &late).unwrap(), Some(52.0));
        assert_eq!(detect_surface_sustained(&d, &late).unwrap(), None);
        assert!(detect_surface_sustained(&[0.0, 1.0], &[0.0]).is_err());
    }

    #[test]
    fn ground_steps_back_from_the_overload_to_the_reference_threshold() {
        // 0.1 mm spacing, 1000 samples. Snow: force alternating 1 and 3 N (mean 2, SD 1 over
        // the samples before 79 mm = 99 mm − 20 mm, so the threshold is 7 N); from sample 900
        // the force climbs 0.1 N per sample from 0.5 N, then holds the overload (10 N) from
        // sample 990. Stepping back 10 samples from 990: 980 (8.5 N), 970 (7.5 N), 960 (6.5 N,
        // below 7): ground at sample 960.
        let d = axis(1000, 0.1);
        let f: Vec<f64> = (0..1000)
            .map(|i| match i {
                0..=899 => 1.0 + 2.0 * (i % 2) as f64,
                900..=989 => 0.5 + (i - 900) as f64 * 0.1,
                _ => 10.0,
            })
            .collect();
        let g = detect_ground(&d, &f, 10.0).unwrap();
        assert!((g - d[960]).abs() < 1e-12, "{g}");
        // Below the overload the ground is the last sample.
        assert_eq!(detect_ground(&d, &f, 10.5).unwrap(), d[999]);
    }

    #[test]
    fn bad_signals_are_errors() {
        assert!(detect_surface(&[0.0, 1.0], &[0.0]).is_err());
        assert!(detect_ground(&[], &[], 40.0).is_err());
        let e = detect_surface(&[0.0, 1.0], &[0.0, f64::NAN]).unwrap_err();
        assert!(e.to_string().contains("sample 1"), "{e}");
        // Force above the threshold right back to the start: the reference is the 5 samples
        // before 0.5 mm (20 mm above the maximum at 20.5 mm), all 0 N, so the threshold is 0 N
        // and every sample stepped back to (205, 195, …, 5) is above it.
        let d = axis(300, 0.1);
        let mut f = vec![5.0; 300];
        f[..5].fill(0.0);
        f[205] = 41.0;
        let e = detect_ground(&d, &f, 40.0).unwrap_err();
        assert!(e.to_string().contains("back to the start"), "{e}");
    }
}
