//! Grain bodies as gauge functions.
//!
//! A body is described by a *gauge* `g(d)` of the offset `d = x − centre` (voxel units): the body
//! is `{g ≤ 1}`. Unions of ellipsoids use `g = min_e |M_e (d − o_e)|`; convex polytopes use
//! `g = max_k n_k·d / h_k`. Both are 1 on the surface, < 1 inside and grow outwards, so the
//! generator can give each voxel to the body with the smallest gauge: between two overlapping
//! bodies the separating surface `{g_a = g_b}` passes through their intersection rim, i.e. it is
//! the neck.

use rand::Rng;
use rand_chacha::ChaCha8Rng;

use crate::Preset;

type V3 = [f64; 3];

fn dot(a: V3, b: V3) -> f64 {
    a[0] * b[0] + a[1] * b[1] + a[2] * b[2]
}

fn norm(a: V3) -> f64 {
    dot(a, a).sqrt()
}

/// Rotation matrix (rows) of a uniformly random rotation (Shoemake's quaternion method).
pub(crate) fn random_rotation(rng: &mut ChaCha8Rng) -> [V3; 3] {
    let u1: f64 = rng.gen();
    let u2: f64 = rng.gen::<f64>() * std::f64::consts::TAU;
    let u3: f64 = rng.gen::<f64>() * std::f64::consts::TAU;
    let (a, b) = ((1.0 - u1).sqrt(), u1.sqrt());
    let (w, x, y, z) = (a * u2.sin(), a * u2.cos(), b * u3.sin(), b * u3.cos());
    [
        [
            1.0 - 2.0 * (y * y + z * z),
            2.0 * (x * y - z * w),
            2.0 * (x * z + y * w),
        ],
        [
            2.0 * (x * y + z * w),
            1.0 - 2.0 * (x * x + z * z),
            2.0 * (y * z - x * w),
        ],
        [
            2.0 * (x * z - y * w),
            2.0 * (y * z + x * w),
            1.0 - 2.0 * (x * x + y * y),
        ],
    ]
}

/// Uniform random unit vector.
pub(crate) fn random_direction(rng: &mut ChaCha8Rng) -> V3 {
    let z: f64 = rng.gen_range(-1.0..1.0);
    let phi: f64 = rng.gen::<f64>() * std::f64::consts::TAU;
    let r = (1.0 - z * z).max(0.0).sqrt();
    [r * phi.cos(), r * phi.sin(), z]
}

/// One ellipsoid of a union: `|m (d − offset)| ≤ 1`.
#[derive(Debug, Clone)]
struct Ellipsoid {
    offset: V3,
    /// Rows = body axes divided by the semi-axis lengths.
    m: [V3; 3],
    /// Half-extents `[x, y, z]` of its axis-aligned bounding box about `offset`.
    half: V3,
}

/// A half-space `n·d ≤ h` of a convex polytope (n unit, h > 0).
#[derive(Debug, Clone)]
struct Plane {
    n: V3,
    h: f64,
}

#[derive(Debug, Clone)]
enum Body {
    Ellipsoids(Vec<Ellipsoid>),
    Polytope(Vec<Plane>),
}

/// A grain body centred at the origin, in voxel units.
#[derive(Debug, Clone)]
pub(crate) struct GrainShape {
    body: Body,
    /// Radius of a ball around the origin containing the body.
    pub bound_radius: f64,
    /// Half-extents `[x, y, z]` of an axis-aligned box around the origin containing the body.
    pub half_extent: V3,
}

impl GrainShape {
    /// Gauge at offset `d` from the centre (≤ 1 inside).
    #[inline]
    pub fn gauge(&self, d: V3) -> f64 {
        match &self.body {
            Body::Ellipsoids(es) => {
                let mut best = f64::INFINITY;
                for e in es {
                    let p = [d[0] - e.offset[0], d[1] - e.offset[1], d[2] - e.offset[2]];
                    let q = [dot(e.m[0], p), dot(e.m[1], p), dot(e.m[2], p)];
                    best = best.min(dot(q, q));
                }
                best.sqrt()
            }
            Body::Polytope(ps) => {
                let mut best = f64::NEG_INFINITY;
                for p in ps {
                    best = best.max(dot(p.n, d) / p.h);
                }
                best
            }
        }
    }

    /// Uniform scaling by `f` about the centre.
    fn scale(&mut self, f: f64) {
        self.bound_radius *= f;
        self.half_extent = self.half_extent.map(|h| h * f);
        match &mut self.body {
            Body::Ellipsoids(es) => {
                for e in es {
                    e.offset = [e.offset[0] * f, e.offset[1] * f, e.offset[2] * f];
                    for row in &mut e.m {
                        *row = [row[0] / f, row[1] / f, row[2] / f];
                    }
                }
            }
            Body::Polytope(ps) => ps.iter_mut().for_each(|p| p.h *= f),
        }
    }

