//! Phase 3 of a step, one pass per clump: gather the member forces from the contact results,
//! integrate the clump (leap-frog, Cundall damping, free rotation, sleep and wake), place its
//! members, and measure how far they moved since the last Verlet rebuild.
//!
//! The pass reads only the contact results and the clump's own members, and writes only the
//! clump and its members, so clumps are independent: the work is split into fixed chunks of
//! [`BODY_CHUNK`] clumps, each with its own statistics, reduced in chunk order (same bits for
//! any number of threads). This one pass replaces five parallel regions of the earlier solver
//! (Verlet sweep, sphere loads, clump sums, clump integration, member placement) and its three
//! sweeps over the spheres.

use super::rotation::{
    free_rotation_large, free_rotation_small, free_rotation_x4, larger, rotation_rate,
    small_rotation, F4,
};
use super::zone::{clump_extent, near_probe, ZoneEvent};
use super::*;

/// What the body pass reads and does not change.
struct BodyInputs<'a> {
    pairs: &'a ContactList,
    boundary: &'a ContactList,
    load_start: &'a [u32],
    load_entries: &'a [u32],
    /// Per pair contact, its live flag ([`ContactScratch::live`]).
    live: &'a [u8],
    /// Compact the live entries of every chunk first (a live flag changed).
    live_dirty: bool,
    bnd_start: &'a [u32],
    radius_m: &'a [f64],
    offset_body_m: &'a [V3],
    mass_kg: &'a [f64],
    /// Inertial over true mass (empty = all 1).
    mass_scale: &'a [f64],
    inertia_kg_m2: &'a [V3],
    kinematic: &'a [bool],
    first_sphere: &'a [u32],
    pair_reference_m: &'a [V3],
    boundary_reference_m: &'a [V3],
    dt: f64,
    lambda: f64,
    g: V3,
    g_norm: f64,
    moments: bool,
    zone: Option<ZoneSettings>,
    /// Young's modulus [Pa], for the contact stiffness of the zone's displacement rule.
    young_pa: f64,
    /// The zone's displacement rule is on: sum each clump's bond stiffness.
    stiffness_sum: bool,
    img: Imager,
    /// The clumps to visit (None: all), and the chunk boundaries over the clumps.
    visit: Option<&'a [u32]>,
    bounds: &'a [usize],
    /// Record the sleep and wake events (for the zone's work lists).
    record_events: bool,
}

/// One chunk of clumps `[c0, c0 + x.len())` and their member spheres, which start at `s0`.
struct BodyChunk<'a> {
    c0: usize,
    s0: usize,
    x: &'a mut [V3],
    q: &'a mut [UnitQuaternion<f64>],
    v: &'a mut [V3],
    l: &'a mut [V3],
    w: &'a mut [V3],
    force: &'a mut [V3],
    torque: &'a mut [V3],
    asleep: &'a mut [bool],
    calm: &'a mut [u32],
    sphere_x: &'a mut [V3],
    sphere_v: &'a mut [V3],
    /// The chunk's spheres' part of `Solver::live_entries` (from `load_start[s0]`) and of
    /// `Solver::live_end` (from `s0`).
    live_entries: &'a mut [u32],
    live_end: &'a mut [u32],
    stats: ClumpChunkStats,
    events: Vec<ZoneEvent>,
    /// Chunk number.
    index: usize,
}

/// Clump `k`'s pose and velocities (x, q, v, L, ω) and its sleep state (asleep, calm steps).
type ClumpMut<'c> = (
    (
        &'c mut V3,
        &'c mut UnitQuaternion<f64>,
        &'c mut V3,
        &'c mut V3,
        &'c mut V3,
    ),
    (&'c mut bool, &'c mut u32),
);

impl BodyChunk<'_> {
    /// Clump `k` of the chunk (counted from `c0`), to update in place.
    #[inline(always)]
    fn clump_mut(&mut self, k: usize) -> ClumpMut<'_> {
        (
            (
                &mut self.x[k],
                &mut self.q[k],
                &mut self.v[k],
                &mut self.l[k],
                &mut self.w[k],
            ),
            (&mut self.asleep[k], &mut self.calm[k]),
        )
    }
}

