//! Phase 1 of a step: the Verlet check and the rebuild of the candidate lists.

use super::timestep::level_of;
use super::*;

impl<L: ContactLaw> Solver<L> {
    pub(super) fn rebuild_pairs(&mut self, state: &mut State) {
        let skin = state.verlet.skin_m;
        let sp = &state.spheres;
        let rmax = sp.radius_m.iter().cloned().fold(0.0, f64::max);
        self.grid
            .build_periodic(&sp.position_m, 2.0 * rmax + skin, state.periodic.as_ref());
        self.grid.candidate_pairs(
            &sp.position_m,
            &sp.radius_m,
            &sp.clump,
            skin,
            &mut self.candidates,
        );
        merge_contacts(&mut state.contacts, &self.candidates);
        state.verlet.sphere_reference_m.clone_from(&sp.position_m);
        state.verlet.pair_level = 1;
        state.verlet.pair_builds += 1;
        state.contacts_generation += 1;
    }

    pub(super) fn rebuild_boundary(&mut self, state: &mut State) {
        let skin = state.verlet.skin_m;
        let sp = &state.spheres;
        boundary_candidates(
            &sp.position_m,
            &sp.radius_m,
            &state.walls,
            state.probe.as_ref(),
            state.periodic.as_ref(),
            skin,
            &mut self.candidates,
        );
        merge_contacts(&mut state.boundary_contacts, &self.candidates);
        state
            .verlet
            .boundary_sphere_reference_m
            .clone_from(&sp.position_m);
        state.verlet.probe_reference_m = state
            .probe
            .as_ref()
            .map(|p| p.tip_position_m)
            .unwrap_or_default();
        state.verlet.wall_reference_m = state.walls.iter().map(|w| w.point_m).collect();
        state.verlet.boundary_level = 1;
        state.verlet.boundary_builds += 1;
        state.contacts_generation += 1;
    }

    pub(super) fn refresh_indices(&mut self, state: &State) {
        let key = (state.contacts.len(), state.boundary_contacts.len());
        if self.seen_generation == state.contacts_generation && self.seen_len == key {
            return;
        }
        let ns = state.spheres.len();
        let c = &state.contacts;
        // Per sphere: its pair contacts where it is body 1, then those where it is body 2
        // (flagged with SECOND_BODY), each group in list order.
        self.load_start.clear();
        self.load_start.resize(ns + 1, 0);
        for k in 0..c.len() {
            self.load_start[c.body1[k] as usize + 1] += 1;
            self.load_start[c.body2[k] as usize + 1] += 1;
        }
        for s in 0..ns {
            self.load_start[s + 1] += self.load_start[s];
        }
        self.load_entries.resize(2 * c.len(), 0);
        let mut fill: Vec<u32> = self.load_start[..ns].to_vec();
        for k in 0..c.len() {
            let i = c.body1[k] as usize;
            self.load_entries[fill[i] as usize] = k as u32;
            fill[i] += 1;
        }
        for k in 0..c.len() {
            let j = c.body2[k] as usize;
            self.load_entries[fill[j] as usize] = k as u32 | SECOND_BODY;
            fill[j] += 1;
        }
        let b = &state.boundary_contacts;
        self.bnd_start.clear();
        self.bnd_start.resize(ns + 1, 0);
        for k in 0..b.len() {
            self.bnd_start[b.body1[k] as usize + 1] += 1;
        }
        for s in 0..ns {
            self.bnd_start[s + 1] += self.bnd_start[s];
        }
        self.pair_scratch.resize(c.len());
        self.bnd_scratch.resize(b.len());
        // Contact indices may have moved: every contact is live until evaluated.
        self.pair_scratch.live.clear();
        self.pair_scratch.live.resize(c.len(), 1);
        self.live_entries.resize(self.load_entries.len(), 0);
        self.live_end.resize(ns, 0);
        self.live_dirty = true;
        self.seen_generation = state.contacts_generation;
        self.seen_len = key;
    }

    /// Verlet check: rebuild the sphere-pair list when a sphere moved more than skin/2 since the
    /// last build, the boundary list when a sphere plus the probe/walls moved more than skin/2;
    /// check the time step after a build and whenever a list's motion passes its stiffness
    /// level (see `solver::timestep`).
    pub(super) fn broad_phase(&mut self, state: &mut State) -> Result<(), DemError> {
        let skin = state.verlet.skin_m;
        let half = 0.5 * skin;
        if state.verlet.dirty {
            // The caller may have changed the cell, walls or probe.
            Self::check_periodic(state)?;
        }
        let (mut pair_rebuild, mut bnd_rebuild) = (state.verlet.dirty, state.verlet.dirty);
        let (mut d_pair, mut d_bnd) = (0.0, 0.0);
        if !state.verlet.dirty {
            let (m_pair, m_bnd) = match self.verlet_motion {
                Some(m)
                    if m.step_count == state.step_count
                        && m.generation == state.contacts_generation =>
                {
                    (m.pair_motion2_m2, m.boundary_motion2_m2)
                }
                _ => member_motion2(state),
            };
            d_pair = m_pair.sqrt();
            pair_rebuild = d_pair > half;
            let mut body_move: f64 = 0.0;
            if let Some(p) = &state.probe {
                body_move =
                    body_move.max((p.tip_position_m - state.verlet.probe_reference_m).norm());
            }
            for (w, r) in state.walls.iter().zip(&state.verlet.wall_reference_m) {
                body_move = body_move.max((w.point_m - r).norm());
            }
            d_bnd = m_bnd.sqrt() + body_move;
            bnd_rebuild = d_bnd > half;
        }
        if pair_rebuild {
            self.rebuild_pairs(state);
        }
        if bnd_rebuild {
            self.rebuild_boundary(state);
        }
        state.verlet.dirty = false;
        // Levels of the lists not rebuilt now.
        let mut rise = (false, false);
        if !pair_rebuild {
            let l = level_of(d_pair, skin);
            if l > state.verlet.pair_level {
                state.verlet.pair_level = l;
                rise.0 = true;
            }
        }
        if !bnd_rebuild {
            let l = level_of(d_bnd, skin);
            if l > state.verlet.boundary_level {
                state.verlet.boundary_level = l;
                rise.1 = true;
            }
        }
        if !pair_rebuild && !bnd_rebuild && (rise.0 || rise.1) {
            state.verlet.time_step_checks += 1;
        }
        let checked = pair_rebuild || bnd_rebuild || rise.0 || rise.1;
        if checked && !self.params.allow_unstable_time_step {
            // A list at a raised level may still hold far candidates that can be shed by a
            // rebuild; one built now cannot.
            self.check_time_step(state, !pair_rebuild, !bnd_rebuild)?;
        }
        Ok(())
    }
}

/// Largest squared displacement of a sphere since the last pair-list and boundary-list
/// rebuilds [m²] (a full sweep, for the first step of a solver or after a change by the caller).
fn member_motion2(state: &State) -> (f64, f64) {
    let sp = &state.spheres.position_m;
    let (r1, r2) = (
        &state.verlet.sphere_reference_m,
        &state.verlet.boundary_sphere_reference_m,
    );
    let mut m = (0.0f64, 0.0f64);
    for k in 0..sp.len() {
        m.0 = m.0.max((sp[k] - r1[k]).norm_squared());
        m.1 = m.1.max((sp[k] - r2[k]).norm_squared());
    }
    m
}
