//! Work lists of the active zone, so that a step costs in proportion to the awake part of the
//! sample: the clumps the body pass visits, the contacts that are evaluated, the frozen
//! contacts' share of the elastic energy and the wall forces, the largest motion of the
//! sleepers' members, and the queue of sleepers that the probe, moving along its axis, will reach.
//!
//! The lists change nothing the zone decides. A contact between two bodies at rest (asleep, or
//! kinematic and not moving) is frozen: it is not evaluated, and the lists leave it out. A
//! sleeper none of whose contacts is evaluated keeps its load, so it stays asleep, and the lists
//! do not visit it. A sleeper the probe may reach is taken from the queue in time. The
//! trajectory is therefore the same, bit for bit, as when every clump and contact is visited
//! ([`Solver::set_zone_visit_all`]). Only the energy and wall-force sums are added in another
//! order.
//!
//! The lists are built from the state at every contact-list rebuild, a pass over all bodies that
//! the rebuild pays anyway. Between rebuilds they follow the sleep and wake events, at a cost in
//! proportion to the clumps that change.

use std::collections::{BTreeMap, BTreeSet};

use super::*;

/// A change of a clump's sleep flag in the body pass, in the order it happened.
#[derive(Debug, Clone, Copy)]
pub(super) enum ZoneEvent {
    Wake(u32),
    /// The clump fell asleep; the largest squared motion of its members since the last pair and
    /// boundary list builds [m²].
    Sleep(u32, [f64; 2]),
}

/// Active-zone work lists (see the module documentation).
#[derive(Debug, Default)]
pub(super) struct ZoneLists {
    /// Contact-list generation the lists were built for (None: build them from the state).
    generation: Option<u64>,
    /// The probe axis (x, y) the queue was built for [m].
    axis: Option<[f64; 2]>,
    /// Per clump: at rest (asleep, or kinematic with zero velocity and angular velocity).
    pub(super) at_rest: Vec<bool>,
    /// Kinematic clumps (their rest flag follows their prescribed velocity).
    kinematic: Vec<u32>,
    /// Per wall: it moves (its contacts are always evaluated).
    wall_moves: Vec<bool>,
    /// Clumps not at rest, sorted.
    awake: Vec<u32>,
    /// Awake clumps and the sleepers that share an evaluated contact with them, sorted.
    visit_base: Vec<u32>,
    /// This step's visit list when the probe queue added sleepers (else `visit_base`).
    visit_step: Vec<u32>,
    use_step: bool,
    /// The probe does not move along its vertical axis: the queue cannot order the sleepers, and the
    /// body pass visits every clump.
    pub(super) visit_all_clumps: bool,
    /// Pair contacts evaluated this step, sorted.
    pub(super) pairs: Vec<u32>,
    /// Boundary contacts evaluated this step, sorted.
    pub(super) boundary: Vec<u32>,
    /// Boundary contacts with the probe or a moving wall (always evaluated).
    moving_boundary: Vec<u32>,
    /// Sleepers the probe has not reached, keyed by the tip height below which it may (in
    /// [`ordered`] bits), highest first when read from the back.
    queue: BTreeSet<(u64, u32)>,
    /// Per clump: its queue key (u64::MAX: not queued).
    queue_key: Vec<u64>,
    /// Multisets (bits → count) of the sleepers' largest squared member motions since the last
    /// pair and boundary list builds [m²].
    motion: [BTreeMap<u64, u32>; 2],
    /// Per clump: its entries in `motion` (u64::MAX: none).
    motion_key: Vec<[u64; 2]>,
    /// Elastic energy of the frozen contacts [J].
    pub(super) frozen_elastic_j: f64,
    /// Force of the frozen contacts on each wall [N].
    pub(super) frozen_wall_force_n: Vec<V3>,
    /// The sleep set changed: derive the contact and visit lists again.
    stale: bool,
    /// Dynamic clumps asleep.
    pub(super) asleep_count: usize,
    /// Clumps woken since the lists were derived (merged into `awake` then).
    woken: Vec<u32>,
}