impl<L: ContactLaw> Solver<L> {
    /// The body pass over the clumps to visit (all, or the zone's work list); returns the
    /// reduced statistics (the members' motion of the visited clumps) and the sleep and wake
    /// events in order.
    pub(super) fn bodies(&mut self, state: &mut State) -> (ClumpChunkStats, Vec<ZoneEvent>) {
        let p = &self.params;
        let zone_on = p.active_zone;
        let zone = zone_on.then(|| self.zone_settings(state));
        let g = v3(p.gravity_m_per_s2);
        let nc = state.clumps.len();
        let visit = if self.lists { self.zone.visit() } else { None };
        let mut bounds = std::mem::take(&mut self.body_bounds);
        chunk_bounds(visit, nc, BODY_CHUNK, &mut bounds);
        let inputs = BodyInputs {
            pairs: &state.contacts,
            boundary: &state.boundary_contacts,
            load_start: &self.load_start,
            load_entries: &self.load_entries,
            live: &self.pair_scratch.live,
            live_dirty: self.live_dirty,
            bnd_start: &self.bnd_start,
            radius_m: &state.spheres.radius_m,
            offset_body_m: &state.spheres.offset_body_m,
            mass_kg: &state.clumps.mass_kg,
            mass_scale: &state.clumps.mass_scale,
            inertia_kg_m2: &state.clumps.principal_inertia_kg_m2,
            kinematic: &state.clumps.kinematic,
            first_sphere: &state.clumps.first_sphere,
            pair_reference_m: &state.verlet.sphere_reference_m,
            boundary_reference_m: &state.verlet.boundary_sphere_reference_m,
            dt: state.time_step_s,
            lambda: p.damping,
            g,
            g_norm: g.norm(),
            moments: p.moment_law,
            zone,
            young_pa: p.young_modulus_pa,
            stiffness_sum: zone.is_some_and(|z| z.displacement_m.is_some()),
            img: Imager::from(state.periodic.as_ref()),
            visit,
            bounds: &bounds,
            record_events: self.lists,
        };
        let (asleep, calm) = if zone_on {
            (&mut state.sleep.asleep, &mut state.sleep.calm_steps)
        } else {
            (&mut self.off_asleep, &mut self.off_calm)
        };
        let first_sphere = inputs.first_sphere;
        // Cut every per-clump and per-sphere array at the chunk boundaries.
        let mut chunks = Vec::with_capacity(bounds.len() - 1);
        let mut rest = (
            &mut state.clumps.position_m[..],
            &mut state.clumps.orientation[..],
            &mut state.clumps.velocity_m_s[..],
            &mut state.clumps.angular_momentum_kg_m2_s[..],
            &mut state.clumps.angular_velocity_rad_s[..],
            &mut state.clumps.force_n[..],
            &mut state.clumps.torque_n_m[..],
            &mut asleep[..],
            &mut calm[..],
            &mut state.spheres.position_m[..],
            &mut state.spheres.velocity_m_s[..],
            &mut self.live_entries[..],
            &mut self.live_end[..],
        );
        let load_start = inputs.load_start;
        for (index, w) in bounds.windows(2).enumerate() {
            let (c0, n) = (w[0], w[1] - w[0]);
            let s0 = first_sphere[c0] as usize;
            let ns = first_sphere[c0 + n] as usize - s0;
            let (x, x_rest) = std::mem::take(&mut rest.0).split_at_mut(n);
            let (q, q_rest) = std::mem::take(&mut rest.1).split_at_mut(n);
            let (v, v_rest) = std::mem::take(&mut rest.2).split_at_mut(n);
            let (l, l_rest) = std::mem::take(&mut rest.3).split_at_mut(n);
            let (w, w_rest) = std::mem::take(&mut rest.4).split_at_mut(n);
            let (force, f_rest) = std::mem::take(&mut rest.5).split_at_mut(n);
            let (torque, t_rest) = std::mem::take(&mut rest.6).split_at_mut(n);
            let (asl, a_rest) = std::mem::take(&mut rest.7).split_at_mut(n);
            let (clm, m_rest) = std::mem::take(&mut rest.8).split_at_mut(n);
            let (sx, sx_rest) = std::mem::take(&mut rest.9).split_at_mut(ns);
            let (sv, sv_rest) = std::mem::take(&mut rest.10).split_at_mut(ns);
            let ne = (load_start[s0 + ns] - load_start[s0]) as usize;
            let (le, le_rest) = std::mem::take(&mut rest.11).split_at_mut(ne);
            let (lend, lend_rest) = std::mem::take(&mut rest.12).split_at_mut(ns);
            rest = (
                x_rest, q_rest, v_rest, l_rest, w_rest, f_rest, t_rest, a_rest, m_rest, sx_rest,
                sv_rest, le_rest, lend_rest,
            );
            chunks.push(BodyChunk {
                c0,
                s0,
                x,
                q,
                v,
                l,
                w,
                force,
                torque,
                asleep: asl,
                calm: clm,
                sphere_x: sx,
                sphere_v: sv,
                live_entries: le,
                live_end: lend,
                stats: ClumpChunkStats::default(),
                events: Vec::new(),
                index,
            });
        }
        let min_len = min_chunks_per_task(chunks.len());
        let isa = self.isa;
        chunks
            .par_iter_mut()
            .with_min_len(min_len)
            .for_each(|ch| match isa {
                #[cfg(target_arch = "x86_64")]
                // SAFETY: a solver holds `Avx2` only where the processor has it.
                KernelIsa::Avx2 => unsafe { body_chunk_avx2(&inputs, ch) },
                _ => body_chunk(&inputs, ch),
            });
        let mut tot = ClumpChunkStats::default();
        let mut events = Vec::new();
        for ch in &mut chunks {
            events.append(&mut ch.events);
            let s = &ch.stats;
            tot.kinetic_j += s.kinetic_j;
            tot.damping_j += s.damping_j;
            tot.gravity_j += s.gravity_j;
            tot.kinematic_j += s.kinematic_j;
            tot.max_speed2 = tot.max_speed2.max(s.max_speed2);
            tot.non_finite |= s.non_finite;
            tot.frozen_kinetic_j += s.frozen_kinetic_j;
            tot.asleep += s.asleep;
            tot.sleeps += s.sleeps;
            tot.wakes += s.wakes;
            tot.sphere_updates += s.sphere_updates;
            tot.pair_motion2_m2 = tot.pair_motion2_m2.max(s.pair_motion2_m2);
            tot.boundary_motion2_m2 = tot.boundary_motion2_m2.max(s.boundary_motion2_m2);
        }
        let compacted = inputs.live_dirty && !chunks.is_empty();
        drop(chunks);
        self.body_bounds = bounds;
        if compacted {
            // The chunks cover every clump (also with a work list), so every sphere's live
            // entries are current.
            self.live_dirty = false;
        }
        if zone_on {
            state.energy.frozen_kinetic_j += tot.frozen_kinetic_j;
            state.sleep.asleep_count = tot.asleep;
            state.sleep.sleep_events += tot.sleeps;
            state.sleep.wake_events += tot.wakes;
            state.sleep.sphere_updates += tot.sphere_updates;
        }
        (tot, events)
    }
}

