//! Critical time step: the leap-frog stability limit from the clump masses and the stiffness of
//! the contacts that can load a clump before the next check.
//!
//! **The bound.** Per clump, the translational stiffness (diagonal in world axes) and the
//! rotational stiffness (diagonal in the principal axes) of its contacts give √2·√(m/K) and
//! √2·√(I/K_r); the least over clumps is the critical step (√2: a contact couples two free
//! bodies, the Gershgorin bound of the two-body system).
//!
//! **Which contacts count.** Only those that can carry load at some force evaluation before the
//! next check: intact bonds (whatever their gap), touching pairs, and Verlet candidates that can
//! close in the interval. Closing is decided from motion measured every step, not from a guessed
//! speed: let g₀ be a pair's gap at the last pair-list build and D the largest displacement of
//! any sphere since then (the Verlet check measures it every step). The gap now is at least
//! g₀ − 2D, so a pair with g₀ > 2L cannot touch while D ≤ L. Likewise a sphere–probe/wall gap is
//! at least g₀ − (D + the probe's/wall's motion), both since the last boundary build.
//!
//! **Checks.** The half skin is split into [`STIFFNESS_LEVELS`] levels ΔL = skin / (2 ×
//! levels). A list built afresh is at level 1 (L = ΔL); whenever its D passes the level's L the
//! level rises to ⌈D / ΔL⌉ and the step is checked again with the pairs that level admits; at
//! the last level (L = skin/2, every candidate counts) the list is rebuilt as before. A check
//! whose estimate falls below the step in use first rebuilds the stale lists (fresh gaps, level
//! 1); if the estimate is still below, new contacts really stiffened a clump, and:
//! - with the automatic step (`time_step_s` unset) the step is lowered to `time_step_safety` ×
//!   the new estimate and the change recorded in [`State::time_step_changes`];
//! - with a fixed `time_step_s` the run stops with [`DemError::TimeStepAboveStabilityLimit`]
//!   naming the clump.
//!
//! Everything a check uses (gaps at the last build, levels, displacements) is in the state, so
//! the checks, rebuilds and step changes fall on the same steps for any thread count and after
//! a resume. A lowered step enters leap-frog as is: the half-step velocity of that one step
//! spans (Δt_old + Δt_new)/2 instead of Δt_new, a one-off error of a·(Δt_old − Δt_new)/2.

use super::*;
use crate::geometry::Probe;

/// Stiffness levels per half Verlet skin (see the module doc).
pub const STIFFNESS_LEVELS: u32 = 16;

/// Which pairs an estimate counts.
#[derive(Debug, Clone, Copy)]
pub(super) enum Count {
    /// Pairs with a gap ≤ `pair_gap_m` at the last pair build, boundary candidates with a gap
    /// ≤ `boundary_gap_m` at the last boundary build, and every bonded or touching one.
    Reachable {
        pair_gap_m: f64,
        boundary_gap_m: f64,
    },
    /// Every Verlet candidate, and a virtual probe contact E·R for every member sphere (the
    /// estimate before session 8, kept for comparison).
    EveryCandidate,
}

/// Level of a list whose spheres (plus probe/walls) moved at most `d_m` since its build.
pub(super) fn level_of(d_m: f64, skin_m: f64) -> u32 {
    let dl = 0.5 * skin_m / STIFFNESS_LEVELS as f64;
    if dl.is_nan() || dl <= 0.0 {
        return STIFFNESS_LEVELS;
    }
    ((d_m / dl).ceil() as u32).clamp(1, STIFFNESS_LEVELS)
}

impl<L: ContactLaw> Solver<L> {
    /// Critical time step at the state's stiffness levels: the clump masses and the stiffness
    /// of every contact that can load a clump before the next check (bonded, touching, and
    /// candidates within reach; see the module doc of `solver::timestep`), and the P-wave
    /// bound for comparison.
    pub fn critical_time_step(&self, state: &State) -> TimeStepEstimate {
        let dl = 0.5 * state.verlet.skin_m / STIFFNESS_LEVELS as f64;
        let lp = state.verlet.pair_level.max(1) as f64;
        let lb = state.verlet.boundary_level.max(1) as f64;
        self.estimate(
            state,
            Count::Reachable {
                pair_gap_m: 2.0 * lp * dl,
                boundary_gap_m: lb * dl,
            },
        )
    }

    /// The earlier, conservative estimate: every Verlet candidate counted as a contact and a
    /// virtual probe contact E·R on every member sphere (for comparison and diagnosis).
    pub fn critical_time_step_every_candidate(&self, state: &State) -> TimeStepEstimate {
        self.estimate(state, Count::EveryCandidate)
    }

