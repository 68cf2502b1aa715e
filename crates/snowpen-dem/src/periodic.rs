//! Lateral periodic boundaries: a periodic cell along x and y (z is never periodic).
//!
//! Design (see `docs/dem.md`, "Lateral periodic boundaries"):
//! - Positions are **never wrapped**: clumps move continuously and may leave the primary cell;
//!   every sphere–sphere branch vector (bonded or not, including the bond's reference geometry
//!   at creation), every sphere–probe distance (image of the sphere nearest the probe axis) and
//!   the active-zone distance use the minimum image. Displacements are therefore plain
//!   differences of positions, and a checkpoint holds no wrap counters.
//! - The broad phase hashes cells modulo the number of cells per period.
//! - The minimum image is unique only if the period exceeds twice every interaction range:
//!   the solver refuses a cell shorter than 2·(2·R_max + skin) (sphere pairs) or
//!   2·(probe base radius + R_max + skin) (probe) along either axis.
//! - Walls must be parallel to both periodic directions (normal along ±z).

use serde::{Deserialize, Serialize};

use crate::error::DemError;
use crate::state::V3;

/// A periodic cell along x and y: the scene repeats with periods `length_m[0]` along x and
/// `length_m[1]` along y. z is not periodic.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct PeriodicCell {
    /// Periods along x and y [m] (finite, > 0).
    pub length_m: [f64; 2],
    /// Lower corner `[x, y]` of the primary cell [m]. Only [`PeriodicCell::wrap`] uses it (for
    /// output); the physics depends on the lengths only.
    pub origin_m: [f64; 2],
}

/// Nearest integer to `x` (ties away from zero), as f64; fast (no libm call) for |x| < 2⁶².
#[inline(always)]
fn nearest(x: f64) -> f64 {
    (x + 0.5f64.copysign(x)) as i64 as f64
}

impl PeriodicCell {
    /// A cell of periods `length_m` = [L_x, L_y] [m] whose primary image starts at `origin_m`.
    pub fn new(length_m: [f64; 2], origin_m: [f64; 2]) -> Result<Self, DemError> {
        let cell = Self { length_m, origin_m };
        cell.validate()?;
        Ok(cell)
    }

    pub(crate) fn validate(&self) -> Result<(), DemError> {
        for a in 0..2 {
            let l = self.length_m[a];
            if !(l.is_finite() && l > 0.0 && self.origin_m[a].is_finite()) {
                return Err(DemError::InvalidInput {
                    what: "periodic cell",
                    index: a,
                    problem: format!(
                        "length_m[{a}] must be finite and > 0 and origin_m[{a}] finite, found length {l} m, origin {} m",
                        self.origin_m[a]
                    ),
                });
            }
        }
        Ok(())
    }

    /// Minimum image of a branch vector `d` (x and y reduced to [−L/2, L/2]; z unchanged).
    #[inline]
    pub fn minimum_image(&self, d: V3) -> V3 {
        Imager::from(Some(self)).delta(d)
    }

    /// The image of `x` (shifted by whole periods along x and y) nearest to `reference`.
    #[inline]
    pub fn image_near(&self, x: &V3, reference: &V3) -> V3 {
        Imager::from(Some(self)).near(x, reference)
    }

    /// The image of `x` inside the primary cell [origin, origin + L) along x and y.
    pub fn wrap(&self, x: &V3) -> V3 {
        let mut y = *x;
        for a in 0..2 {
            let l = self.length_m[a];
            let o = self.origin_m[a];
            let mut v = o + (x[a] - o).rem_euclid(l);
            if v >= o + l {
                v = o;
            }
            y[a] = v;
        }
        y
    }
}

/// Hot-loop helper: minimum image with precomputed inverse periods; a no-op (bit for bit)
/// without a periodic cell.
#[derive(Debug, Clone, Copy, Default)]
pub(crate) struct Imager {
    on: bool,
    l: [f64; 2],
    half: [f64; 2],
    inv: [f64; 2],
}

impl Imager {
    pub(crate) fn from(cell: Option<&PeriodicCell>) -> Self {
        match cell {
            Some(c) => Self {
                on: true,
                l: c.length_m,
                half: [0.5 * c.length_m[0], 0.5 * c.length_m[1]],
                inv: [1.0 / c.length_m[0], 1.0 / c.length_m[1]],
            },
            None => Self::default(),
        }
    }

    /// Minimum image of the branch vector `d`. Components already within half a period are
    /// left alone (the common case, a well-predicted branch instead of a rounding).
    #[inline(always)]
    pub(crate) fn delta(&self, mut d: V3) -> V3 {
        if self.on {
            if d.x.abs() > self.half[0] {
                d.x -= self.l[0] * nearest(d.x * self.inv[0]);
            }
            if d.y.abs() > self.half[1] {
                d.y -= self.l[1] * nearest(d.y * self.inv[1]);
            }
        }
        d
    }

    /// Image of `x` nearest to `reference` (`x` itself without a cell).
    #[inline(always)]
    pub(crate) fn near(&self, x: &V3, reference: &V3) -> V3 {
        let mut y = *x;
        if self.on {
            y.x -= self.l[0] * nearest((x.x - reference.x) * self.inv[0]);
            y.y -= self.l[1] * nearest((x.y - reference.y) * self.inv[1]);
        }
        y
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn minimum_image_and_wrap() {
        let c = PeriodicCell::new([2.0, 3.0], [-1.0, 0.0]).unwrap();
        let d = c.minimum_image(V3::new(1.9, -2.9, 5.0));
        assert!((d - V3::new(-0.1, 0.1, 5.0)).norm() < 1e-15);
        let d = c.minimum_image(V3::new(10.3, 0.2, 0.0));
        assert!((d.x - 0.3).abs() < 1e-14 && d.y == 0.2);
        let y = c.image_near(&V3::new(7.2, 7.0, 1.0), &V3::new(0.0, 0.0, 0.0));
        assert!((y - V3::new(-0.8, 1.0, 1.0)).norm() < 1e-14, "{y}");
        let w = c.wrap(&V3::new(-3.5, -0.5, 2.0));
        assert!((w - V3::new(0.5, 2.5, 2.0)).norm() < 1e-15, "{w}");
        assert!(PeriodicCell::new([0.0, 1.0], [0.0; 2]).is_err());
        assert!(PeriodicCell::new([1.0, f64::NAN], [0.0; 2]).is_err());
        // No cell: identity, bit for bit.
        let v = V3::new(0.1, 0.2, 0.3);
        assert_eq!(Imager::from(None).delta(v), v);
    }
}