    /// Volume estimate by midpoint sampling of the bounding cube on an `n³` lattice.
    fn volume(&self, n: usize) -> f64 {
        let r = self.bound_radius;
        let step = 2.0 * r / n as f64;
        let mut count = 0usize;
        for a in 0..n {
            for b in 0..n {
                for c in 0..n {
                    let d = [
                        -r + (a as f64 + 0.5) * step,
                        -r + (b as f64 + 0.5) * step,
                        -r + (c as f64 + 0.5) * step,
                    ];
                    if self.gauge(d) <= 1.0 {
                        count += 1;
                    }
                }
            }
        }
        count as f64 * step * step * step
    }

    /// Distance from the centre to the outermost surface point along the unit direction `u`.
    pub fn extent_along(&self, u: V3) -> f64 {
        let inside = |t: f64| self.gauge([u[0] * t, u[1] * t, u[2] * t]) <= 1.0;
        let step = (self.bound_radius / 64.0).max(1e-3);
        let mut t = self.bound_radius;
        while t > 0.0 && !inside(t) {
            t -= step;
        }
        if t <= 0.0 {
            return 0.0;
        }
        let (mut lo, mut hi) = (t, t + step);
        for _ in 0..30 {
            let mid = 0.5 * (lo + hi);
            if inside(mid) {
                lo = mid;
            } else {
                hi = mid;
            }
        }
        lo
    }

    /// A random body of the preset whose volume is that of a sphere of radius
    /// `equivalent_radius` (voxels), up to the lattice volume estimate (≈ 1 %).
    pub fn random(preset: Preset, equivalent_radius: f64, rng: &mut ChaCha8Rng) -> Self {
        let mut shape = match preset {
            Preset::Rg => rounded(rng),
            Preset::Df => fragment(rng),
            Preset::Fc => faceted(rng),
        };
        let target = 4.0 / 3.0 * std::f64::consts::PI * equivalent_radius.powi(3);
        let v = shape.volume(28);
        shape.scale((target / v).cbrt());
        shape
    }
}

/// Ellipsoid with semi-axes `radii` along the rows of `rot`, centred at `offset`.
fn ellipsoid(offset: V3, radii: V3, rot: [V3; 3]) -> Ellipsoid {
    let m = [0, 1, 2].map(|a| {
        [
            rot[a][0] / radii[a],
            rot[a][1] / radii[a],
            rot[a][2] / radii[a],
        ]
    });
    // Support function of the ellipsoid along world axis w: √(Σ_b (r_b · rot[b][w])²).
    let half = [0, 1, 2].map(|w| {
        (0..3)
            .map(|b| (radii[b] * rot[b][w]).powi(2))
            .sum::<f64>()
            .sqrt()
    });
    Ellipsoid { offset, m, half }
}

fn union_shape(es: Vec<Ellipsoid>, bounds: f64) -> GrainShape {
    let half_extent = [0, 1, 2].map(|w| {
        es.iter()
            .map(|e| e.offset[w].abs() + e.half[w])
            .fold(0.0, f64::max)
            * 1.02
    });
    GrainShape {
        body: Body::Ellipsoids(es),
        bound_radius: bounds * 1.02,
        half_extent,
    }
}

/// RG: one near-spherical ellipsoid, plus 0–2 smaller lobes that contain the centre.
fn rounded(rng: &mut ChaCha8Rng) -> GrainShape {
    let main_r = [1.0, rng.gen_range(0.8..1.0), rng.gen_range(0.72..1.0)];
    let mut es = vec![ellipsoid([0.0; 3], main_r, random_rotation(rng))];
    let mut bound: f64 = 1.0;
    let extra = (rng.gen::<f64>() < 0.5) as usize + (rng.gen::<f64>() < 0.2) as usize;
    for _ in 0..extra {
        let dir = random_direction(rng);
        let dist = rng.gen_range(0.3..0.5);
        let r = rng.gen_range(0.6..0.85);
        let radii = [r, r * rng.gen_range(0.8..1.0), r * rng.gen_range(0.75..1.0)];
        es.push(ellipsoid(
            dir.map(|c| c * dist),
            radii,
            random_rotation(rng),
        ));
        bound = bound.max(dist + r);
    }
    union_shape(es, bound)
}

/// DF: 2–4 prolate arms (aspect 1.8–3) radiating from the centre.
fn fragment(rng: &mut ChaCha8Rng) -> GrainShape {
    let n = rng.gen_range(2..=4usize);
    let mut es = Vec::with_capacity(n);
    let mut bound: f64 = 0.0;
    for _ in 0..n {
        let rot = random_rotation(rng);
        let long = rng.gen_range(0.8..1.2);
        let aspect = rng.gen_range(1.8..3.0);
        let radii = [long, long / aspect, long / aspect * rng.gen_range(0.7..1.0)];
        // Shift along the arm's long axis so that the arm still contains the centre.
        let shift = long * rng.gen_range(0.15..0.5) * if rng.gen::<bool>() { 1.0 } else { -1.0 };
        let offset = rot[0].map(|c| c * shift);
        es.push(ellipsoid(offset, radii, rot));
        bound = bound.max(shift.abs() + long);
    }
    union_shape(es, bound)
}