    pub(super) fn estimate(&self, state: &State, count: Count) -> TimeStepEstimate {
        let p = &self.params;
        let e = p.young_modulus_pa;
        let sp = &state.spheres;
        let cl = &state.clumps;
        let nc = cl.len();
        let img = Imager::from(state.periodic.as_ref());
        let vs = &state.verlet;
        let (pair_gap, bnd_gap) = match count {
            Count::Reachable {
                pair_gap_m,
                boundary_gap_m,
            } => (pair_gap_m, boundary_gap_m),
            Count::EveryCandidate => (f64::INFINITY, f64::INFINITY),
        };
        // Gaps at the last builds (a state never built counts every candidate).
        let pair_ref = (vs.sphere_reference_m.len() == sp.len() && pair_gap.is_finite())
            .then_some(&vs.sphere_reference_m);
        let bnd_ref = (vs.boundary_sphere_reference_m.len() == sp.len() && bnd_gap.is_finite())
            .then_some(&vs.boundary_sphere_reference_m);
        let ref_probe: Option<Probe> = state.probe.as_ref().map(|pr| {
            let mut q = *pr;
            q.tip_position_m = vs.probe_reference_m;
            q
        });
        let ref_walls: Vec<_> = state
            .walls
            .iter()
            .enumerate()
            .map(|(k, w)| {
                let mut q = *w;
                if let Some(x) = vs.wall_reference_m.get(k) {
                    q.point_m = *x;
                }
                q
            })
            .collect();
        let mut kt = vec![V3::zeros(); nc];
        let mut kr = vec![V3::zeros(); nc];
        let mut kr_extra = vec![V3::zeros(); nc];
        // Translation: the diagonal of the stiffness in world axes (the mass is isotropic).
        // Rotation: the diagonal in the clump's principal axes, each divided by the moment about
        // that axis (the rotation is integrated in those axes).
        let to_body = |c: usize, v: &V3| cl.orientation[c].inverse_transform_vector(v);
        let mut add = |s: usize, n: &V3, kn: f64, ks: f64, contact: &V3| {
            let c = sp.clump[s] as usize;
            kt[c] += V3::repeat(ks) + (kn - ks) * n.component_mul(n);
            let r = to_body(c, &(contact - cl.position_m[c]));
            let nb = to_body(c, n);
            let nxr = nb.cross(&r);
            let r2 = r.norm_squared();
            kr[c] +=
                ks * (V3::repeat(r2) - r.component_mul(&r)) + (kn - ks) * nxr.component_mul(&nxr);
        };
        for k in 0..state.contacts.len() {
            let (i, j) = (
                state.contacts.body1[k] as usize,
                state.contacts.body2[k] as usize,
            );
            let (ri, rj) = (sp.radius_m[i], sp.radius_m[j]);
            let flags = state.contacts.state[k].flags;
            if let Some(x0) = pair_ref {
                if flags & (FLAG_BONDED | FLAG_ACTIVE) == 0
                    && img.delta(x0[j] - x0[i]).norm() - ri - rj > pair_gap
                {
                    continue;
                }
            }
            let d = img.delta(sp.position_m[j] - sp.position_m[i]);
            let dist = d.norm();
            if dist <= 0.0 {
                continue;
            }
            let n = d / dist;
            let kn = 2.0 * e * ri * rj / (ri + rj);
            let ks = p.stiffness_ratio * kn;
            // Lever arms to each sphere's own surface point (a stretched bond keeps them short).
            add(i, &n, kn, ks, &(sp.position_m[i] + ri * n));
            add(j, &n, kn, ks, &(sp.position_m[j] - rj * n));
            if p.moment_law && flags & FLAG_BONDED != 0 {
                let kr = p.rolling_stiffness_factor * ri * rj * ks;
                let ktw = p.twisting_stiffness_factor * ri * rj * ks;
                let nb = to_body(sp.clump[i] as usize, &n);
                let km = V3::repeat(kr) + (ktw - kr) * nb.component_mul(&nb);
                kr_extra[sp.clump[i] as usize] += km;
                kr_extra[sp.clump[j] as usize] += km;
            }
        }
        for k in 0..state.boundary_contacts.len() {
            let s = state.boundary_contacts.body1[k] as usize;
            let r = sp.radius_m[s];
            let body = BoundaryBody::from_code(state.boundary_contacts.body2[k]);
            if let Some(x0) = bnd_ref {
                if state.boundary_contacts.state[k].flags & (FLAG_BONDED | FLAG_ACTIVE) == 0 {
                    let g0 = match body {
                        BoundaryBody::Wall(w) => ref_walls
                            .get(w as usize)
                            .map(|wall| wall.signed_distance(&x0[s]) - r),
                        BoundaryBody::Probe => ref_probe.as_ref().map(|pr| {
                            pr.surface_point(&img.near(&x0[s], &pr.tip_position_m))
                                .signed_distance_m
                                - r
                        }),
                    };
                    if g0.is_some_and(|g| g > bnd_gap) {
                        continue;
                    }
                }
            }
            let n = match body {
                BoundaryBody::Wall(w) => match state.walls.get(w as usize) {
                    Some(wall) => wall.normal,
                    None => continue,
                },
                BoundaryBody::Probe => match &state.probe {
                    Some(pr) => {
                        pr.surface_point(&img.near(&sp.position_m[s], &pr.tip_position_m))
                            .normal
                    }
                    None => continue,
                },
            };
            let kn = e * r;
            let c = sp.position_m[s] - r * n;
            add(s, &n, kn, p.stiffness_ratio * kn, &c);
        }
        if state.probe.is_some() && matches!(count, Count::EveryCandidate) {
            // Any sphere may meet the probe later: a virtual contact of kn = E·R in the
            // worst direction. About principal axis a its lever arm is at most the distance
            // of the sphere's centre from that axis plus the radius.
            for s in 0..sp.len() {
                let c = sp.clump[s] as usize;
                let radius = sp.radius_m[s];
                let kn = e * radius;
                let r = to_body(c, &(sp.position_m[s] - cl.position_m[c]));
                let r2 = r.component_mul(&r);
                let arm = |a: usize, b: usize| (r2[a] + r2[b]).sqrt() + radius;
                let arms = V3::new(arm(1, 2), arm(0, 2), arm(0, 1));
                kt[c] += V3::repeat(kn);
                kr[c] += kn * arms.component_mul(&arms);
            }
        }
        for (a, b) in kr.iter_mut().zip(&kr_extra) {
            *a += b;
        }
        let mut best = f64::INFINITY;
        let mut who = None;
        let mut by_rotation = false;
        for c in 0..nc {
            if cl.kinematic[c] {
                continue;
            }
            let ktm = kt[c].max();
            let mut ratio = f64::INFINITY;
            let mut rotation = false;
            if ktm > 0.0 {
                ratio = ratio.min(cl.mass_kg[c] / ktm);
            }
            for (moment, stiffness) in cl.principal_inertia_kg_m2[c].iter().zip(kr[c].iter()) {
                if *stiffness > 0.0 {
                    let r = moment / stiffness;
                    if r < ratio {
                        ratio = r;
                        rotation = true;
                    }
                }
            }
            let dt = std::f64::consts::SQRT_2 * ratio.sqrt();
            if dt < best {
                best = dt;
                who = Some(c as u32);
                by_rotation = rotation;
            }
        }
        let mut pw = f64::INFINITY;
        for c in 0..nc {
            let (a, b) = (cl.first_sphere[c] as usize, cl.first_sphere[c + 1] as usize);
            let vol: f64 = sp.radius_m[a..b]
                .iter()
                .map(|r| 4.0 / 3.0 * std::f64::consts::PI * r * r * r)
                .sum();
            let rho = cl.mass_kg[c] / vol;
            for r in &sp.radius_m[a..b] {
                pw = pw.min(r * (rho / e).sqrt());
            }
        }
        if best.is_infinite() {
            who = None;
            best = pw;
        }
        let skin = state.verlet.skin_m;
        TimeStepEstimate {
            critical_s: best,
            p_wave_s: pw,
            limiting_clump: who,
            limited_by_rotation: by_rotation,
            pair_gap_m: if pair_gap.is_finite() { pair_gap } else { skin },
            boundary_gap_m: if bnd_gap.is_finite() { bnd_gap } else { skin },
        }
    }

