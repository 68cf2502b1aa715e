//! The snow surface under the probe: the height of the tip at its first touch of the sample.
//!
//! Depths are measured from this surface, as an SMP measures them from the snow surface at the
//! probe, not from the highest grain anywhere in the sample (which on a rough top lies well
//! above the snow the probe meets).

use snowpen_dem::{PeriodicCell, Probe, V3};

/// Highest tip height [m] at which `probe`, descending along its vertical axis, touches one of
/// `spheres` (centre [m], radius [m]), counting the periodic images of a lateral cell; `None`
/// if no sphere lies within the probe's footprint.
pub fn surface_under_probe_z_m(
    probe: &Probe,
    spheres: &[([f64; 3], f64)],
    periodic: Option<&PeriodicCell>,
) -> Option<f64> {
    let shifts: Vec<[f64; 2]> = match periodic {
        None => vec![[0.0, 0.0]],
        Some(cell) => {
            let [lx, ly] = cell.length_m;
            (-1..=1)
                .flat_map(|i| (-1..=1).map(move |j| [i as f64 * lx, j as f64 * ly]))
                .collect()
        }
    };
    let mut surface: Option<f64> = None;
    for &(c, r) in spheres {
        // The image nearest the axis, then its neighbours (a footprint wider than half a
        // period can reach more than one image).
        let near = match periodic {
            Some(cell) => cell.image_near(&V3::from(c), &probe.tip_position_m),
            None => V3::from(c),
        };
        for s in &shifts {
            let x = V3::new(near.x + s[0], near.y + s[1], near.z);
            if let Some(z) = probe.first_touch_tip_z_m(&x, r) {
                surface = Some(surface.map_or(z, |best| best.max(z)));
            }
        }
    }
    surface
}