/// f64 → u64 with the same order (all finite values, −0 below +0).
fn ordered(x: f64) -> u64 {
    let b = x.to_bits();
    if b >> 63 == 1 {
        !b
    } else {
        b | (1 << 63)
    }
}

/// Radius of clump `c`'s bounding sphere about its centre of mass [m].
#[inline]
pub(super) fn clump_extent(
    first_sphere: &[u32],
    offset_body_m: &[V3],
    radius_m: &[f64],
    c: usize,
) -> f64 {
    let (a, b) = (first_sphere[c] as usize, first_sphere[c + 1] as usize);
    (a..b)
        .map(|s| offset_body_m[s].norm() + radius_m[s])
        .fold(0.0, f64::max)
}

/// True if a clump at `x` with bounding radius `ext` is within the zone radius of the probe.
#[inline]
pub(super) fn near_probe(img: &Imager, x: &V3, ext: f64, tip: &V3, radius_m: f64) -> bool {
    probe_distance(&img.near(x, tip), tip) - ext <= radius_m
}

/// Elastic energy stored in a frozen pair contact, from its last evaluation [J].
#[inline]
pub(super) fn frozen_pair_energy_j(
    p: &ValidDemParams,
    st: &ContactState,
    out: &ContactOutput,
    moment: &[f64; 3],
    ri: f64,
    rj: f64,
) -> f64 {
    let kn = 2.0 * p.young_modulus_pa * ri * rj / (ri + rj);
    let mut e = frozen_force_energy_j(p.stiffness_ratio, st, out, kn);
    if p.moment_law && st.flags & FLAG_BONDED != 0 {
        let ks = p.stiffness_ratio * kn;
        let kr = p.rolling_stiffness_factor * ri * rj * ks;
        let ktw = p.twisting_stiffness_factor * ri * rj * ks;
        let n = v3(st.normal);
        let m = v3(*moment);
        let mt = n.dot(&m) * n;
        let mb = m - mt;
        if kr > 0.0 {
            e += 0.5 * mb.norm_squared() / kr;
        }
        if ktw > 0.0 {
            e += 0.5 * mt.norm_squared() / ktw;
        }
    }
    e
}

/// Elastic energy of the normal and shear force of a frozen contact of normal stiffness `kn`
/// [J] (zero if it does not touch).
#[inline]
pub(super) fn frozen_force_energy_j(
    ratio: f64,
    st: &ContactState,
    out: &ContactOutput,
    kn: f64,
) -> f64 {
    if st.flags & FLAG_ACTIVE == 0 {
        return 0.0;
    }
    let fs = v3(st.shear_force_n);
    let fnorm = (v3(out.force_n) - fs).dot(&v3(st.normal));
    let ks = ratio * kn;
    let shear = if ks > 0.0 {
        0.5 * fs.norm_squared() / ks
    } else {
        0.0
    };
    0.5 * fnorm * fnorm / kn + shear
}

/// Rest flag of clump `c` as the state has it.
fn rest_of(state: &State, c: usize) -> bool {
    let cl = &state.clumps;
    if cl.kinematic[c] {
        cl.velocity_m_s[c] == V3::zeros() && cl.angular_velocity_rad_s[c] == V3::zeros()
    } else {
        state.sleep.asleep[c]
    }
}

/// The probe tip, if the probe moves along its vertical axis (the queue's assumption: then a
/// sleeper is within reach exactly when the tip is below its key).
fn vertical_tip(state: &State) -> Option<Option<V3>> {
    match &state.probe {
        None => Some(None),
        Some(p) => {
            let v = p.velocity_m_s;
            (v.x == 0.0 && v.y == 0.0).then_some(Some(p.tip_position_m))
        }
    }
}

impl<L: ContactLaw> Solver<L> {
    /// Per clump, at rest or not, for every clump (visit-all mode: recomputed every step).
    pub(super) fn zone_rest_flags(&mut self, state: &State) {
        let nc = state.clumps.len();
        let z = &mut self.zone;
        z.at_rest.clear();
        z.at_rest.extend((0..nc).map(|c| rest_of(state, c)));
    }