/// Force and torque on a sphere of radius `r` from its pair-contact entries `entries` (see
/// [`Solver::refresh_indices`]) and its boundary contact results `bnd`, in list order: pairs
/// where it is body 1, pairs where it is body 2, bond moments (same order), boundaries.
#[inline(always)]
fn sphere_load(inp: &BodyInputs, r: f64, entries: &[u32], bnd: &[ContactOutput]) -> (V3, V3) {
    let c = inp.pairs;
    let mut f = V3::zeros();
    let mut t = V3::zeros();
    for &e in entries {
        let o = &c.output[(e & !SECOND_BODY) as usize];
        // Body 1: force −F, body 2: +F (negation is exact, so f + (−F) = f − F bit for bit);
        // arm ∓(r − u_n/2) n on either side, hence the same torque term.
        let sgn = if e & SECOND_BODY != 0 { 1.0 } else { -1.0 };
        f += sgn * v3(o.force_n);
        t -= (r - 0.5 * o.overlap_m) * v3(o.normal_cross_force_n);
    }
    if inp.moments {
        // Bond moments: −M on body 1, +M on body 2.
        for &e in entries {
            let m = v3(c.moment_n_m[(e & !SECOND_BODY) as usize]);
            if e & SECOND_BODY != 0 {
                t += m;
            } else {
                t -= m;
            }
        }
    }
    for o in bnd {
        f += v3(o.force_n);
        t -= (r - 0.5 * o.overlap_m) * v3(o.normal_cross_force_n);
    }
    (f, t)
}

