//! Analytic kinematic bodies: planar walls and the penetrometer probe (rounded cone + shaft),
//! with exact signed distance and outward normal.

use serde::{Deserialize, Serialize};

use crate::error::DemError;
use crate::state::V3;

/// An infinite planar wall moving at a constant velocity.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct Wall {
    /// A point of the plane at time t [m].
    pub point_m: V3,
    /// Unit normal pointing into the half-space where the spheres live.
    pub normal: V3,
    /// Prescribed velocity [m s⁻¹].
    pub velocity_m_s: V3,
    /// Force exerted by the spheres on the wall at the last step [N].
    pub force_n: [f64; 3],
}

impl Wall {
    /// A fixed wall through `point_m` with inward normal `normal` (normalised here).
    pub fn fixed(point_m: [f64; 3], normal: [f64; 3]) -> Self {
        Self {
            point_m: V3::from(point_m),
            normal: V3::from(normal),
            velocity_m_s: V3::zeros(),
            force_n: [0.0; 3],
        }
    }

    pub(crate) fn validate(&self, index: usize) -> Result<(), DemError> {
        let n = self.normal.norm();
        let ok = n.is_finite()
            && n > 0.0
            && self.point_m.iter().all(|x| x.is_finite())
            && self.velocity_m_s.iter().all(|x| x.is_finite());
        if !ok {
            return Err(DemError::InvalidInput {
                what: "wall",
                index,
                problem: format!(
                    "need a finite point and velocity and a non-zero normal, found point {:?} normal {:?}",
                    self.point_m, self.normal
                ),
            });
        }
        Ok(())
    }

    /// Signed distance of `x` from the plane (positive on the sphere side) [m].
    #[inline]
    pub fn signed_distance(&self, x: &V3) -> f64 {
        (x - self.point_m).dot(&self.normal)
    }
}

/// Kinematic penetrometer: a cone of full apex angle `apex_angle_rad` whose tip is rounded by a
/// sphere of radius `apex_radius_m` tangent to the cone, widening to `base_radius_m`, followed by
/// a cylindrical shaft of the same radius and length `shaft_length_m` (closed by a flat top).
/// Its axis is the world z axis; the tip points to −z. It translates at `velocity_m_s`.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct Probe {
    /// Lowest point of the (rounded) tip at time t [m].
    pub tip_position_m: V3,
    /// Prescribed velocity [m s⁻¹] (e.g. [0, 0, −0.02]).
    pub velocity_m_s: V3,
    /// Full apex angle of the cone [rad] (SMP: 60° = π/3).
    pub apex_angle_rad: f64,
    /// Radius of the cone base and of the shaft [m] (SMP: 2.5 mm).
    pub base_radius_m: f64,
    /// Length of the cylindrical shaft above the cone base [m].
    pub shaft_length_m: f64,
    /// Radius of the rounding sphere at the apex [m] (0 = sharp).
    pub apex_radius_m: f64,
    /// Force exerted by the spheres on the probe at the last step [N].
    pub force_n: [f64; 3],
    /// Torque of those forces about the tip point [N m].
    pub torque_n_m: [f64; 3],
}

/// Closest-point query result on a kinematic surface.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct SurfacePoint {
    /// Signed distance (negative inside the body) [m].
    pub signed_distance_m: f64,
    /// Outward unit normal of the body at the closest point.
    pub normal: V3,
}

impl Probe {
    /// A 60° cone probe with the given base radius, shaft length and apex rounding radius,
    /// tip at `tip_position_m`, moving at `velocity_m_s`.
    pub fn smp_like(
        tip_position_m: [f64; 3],
        velocity_m_s: [f64; 3],
        base_radius_m: f64,
        shaft_length_m: f64,
        apex_radius_m: f64,
    ) -> Self {
        Self {
            tip_position_m: V3::from(tip_position_m),
            velocity_m_s: V3::from(velocity_m_s),
            apex_angle_rad: std::f64::consts::FRAC_PI_3,
            base_radius_m,
            shaft_length_m,
            apex_radius_m,
            force_n: [0.0; 3],
            torque_n_m: [0.0; 3],
        }
    }