/// FC: hexagonal plate (c/a 0.25–0.5) or prism (c/a 1.2–2.2), face distances jittered ±10 %.
fn faceted(rng: &mut ChaCha8Rng) -> GrainShape {
    let rot = random_rotation(rng);
    let a = 1.0; // circumradius of the hexagon
    let c_over_a = if rng.gen::<bool>() {
        rng.gen_range(0.25..0.5)
    } else {
        rng.gen_range(1.2..2.2)
    };
    let half_c = 0.5 * c_over_a * a;
    let apothem = a * 3f64.sqrt() / 2.0;
    let twist: f64 = rng.gen::<f64>() * std::f64::consts::FRAC_PI_3;
    let mut planes = Vec::with_capacity(8);
    // Body frame: rows of `rot` are the body axes; c axis = rot[2].
    let to_world =
        |b: V3| -> V3 { [0, 1, 2].map(|w| rot[0][w] * b[0] + rot[1][w] * b[1] + rot[2][w] * b[2]) };
    for k in 0..6 {
        let ang = twist + k as f64 * std::f64::consts::FRAC_PI_3;
        let n = to_world([ang.cos(), ang.sin(), 0.0]);
        planes.push(Plane {
            n,
            h: apothem * rng.gen_range(0.9..1.1),
        });
    }
    for sign in [1.0, -1.0] {
        planes.push(Plane {
            n: to_world([0.0, 0.0, sign]),
            h: half_c * rng.gen_range(0.9..1.1),
        });
    }
    // Side faces at most 1.1 apothems away put the vertices within 1.1 a radially; basal faces
    // within 1.1 half_c axially: the body lies in that cylinder.
    let (radial, axial) = (1.1 * a, 1.1 * half_c);
    let bound = (radial * radial + axial * axial).sqrt();
    let c_axis = rot[2];
    let half_extent =
        c_axis.map(|cw| (radial * (1.0 - cw * cw).max(0.0).sqrt() + axial * cw.abs()) * 1.02);
    debug_assert!(planes.iter().all(|p| (norm(p.n) - 1.0).abs() < 1e-9));
    GrainShape {
        body: Body::Polytope(planes),
        bound_radius: bound * 1.02,
        half_extent,
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use rand::SeedableRng;

    #[test]
    fn bodies_have_requested_volume_and_contain_centre() {
        let mut rng = ChaCha8Rng::seed_from_u64(7);
        for preset in Preset::ALL {
            for _ in 0..20 {
                let s = GrainShape::random(preset, 10.0, &mut rng);
                assert!(s.gauge([0.0; 3]) < 1.0, "{preset:?} centre outside");
                let v = s.volume(80);
                let target = 4.0 / 3.0 * std::f64::consts::PI * 1000.0;
                assert!(
                    (v / target - 1.0).abs() < 0.03,
                    "{preset:?}: {v} vs {target}"
                );
                // Nothing beyond the bounding radius.
                for _ in 0..50 {
                    let u = random_direction(&mut rng);
                    let t = s.bound_radius * 1.001;
                    assert!(s.gauge(u.map(|c| c * t)) > 1.0);
                    // Points inside the body lie inside the axis-aligned box.
                    let p = u.map(|c| c * s.extent_along(u) * 0.999);
                    assert!(
                        (0..3).all(|w| p[w].abs() <= s.half_extent[w]),
                        "{preset:?} AABB"
                    );
                }
            }
        }
    }

    #[test]
    fn axis_aligned_bounds_contain_the_body() {
        let mut rng = ChaCha8Rng::seed_from_u64(3);
        for preset in Preset::ALL {
            for _ in 0..30 {
                let s = GrainShape::random(preset, 8.0, &mut rng);
                let r = s.bound_radius;
                let n = 40;
                for a in 0..n {
                    for b in 0..n {
                        for c in 0..n {
                            let d = [a, b, c].map(|q| -r + (q as f64 + 0.5) * 2.0 * r / n as f64);
                            if s.gauge(d) <= 1.0 {
                                assert!(
                                    (0..3).all(|w| d[w].abs() <= s.half_extent[w]),
                                    "{preset:?}: {d:?} outside {:?}",
                                    s.half_extent
                                );
                            }
                        }
                    }
                }
            }
        }
    }

    #[test]
    fn extent_of_sphere_is_radius() {
        let s = union_shape(
            vec![ellipsoid(
                [0.0; 3],
                [5.0; 3],
                [[1.0, 0.0, 0.0], [0.0, 1.0, 0.0], [0.0, 0.0, 1.0]],
            )],
            5.0,
        );
        assert!(s.half_extent.iter().all(|&h| (h - 5.1).abs() < 1e-9));
        let t = s.extent_along([0.6, 0.0, 0.8]);
        assert!((t - 5.0).abs() < 1e-6, "{t}");
    }
}