/// Normal stiffness [N/m] of the intact bonds of a sphere of radius `r`, from its pair entries
/// `entries` (all of them: a bond is stiff also while its force is zero), kn = 2·E·r·r'/(r + r').
/// The zone's displacement rule measures loads against it. Frictional contacts do not count: a
/// clump they alone hold can slide or roll under a load far below kn × any small length.
#[inline]
fn bond_stiffness(inp: &BodyInputs, r: f64, entries: &[u32]) -> f64 {
    let c = inp.pairs;
    let e = inp.young_pa;
    let mut k = 0.0;
    for &en in entries {
        let i = (en & !SECOND_BODY) as usize;
        if c.state[i].flags & FLAG_BONDED == 0 {
            continue;
        }
        let other = if en & SECOND_BODY != 0 {
            c.body1[i]
        } else {
            c.body2[i]
        } as usize;
        let ro = inp.radius_m[other];
        k += 2.0 * e * r * ro / (r + ro);
    }
    k
}

/// |F|² + |T|²/ext²: the load of the displacement rule as a force [N²] (a torque T about the
/// centre acts on the clump's rim like a force T/ext).
#[inline]
fn load_squared(f: &V3, t: &V3, ext: f64) -> f64 {
    f.norm_squared() + t.norm_squared() / (ext * ext)
}

/// [`body_chunk`] compiled with AVX2 (same operations, same bits; see [`super::isa`]).
///
/// # Safety
/// The processor must have AVX2.
#[cfg(target_arch = "x86_64")]
#[target_feature(enable = "avx2")]
unsafe fn body_chunk_avx2(inp: &BodyInputs, ch: &mut BodyChunk) {
    body_chunk(inp, ch)
}

/// Clumps per batch of the body pass: the free rotations of a batch's aspherical clumps run
/// together, one clump per lane of a SIMD vector.
const LANES: usize = 4;

/// How a clump of a batch moves.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
enum Motion {
    /// Kinematic: moved (at its prescribed velocity) or not.
    Kinematic(bool),
    /// Asleep (the active zone): its members stay.
    #[default]
    Asleep,
    /// Dynamic, isotropic: the rotation is done.
    Isotropic,
    /// Dynamic, aspherical, every splitting angle below the small-angle limit: the rotation
    /// runs in a batch.
    SmallRotation,
    /// Dynamic, aspherical, a larger angle: the rotation runs alone.
    LargeRotation,
}

/// What the first half of a clump's update (loads, translation, torque and angular momentum)
/// leaves for its rotation and the second half (energies in their order, zone rules, members).
#[derive(Debug, Clone, Copy, Default)]
struct Pending {
    c: usize,
    motion: Motion,
    /// A sleeping clump woke up in this step.
    woke: bool,
    f: V3,
    t: V3,
    /// Its intact bonds' normal stiffness [N/m] (the zone's displacement rule only, else 0).
    stiffness: f64,
    m: f64,
    g: V3,
    ext: f64,
    thr: f64,
    /// The translation's damping, gravity and kinetic energy terms, v_new².
    damping_j: f64,
    gravity_j: f64,
    kinetic_j: f64,
    speed2: f64,
    v_new: V3,
    td: V3,
    w_old: V3,
    l_old: V3,
    l_new: V3,
    inertia: V3,
    rate: V3,
    q_new: UnitQuaternion<f64>,
    w_new: V3,
}

/// The body pass over one chunk of clumps, in batches of [`LANES`] clumps: the first halves of
/// the batch's clumps, their rotations (the small ones together, one per lane), their second
/// halves. Every clump's arithmetic is the same as one clump at a time, and every energy term
/// is added in the same order (the first half only computes them), so the results are the same
/// bits.
#[inline(always)]
fn body_chunk(inp: &BodyInputs, ch: &mut BodyChunk) {
    let mut acc = ClumpChunkStats::default();
    // Entries of this chunk's spheres start at `base` in `load_entries` and `live_entries`.
    let base = inp.load_start[ch.s0] as usize;
    if inp.live_dirty {
        // Keep the live entries of each sphere, in order (branch-free: every entry is written,
        // the next write moves on only after a live one).
        for (m, end) in ch.live_end.iter_mut().enumerate() {
            let s = ch.s0 + m;
            let (a, b) = (inp.load_start[s] as usize, inp.load_start[s + 1] as usize);
            let mut n = a - base;
            for &e in &inp.load_entries[a..b] {
                ch.live_entries[n] = e;
                n += inp.live[(e & !SECOND_BODY) as usize] as usize;
            }
            *end = (n + base) as u32;
        }
    }
    let mut items = chunk_items(inp.visit, inp.bounds, ch.index, BODY_CHUNK);
    let mut batch = [Pending::default(); LANES];
    loop {
        let mut n = 0;
        for p in batch.iter_mut() {
            let Some(c) = items.next() else { break };
            first_half(inp, ch, base, c, &mut acc, p);
            n += 1;
        }
        if n == 0 {
            break;
        }
        rotate_batch(&mut batch[..n]);
        for p in &batch[..n] {
            second_half(inp, ch, p, &mut acc);
        }
    }
    ch.stats = acc;
}

