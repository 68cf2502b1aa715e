//! Critical time step: the leap-frog stability limit from the clump masses and the stiffness of
//! the contacts that can load a clump before the next check.
//!
//! **The bound.** Leap-frog is stable while Δt < 2/√λmax, λmax the largest eigenvalue of
//! M⁻¹ᐟ²KM⁻¹ᐟ² over every clump's translation and rotation. A contact between clumps i and j
//! stores (a_i − a_j)ᵀk(a_i − a_j), a the contact point's displacement; for any t > 0 that is
//! at most (1 + t)·a_iᵀk a_i + (1 + 1/t)·a_jᵀk a_j. Charging each contact that way splits K
//! into per-clump 6×6 blocks, so λmax ≤ maxᵢ λmax(block i / mass and inertia i), each block's
//! eigenvalue computed exactly (from above, within 1e-6). A contact with a wall, the probe or a
//! kinematic clump is charged once (t → 0). With t = wⱼ/wᵢ from per-clump weights (kept in
//! the state and refined by one damped power-iteration step at each check) a light clump held
//! by a heavy one is charged little more than its own stiffness; with every weight 1 the bound
//! is the two-body √2 factor of equal clumps. Before session 10 the bound took only the
//! diagonal of each block, which misses the coupling of sliding and rolling at a lever arm: on
//! the 250³ sample of docs/penetration.md it gave 7.15e-8 s where the whole system's limit is
//! 5.67e-8 s (this bound: 5.65e-8 s).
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
//! that finds the step too large first refines the weights [`REFINE_ROUNDS`] times, then
//! rebuilds the stale lists (fresh gaps, level 1); if the step is still too large, new contacts
//! really stiffened a clump, and:
//! - with the automatic step (`time_step_s` unset), whenever it exceeds `time_step_safety` ×
//!   the estimate by more than [`LOWERING_TOLERANCE`] (or the estimate itself), it is lowered to
//!   that and the change
//!   recorded in [`State::time_step_changes`] (until session 10 only once it exceeded the
//!   estimate itself, so a run could go on at up to the limit);
//! - with a fixed `time_step_s` the run stops with [`DemError::TimeStepAboveStabilityLimit`]
//!   naming the clump.
//!
//! Everything a check uses (gaps at the last build, levels, displacements, weights) is in the
//! state, so the checks, rebuilds and step changes fall on the same steps for any thread count
//! and after a resume. A lowered step enters leap-frog as is: the half-step velocity of that one step
//! spans (Δt_old + Δt_new)/2 instead of Δt_new, a one-off error of a·(Δt_old − Δt_new)/2.

use nalgebra::{Matrix6, Vector6};

use super::*;
use crate::geometry::Probe;

/// Stiffness levels per half Verlet skin (see the module doc).
pub const STIFFNESS_LEVELS: u32 = 16;

/// Weight refinements at the first estimate and before a check lowers the step.
pub const REFINE_ROUNDS: u32 = 8;