    /// Prepare this step's work lists (after the broad phase and the index refresh).
    pub(super) fn zone_begin_step(&mut self, state: &State) {
        let walls_changed = self.zone.wall_moves.len() != state.walls.len()
            || state
                .walls
                .iter()
                .zip(&self.zone.wall_moves)
                .any(|(w, &m)| (w.velocity_m_s != V3::zeros()) != m);
        let axis = state
            .probe
            .as_ref()
            .map(|p| [p.tip_position_m.x, p.tip_position_m.y]);
        if self.zone.generation != Some(state.contacts_generation)
            || self.zone.at_rest.len() != state.clumps.len()
            || walls_changed
            || axis != self.zone.axis
        {
            self.zone_build(state);
        } else {
            // A kinematic clump's prescribed motion may have been changed by the caller.
            for i in 0..self.zone.kinematic.len() {
                let c = self.zone.kinematic[i] as usize;
                let rest = rest_of(state, c);
                if rest != self.zone.at_rest[c] {
                    self.zone_flip(state, c, rest);
                    if rest {
                        self.zone.insert_motion(c, member_motion(state, c));
                    } else {
                        self.zone.remove_motion(c);
                    }
                }
            }
        }
        if self.zone.stale {
            self.zone_derive_lists(state);
        }
        // Sleepers the probe reaches at this step's tip are visited (and woken by the pass).
        let z = &mut self.zone;
        z.use_step = false;
        let Some(Some(tip)) = vertical_tip(state).filter(|_| !z.visit_all_clumps) else {
            return;
        };
        let zs = self.zone_settings(state);
        let img = Imager::from(state.periodic.as_ref());
        let floor = ordered(tip.z - 1e-9 * zs.radius_m.abs() - 1e-15);
        let mut reached = Vec::new();
        let mut keep = Vec::new();
        while let Some(&(key, c)) = self.zone.queue.last() {
            if key < floor {
                break;
            }
            self.zone.queue.pop_last();
            let ci = c as usize;
            let ext = clump_extent(
                &state.clumps.first_sphere,
                &state.spheres.offset_body_m,
                &state.spheres.radius_m,
                ci,
            );
            if near_probe(&img, &state.clumps.position_m[ci], ext, &tip, zs.radius_m) {
                self.zone.queue_key[ci] = u64::MAX;
                reached.push(c);
            } else {
                // Within the rounding margin of its key: check again at the next step.
                keep.push((key, c));
            }
        }
        let z = &mut self.zone;
        z.queue.extend(keep);
        if !reached.is_empty() {
            reached.sort_unstable();
            z.visit_step.clear();
            merge_sorted(&z.visit_base, &reached, &mut z.visit_step);
            z.use_step = true;
        }
    }