/// The rotations of a batch's aspherical clumps: the small ones together (one per lane; the
/// free lanes repeat the first), the others alone.
#[inline(always)]
fn rotate_batch(batch: &mut [Pending]) {
    let mut lanes = [0usize; LANES];
    let mut n = 0;
    for (i, p) in batch.iter_mut().enumerate() {
        match p.motion {
            Motion::SmallRotation => {
                lanes[n] = i;
                n += 1;
            }
            Motion::LargeRotation => {
                let q = p.q_new;
                (p.q_new, p.w_new) = free_rotation_large(&q, &p.l_new, &p.inertia, &p.rate);
            }
            _ => {}
        }
    }
    if n == 1 {
        let p = &mut batch[lanes[0]];
        let q = p.q_new;
        (p.q_new, p.w_new) = free_rotation_small(&q, &p.l_new, &p.inertia, &p.rate);
    } else if n > 1 {
        // Lane j holds clump lanes[j]; the free lanes repeat the first (results dropped).
        let mut v = [[0.0f64; LANES]; 13];
        for j in 0..LANES {
            let p = &batch[lanes[if j < n { j } else { 0 }]];
            let qc = p.q_new.quaternion();
            let vals = [
                qc.w,
                qc.i,
                qc.j,
                qc.k,
                p.l_new[0],
                p.l_new[1],
                p.l_new[2],
                p.inertia[0],
                p.inertia[1],
                p.inertia[2],
                p.rate[0],
                p.rate[1],
                p.rate[2],
            ];
            for (row, x) in v.iter_mut().zip(vals) {
                row[j] = x;
            }
        }
        let f4 = |r: usize| F4::new(v[r]);
        let (qn, w) = free_rotation_x4(
            [f4(0), f4(1), f4(2), f4(3)],
            &[f4(4), f4(5), f4(6)],
            &[f4(7), f4(8), f4(9)],
            &[f4(10), f4(11), f4(12)],
        );
        for (j, &i) in lanes[..n].iter().enumerate() {
            let p = &mut batch[i];
            p.q_new = UnitQuaternion::new_unchecked(Quaternion::new(
                qn[0].as_array_ref()[j],
                qn[1].as_array_ref()[j],
                qn[2].as_array_ref()[j],
                qn[3].as_array_ref()[j],
            ));
            p.w_new = V3::new(
                w[0].as_array_ref()[j],
                w[1].as_array_ref()[j],
                w[2].as_array_ref()[j],
            );
        }
    }
}

