//! Rigid-body rotation helpers: branch-free sign, small-angle sin/cos, free rotation.

use super::*;

#[inline]
pub(super) fn v3(a: [f64; 3]) -> V3 {
    V3::new(a[0], a[1], a[2])
}

/// The larger of a running maximum `acc` and `x`: `acc.max(x)` in one instruction (`maxsd`).
/// The same bits as `f64::max` while `acc` is not NaN (it starts at 0 and only takes values that
/// compare greater): a NaN `x` leaves `acc`, as `max` does; the values here are squared norms,
/// never −0, so ties are equal bits.
#[inline(always)]
pub(super) fn larger(acc: f64, x: f64) -> f64 {
    if x > acc {
        x
    } else {
        acc
    }
}

/// sign(x) ∈ {−1, 0, 1} (0 for ±0 and NaN), branch-free.
#[inline]
pub(super) fn sign(x: f64) -> f64 {
    ((x > 0.0) as i32 - (x < 0.0) as i32) as f64
}

/// Angles below which [`sin_cos_small`] uses its Taylor series [rad].
const SMALL_ANGLE: f64 = 1e-3;

/// sin and cos; Taylor series for small angles (exact to rounding for |θ| < 1e-3: the first
/// neglected terms are θ⁷/5040 and θ⁸/40320), libm otherwise. With `SMALL` the caller has
/// shown |θ| < 1e-3 and the series is used without a test (the same bits as the test would give).
#[inline(always)]
fn sin_cos_small<const SMALL: bool>(theta: f64) -> (f64, f64) {
    if SMALL || theta.abs() < SMALL_ANGLE {
        let t2 = theta * theta;
        // Multiplications by reciprocal constants (no divisions in the hot loop).
        let s = theta * (1.0 - t2 * (1.0 / 6.0) * (1.0 - t2 * (1.0 / 20.0)));
        let c = 1.0 - t2 * 0.5 * (1.0 - t2 * (1.0 / 12.0) * (1.0 - t2 * (1.0 / 30.0)));
        (s, c)
    } else {
        sin_cos_libm(theta)
    }
}

/// libm's sin and cos, out of line: the common small-angle path then keeps its values in registers.
#[cold]
#[inline(never)]
fn sin_cos_libm(theta: f64) -> (f64, f64) {
    theta.sin_cos()
}

/// Free rigid-body rotation over `dt` at constant world angular momentum `l`, by the symplectic
/// splitting of Dullweber, Leimkuhler & McLachlan (1997): exact rotations about the principal
/// axes 1(dt/2) 2(dt/2) 3(dt) 2(dt/2) 1(dt/2). Conserves |L| exactly and the rotational energy
/// without drift (bounded O(dt²) error). Returns the new orientation and world angular velocity.
#[inline(always)]
pub fn free_rotation(
    q: &UnitQuaternion<f64>,
    l: &V3,
    inertia: &V3,
    dt: f64,
) -> (UnitQuaternion<f64>, V3) {
    let mut lb = q.inverse_transform_vector(l);
    let qi = q.quaternion();
    let mut wxyz = (qi.w, qi.i, qi.j, qi.k);
    let rate = V3::new(dt / inertia[0], dt / inertia[1], dt / inertia[2]);
    // Every factor's angle is c·rate[a]·lb[a] with |lb[a]| ≤ |lb| = |l| (the factors are
    // rotations; rounding moves |lb| by a few ulps, far inside the 1e-6 margin), so below the
    // sum of the c·rate[a] times |l|: when that is below the small-angle limit, all ten angles
    // (and their halves) are, and the series runs without its tests and without the register
    // spills of the libm calls. A NaN anywhere fails the test (a sum, not a max, keeps it).
    let bound = (0.5 * rate[0] + 0.5 * rate[1] + rate[2]) * (1.0 + 1e-6);
    if bound * bound * l.norm_squared() < SMALL_ANGLE * SMALL_ANGLE {
        splitting::<true>(&rate, &mut lb, &mut wxyz);
    } else {
        splitting::<false>(&rate, &mut lb, &mut wxyz);
    }
    let (w, x, y, z) = wxyz;
    let qq = Quaternion::new(w, x, y, z);
    let qn = UnitQuaternion::from_quaternion(qq);
    let w = qn.transform_vector(&lb.component_div(inertia));
    (qn, w)
}

/// The five factors 1(dt/2) 2(dt/2) 3(dt) 2(dt/2) 1(dt/2), unrolled with the axis as a constant
/// (no index arithmetic or branches on the axis).
#[inline(always)]
fn splitting<const SMALL: bool>(rate: &V3, lb: &mut V3, wxyz: &mut (f64, f64, f64, f64)) {
    principal_rotation::<0, SMALL>(0.5 * rate[0] * lb[0], lb, wxyz);
    principal_rotation::<1, SMALL>(0.5 * rate[1] * lb[1], lb, wxyz);
    principal_rotation::<2, SMALL>(1.0 * rate[2] * lb[2], lb, wxyz);
    principal_rotation::<1, SMALL>(0.5 * rate[1] * lb[1], lb, wxyz);
    principal_rotation::<0, SMALL>(0.5 * rate[0] * lb[0], lb, wxyz);
}

/// One factor of the splitting: rotation by `theta` about body axis `AXIS`, applied to the
/// body-frame angular momentum `lb` (by −θ, the frame turns) and to the orientation
/// q ← q ⊗ (cos θ/2, sin θ/2 e_AXIS), written out for the axis-aligned factor.
#[inline(always)]
fn principal_rotation<const AXIS: usize, const SMALL: bool>(
    theta: f64,
    lb: &mut V3,
    wxyz: &mut (f64, f64, f64, f64),
) {
    let (s, c) = sin_cos_small::<SMALL>(theta);
    let (a, b) = ((AXIS + 1) % 3, (AXIS + 2) % 3);
    let (la, lbb) = (lb[a], lb[b]);
    lb[a] = c * la + s * lbb;
    lb[b] = -s * la + c * lbb;
    let (hs, hc) = sin_cos_small::<SMALL>(0.5 * theta);
    let (w, x, y, z) = *wxyz;
    *wxyz = match AXIS {
        0 => (
            w * hc - x * hs,
            w * hs + x * hc,
            y * hc + z * hs,
            z * hc - y * hs,
        ),
        1 => (
            w * hc - y * hs,
            x * hc - z * hs,
            w * hs + y * hc,
            x * hs + z * hc,
        ),
        _ => (
            w * hc - z * hs,
            x * hc + y * hs,
            y * hc - x * hs,
            w * hs + z * hc,
        ),
    };
}
