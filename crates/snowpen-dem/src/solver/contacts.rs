//! Phase 2 of a step: contact geometry and the contact law for every candidate pair and
//! every sphere–wall/probe candidate.

use super::*;
use rayon::iter::Either;

use super::zone::{frozen_force_energy_j, frozen_pair_energy_j};

/// One chunk of the pair list: (chunk index, ((((((state, output), moment), event), event
/// forces), live flags), statistics)); the slices start at the chunk's first element.
type PairChunk<'a> = (
    usize,
    (
        (
            (
                (
                    (
                        (&'a mut [ContactState], &'a mut [ContactOutput]),
                        &'a mut [[f64; 3]],
                    ),
                    &'a mut [u8],
                ),
                &'a mut [[f64; 2]],
            ),
            &'a mut [u8],
        ),
        &'a mut ChunkStats,
    ),
);

/// One chunk of the boundary list with its scratch.
type BoundaryChunk<'a> = (
    usize,
    (
        (
            (&'a mut [ContactState], &'a mut [ContactOutput]),
            &'a mut [u8],
        ),
        &'a mut ChunkStats,
    ),
);

impl<L: ContactLaw> Solver<L> {
    /// Evaluate the contacts of the work lists (`lists`: the active zone's, else every contact).
    pub(super) fn contact_forces(&mut self, state: &mut State, lists: bool) {
        let p = &self.params;
        let dt = state.time_step_s;
        let e = p.young_modulus_pa;
        let ratio = p.stiffness_ratio;
        let mu = p.friction_coefficient;
        let ratchet = p.avoid_granular_ratcheting;
        let law = &self.law;
        let sp = &state.spheres;
        // The sphere arrays cut to one length: one index check serves them all.
        let ns = sp.len();
        let (pos, rad, clump, vel) = (
            &sp.position_m[..ns],
            &sp.radius_m[..ns],
            &sp.clump[..ns],
            &sp.velocity_m_s[..ns],
        );
        let w_clump = &state.clumps.angular_velocity_rad_s;
        let img = Imager::from(state.periodic.as_ref());
        let periodic = state.periodic.is_some();
        // Active zone: a contact between two bodies at rest (asleep, or kinematic and still), or
        // a body at rest and a fixed wall, is frozen: its overlap, normal and forces do not
        // change. Visiting every contact, its elastic energy is re-counted from the stored
        // force; the work lists leave it out and keep its energy in the zone's ledger.
        let zone_on = p.active_zone;
        let at_rest: &[bool] = &self.zone.at_rest;
        let pair_work = lists.then_some(&self.zone.pairs[..]);
        let bnd_work = lists.then_some(&self.zone.boundary[..]);
        chunk_bounds(
            pair_work,
            state.contacts.len(),
            CONTACT_CHUNK,
            &mut self.pair_bounds,
        );
        chunk_bounds(
            bnd_work,
            state.boundary_contacts.len(),
            CONTACT_CHUNK,
            &mut self.bnd_bounds,
        );
        let (pb, bb) = (&self.pair_bounds, &self.bnd_bounds);
        self.pair_scratch.stats.clear();
        self.pair_scratch
            .stats
            .resize(pb.len() - 1, ChunkStats::default());
        self.bnd_scratch.stats.clear();
        self.bnd_scratch
            .stats
            .resize(bb.len() - 1, ChunkStats::default());
        // Pair chunks and boundary chunks run in one parallel region (one fork–join).
        {
            let cp = &mut state.contacts;
            let (b1, b2) = (&cp.body1, &cp.body2);
            let moments = p.moment_law;
            let (akr, aktw) = (p.rolling_stiffness_factor, p.twisting_stiffness_factor);
            let params = p;
            let cx = PairCx {
                b1,
                b2,
                pos,
                rad,
                clump,
                vel,
                w_clump,
                img,
                periodic,
                zone_on,
                at_rest,
                params,
                law,
                dt,
                e,
                ratio,
                mu,
                ratchet,
                moments,
                akr,
                aktw,
            };
            let isa = self.isa;
            let pair_chunk =
                |(ch, ((((((st, out), mom), ev), evf), live), stat)): PairChunk<'_>| {
                    let sl = PairSlices {
                        st,
                        out,
                        mom,
                        ev,
                        evf,
                        live,
                    };
                    *stat = match isa {
                        #[cfg(target_arch = "x86_64")]
                        // SAFETY: a solver holds `Avx2` only where the processor has it.
                        KernelIsa::Avx2 => unsafe { pair_chunk_avx2(&cx, pair_work, pb, ch, sl) },
                        _ => pair_chunk(&cx, pair_work, pb, ch, sl),
                    };
                };
            let walls = &state.walls;
            let probe = state.probe.as_ref();
            let (mu_w, mu_p) = (p.wall_friction_coefficient, p.probe_friction_coefficient);
            let cb = &mut state.boundary_contacts;
            let (q1, q2) = (&cb.body1, &cb.body2);
            let boundary_chunk = |(ch, (((st, out), ev), stat)): BoundaryChunk<'_>| {
                let base = bb[ch];
                let mut acc = ChunkStats::default();
                for g in chunk_items(bnd_work, bb, ch, CONTACT_CHUNK) {
                    let k = g - base;
                    let s_idx = q1[g] as usize;
                    let x = pos[s_idx];
                    let r = rad[s_idx];
                    if zone_on && at_rest[clump[s_idx] as usize] {
                        if let BoundaryBody::Wall(w) = BoundaryBody::from_code(q2[g]) {
                            if walls
                                .get(w as usize)
                                .is_some_and(|wall| wall.velocity_m_s == V3::zeros())
                            {
                                acc.elastic_j +=
                                    frozen_force_energy_j(ratio, &st[k], &out[k], e * r);
                                ev[k] = 0;
                                continue;
                            }
                        }
                    }
                    // A body removed by the caller since the last rebuild: no force.
                    let geom = match BoundaryBody::from_code(q2[g]) {
                        BoundaryBody::Wall(w) => walls.get(w as usize).map(|wall| {
                            (
                                wall.signed_distance(&x),
                                wall.normal,
                                wall.velocity_m_s,
                                mu_w,
                            )
                        }),
                        BoundaryBody::Probe => probe.map(|pr| {
                            let q = pr.surface_point(&img.near(&x, &pr.tip_position_m));
                            (q.signed_distance_m, q.normal, pr.velocity_m_s, mu_p)
                        }),
                    };
                    let Some((sd, n, vb, mu_b)) = geom else {
                        st[k] = ContactState::default();
                        out[k] = ContactOutput::default();
                        ev[k] = 0;
                        continue;
                    };
                    let s = &mut st[k];
                    let active = s.flags & FLAG_ACTIVE != 0;
                    let un = r - sd;
                    if !active && un <= 0.0 {
                        out[k] = ContactOutput::default();
                        ev[k] = 0;
                        continue;
                    }
                    let n_prev = if active { v3(s.normal) } else { n };
                    if !active {
                        *s = ContactState::default();
                    }
                    let ws = w_clump[clump[s_idx] as usize];
                    let arm = -(r - 0.5 * un) * n;
                    let v12 = vel[s_idx] + ws.cross(&arm) - vb;
                    let kn = e * r;
                    let kin = ContactKinematics {
                        normal: n,
                        overlap_m: un,
                        shear_increment_m: (v12 - n.dot(&v12) * n) * dt,
                        frame_rotation: n_prev.cross(&n),
                        twist_rotation: (0.5 * dt * n.dot(&ws)) * n,
                        normal_stiffness_n_m: kn,
                        shear_stiffness_n_m: ratio * kn,
                        friction_coefficient: mu_b,
                    };
                    let res = law.evaluate(&kin, s);
                    out[k] = ContactOutput {
                        force_n: res.force_n.into(),
                        overlap_m: un,
                        normal_cross_force_n: n.cross(&res.force_n).into(),
                    };
                    ev[k] = res.event as u8;
                    acc.elastic_j += res.elastic_j;
                    acc.friction_j += res.friction_dissipated_j;
                    acc.released_j += res.released_j;
                }
                *stat = acc;
            };
            let sc = &mut self.pair_scratch;
            let pairs = split_at_bounds(&mut cp.state, pb)
                .into_par_iter()
                .zip(split_at_bounds(&mut cp.output, pb))
                .zip(split_at_bounds(&mut cp.moment_n_m, pb))
                .zip(split_at_bounds(&mut sc.event, pb))
                .zip(split_at_bounds(&mut sc.event_forces, pb))
                .zip(split_at_bounds(&mut sc.live, pb))
                .zip(sc.stats.par_iter_mut())
                .enumerate()
                .map(Either::Left);
            let sb = &mut self.bnd_scratch;
            let boundary = split_at_bounds(&mut cb.state, bb)
                .into_par_iter()
                .zip(split_at_bounds(&mut cb.output, bb))
                .zip(split_at_bounds(&mut sb.event, bb))
                .zip(sb.stats.par_iter_mut())
                .enumerate()
                .map(Either::Right);
            let all = pairs.chain(boundary);
            let min_len = min_chunks_per_task(all.len());
            all.with_min_len(min_len).for_each(|item| match item {
                Either::Left(x) => pair_chunk(x),
                Either::Right(x) => boundary_chunk(x),
            });
        }
        self.live_dirty |= self.pair_scratch.stats.iter().any(|s| s.live_changed);
    }
}