/// The first half of clump `c`'s update: its member loads, then (kinematic) its prescribed
/// motion, or (dynamic) the wake check, the translation and the damped angular momentum, with
/// the energy terms computed but not yet added.
#[inline(always)]
fn first_half(
    inp: &BodyInputs,
    ch: &mut BodyChunk,
    base: usize,
    c: usize,
    acc: &mut ClumpChunkStats,
    p: &mut Pending,
) {
    let dt = inp.dt;
    let bnd_out = &inp.boundary.output[..];
    let k = c - ch.c0;
    let (sa, sb) = (
        inp.first_sphere[c] as usize,
        inp.first_sphere[c + 1] as usize,
    );
    // The members' slices (one bounds check each instead of one per member and access).
    let (la, lb) = (sa - ch.s0, sb - ch.s0);
    let sx = &ch.sphere_x[la..lb];
    let load_start = &inp.load_start[sa..sb];
    let live_end = &ch.live_end[la..lb];
    let bnd_start = &inp.bnd_start[sa..=sb];
    let radius = &inp.radius_m[sa..sb];
    // Accumulation: member forces, then the clump's force and torque about its centre.
    let mut f = V3::zeros();
    let mut t = V3::zeros();
    let mut stiffness = 0.0;
    let xc = ch.x[k];
    let stiffness_sum = inp.stiffness_sum && !inp.kinematic[c];
    for m in 0..radius.len() {
        let entries = &ch.live_entries[load_start[m] as usize - base..live_end[m] as usize - base];
        let bnd = &bnd_out[bnd_start[m] as usize..bnd_start[m + 1] as usize];
        let (fs, ts) = sphere_load(inp, radius[m], entries, bnd);
        f += fs;
        t += ts + (sx[m] - xc).cross(&fs);
        if stiffness_sum {
            let all = &inp.load_entries
                [inp.load_start[sa + m] as usize..inp.load_start[sa + m + 1] as usize];
            stiffness += bond_stiffness(inp, radius[m], all);
        }
    }
    ch.force[k] = f;
    ch.torque[k] = t;
    // Every field a later stage reads on this clump's path is written below (the slot keeps
    // the previous clump's values otherwise: no struct-sized copy per clump).
    (p.c, p.f, p.t, p.stiffness, p.woke) = (c, f, t, stiffness, false);
    let ((x, q, v, l, w), sleep) = ch.clump_mut(k);
    if inp.kinematic[c] {
        // Held still, its members stay exactly where they are (with the active zone it is
        // at rest, and the work lists do not visit it).
        let moves = *v != V3::zeros() || *w != V3::zeros();
        if moves {
            acc.kinematic_j -= (f.dot(v) + t.dot(w)) * dt;
            *x += *v * dt;
            *q = UnitQuaternion::from_scaled_axis(*w * dt) * *q;
        }
        p.motion = Motion::Kinematic(moves);
        return;
    }
    integrate_first_half(inp, p, (x, q, v, l, w), sleep, acc);
}

/// The second half of a clump's update: (dynamic) the energy terms in their order, the new
/// angular momentum, velocity and orientation, the zone's sleep rule and the finiteness check;
/// then its members from the pose and their Verlet motion, and its zone events.
#[inline(always)]
fn second_half(inp: &BodyInputs, ch: &mut BodyChunk, p: &Pending, acc: &mut ClumpChunkStats) {
    let c = p.c;
    let k = c - ch.c0;
    let (sa, sb) = (
        inp.first_sphere[c] as usize,
        inp.first_sphere[c + 1] as usize,
    );
    let sleeps = acc.sleeps;
    let moved = match p.motion {
        Motion::Kinematic(moves) => moves,
        Motion::Asleep => false,
        _ => {
            let (pose, sleep) = ch.clump_mut(k);
            integrate_second_half(inp, p, pose, sleep, acc);
            true
        }
    };
    let (x, q, v, w) = (&ch.x[k], &ch.q[k], &ch.v[k], &ch.w[k]);
    let (la, lb) = (sa - ch.s0, sb - ch.s0);
    let sx = &mut ch.sphere_x[la..lb];
    let sv = &mut ch.sphere_v[la..lb];
    let offsets = &inp.offset_body_m[sa..sb];
    let pair_ref = &inp.pair_reference_m[sa..sb];
    let bnd_ref = &inp.boundary_reference_m[sa..sb];
    // Members from the pose, and their Verlet motion since the last rebuilds (asleep ones
    // too: they may have moved before).
    let mut motion = [0.0f64; 2];
    if moved {
        acc.sphere_updates += (sb - sa) as u64;
        let rot = *q.to_rotation_matrix().matrix();
        for m in 0..offsets.len() {
            let arm = rot * offsets[m];
            let xs = *x + arm;
            sx[m] = xs;
            sv[m] = *v + w.cross(&arm);
            motion[0] = larger(motion[0], (xs - pair_ref[m]).norm_squared());
            motion[1] = larger(motion[1], (xs - bnd_ref[m]).norm_squared());
        }
    } else {
        for m in 0..sx.len() {
            let xs = sx[m];
            motion[0] = larger(motion[0], (xs - pair_ref[m]).norm_squared());
            motion[1] = larger(motion[1], (xs - bnd_ref[m]).norm_squared());
        }
    }
    acc.pair_motion2_m2 = larger(acc.pair_motion2_m2, motion[0]);
    acc.boundary_motion2_m2 = larger(acc.boundary_motion2_m2, motion[1]);
    if inp.record_events {
        if p.woke {
            ch.events.push(ZoneEvent::Wake(c as u32));
        }
        if acc.sleeps > sleeps {
            ch.events.push(ZoneEvent::Sleep(c as u32, motion));
        }
    }
}