    pub(crate) fn validate(&self) -> Result<(), DemError> {
        let err = |problem: String| DemError::InvalidInput {
            what: "probe",
            index: 0,
            problem,
        };
        if !(self.apex_angle_rad > 0.0 && self.apex_angle_rad < std::f64::consts::PI) {
            return Err(err(format!(
                "apex_angle_rad must be in (0, π), found {}",
                self.apex_angle_rad
            )));
        }
        if !(self.base_radius_m.is_finite() && self.base_radius_m > 0.0) {
            return Err(err(format!(
                "base_radius_m must be > 0, found {}",
                self.base_radius_m
            )));
        }
        if !(self.shaft_length_m.is_finite() && self.shaft_length_m >= 0.0) {
            return Err(err(format!(
                "shaft_length_m must be >= 0, found {}",
                self.shaft_length_m
            )));
        }
        let ha = 0.5 * self.apex_angle_rad;
        if !(self.apex_radius_m.is_finite()
            && self.apex_radius_m >= 0.0
            && self.apex_radius_m * ha.cos() < self.base_radius_m)
        {
            return Err(err(format!(
                "apex_radius_m must be >= 0 and smaller than base_radius_m / cos(half angle) = {}, found {}",
                self.base_radius_m / ha.cos(),
                self.apex_radius_m
            )));
        }
        if !self.tip_position_m.iter().all(|x| x.is_finite())
            || !self.velocity_m_s.iter().all(|x| x.is_finite())
        {
            return Err(err("non-finite tip position or velocity".into()));
        }
        Ok(())
    }

    /// Height of the cone base above the tip [m].
    pub fn cone_height_m(&self) -> f64 {
        let ha = 0.5 * self.apex_angle_rad;
        let hs = self.apex_radius_m * (1.0 - 1.0 / ha.sin());
        hs + self.base_radius_m / ha.tan()
    }

    /// Radius of the probe's cross-section at height `h_m` above the tip (0 outside) [m].
    pub fn profile_radius_m(&self, h_m: f64) -> f64 {
        let ha = 0.5 * self.apex_angle_rad;
        let (s, c) = ha.sin_cos();
        let ra = self.apex_radius_m;
        let hs = ra * (1.0 - 1.0 / s);
        let ht = ra * (1.0 - s);
        let hb = self.cone_height_m();
        let top = hb + self.shaft_length_m;
        if h_m < 0.0 || h_m > top {
            0.0
        } else if h_m < ht {
            (ra * ra - (h_m - ra) * (h_m - ra)).max(0.0).sqrt()
        } else if h_m < hb {
            ((h_m - hs) * s / c).min(self.base_radius_m)
        } else {
            self.base_radius_m
        }
    }