/// What [`eval_pair`] reads besides the contact's own entries.
struct PairCx<'a, L> {
    b1: &'a [u32],
    b2: &'a [u32],
    pos: &'a [V3],
    rad: &'a [f64],
    clump: &'a [u32],
    vel: &'a [V3],
    w_clump: &'a [V3],
    img: Imager,
    periodic: bool,
    zone_on: bool,
    at_rest: &'a [bool],
    params: &'a ValidDemParams,
    law: &'a L,
    dt: f64,
    e: f64,
    ratio: f64,
    mu: f64,
    ratchet: bool,
    moments: bool,
    akr: f64,
    aktw: f64,
}

/// One chunk's slices of the pair list and its scratch (they start at the chunk's first contact).
struct PairSlices<'a> {
    st: &'a mut [ContactState],
    out: &'a mut [ContactOutput],
    mom: &'a mut [[f64; 3]],
    ev: &'a mut [u8],
    evf: &'a mut [[f64; 2]],
    live: &'a mut [u8],
}

/// [`pair_chunk`] compiled with AVX2 (same operations, same bits; see [`super::isa`]).
///
/// # Safety
/// The processor must have AVX2.
#[cfg(target_arch = "x86_64")]
#[target_feature(enable = "avx2")]
unsafe fn pair_chunk_avx2<L: ContactLaw>(
    cx: &PairCx<L>,
    pair_work: Option<&[u32]>,
    pb: &[usize],
    ch: usize,
    sl: PairSlices,
) -> ChunkStats {
    pair_chunk(cx, pair_work, pb, ch, sl)
}