/// Leap-frog update of dynamic clump `p.c` under force and torque `p.f`, `p.t`, first half:
/// the active zone's wake check (an asleep clump stays: [`Motion::Asleep`]), the translation
/// with Cundall damping and gravity (energy terms kept in `p`), the damped torque and the new
/// angular momentum; an isotropic clump's rotation; the rotation rate and the small-angle test
/// of an aspherical one.
#[allow(clippy::type_complexity)]
#[inline(always)]
fn integrate_first_half(
    inp: &BodyInputs,
    p: &mut Pending,
    body: (&mut V3, &mut UnitQuaternion<f64>, &mut V3, &mut V3, &mut V3),
    sleep: (&mut bool, &mut u32),
    acc: &mut ClumpChunkStats,
) {
    let c = p.c;
    let (f, t, stiffness) = (p.f, p.t, p.stiffness);
    let (x, q, v, l, w) = body;
    let (sleeping, calm) = sleep;
    let (dt, lambda, mut g, mut g_norm) = (inp.dt, inp.lambda, inp.g, inp.g_norm);
    // A mass-scaled clump keeps its true weight.
    if let Some(&s) = inp.mass_scale.get(c) {
        g /= s;
        g_norm /= s;
    }
    let img = inp.img;
    let m = inp.mass_kg[c];
    let inertia = inp.inertia_kg_m2[c];
    // Active zone: extent, force threshold (of the force rule), wake check of a sleeping clump.
    let (ext, thr) = match &inp.zone {
        Some(zs) => {
            let ext = clump_extent(inp.first_sphere, inp.offset_body_m, inp.radius_m, c);
            (ext, zs.force_n.unwrap_or(0.1 * m * g_norm))
        }
        None => (0.0, 0.0),
    };
    (p.m, p.g, p.ext, p.thr) = (m, g, ext, thr);
    if let (Some(zs), true) = (&inp.zone, *sleeping) {
        let near = zs
            .tip
            .is_some_and(|tip| near_probe(&img, x, ext, &tip, zs.radius_m));
        let f_net = f + m * g;
        let loaded = match zs.displacement_m {
            // The load would move it by more than 2δ: |F|² + |T|²/ext² > (2δ·k)².
            Some(d) => load_squared(&f_net, &t, ext) > 4.0 * d * d * stiffness * stiffness,
            None => f_net.norm() > 2.0 * thr || t.norm() > 2.0 * thr * ext,
        };
        if near || loaded {
            *sleeping = false;
            *calm = 0;
            acc.wakes += 1;
            p.woke = true;
        } else {
            acc.asleep += 1;
            p.motion = Motion::Asleep;
            return;
        }
    }
    // Translation: a = F/m + g, Cundall damping per component.
    let a0 = f / m + g;
    let mut a = a0;
    for d in 0..3 {
        a[d] *= 1.0 - lambda * sign(a[d] * (v[d] + 0.5 * dt * a[d]));
    }
    let v_new = *v + dt * a;
    let vbar = 0.5 * (*v + v_new);
    p.damping_j = m * (a - a0).dot(&vbar) * dt;
    p.gravity_j = m * g.dot(&vbar) * dt;
    p.kinetic_j = 0.5 * m * vbar.norm_squared();
    p.speed2 = v_new.norm_squared();
    p.v_new = v_new;
    *v = v_new;
    *x += dt * v_new;
    // Rotation.
    let imax = inertia.max();
    let isotropic = imax - inertia.min() <= 1e-12 * imax;
    let w_old = *w;
    let mut td = t;
    if isotropic {
        let alpha = t / imax;
        for d in 0..3 {
            td[d] *= 1.0 - lambda * sign(alpha[d] * (w_old[d] + 0.5 * dt * alpha[d]));
        }
    } else {
        for d in 0..3 {
            td[d] *= 1.0 - lambda * sign(t[d] * w_old[d]);
        }
    }
    let l_old = *l;
    let l_new = l_old + dt * td;
    (p.td, p.w_old, p.l_old, p.l_new) = (td, w_old, l_old, l_new);
    if isotropic {
        let w_new = l_new / imax;
        p.q_new = UnitQuaternion::from_scaled_axis(w_new * dt) * *q;
        p.w_new = w_new;
        p.motion = Motion::Isotropic;
    } else {
        // The rotation starts from the current orientation.
        p.q_new = *q;
        p.inertia = inertia;
        p.rate = rotation_rate(&inertia, dt);
        p.motion = if small_rotation(&p.rate, &l_new) {
            Motion::SmallRotation
        } else {
            Motion::LargeRotation
        };
    }
}