    /// Everything from the state: rest flags, awake list, ledger, motions, queue, lists.
    fn zone_build(&mut self, state: &State) {
        let nc = state.clumps.len();
        let zs = self.zone_settings(state);
        let img = Imager::from(state.periodic.as_ref());
        let z = &mut self.zone;
        z.generation = Some(state.contacts_generation);
        z.axis = state
            .probe
            .as_ref()
            .map(|p| [p.tip_position_m.x, p.tip_position_m.y]);
        z.at_rest.clear();
        z.at_rest.extend((0..nc).map(|c| rest_of(state, c)));
        z.kinematic.clear();
        z.kinematic
            .extend((0..nc as u32).filter(|&c| state.clumps.kinematic[c as usize]));
        z.wall_moves.clear();
        z.wall_moves
            .extend(state.walls.iter().map(|w| w.velocity_m_s != V3::zeros()));
        z.awake.clear();
        z.awake
            .extend((0..nc as u32).filter(|&c| !z.at_rest[c as usize]));
        z.woken.clear();
        z.asleep_count = (0..nc)
            .filter(|&c| !state.clumps.kinematic[c] && z.at_rest[c])
            .count();
        // Boundary contacts that are always evaluated.
        let b = &state.boundary_contacts;
        z.moving_boundary.clear();
        z.moving_boundary.extend((0..b.len() as u32).filter(|&k| {
            match BoundaryBody::from_code(b.body2[k as usize]) {
                BoundaryBody::Probe => true,
                BoundaryBody::Wall(w) => z.wall_moves.get(w as usize).copied().unwrap_or(false),
            }
        }));
        // The frozen contacts' energy and wall forces.
        let sp = &state.spheres;
        let c = &state.contacts;
        let mut elastic = 0.0;
        for k in 0..c.len() {
            let (i, j) = (c.body1[k] as usize, c.body2[k] as usize);
            if z.at_rest[sp.clump[i] as usize] && z.at_rest[sp.clump[j] as usize] {
                let m = c.moment_n_m.get(k).copied().unwrap_or([0.0; 3]);
                elastic += frozen_pair_energy_j(
                    &self.params,
                    &c.state[k],
                    &c.output[k],
                    &m,
                    sp.radius_m[i],
                    sp.radius_m[j],
                );
            }
        }
        z.frozen_wall_force_n.clear();
        z.frozen_wall_force_n.resize(state.walls.len(), V3::zeros());
        for k in 0..b.len() {
            let s = b.body1[k] as usize;
            if let BoundaryBody::Wall(w) = BoundaryBody::from_code(b.body2[k]) {
                let w = w as usize;
                if w < state.walls.len() && !z.wall_moves[w] && z.at_rest[sp.clump[s] as usize] {
                    elastic += frozen_force_energy_j(
                        self.params.stiffness_ratio,
                        &b.state[k],
                        &b.output[k],
                        self.params.young_modulus_pa * sp.radius_m[s],
                    );
                    z.frozen_wall_force_n[w] -= v3(b.output[k].force_n);
                }
            }
        }
        z.frozen_elastic_j = elastic;
        // Sleepers: their members' motion and their place in the probe queue.
        z.motion = Default::default();
        z.motion_key.clear();
        z.motion_key.resize(nc, [u64::MAX; 2]);
        z.queue.clear();
        z.queue_key.clear();
        z.queue_key.resize(nc, u64::MAX);
        let tip = vertical_tip(state);
        z.visit_all_clumps = tip.is_none();
        for cl in 0..nc {
            if !z.at_rest[cl] {
                continue;
            }
            let m = member_motion(state, cl);
            z.insert_motion(cl, m);
            if state.clumps.kinematic[cl] {
                continue;
            }
            if let Some(Some(tip)) = tip {
                z.enqueue(state, &img, &tip, zs.radius_m, cl);
            }
        }
        self.zone_derive_lists(state);
    }

    /// Contact and visit lists from the awake list.
    fn zone_derive_lists(&mut self, state: &State) {
        let sp = &state.spheres;
        let fs = &state.clumps.first_sphere;
        let c = &state.contacts;
        let z = &mut self.zone;
        // The awake list: those still awake, and those woken since.
        let at_rest = &z.at_rest;
        z.awake.retain(|&cl| !at_rest[cl as usize]);
        z.woken.retain(|&cl| !at_rest[cl as usize]);
        if !z.woken.is_empty() {
            z.woken.sort_unstable();
            let mut merged = Vec::with_capacity(z.awake.len() + z.woken.len());
            merge_sorted(&z.awake, &z.woken, &mut merged);
            z.awake = merged;
            z.woken.clear();
        }
        z.pairs.clear();
        z.boundary.clear();
        for &cl in &z.awake {
            for s in fs[cl as usize] as usize..fs[cl as usize + 1] as usize {
                let entries = &self.load_entries
                    [self.load_start[s] as usize..self.load_start[s + 1] as usize];
                for &e in entries {
                    let k = e & !SECOND_BODY;
                    // Each contact once: from body 1 if it is awake, else from body 2.
                    if e & SECOND_BODY == 0
                        || z.at_rest[sp.clump[c.body1[k as usize] as usize] as usize]
                    {
                        z.pairs.push(k);
                    }
                }
                z.boundary.extend(self.bnd_start[s]..self.bnd_start[s + 1]);
            }
        }
        z.pairs.sort_unstable();
        z.boundary.extend_from_slice(&z.moving_boundary);
        z.boundary.sort_unstable();
        z.boundary.dedup();
        // Sleepers that share an evaluated contact: their load may change.
        let mut frontier: Vec<u32> = Vec::new();
        let dynamic_rest = |cl: u32| !state.clumps.kinematic[cl as usize] && z.at_rest[cl as usize];
        for &k in &z.pairs {
            for body in [c.body1[k as usize], c.body2[k as usize]] {
                let cl = sp.clump[body as usize];
                if dynamic_rest(cl) {
                    frontier.push(cl);
                }
            }
        }
        let b = &state.boundary_contacts;
        for &k in &z.boundary {
            let cl = sp.clump[b.body1[k as usize] as usize];
            if dynamic_rest(cl) {
                frontier.push(cl);
            }
        }
        frontier.sort_unstable();
        frontier.dedup();
        z.visit_base.clear();
        merge_sorted(&z.awake, &frontier, &mut z.visit_base);
        z.stale = false;
    }