    /// Exact signed distance from `x` to the probe surface and the outward normal there.
    pub fn surface_point(&self, x: &V3) -> SurfacePoint {
        let ha = 0.5 * self.apex_angle_rad;
        let (s, c) = ha.sin_cos();
        let ra = self.apex_radius_m;
        let rb = self.base_radius_m;
        let d = x - self.tip_position_m;
        let rho = (d.x * d.x + d.y * d.y).sqrt();
        let h = d.z;
        let hb = self.cone_height_m();
        let top = hb + self.shaft_length_m;
        // Meridian-plane points: circle centre C = (0, ra), tangent point T, base B, top corner U.
        let (tr, th) = (ra * c, ra * (1.0 - s));
        let (br, bh) = (rb, hb);
        let (ur, uh) = (rb, top);
        // Closest point on each boundary piece (q_rho, q_h, piece normal).
        let mut best = (f64::INFINITY, 0.0, 0.0, 0.0, -1.0);
        let mut consider = |qr: f64, qh: f64, nr: f64, nh: f64| {
            let dd = (rho - qr) * (rho - qr) + (h - qh) * (h - qh);
            if dd < best.0 {
                best = (dd, qr, qh, nr, nh);
            }
        };
        // Arc (outward directions from (0,-1) to (c,-s)).
        if ra > 0.0 {
            let (ur_, uh_) = (rho, h - ra);
            let len = (ur_ * ur_ + uh_ * uh_).sqrt();
            if len > 0.0 {
                let theta = ur_.atan2(-uh_);
                if (0.0..=std::f64::consts::FRAC_PI_2 - ha).contains(&theta) {
                    consider(ra * ur_ / len, ra + ra * uh_ / len, ur_ / len, uh_ / len);
                } else {
                    consider(0.0, 0.0, 0.0, -1.0);
                    consider(tr, th, c, -s);
                }
            } else {
                consider(0.0, 0.0, 0.0, -1.0);
            }
        }
        let mut segment = |ar: f64, ah: f64, br_: f64, bh_: f64, nr: f64, nh: f64| {
            let (er, eh) = (br_ - ar, bh_ - ah);
            let l2 = er * er + eh * eh;
            let t = if l2 > 0.0 {
                (((rho - ar) * er + (h - ah) * eh) / l2).clamp(0.0, 1.0)
            } else {
                0.0
            };
            consider(ar + t * er, ah + t * eh, nr, nh);
        };
        segment(tr, th, br, bh, c, -s);
        segment(br, bh, ur, uh, 1.0, 0.0);
        segment(ur, uh, 0.0, uh, 0.0, 1.0);
        let (dd, qr, qh, pnr, pnh) = best;
        let dist = dd.sqrt();
        let inside = h >= 0.0 && h <= top && rho <= self.profile_radius_m(h);
        let (mut nr, mut nh) = (pnr, pnh);
        if dist > 1e-12 * rb {
            let sgn = if inside { -1.0 } else { 1.0 };
            nr = sgn * (rho - qr) / dist;
            nh = sgn * (h - qh) / dist;
        }
        let (ex, ey) = if rho > 1e-300 {
            (d.x / rho, d.y / rho)
        } else {
            (1.0, 0.0)
        };
        SurfacePoint {
            signed_distance_m: if inside { -dist } else { dist },
            normal: V3::new(nr * ex, nr * ey, nh),
        }
    }

    /// Highest tip height [m] at which this probe, moved along z with its axis fixed, touches
    /// the sphere of centre `centre_m` and radius `radius_m`; `None` when the sphere lies
    /// outside the probe's footprint (horizontal distance to the axis ≥ base radius + radius),
    /// so that the descending probe never meets it.
    ///
    /// The probe is convex, so its signed distance to the centre is a convex function of the
    /// tip height and the heights where it is ≤ `radius_m` form one interval. The result is the
    /// upper end of that interval, found by bisection on [`Probe::surface_point`] to the last
    /// representable bit.
    pub fn first_touch_tip_z_m(&self, centre_m: &V3, radius_m: f64) -> Option<f64> {
        let dx = centre_m.x - self.tip_position_m.x;
        let dy = centre_m.y - self.tip_position_m.y;
        let rho = (dx * dx + dy * dy).sqrt();
        let rb = self.base_radius_m;
        // (NaN inputs fail this test too.)
        if rho.is_nan() || radius_m.is_nan() || rho >= rb + radius_m {
            return None;
        }
        let hb = self.cone_height_m();
        let distance_at = |tip_z: f64| {
            let x = V3::new(
                centre_m.x,
                centre_m.y,
                centre_m.z - tip_z + self.tip_position_m.z,
            );
            self.surface_point(&x).signed_distance_m
        };
        // Above: every point of the probe is at least `radius_m` above the centre.
        let mut above = centre_m.z + radius_m;
        // Below: the centre is inside the cone base (rho ≤ rb) or within `radius_m` of the
        // shaft's side (rho > rb).
        let mut below = if rho <= rb {
            centre_m.z - hb
        } else {
            centre_m.z - hb - 0.5 * self.shaft_length_m
        };
        if distance_at(above) <= radius_m {
            return Some(above);
        }
        debug_assert!(distance_at(below) <= radius_m);
        loop {
            let mid = 0.5 * (above + below);
            if mid <= below || mid >= above {
                return Some(below);
            }
            if distance_at(mid) <= radius_m {
                below = mid;
            } else {
                above = mid;
            }
        }
    }
}
