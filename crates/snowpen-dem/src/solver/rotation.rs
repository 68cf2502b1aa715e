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

/// A value the rotation arithmetic runs on: one f64, or [`F4`] (four clumps, one per lane).
pub(super) trait Lane:
    Copy
    + std::ops::Add<Output = Self>
    + std::ops::Sub<Output = Self>
    + std::ops::Mul<Output = Self>
    + std::ops::Div<Output = Self>
{
    /// Every lane `x`.
    fn splat(x: f64) -> Self;
    /// −x with its sign bit flipped (−(+0) = −0, as f64 negation; not 0 − x).
    fn negated(self) -> Self;
}

impl Lane for f64 {
    #[inline(always)]
    fn splat(x: f64) -> Self {
        x
    }
    #[inline(always)]
    fn negated(self) -> Self {
        -self
    }
}

/// Four f64 lanes (`wide`'s portable vector: two SSE2 registers on the baseline target, so
/// two clumps per instruction). Every operation is the IEEE f64 operation lane by lane (no
/// fused multiply-add), so a lane holds the same bits as the same arithmetic on one f64.
pub(super) type F4 = wide::f64x4;

impl Lane for F4 {
    #[inline(always)]
    fn splat(x: f64) -> Self {
        F4::splat(x)
    }
    /// A sign-bit flip: `wide`'s own `Neg` is 0 − x, which gives +0 for +0 where f64 negation
    /// gives −0 (and a zero's sign can reach the state).
    #[inline(always)]
    fn negated(self) -> Self {
        self ^ F4::splat(-0.0)
    }
}

/// sin and cos; Taylor series for small angles (exact to rounding for |θ| < 1e-3: the first
/// neglected terms are θ⁷/5040 and θ⁸/40320), libm otherwise.
#[inline(always)]
fn sin_cos_small(theta: f64) -> (f64, f64) {
    if theta.abs() < SMALL_ANGLE {
        series(theta)
    } else {
        sin_cos_libm(theta)
    }
}

/// The Taylor series of sin and cos, lane by lane.
#[inline(always)]
fn series<T: Lane>(theta: T) -> (T, T) {
    let one = T::splat(1.0);
    let t2 = theta * theta;
    // Multiplications by reciprocal constants (no divisions in the hot loop).
    let s = theta * (one - t2 * T::splat(1.0 / 6.0) * (one - t2 * T::splat(1.0 / 20.0)));
    let c = one
        - t2 * T::splat(0.5)
            * (one - t2 * T::splat(1.0 / 12.0) * (one - t2 * T::splat(1.0 / 30.0)));
    (s, c)
}

/// libm's sin and cos, out of line: the common small-angle path then keeps its values in registers.
#[cold]
#[inline(never)]
fn sin_cos_libm(theta: f64) -> (f64, f64) {
    theta.sin_cos()
}

/// dt/I per principal axis.
#[inline(always)]
pub(super) fn rotation_rate(inertia: &V3, dt: f64) -> V3 {
    V3::new(dt / inertia[0], dt / inertia[1], dt / inertia[2])
}

/// True if every angle of the splitting over `rate` = dt/I at angular momentum `l` is below the
/// small-angle limit, so that the series applies without a test per angle. Every factor's
/// angle is c·rate[a]·lb[a] with |lb[a]| ≤ |lb| = |l| (the factors are rotations; rounding moves
/// |lb| by a few ulps, far inside the 1e-6 margin), so below the sum of the c·rate[a] times |l|.
/// A NaN anywhere fails the test (a sum, not a max, keeps it).
#[inline(always)]
pub(super) fn small_rotation(rate: &V3, l: &V3) -> bool {
    let bound = (0.5 * rate[0] + 0.5 * rate[1] + rate[2]) * (1.0 + 1e-6);
    bound * bound * l.norm_squared() < SMALL_ANGLE * SMALL_ANGLE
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
    let rate = rotation_rate(inertia, dt);
    // When every angle is small, the series runs without its ten tests and without the
    // register spills of the libm calls.
    if small_rotation(&rate, l) {
        free_rotation_small(q, l, inertia, &rate)
    } else {
        free_rotation_large(q, l, inertia, &rate)
    }
}