    /// Apply the body pass's sleep and wake events (in the order they happened); returns the
    /// sleepers' largest squared member motions since the last pair and boundary builds [m²].
    pub(super) fn zone_end_step(&mut self, state: &State, events: &[ZoneEvent]) -> [f64; 2] {
        let zs = self.zone_settings(state);
        let img = Imager::from(state.periodic.as_ref());
        let tip = vertical_tip(state);
        for ev in events {
            match *ev {
                ZoneEvent::Wake(c) => {
                    let c = c as usize;
                    self.zone.remove_motion(c);
                    self.zone.dequeue(c);
                    self.zone_flip(state, c, false);
                }
                ZoneEvent::Sleep(c, m) => {
                    let c = c as usize;
                    self.zone_flip(state, c, true);
                    self.zone.insert_motion(c, m);
                    if let Some(Some(tip)) = tip {
                        self.zone.enqueue(state, &img, &tip, zs.radius_m, c);
                    }
                }
            }
        }
        let z = &self.zone;
        let top = |m: &BTreeMap<u64, u32>| {
            m.last_key_value()
                .map(|(&k, _)| f64::from_bits(k & !(1 << 63)))
                .unwrap_or(0.0)
        };
        [top(&z.motion[0]), top(&z.motion[1])]
    }

    /// Clump `c` comes to rest (`rest`) or leaves it: the ledger of frozen contacts, the awake
    /// list and the sleeper count follow.
    fn zone_flip(&mut self, state: &State, c: usize, rest: bool) {
        let sp = &state.spheres;
        let fs = &state.clumps.first_sphere;
        let (pc, bc) = (&state.contacts, &state.boundary_contacts);
        let z = &mut self.zone;
        if z.at_rest[c] == rest {
            return;
        }
        let sign = if rest { 1.0 } else { -1.0 };
        let mut de = 0.0;
        for s in fs[c] as usize..fs[c + 1] as usize {
            for &e in
                &self.load_entries[self.load_start[s] as usize..self.load_start[s + 1] as usize]
            {
                let k = (e & !SECOND_BODY) as usize;
                let other = if e & SECOND_BODY != 0 {
                    pc.body1[k]
                } else {
                    pc.body2[k]
                } as usize;
                if z.at_rest[sp.clump[other] as usize] {
                    let m = pc.moment_n_m.get(k).copied().unwrap_or([0.0; 3]);
                    de += frozen_pair_energy_j(
                        &self.params,
                        &pc.state[k],
                        &pc.output[k],
                        &m,
                        sp.radius_m[s],
                        sp.radius_m[other],
                    );
                }
            }
            for k in self.bnd_start[s] as usize..self.bnd_start[s + 1] as usize {
                if let BoundaryBody::Wall(w) = BoundaryBody::from_code(bc.body2[k]) {
                    let w = w as usize;
                    if w < z.wall_moves.len() && !z.wall_moves[w] {
                        de += frozen_force_energy_j(
                            self.params.stiffness_ratio,
                            &bc.state[k],
                            &bc.output[k],
                            self.params.young_modulus_pa * sp.radius_m[s],
                        );
                        z.frozen_wall_force_n[w] -= sign * v3(bc.output[k].force_n);
                    }
                }
            }
        }
        z.frozen_elastic_j += sign * de;
        z.at_rest[c] = rest;
        if !state.clumps.kinematic[c] {
            if rest {
                z.asleep_count += 1;
            } else {
                z.asleep_count -= 1;
            }
        }
        if !rest {
            z.woken.push(c as u32);
        }
        z.stale = true;
    }
}

