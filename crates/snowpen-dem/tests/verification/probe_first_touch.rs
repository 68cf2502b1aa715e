//! The probe's first-touch height (the push starts where the snow is) against closed forms.

use super::*;

/// First touch of a sharp cone from its three features (apex point, cone face, base rim), each
/// solved in closed form in the meridian plane; the first touch is the highest of them.
fn first_touch_analytic(probe: &snowpen_dem::Probe, d: f64, zc: f64, r: f64) -> Option<f64> {
    let a = 0.5 * probe.apex_angle_rad;
    let (s, c) = a.sin_cos();
    let (rb, hb) = (probe.base_radius_m, probe.cone_height_m());
    let mut best: Option<f64> = None;
    let mut take = |t: f64| best = Some(best.map_or(t, |b: f64| b.max(t)));
    if d <= r {
        take(zc + (r * r - d * d).sqrt());
    }
    if (d - rb).abs() <= r {
        take(zc - hb + (r * r - (d - rb) * (d - rb)).sqrt());
    }
    // Face: signed distance d·cos a − zr·sin a = r with zr = zc − T, foot on the segment.
    let zr = (d * c - r) / s;
    let foot = d * s + zr * c;
    if foot >= 0.0 && foot <= hb / c {
        take(zc - zr);
    }
    best
}

#[test]
fn probe_first_touch_matches_closed_form_for_a_sharp_cone() {
    // A 1 mm cone (60°, sharp) and spheres all around its footprint, seeded.
    let probe = snowpen_dem::Probe::smp_like([0.2e-3, -0.1e-3, 5e-3], [0.0; 3], 1e-3, 2e-3, 0.0);
    let mut seed = 0x9e37_79b9_7f4a_7c15u64;
    let mut uniform = || {
        seed = seed
            .wrapping_mul(6364136223846793005)
            .wrapping_add(1442695040888963407);
        (seed >> 11) as f64 / (1u64 << 53) as f64
    };
    let (mut apex, mut face, mut rim, mut missed) = (0, 0, 0, 0);
    for _ in 0..4000 {
        let r = 20e-6 + 300e-6 * uniform();
        let d = (1e-3 + r) * 1.05 * uniform();
        let phi = 2.0 * PI * uniform();
        let zc = 1e-3 * uniform();
        let centre = V3::new(0.2e-3 + d * phi.cos(), -0.1e-3 + d * phi.sin(), zc);
        let got = probe.first_touch_tip_z_m(&centre, r);
        let want = first_touch_analytic(&probe, d, zc, r);
        match (got, want) {
            (Some(g), Some(w)) => {
                assert!(
                    (g - w).abs() <= 1e-12 * r.max(1e-3),
                    "d {d} r {r}: {g} vs {w}"
                );
                if d <= r && (w - zc - (r * r - d * d).sqrt()).abs() < 1e-15 {
                    apex += 1;
                } else if (d - 1e-3).abs() <= r && w > zc - probe.cone_height_m() + 1e-15 {
                    rim += 1;
                } else {
                    face += 1;
                }
            }
            (None, None) => missed += 1,
            other => panic!("d {d} r {r}: bisection and closed form disagree: {other:?}"),
        }
    }
    // Every feature and the outside of the footprint were exercised.
    assert!(
        apex > 20 && face > 1000 && rim > 20 && missed > 20,
        "{apex} {face} {rim} {missed}"
    );
}

#[test]
fn probe_first_touch_with_a_rounded_apex_touches_and_not_before() {
    let probe = snowpen_dem::Probe::smp_like([0.0, 0.0, 3e-3], [0.0; 3], 1e-3, 2e-3, 50e-6);
    let r = 100e-6;
    // Straight below the axis: the lowest point of the rounding touches the sphere's top.
    let t = probe
        .first_touch_tip_z_m(&V3::new(0.0, 0.0, 1e-3), r)
        .unwrap();
    assert!((t - (1e-3 + r)).abs() < 1e-18, "{t}");
    // Off axis: at the returned height the distance is r; a hair higher it is more.
    for d in [20e-6, 60e-6, 300e-6, 999e-6, 1.05e-3] {
        let centre = V3::new(d, 0.0, 1e-3);
        let t = probe.first_touch_tip_z_m(&centre, r).unwrap();
        let at = |tip_z: f64| {
            let mut p = probe;
            p.tip_position_m.z = tip_z;
            p.surface_point(&centre).signed_distance_m
        };
        assert!(
            (at(t) - r).abs() < 1e-15,
            "d {d}: distance {} at the touch",
            at(t)
        );
        assert!(at(t + 1e-9) > r, "d {d}: touching above the first touch");
    }
    assert_eq!(
        probe.first_touch_tip_z_m(&V3::new(1.2e-3, 0.0, 0.0), r),
        None
    );
}