/// The pair contacts of chunk `ch` (all of them, or those of the work list `pair_work`);
/// returns the chunk's statistics.
#[inline(always)]
fn pair_chunk<L: ContactLaw>(
    cx: &PairCx<L>,
    pair_work: Option<&[u32]>,
    pb: &[usize],
    ch: usize,
    sl: PairSlices,
) -> ChunkStats {
    let PairSlices {
        st,
        out,
        mom,
        ev,
        evf,
        live,
    } = sl;
    let base = pb[ch];
    let mut acc = ChunkStats::default();
    match pair_work {
        // Every contact of the chunk: walk its slices together (no index checks).
        None => {
            let items = st
                .iter_mut()
                .zip(out.iter_mut())
                .zip(mom.iter_mut())
                .zip(ev.iter_mut())
                .zip(evf.iter_mut())
                .zip(live.iter_mut());
            for (g, (((((s, o), mo), e), ef), l)) in (base..).zip(items) {
                eval_pair(cx, g, s, o, mo, e, ef, l, &mut acc);
            }
        }
        Some(_) => {
            for g in chunk_items(pair_work, pb, ch, CONTACT_CHUNK) {
                let k = g - base;
                eval_pair(
                    cx,
                    g,
                    &mut st[k],
                    &mut out[k],
                    &mut mom[k],
                    &mut ev[k],
                    &mut evf[k],
                    &mut live[k],
                    &mut acc,
                );
            }
        }
    }
    acc
}

/// Output reset to its default: live only while a stored moment is left.
#[inline(always)]
fn dead(moments: bool, mom: &[f64; 3]) -> u8 {
    (moments && *mom != [0.0; 3]) as u8
}

#[inline(always)]
fn set_live(l: &mut u8, v: u8, acc: &mut ChunkStats) {
    if *l != v {
        *l = v;
        acc.live_changed = true;
    }
}