/// Relative excess of the automatic step over `time_step_safety` × the bound that a check
/// tolerates before lowering it (never above the bound itself).
pub const LOWERING_TOLERANCE: f64 = 0.02;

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
    /// Critical time step at the state's stiffness levels and bound weights: the clump masses and the stiffness
    /// of every contact that can load a clump before the next check (bonded, touching, and
    /// candidates within reach; see the module doc of `solver::timestep`), and the P-wave
    /// bound for comparison.
    pub fn critical_time_step(&self, state: &State) -> TimeStepEstimate {
        self.estimate(state, self.reachable(state))
    }

    /// The earlier, conservative estimate: every Verlet candidate counted as a contact and a
    /// virtual probe contact E·R on every member sphere (for comparison and diagnosis).
    pub fn critical_time_step_every_candidate(&self, state: &State) -> TimeStepEstimate {
        self.estimate(state, Count::EveryCandidate)
    }

    pub(super) fn estimate(&self, state: &State, count: Count) -> TimeStepEstimate {
        self.bound(state, count).0
    }

    /// The bound at the state's weights, and each clump's bound on ω² [s⁻²] (0 for kinematic
    /// clumps and clumps without stiffness).
    fn bound(&self, state: &State, count: Count) -> (TimeStepEstimate, Vec<f64>) {
        let cl = &state.clumps;
        let nc = cl.len();
        let ones;
        let weights = if state.verlet.step_bound_weights.len() == nc {
            &state.verlet.step_bound_weights
        } else {
            ones = vec![1.0; nc];
            &ones
        };
        let mut h = vec![Matrix6::<f64>::zeros(); nc];
        self.for_each_side(state, count, |s| {
            let c = s.clump as usize;
            let w = if s.partner == FIXED {
                1.0
            } else {
                1.0 + weights[s.partner as usize] / weights[c]
            };
            s.add_to(&mut h[c], w);
        });
        let mut omega2 = vec![0.0; nc];
        let mut best = (0.0, None, false);
        for c in 0..nc {
            if cl.kinematic[c] || h[c] == Matrix6::zeros() {
                continue;
            }
            let m = cl.mass_kg[c];
            let i = cl.principal_inertia_kg_m2[c];
            let d = Vector6::new(m, m, m, i.x, i.y, i.z).map(|x| 1.0 / x.sqrt());
            let a = Matrix6::from_diagonal(&d) * h[c] * Matrix6::from_diagonal(&d);
            let (w2, mode) = largest_eigenvalue(&a);
            omega2[c] = w2;
            if w2 > best.0 {
                let rotation =
                    mode.fixed_rows::<3>(3).norm_squared() > mode.fixed_rows::<3>(0).norm_squared();
                best = (w2, Some(c as u32), rotation);
            }
        }
        let pw = p_wave_step(state, self.params.young_modulus_pa);
        let (critical_s, who, by_rotation) = if best.0 > 0.0 {
            (2.0 / best.0.sqrt(), best.1, best.2)
        } else {
            (pw, None, false)
        };
        let skin = state.verlet.skin_m;
        let (pair_gap, bnd_gap) = count.gaps();
        let est = TimeStepEstimate {
            critical_s,
            p_wave_s: pw,
            limiting_clump: who,
            limited_by_rotation: by_rotation,
            pair_gap_m: if pair_gap.is_finite() { pair_gap } else { skin },
            boundary_gap_m: if bnd_gap.is_finite() { bnd_gap } else { skin },
        };
        (est, omega2)
    }

    /// True if the bound at the state's weights (what [`Self::bound`] computes) is certainly at
    /// least `step_s`: every free clump's block A = D·H·D (D = diag(m, m, m, I₁, I₂, I₃)^−½) has
    /// λmax(A) ≤ Λ = (2 / `step_s`)². A is positive semi-definite, so λmax ≤ trace(A), which
    /// needs only H's diagonal; a clump whose trace exceeds Λ is tested exactly by a Cholesky
    /// factor of Λ·I − A (the test [`largest_eigenvalue`] bounds from above with). False when a
    /// clump fails, or when no clump has any stiffness (the bound is then the P-wave step):
    /// the caller computes the bound itself. The check after a level rise costs this instead of
    /// 24 power iterations and a bisection per clump (session 11: ≈ 10.8 M instructions per
    /// check on the 5 k snow scene, ≈ 2.4 of its steps).
    fn bound_admits(&self, state: &State, count: Count, step_s: f64) -> bool {
        let limit = (2.0 / step_s).powi(2);
        if !(limit.is_finite() && limit > 0.0) {
            return false;
        }
        let sides = self.sides(state, count);
        let cl = &state.clumps;
        let nc = cl.len();
        let weights = &state.verlet.step_bound_weights;
        let charge = |s: &Side| {
            let c = s.clump as usize;
            if s.partner == FIXED {
                1.0
            } else {
                1.0 + weights[s.partner as usize] / weights[c]
            }
        };
        let mut diag = vec![[0.0f64; 6]; nc];
        for s in &sides {
            s.add_diagonal_to(&mut diag[s.clump as usize], charge(s));
        }
        // Relative margin on the computed trace (a sum of non-negative terms, each a few
        // roundings from its exact value).
        const TRACE_MARGIN: f64 = 1e-12;
        let mut stiff = false;
        let mut open: Vec<u32> = Vec::new();
        for (c, d) in diag.iter().enumerate() {
            if cl.kinematic[c] || *d == [0.0; 6] {
                continue;
            }
            stiff = true;
            let m = cl.mass_kg[c];
            let i = cl.principal_inertia_kg_m2[c];
            let trace = (d[0] + d[1] + d[2]) / m + d[3] / i.x + d[4] / i.y + d[5] / i.z;
            if !trace.is_finite() {
                return false;
            }
            if trace * (1.0 + TRACE_MARGIN) > limit {
                open.push(c as u32);
            }
        }
        if !stiff {
            return false;
        }
        if open.is_empty() {
            return true;
        }
        // The exact test for the clumps the trace leaves open.
        let mut slot = vec![u32::MAX; nc];
        for (k, &c) in open.iter().enumerate() {
            slot[c as usize] = k as u32;
        }
        let mut h = vec![Matrix6::<f64>::zeros(); open.len()];
        for s in &sides {
            let k = slot[s.clump as usize];
            if k != u32::MAX {
                s.add_to(&mut h[k as usize], charge(s));
            }
        }
        open.iter().zip(&h).all(|(&c, h)| {
            let c = c as usize;
            let m = cl.mass_kg[c];
            let i = cl.principal_inertia_kg_m2[c];
            let d = Vector6::new(m, m, m, i.x, i.y, i.z).map(|x| 1.0 / x.sqrt());
            let a = Matrix6::from_diagonal(&d) * h * Matrix6::from_diagonal(&d);
            (Matrix6::identity() * limit - a).cholesky().is_some()
        })
    }

    /// `rounds` refinements of the state's bound weights (each: the bound at the current
    /// weights, then wᵢ ← wᵢ·√(ω²ᵢ / max ω²), a damped power-iteration step); keeps the weights
    /// that gave the best bound and returns that bound.
    pub(super) fn refine_step_bound(&self, state: &mut State, rounds: u32) -> TimeStepEstimate {
        let nc = state.clumps.len();
        if state.verlet.step_bound_weights.len() != nc {
            state.verlet.step_bound_weights = vec![1.0; nc];
        }
        let count = self.reachable(state);
        let mut best: Option<(TimeStepEstimate, Vec<f64>)> = None;
        for _ in 0..rounds.max(1) {
            let (est, omega2) = self.bound(state, count);
            if best
                .as_ref()
                .is_none_or(|b| est.critical_s > b.0.critical_s)
            {
                best = Some((est, state.verlet.step_bound_weights.clone()));
            }
            let top = omega2.iter().cloned().fold(0.0, f64::max);
            if top <= 0.0 {
                break;
            }
            let w = &mut state.verlet.step_bound_weights;
            for (w, o) in w.iter_mut().zip(&omega2) {
                *w *= (o / top).sqrt();
            }
            let wmax = w.iter().cloned().fold(0.0, f64::max);
            for w in w.iter_mut() {
                *w = (*w / wmax).max(WEIGHT_FLOOR);
            }
        }
        let (est, weights) = best.expect("at least one round");
        state.verlet.step_bound_weights = weights;
        est
    }

    /// Mass scaling (`mass_scaling_time_step_s`). Scaling a clump's mass, inertia and angular
    /// momentum (so its velocities) by s divides its block's eigenvalue by s and changes no
    /// other clump's, at the same weights. First, at unit weights, each clump whose ω²ᵢ exceeds
    /// (2 / target)² is scaled by the ratio (a 2e-6 margin covers the eigenvalue's precision);
    /// then the weights are refined, and each scaled clump the refined bound leaves room for is
    /// made lighter again, down to the target or its true mass. Returns the clumps scaled.
    pub(super) fn scale_masses(&self, state: &mut State, target_s: f64) -> usize {
        let limit = (2.0 / target_s).powi(2);
        let nc = state.clumps.len();
        state.clumps.mass_scale.resize(nc, 1.0);
        state.verlet.step_bound_weights = vec![1.0; nc];
        for pass in 0..2 {
            let (_, omega2) = self.bound(state, self.reachable(state));
            let cl = &mut state.clumps;
            for (c, &w2) in omega2.iter().enumerate() {
                if cl.kinematic[c] || w2 == 0.0 {
                    continue;
                }
                let need = w2 / limit * (1.0 + 2e-6);
                let s = if pass == 0 {
                    need.max(1.0)
                } else {
                    need.clamp(1.0 / cl.mass_scale[c], 1.0)
                };
                if s != 1.0 {
                    cl.mass_kg[c] *= s;
                    cl.principal_inertia_kg_m2[c] *= s;
                    cl.angular_momentum_kg_m2_s[c] *= s;
                    cl.mass_scale[c] *= s;
                }
            }
            self.refine_step_bound(state, REFINE_ROUNDS);
        }
        state.clumps.mass_scale.iter().filter(|&&s| s > 1.0).count()
    }

    /// What a check at the state's stiffness levels counts.
    fn reachable(&self, state: &State) -> Count {
        let dl = 0.5 * state.verlet.skin_m / STIFFNESS_LEVELS as f64;
        let lp = state.verlet.pair_level.max(1) as f64;
        let lb = state.verlet.boundary_level.max(1) as f64;
        Count::Reachable {
            pair_gap_m: 2.0 * lp * dl,
            boundary_gap_m: lb * dl,
        }
    }

    /// Every contact that `count` admits, as each free clump it loads sees it.
    fn sides(&self, state: &State, count: Count) -> Vec<Side> {
        let mut out = Vec::with_capacity(2 * state.contacts.len());
        self.for_each_side(state, count, |s| out.push(s));
        out
    }

    /// [`Self::sides`] one at a time, in the same order, without holding them all (at 500 k
    /// spheres the list of every candidate's sides and the virtual probe contacts took 88 B
    /// per side, about 270 MB, the run's peak).
    fn for_each_side(&self, state: &State, count: Count, mut emit: impl FnMut(Side)) {
        let p = &self.params;
        let e = p.young_modulus_pa;
        let sp = &state.spheres;
        let cl = &state.clumps;
        let img = Imager::from(state.periodic.as_ref());
        let vs = &state.verlet;
        let (pair_gap, bnd_gap) = count.gaps();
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
        let free = |c: usize| !cl.kinematic[c];
        let side = |s: usize, partner: u32, n: &V3, kn: f64, ks: f64, contact: &V3| {
            let c = sp.clump[s] as usize;
            let to_body = |v: &V3| cl.orientation[c].inverse_transform_vector(v);
            Side {
                clump: c as u32,
                partner,
                kn,
                ks,
                n: to_body(n),
                r: to_body(&(contact - cl.position_m[c])),
                k_roll: 0.0,
                k_twist: 0.0,
            }
        };
        for k in 0..state.contacts.len() {
            let (i, j) = (
                state.contacts.body1[k] as usize,
                state.contacts.body2[k] as usize,
            );
            let (ci, cj) = (sp.clump[i] as usize, sp.clump[j] as usize);
            if ci == cj || !(free(ci) || free(cj)) {
                continue;
            }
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
            let (k_roll, k_twist) = if p.moment_law && flags & FLAG_BONDED != 0 {
                (
                    p.rolling_stiffness_factor * ri * rj * ks,
                    p.twisting_stiffness_factor * ri * rj * ks,
                )
            } else {
                (0.0, 0.0)
            };
            // Lever arms to each sphere's own surface point (a stretched bond keeps them short).
            let partner = |c: usize| if free(c) { c as u32 } else { FIXED };
            for (s, other, contact) in [
                (i, cj, sp.position_m[i] + ri * n),
                (j, ci, sp.position_m[j] - rj * n),
            ] {
                if free(sp.clump[s] as usize) {
                    let mut sd = side(s, partner(other), &n, kn, ks, &contact);
                    sd.k_roll = k_roll;
                    sd.k_twist = k_twist;
                    emit(sd);
                }
            }
        }
        for k in 0..state.boundary_contacts.len() {
            let s = state.boundary_contacts.body1[k] as usize;
            if !free(sp.clump[s] as usize) {
                continue;
            }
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
            emit(side(s, FIXED, &n, kn, p.stiffness_ratio * kn, &c));
        }
        if state.probe.is_some() && matches!(count, Count::EveryCandidate) {
            // Any sphere may meet the probe later: a virtual contact of kn = E·R in any
            // direction, approximated by an isotropic spring kn at the sphere's outermost point.
            for s in 0..sp.len() {
                if !free(sp.clump[s] as usize) {
                    continue;
                }
                let radius = sp.radius_m[s];
                let kn = e * radius;
                let c = sp.clump[s] as usize;
                let arm = sp.position_m[s] - cl.position_m[c];
                let len = arm.norm();
                let out_dir = if len > 0.0 { arm / len } else { V3::z() };
                emit(side(
                    s,
                    FIXED,
                    &out_dir,
                    kn,
                    kn,
                    &(sp.position_m[s] + radius * out_dir),
                ));
            }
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
        // A fixed step may go up to the bound; the automatic one stays at `time_step_safety` ×
        // the bound (within `LOWERING_TOLERANCE`, so that small changes of the bound as lever
        // arms move do not lower it again and again, and never above the bound).
        let fixed = self.params.time_step_s.is_some();
        let safety = self.params.time_step_safety;
        let fits = |dt: f64, est: &TimeStepEstimate| {
            if fixed {
                dt <= est.critical_s
            } else {
                dt <= est
                    .critical_s
                    .min(safety * est.critical_s * (1.0 + LOWERING_TOLERANCE))
            }
        };
        // The bound at the current weights (one round keeps them): first the cheap test whether
        // it admits the step, which needs no eigenvalue (see `bound_admits`).
        let nc = state.clumps.len();
        if state.verlet.step_bound_weights.len() != nc {
            state.verlet.step_bound_weights = vec![1.0; nc];
        }
        // The least bound that `fits` accepts for this step.
        let dt = state.time_step_s;
        let admitted_s = if fixed {
            dt
        } else {
            dt.max(dt / (safety * (1.0 + LOWERING_TOLERANCE)))
        };
        if self.bound_admits(state, self.reachable(state), admitted_s) {
            return Ok(());
        }
        let mut est = self.refine_step_bound(state, 1);
        if fits(state.time_step_s, &est) {
            return Ok(());
        }
        // A low bound may come from weights that lag the contacts: refine them first.
        est = self.refine_step_bound(state, REFINE_ROUNDS);
        if fits(state.time_step_s, &est) {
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
            est = self.refine_step_bound(state, REFINE_ROUNDS);
            if fits(state.time_step_s, &est) {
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
        let to = safety * est.critical_s;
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

impl Count {
    /// Pair and boundary gap limits [m] (infinite when every candidate counts).
    fn gaps(self) -> (f64, f64) {
        match self {
            Count::Reachable {
                pair_gap_m,
                boundary_gap_m,
            } => (pair_gap_m, boundary_gap_m),
            Count::EveryCandidate => (f64::INFINITY, f64::INFINITY),
        }
    }
}

/// `Side::partner` of a contact with something that does not move with the bound: a wall, the
/// probe, a kinematic clump.
const FIXED: u32 = u32::MAX;

/// Least bound weight relative to the largest (keeps every weight positive).
const WEIGHT_FLOOR: f64 = 1e-9;

/// One contact as one free clump sees it, in the clump's principal axes.
#[derive(Debug, Clone, Copy)]
struct Side {
    clump: u32,
    /// The other clump if it is free, else [`FIXED`].
    partner: u32,
    /// Normal and shear stiffness [N/m].
    kn: f64,
    ks: f64,
    /// Contact normal (clump axes).
    n: V3,
    /// Lever arm from the clump's centre of mass to the contact point (clump axes) [m].
    r: V3,
    /// Rolling and twisting stiffness on the relative rotation (moment law) [N m/rad].
    k_roll: f64,
    k_twist: f64,
}

impl Side {
    /// Add `w` × the diagonal of this contact's stiffness (the diagonal of what
    /// [`Side::add_to`] adds) to `d`.
    fn add_diagonal_to(&self, d: &mut [f64; 6], w: f64) {
        let (r, n) = (self.r, self.n);
        let ks = w * self.ks;
        let dk = w * (self.kn - self.ks);
        let rn = r.cross(&n);
        let r2 = r.norm_squared();
        for a in 0..3 {
            d[a] += ks + dk * n[a] * n[a];
            let spring = self.k_roll + (self.k_twist - self.k_roll) * n[a] * n[a];
            d[3 + a] += ks * (r2 - r[a] * r[a]) + w * spring + dk * rn[a] * rn[a];
        }
    }

    /// Add `w` × this contact's stiffness on the clump's (translation, rotation) to `h`:
    /// ks·JᵀJ + (kn − ks)·g·gᵀ with J = [I, −[r]×] (contact-point displacement u + θ × r) and
    /// g = Jᵀn = (n, r × n), plus the rotational springs.
    fn add_to(&self, h: &mut Matrix6<f64>, w: f64) {
        let (r, n) = (self.r, self.n);
        let ks = w * self.ks;
        let dk = w * (self.kn - self.ks);
        let rn = r.cross(&n);
        let g = [n.x, n.y, n.z, rn.x, rn.y, rn.z];
        let r2 = r.norm_squared();
        // JᵀJ = [[I, −[r]×], [[r]×, |r|²I − r rᵀ]].
        let skew = [[0.0, -r.z, r.y], [r.z, 0.0, -r.x], [-r.y, r.x, 0.0]];
        for a in 0..3 {
            h[(a, a)] += ks;
            for b in 0..3 {
                h[(a, 3 + b)] -= ks * skew[a][b];
                h[(3 + a, b)] += ks * skew[a][b];
                let rr = if a == b { r2 } else { 0.0 } - r[a] * r[b];
                let spring = if a == b { self.k_roll } else { 0.0 }
                    + (self.k_twist - self.k_roll) * n[a] * n[b];
                h[(3 + a, 3 + b)] += ks * rr + w * spring;
            }
        }
        for a in 0..6 {
            for b in 0..6 {
                h[(a, b)] += dk * g[a] * g[b];
            }
        }
    }
}

/// Largest eigenvalue of a symmetric positive semi-definite 6×6 matrix, from above within a
/// relative 1e-6, and the power iterate (its mode). A power iteration's Rayleigh quotient is a
/// lower bound; μ is an upper bound when μI − A has a Cholesky factor; bisection between them.
fn largest_eigenvalue(a: &Matrix6<f64>) -> (f64, Vector6<f64>) {
    let trace = a.trace();
    let mut v = a.diagonal().map(|x| x.max(0.0)) + Vector6::repeat(1e-3 * trace);
    let mut lo = 0.0f64;
    for _ in 0..24 {
        let norm = v.norm();
        if norm == 0.0 || !norm.is_finite() {
            return (trace, v);
        }
        v /= norm;
        let av = a * v;
        lo = lo.max(v.dot(&av));
        v = av;
    }
    let v = v.normalize();
    let above = |mu: f64| (Matrix6::identity() * mu - a).cholesky().is_some();
    let mut hi = trace;
    for margin in [1e-6, 1e-3, 1e-2, 0.1] {
        let mu = lo * (1.0 + margin);
        if mu >= hi {
            break;
        }
        if above(mu) {
            hi = mu;
            break;
        }
        lo = mu;
    }
    for _ in 0..40 {
        if hi <= lo * (1.0 + 1e-6) {
            break;
        }
        let mid = 0.5 * (lo + hi);
        if above(mid) {
            hi = mid;
        } else {
            lo = mid;
        }
    }
    (hi, v)
}

/// Yade's P-wave step min R·√(ρ/E) over member spheres (ρ = clump mass / Σ member volumes) [s].
fn p_wave_step(state: &State, young_modulus_pa: f64) -> f64 {
    let (sp, cl) = (&state.spheres, &state.clumps);
    let mut pw = f64::INFINITY;
    for c in 0..cl.len() {
        let (a, b) = (cl.first_sphere[c] as usize, cl.first_sphere[c + 1] as usize);
        let vol: f64 = sp.radius_m[a..b]
            .iter()
            .map(|r| 4.0 / 3.0 * std::f64::consts::PI * r * r * r)
            .sum();
        let rho = cl.mass_kg[c] / vol;
        for r in &sp.radius_m[a..b] {
            pw = pw.min(r * (rho / young_modulus_pa).sqrt());
        }
    }
    pw
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::testbed::{bonded_bed, BedSpec};
    use crate::DemParams;

    /// `bound_admits` against the bound itself (eigenvalues from above within 1e-6): it admits
    /// a step 0.1 % below the bound and refuses one 0.1 % above it, for unit and for uneven
    /// weights, with and without the moment law, counting the reachable contacts and every
    /// candidate.
    #[test]
    fn the_cheap_check_admits_what_the_bound_admits() {
        for moment_law in [false, true] {
            let (mut st, bonds) = bonded_bed(&BedSpec {
                sites: [8, 8, 4],
                ..BedSpec::default()
            })
            .unwrap();
            assert!(bonds > 100);
            let p = DemParams {
                moment_law,
                ..DemParams::default()
            }
            .check()
            .unwrap();
            let mut s = Solver::new(&p);
            s.prepare(&mut st).unwrap();
            s.run(&mut st, 50).unwrap();
            let nc = st.clumps.len();
            for uneven in [false, true] {
                st.verlet.step_bound_weights = (0..nc)
                    .map(|c| {
                        if uneven {
                            0.2 + (c * 37 % 11) as f64 / 10.0
                        } else {
                            1.0
                        }
                    })
                    .collect();
                for count in [s.reachable(&st), Count::EveryCandidate] {
                    let crit = s.estimate(&st, count).critical_s;
                    assert!(crit.is_finite() && crit > 0.0);
                    assert!(
                        s.bound_admits(&st, count, 0.999 * crit),
                        "moment law {moment_law}, uneven {uneven}: refused 0.999 × the bound"
                    );
                    assert!(
                        !s.bound_admits(&st, count, 1.001 * crit),
                        "moment law {moment_law}, uneven {uneven}: admitted 1.001 × the bound"
                    );
                }
            }
        }
    }
}