impl ZoneLists {
    /// The clumps the body pass visits this step (None: all).
    pub(super) fn visit(&self) -> Option<&[u32]> {
        if self.visit_all_clumps {
            None
        } else if self.use_step {
            Some(&self.visit_step)
        } else {
            Some(&self.visit_base)
        }
    }

    fn insert_motion(&mut self, c: usize, m: [f64; 2]) {
        self.remove_motion(c);
        for (l, &v) in m.iter().enumerate() {
            let key = ordered(v);
            *self.motion[l].entry(key).or_insert(0) += 1;
            self.motion_key[c][l] = key;
        }
    }

    fn remove_motion(&mut self, c: usize) {
        for l in 0..2 {
            let key = std::mem::replace(&mut self.motion_key[c][l], u64::MAX);
            if key == u64::MAX {
                continue;
            }
            if let Some(n) = self.motion[l].get_mut(&key) {
                *n -= 1;
                if *n == 0 {
                    self.motion[l].remove(&key);
                }
            }
        }
    }

    /// Queue sleeper `c` under the tip height below which the probe (moving along its vertical axis
    /// through `tip`) may come within `radius_m` of it; not queued if the axis passes too far.
    fn enqueue(&mut self, state: &State, img: &Imager, tip: &V3, radius_m: f64, c: usize) {
        self.dequeue(c);
        let ext = clump_extent(
            &state.clumps.first_sphere,
            &state.spheres.offset_body_m,
            &state.spheres.radius_m,
            c,
        );
        let x = img.near(&state.clumps.position_m[c], tip);
        // Inflated by a rounding margin; the exact test is made when the key is reached.
        let reach = (radius_m + ext) * (1.0 + 1e-9) + 1e-15;
        let d = x - tip;
        let h2 = d.x * d.x + d.y * d.y;
        if h2 > reach * reach {
            return;
        }
        let key = ordered(x.z + (reach * reach - h2).sqrt());
        self.queue.insert((key, c as u32));
        self.queue_key[c] = key;
    }

    fn dequeue(&mut self, c: usize) {
        let key = std::mem::replace(&mut self.queue_key[c], u64::MAX);
        if key != u64::MAX {
            self.queue.remove(&(key, c as u32));
        }
    }
}

/// Largest squared motion of clump `c`'s members since the last pair and boundary builds [m²].
fn member_motion(state: &State, c: usize) -> [f64; 2] {
    let fs = &state.clumps.first_sphere;
    let x = &state.spheres.position_m;
    let (r1, r2) = (
        &state.verlet.sphere_reference_m,
        &state.verlet.boundary_sphere_reference_m,
    );
    let mut m = [0.0f64; 2];
    for s in fs[c] as usize..fs[c + 1] as usize {
        m[0] = m[0].max((x[s] - r1[s]).norm_squared());
        m[1] = m[1].max((x[s] - r2[s]).norm_squared());
    }
    m
}

/// Sorted union of two sorted lists (duplicates once).
fn merge_sorted(a: &[u32], b: &[u32], out: &mut Vec<u32>) {
    out.reserve(a.len() + b.len());
    let (mut i, mut j) = (0, 0);
    while i < a.len() && j < b.len() {
        match a[i].cmp(&b[j]) {
            std::cmp::Ordering::Less => {
                out.push(a[i]);
                i += 1;
            }
            std::cmp::Ordering::Greater => {
                out.push(b[j]);
                j += 1;
            }
            std::cmp::Ordering::Equal => {
                out.push(a[i]);
                i += 1;
                j += 1;
            }
        }
    }
    out.extend_from_slice(&a[i..]);
    out.extend_from_slice(&b[j..]);
}