/// Geometry and law of pair contact `g` (list index), with its entries in the chunk's slices.
#[allow(clippy::too_many_arguments)]
#[inline(always)]
fn eval_pair<L: ContactLaw>(
    cx: &PairCx<L>,
    g: usize,
    s: &mut ContactState,
    o: &mut ContactOutput,
    mo: &mut [f64; 3],
    evk: &mut u8,
    evfk: &mut [f64; 2],
    l: &mut u8,
    acc: &mut ChunkStats,
) {
    let PairCx {
        b1,
        b2,
        pos,
        rad,
        clump,
        vel,
        w_clump,
        img,
        periodic,
        zone_on,
        at_rest,
        params,
        law,
        dt,
        e,
        ratio,
        mu,
        ratchet,
        moments,
        akr,
        aktw,
    } = *cx;

    let (i, j) = (b1[g] as usize, b2[g] as usize);
    if zone_on && at_rest[clump[i] as usize] && at_rest[clump[j] as usize] {
        acc.elastic_j += frozen_pair_energy_j(params, &*s, &*o, mo, rad[i], rad[j]);
        *evk = 0;
        return;
    }
    let xi = pos[i];
    let (ri, rj) = (rad[i], rad[j]);
    let d = img.delta(pos[j] - xi);
    // Image of j next to i (j itself without a periodic cell).
    let xj = if periodic { xi + d } else { pos[j] };
    let dist2 = d.norm_squared();
    let active = s.flags & FLAG_ACTIVE != 0;
    let reach = ri + rj - s.reference_overlap_m;
    if !active && dist2 >= reach * reach {
        // A contact that is not live already holds the default output (the common case: a
        // candidate that stays apart); not writing it again spares its cache lines.
        if *l != 0 {
            *o = ContactOutput::default();
        }
        *evk = 0;
        set_live(l, dead(moments, mo), acc);
        return;
    }
    let dist = dist2.sqrt();
    if dist <= 1e-12 * (ri + rj) {
        // Coincident centres: no defined normal; carry no force this step.
        *o = ContactOutput::default();
        *evk = 0;
        set_live(l, dead(moments, mo), acc);
        return;
    }
    set_live(l, 1, acc);
    let inv_dist = 1.0 / dist;
    let n = d * inv_dist;
    let un = ri + rj - dist;
    let n_prev = if active { v3(s.normal) } else { n };
    if !active {
        let keep = s.reference_overlap_m;
        *s = ContactState::default();
        s.reference_overlap_m = keep;
    }
    let wi = w_clump[clump[i] as usize];
    let wj = w_clump[clump[j] as usize];
    let vi = vel[i];
    let vj = vel[j];
    let alpha = if ratchet { (ri + rj) * inv_dist } else { 1.0 };
    let v12 = if ratchet {
        alpha * (vj - vi) - wj.cross(&(rj * n)) - wi.cross(&(ri * n))
    } else {
        let cpt = xi + (ri - 0.5 * un) * n;
        (vj + wj.cross(&(cpt - xj))) - (vi + wi.cross(&(cpt - xi)))
    };
    let kn = 2.0 * e * ri * rj / (ri + rj);
    let kin = ContactKinematics {
        normal: n,
        overlap_m: un,
        shear_increment_m: (v12 - n.dot(&v12) * n) * dt,
        frame_rotation: n_prev.cross(&n),
        twist_rotation: (0.5 * dt * n.dot(&(wi + wj))) * n,
        normal_stiffness_n_m: kn,
        shear_stiffness_n_m: ratio * kn,
        friction_coefficient: mu,
    };
    let r: LawOutput = law.evaluate(&kin, s);
    *o = ContactOutput {
        force_n: r.force_n.into(),
        overlap_m: un,
        normal_cross_force_n: n.cross(&r.force_n).into(),
    };
    *evk = r.event as u8;
    if r.event != ContactEvent::None {
        *evfk = [r.event_normal_force_n, r.event_shear_force_n];
        acc.events += 1;
    }
    if moments {
        // Incremental Yade moment law on intact bonds: rotate the stored
        // moment with the contact frame, then M ← M − kr Δθ_b − ktw Δθ_tw.
        let ks = ratio * kn;
        let kr = akr * ri * rj * ks;
        let ktw = aktw * ri * rj * ks;
        let mut m = v3(*mo);
        let split = |m: &V3| {
            let tw = n.dot(m) * n;
            (*m - tw, tw)
        };
        if s.flags & FLAG_BONDED != 0 {
            m -= m.cross(&kin.frame_rotation);
            m -= m.cross(&kin.twist_rotation);
            let dth = (wj - wi) * dt;
            let (db, dtw) = split(&dth);
            m -= kr * db + ktw * dtw;
            let (mb, mt) = split(&m);
            if kr > 0.0 {
                acc.elastic_j += 0.5 * mb.norm_squared() / kr;
            }
            if ktw > 0.0 {
                acc.elastic_j += 0.5 * mt.norm_squared() / ktw;
            }
            *mo = m.into();
        } else if *mo != [0.0; 3] {
            let (mb, mt) = split(&m);
            if kr > 0.0 {
                acc.released_j += 0.5 * mb.norm_squared() / kr;
            }
            if ktw > 0.0 {
                acc.released_j += 0.5 * mt.norm_squared() / ktw;
            }
            *mo = [0.0; 3];
        }
    }
    acc.elastic_j += r.elastic_j;
    acc.friction_j += r.friction_dissipated_j;
    acc.released_j += r.released_j;
}