/// Second half of a dynamic clump's leap-frog update (after its rotation): the energy terms in
/// the order of one clump at a time, the new state, the active zone's sleep rule, the
/// finiteness check.
#[allow(clippy::type_complexity)]
#[inline(always)]
fn integrate_second_half(
    inp: &BodyInputs,
    p: &Pending,
    body: (&mut V3, &mut UnitQuaternion<f64>, &mut V3, &mut V3, &mut V3),
    sleep: (&mut bool, &mut u32),
    acc: &mut ClumpChunkStats,
) {
    let (x, q, v, l, w) = body;
    let (sleeping, calm) = sleep;
    let dt = inp.dt;
    let img = inp.img;
    let (f, t, m, g, ext, thr, stiffness) = (p.f, p.t, p.m, p.g, p.ext, p.thr, p.stiffness);
    let (v_new, w_new, l_old, l_new) = (p.v_new, p.w_new, p.l_old, p.l_new);
    acc.damping_j -= p.damping_j;
    acc.gravity_j += p.gravity_j;
    let kinetic_translation_j = p.kinetic_j;
    acc.kinetic_j += kinetic_translation_j;
    acc.max_speed2 = larger(acc.max_speed2, p.speed2);
    let wbar = 0.5 * (p.w_old + w_new);
    acc.damping_j -= (p.td - t).dot(&wbar) * dt;
    let kinetic_rotation_j = 0.25 * (l_old + l_new).dot(&wbar);
    acc.kinetic_j += kinetic_rotation_j;
    *l = l_new;
    *w = w_new;
    *q = p.q_new;
    if let Some(zs) = &inp.zone {
        let far = zs
            .tip
            .is_none_or(|tip| !near_probe(&img, x, ext, &tip, zs.radius_m));
        let f_net = f + m * g;
        let calm_now = far
            && v_new.norm() + w_new.norm() * ext < zs.speed_m_s
            && match zs.displacement_m {
                // Its vibration amplitude A, A² = (|F|² + |T|²/ext²)/k² + 2·E_kin/k, at most δ
                // (times k²: no division; a clump without intact bonds is calm only exactly at
                // rest and unloaded). A is conserved along an undamped oscillation about the
                // clump's equilibrium, so the test does not depend on when it is made: not on
                // the time step, nor on mass scaling.
                Some(d) => {
                    let kinetic2 = m * v_new.norm_squared() + l_new.dot(&w_new);
                    load_squared(&f_net, &t, ext) + stiffness * kinetic2
                        <= d * d * stiffness * stiffness
                        && (stiffness > 0.0 || kinetic2 == 0.0)
                }
                None => f_net.norm() < thr && t.norm() < thr * ext,
            };
        if !calm_now {
            *calm = 0;
        } else if *calm + 1 >= zs.steps {
            // Fall asleep: stop the remaining slow motion; its kinetic energy is booked as
            // frozen. The members are placed once more, at rest.
            *calm = 0;
            *sleeping = true;
            acc.sleeps += 1;
            acc.asleep += 1;
            acc.frozen_kinetic_j += kinetic_translation_j + kinetic_rotation_j;
            *v = V3::zeros();
            *l = V3::zeros();
            *w = V3::zeros();
        } else {
            *calm += 1;
        }
    }
    // z − z is 0 for a finite z and NaN for ±∞ or NaN, so the sum is NaN exactly when one of
    // the nine values is not finite (no branch per value).
    #[allow(clippy::eq_op)]
    let probe_sum = (*x - *x).sum() + (v_new - v_new).sum() + (w_new - w_new).sum();
    if probe_sum.is_nan() {
        acc.non_finite = true;
    }
}