/// [`free_rotation`] with a test per angle (libm above the small-angle limit).
#[inline(never)]
pub(super) fn free_rotation_large(
    q: &UnitQuaternion<f64>,
    l: &V3,
    inertia: &V3,
    rate: &V3,
) -> (UnitQuaternion<f64>, V3) {
    free_rotation_with(q, l, inertia, rate, sin_cos_small)
}

/// [`free_rotation`] of one clump when [`small_rotation`] holds.
#[inline(always)]
pub(super) fn free_rotation_small(
    q: &UnitQuaternion<f64>,
    l: &V3,
    inertia: &V3,
    rate: &V3,
) -> (UnitQuaternion<f64>, V3) {
    free_rotation_with(q, l, inertia, rate, series::<f64>)
}

/// The free rotation of one clump with the sin and cos `sc`.
#[inline(always)]
fn free_rotation_with(
    q: &UnitQuaternion<f64>,
    l: &V3,
    inertia: &V3,
    rate: &V3,
    sc: impl Fn(f64) -> (f64, f64) + Copy,
) -> (UnitQuaternion<f64>, V3) {
    let lb = q.inverse_transform_vector(l);
    let mut lb = [lb[0], lb[1], lb[2]];
    let qi = q.quaternion();
    let mut wxyz = (qi.w, qi.i, qi.j, qi.k);
    splitting(&[rate[0], rate[1], rate[2]], &mut lb, &mut wxyz, sc);
    let (w, x, y, z) = wxyz;
    let qn = UnitQuaternion::from_quaternion(Quaternion::new(w, x, y, z));
    let w = qn.transform_vector(&V3::new(lb[0], lb[1], lb[2]).component_div(inertia));
    (qn, w)
}

/// a × b, as nalgebra computes it.
#[inline(always)]
fn cross<T: Lane>(a: &[T; 3], b: &[T; 3]) -> [T; 3] {
    [
        a[1] * b[2] - a[2] * b[1],
        a[2] * b[0] - a[0] * b[2],
        a[0] * b[1] - a[1] * b[0],
    ]
}

/// The unit quaternion (w, u) applied to `v`, as nalgebra's `UnitQuaternion * Vector3`:
/// t = 2 (u × v), v' = t·w + u × t + v.
#[inline(always)]
fn rotate<T: Lane>(w: T, u: &[T; 3], v: &[T; 3]) -> [T; 3] {
    let two = T::splat(2.0);
    let c = cross(u, v);
    let t = [c[0] * two, c[1] * two, c[2] * two];
    let ut = cross(u, &t);
    [
        t[0] * w + ut[0] + v[0],
        t[1] * w + ut[1] + v[1],
        t[2] * w + ut[2] + v[2],
    ]
}

/// [`free_rotation`] of four clumps at once, one per lane, when [`small_rotation`] holds for
/// each: orientation `q` = (w, i, j, k), angular momentum `l`, inertia, `rate` = dt/I; returns
/// the new orientation (w, i, j, k) and angular velocity. Written out in the operations and
/// order nalgebra uses for one clump (inverse rotation, normalisation as (i² + k²) + (j² + w²),
/// division by the norm, rotation), so every lane holds the bits of the one-clump path (checked
/// by the state digests and test `same_bits_with_the_avx2_and_the_baseline_kernels`).
#[inline(always)]
pub(super) fn free_rotation_x4(
    q: [F4; 4],
    l: &[F4; 3],
    inertia: &[F4; 3],
    rate: &[F4; 3],
) -> ([F4; 4], [F4; 3]) {
    let [w, i, j, k] = q;
    // The inverse of a unit quaternion is its conjugate.
    let mut lb = rotate(w, &[i.negated(), j.negated(), k.negated()], l);
    let mut wxyz = (w, i, j, k);
    splitting(rate, &mut lb, &mut wxyz, series::<F4>);
    let (w, i, j, k) = wxyz;
    let n = (F4::splat(0.0) + ((i * i + k * k) + (j * j + w * w))).sqrt();
    let (w, i, j, k) = (w / n, i / n, j / n, k / n);
    let wb = [lb[0] / inertia[0], lb[1] / inertia[1], lb[2] / inertia[2]];
    let om = rotate(w, &[i, j, k], &wb);
    ([w, i, j, k], om)
}