    /// The step check after a list build or a level rise (`stale_pairs` / `stale_boundary`:
    /// the list was not built at this step). Rebuilds stale lists when their far candidates
    /// set the limit; then lowers the automatic step or stops a fixed one.
    pub(super) fn check_time_step(
        &mut self,
        state: &mut State,
        stale_pairs: bool,
        stale_boundary: bool,
    ) -> Result<(), DemError> {
        let mut est = self.critical_time_step(state);
        if state.time_step_s <= est.critical_s {
            return Ok(());
        }
        if stale_pairs || stale_boundary {
            if stale_pairs {
                self.rebuild_pairs(state);
                state.verlet.early_builds += 1;
            }
            if stale_boundary {
                self.rebuild_boundary(state);
                state.verlet.early_builds += 1;
            }
            est = self.critical_time_step(state);
            if state.time_step_s <= est.critical_s {
                return Ok(());
            }
        }
        if self.params.time_step_s.is_some() {
            return Err(DemError::TimeStepAboveStabilityLimit {
                dt_s: state.time_step_s,
                critical_s: est.critical_s,
                diagnosis: format!(
                    "new contacts stiffened the packing during the run (or its lever arms changed); {}",
                    self.timestep_diagnosis(state, &est)
                ),
            });
        }
        let to = self.params.time_step_safety * est.critical_s;
        state.time_step_changes.push(TimeStepChange {
            step: state.step_count,
            time_s: state.time_s,
            from_s: state.time_step_s,
            to_s: to,
            critical_s: est.critical_s,
            limiting_clump: est.limiting_clump,
            limited_by_rotation: est.limited_by_rotation,
        });
        state.time_step_s = to;
        Ok(())
    }
}