/// The five factors 1(dt/2) 2(dt/2) 3(dt) 2(dt/2) 1(dt/2), unrolled with the axis as a constant
/// (no index arithmetic or branches on the axis); `sc` gives sin and cos.
#[inline(always)]
fn splitting<T: Lane>(
    rate: &[T; 3],
    lb: &mut [T; 3],
    wxyz: &mut (T, T, T, T),
    sc: impl Fn(T) -> (T, T) + Copy,
) {
    let (half, one) = (T::splat(0.5), T::splat(1.0));
    principal_rotation::<T, 0>(half * rate[0] * lb[0], lb, wxyz, sc);
    principal_rotation::<T, 1>(half * rate[1] * lb[1], lb, wxyz, sc);
    principal_rotation::<T, 2>(one * rate[2] * lb[2], lb, wxyz, sc);
    principal_rotation::<T, 1>(half * rate[1] * lb[1], lb, wxyz, sc);
    principal_rotation::<T, 0>(half * rate[0] * lb[0], lb, wxyz, sc);
}

/// One factor of the splitting: rotation by `theta` about body axis `AXIS`, applied to the
/// body-frame angular momentum `lb` (by −θ, the frame turns) and to the orientation
/// q ← q ⊗ (cos θ/2, sin θ/2 e_AXIS), written out for the axis-aligned factor.
#[inline(always)]
fn principal_rotation<T: Lane, const AXIS: usize>(
    theta: T,
    lb: &mut [T; 3],
    wxyz: &mut (T, T, T, T),
    sc: impl Fn(T) -> (T, T),
) {
    let (s, c) = sc(theta);
    let (a, b) = ((AXIS + 1) % 3, (AXIS + 2) % 3);
    let (la, lbb) = (lb[a], lb[b]);
    lb[a] = c * la + s * lbb;
    lb[b] = s.negated() * la + c * lbb;
    let (hs, hc) = sc(T::splat(0.5) * theta);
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

#[cfg(test)]
mod tests {
    use super::*;
    use rand::{Rng, SeedableRng};
    use rand_chacha::ChaCha8Rng;

    /// A clump's orientation, angular momentum [kg m²/s] and principal inertia [kg m²].
    type Clump = (UnitQuaternion<f64>, V3, V3);

    /// The bits of a rotation's result: (w, i, j, k) and ω.
    fn bits(q: &UnitQuaternion<f64>, w: &V3) -> [u64; 7] {
        let c = q.quaternion();
        [c.w, c.i, c.j, c.k, w[0], w[1], w[2]].map(f64::to_bits)
    }

    /// The four-lane free rotation gives, lane by lane, the bits of the one-clump rotation
    /// ([`free_rotation`] itself), for batches of one to four clumps (free lanes repeat the
    /// first, as the body pass fills them): random orientations, inertias over three decades
    /// and angular momenta up to the small-angle limit, and the signed zeros of a clump at rest
    /// in the identity orientation (where `wide`'s own negation, 0 − x, would give +0 for −0).
    #[test]
    fn four_lanes_give_the_bits_of_one_clump_at_a_time() {
        let dt = 1e-7;
        let mut rng = ChaCha8Rng::seed_from_u64(14);
        // Orientations and momenta with exact zeros of either sign (identity, half and quarter
        // turns about an axis; momentum components 0, −0 or small).
        let mut clumps: Vec<Clump> = Vec::new();
        let h = std::f64::consts::FRAC_1_SQRT_2;
        let orientations = [
            Quaternion::new(1.0, 0.0, 0.0, 0.0),
            Quaternion::new(0.0, 1.0, 0.0, 0.0),
            Quaternion::new(h, 0.0, -h, 0.0),
            Quaternion::new(-0.0, 0.0, 0.0, -1.0),
        ];
        let parts = [0.0, -0.0, 3e-9, -2e-9];
        for (a, q) in orientations.iter().enumerate() {
            for b in 0..parts.len().pow(3) {
                let l = V3::new(parts[b % 4], parts[(b / 4) % 4], parts[b / 16]);
                let inertia = V3::new(1e-12, 2e-12 + a as f64 * 1e-13, 3e-12);
                clumps.push((UnitQuaternion::new_unchecked(*q), l, inertia));
            }
        }
        for _ in 0..400 {
            let axis = V3::new(rng.gen(), rng.gen(), rng.gen()) - V3::repeat(0.5);
            let q = UnitQuaternion::from_scaled_axis(axis * 6.0);
            let inertia = V3::from_fn(|_, _| 10f64.powf(-13.0 + 3.0 * rng.gen::<f64>()));
            let rate = rotation_rate(&inertia, dt);
            let dir = (V3::new(rng.gen(), rng.gen(), rng.gen()) - V3::repeat(0.5)).normalize();
            // |l| up to just below the small-angle limit of this clump.
            let bound = (0.5 * rate[0] + 0.5 * rate[1] + rate[2]) * (1.0 + 1e-6);
            let l = dir * (rng.gen::<f64>() * 0.999 * SMALL_ANGLE / bound);
            assert!(small_rotation(&rate, &l));
            clumps.push((q, l, inertia));
        }
        let mut checked = 0;
        for n in 1..=4 {
            for batch in clumps.chunks(n) {
                let lane = |j: usize| &batch[if j < batch.len() { j } else { 0 }];
                let row = |f: &dyn Fn(&Clump) -> f64| {
                    F4::new([f(lane(0)), f(lane(1)), f(lane(2)), f(lane(3))])
                };
                let q4 = [
                    row(&|c| c.0.quaternion().w),
                    row(&|c| c.0.quaternion().i),
                    row(&|c| c.0.quaternion().j),
                    row(&|c| c.0.quaternion().k),
                ];
                let l4 = [row(&|c| c.1[0]), row(&|c| c.1[1]), row(&|c| c.1[2])];
                let i4 = [row(&|c| c.2[0]), row(&|c| c.2[1]), row(&|c| c.2[2])];
                let r4 = [
                    row(&|c| dt / c.2[0]),
                    row(&|c| dt / c.2[1]),
                    row(&|c| dt / c.2[2]),
                ];
                let (qn, w) = free_rotation_x4(q4, &l4, &i4, &r4);
                for (j, (q, l, inertia)) in batch.iter().enumerate() {
                    let (q1, w1) = free_rotation(q, l, inertia, dt);
                    let qj = UnitQuaternion::new_unchecked(Quaternion::new(
                        qn[0].as_array_ref()[j],
                        qn[1].as_array_ref()[j],
                        qn[2].as_array_ref()[j],
                        qn[3].as_array_ref()[j],
                    ));
                    let wj = V3::new(
                        w[0].as_array_ref()[j],
                        w[1].as_array_ref()[j],
                        w[2].as_array_ref()[j],
                    );
                    assert_eq!(bits(&qj, &wj), bits(&q1, &w1), "batch of {n}, lane {j}");
                    checked += 1;
                }
            }
        }
        assert_eq!(checked, 4 * clumps.len());
        // The lanes' negation flips the sign bit, as f64's does (−(+0) = −0).
        let z = F4::splat(0.0).negated().to_array();
        assert!(z.iter().all(|x| x.to_bits() == (-0.0f64).to_bits()));
    }
}
