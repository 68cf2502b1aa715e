//! Phase 6 of a step: events, boundary reactions, energy budget, time and the watchdog.

use super::*;

impl<L: ContactLaw> Solver<L> {
    pub(super) fn bookkeeping(
        &mut self,
        state: &mut State,
        stats: ClumpChunkStats,
    ) -> Result<(), DemError> {
        let dt = state.time_step_s;
        let (pair_work, bnd_work) = if self.lists {
            (Some(&self.zone.pairs[..]), Some(&self.zone.boundary[..]))
        } else {
            (None, None)
        };
        // Events and contact energies, in list order.
        let mut elastic = 0.0;
        for (ch, st) in self.pair_scratch.stats.iter().enumerate() {
            elastic += st.elastic_j;
            state.energy.friction_dissipated_j += st.friction_j;
            state.energy.released_at_deletion_j += st.released_j;
            if st.events > 0 {
                for k in chunk_items(pair_work, &self.pair_bounds, ch, CONTACT_CHUNK) {
                    let code = self.pair_scratch.event[k];
                    let mode = match code {
                        1 => BreakMode::Tension,
                        2 => BreakMode::Shear,
                        _ => continue,
                    };
                    let [fnorm, fs] = self.pair_scratch.event_forces[k];
                    state.bond_breaks.push(BondBreak {
                        time_s: state.time_s,
                        step: state.step_count,
                        sphere_a: state.contacts.body1[k],
                        sphere_b: state.contacts.body2[k],
                        mode,
                        normal_force_n: fnorm,
                        shear_force_n: fs,
                    });
                }
            }
        }
        for st in &self.bnd_scratch.stats {
            elastic += st.elastic_j;
            state.energy.friction_dissipated_j += st.friction_j;
            state.energy.released_at_deletion_j += st.released_j;
        }
        if self.lists {
            // The frozen contacts the work lists left out.
            elastic += self.zone.frozen_elastic_j;
        }
        // Forces on the kinematic boundaries (reaction of the spheres), in list order.
        let mut probe_f = V3::zeros();
        let mut probe_t = V3::zeros();
        let mut wall_f = vec![V3::zeros(); state.walls.len()];
        if self.lists {
            for (f, z) in wall_f.iter_mut().zip(&self.zone.frozen_wall_force_n) {
                *f += z;
            }
        }
        let b = &state.boundary_contacts;
        let img = Imager::from(state.periodic.as_ref());
        let tip = state
            .probe
            .as_ref()
            .map(|p| p.tip_position_m)
            .unwrap_or_default();
        let nb = self.bnd_bounds.len() - 1;
        for k in (0..nb).flat_map(|ch| chunk_items(bnd_work, &self.bnd_bounds, ch, CONTACT_CHUNK)) {
            let o = &b.output[k];
            if o.force_n == [0.0; 3] {
                continue;
            }
            let f = -v3(o.force_n);
            match BoundaryBody::from_code(b.body2[k]) {
                BoundaryBody::Probe => {
                    let s = b.body1[k] as usize;
                    let r = state.spheres.radius_m[s];
                    let cpt = img.near(&state.spheres.position_m[s], &tip)
                        - (r - 0.5 * o.overlap_m) * v3(b.state[k].normal);
                    probe_f += f;
                    probe_t += (cpt - tip).cross(&f);
                }
                BoundaryBody::Wall(w) => {
                    if let Some(x) = wall_f.get_mut(w as usize) {
                        *x += f;
                    }
                }
            }
        }
        // Note: sphere positions are already at t + dt here; the probe torque arm uses them
        // (difference O(dt·v)); forces are exact.
        let mut probe_work = 0.0;
        if let Some(p) = state.probe.as_mut() {
            probe_work = -probe_f.dot(&p.velocity_m_s) * dt;
            p.force_n = probe_f.into();
            p.torque_n_m = probe_t.into();
            p.tip_position_m += p.velocity_m_s * dt;
        }
        let mut wall_work = 0.0;
        for (w, f) in state.walls.iter_mut().zip(&wall_f) {
            wall_work -= f.dot(&w.velocity_m_s) * dt;
            w.force_n = (*f).into();
            w.point_m += w.velocity_m_s * dt;
        }
        let en = &mut state.energy;
        en.elastic_j = elastic;
        en.kinetic_j = stats.kinetic_j;
        en.damping_dissipated_j += stats.damping_j;
        en.gravity_work_j += stats.gravity_j;
        en.kinematic_work_j += stats.kinematic_j;
        en.probe_work_j += probe_work;
        en.wall_work_j += wall_work;
        if state.step_count == 0 {
            en.initial_residual_j = en.residual_j();
        }
        if state.probe_log_interval_steps > 0
            && state
                .step_count
                .is_multiple_of(state.probe_log_interval_steps)
        {
            if let Some(p) = &state.probe {
                state.probe_log.push(ProbeSample {
                    time_s: state.time_s,
                    tip_z_m: p.tip_position_m.z - p.velocity_m_s.z * dt,
                    force_n: p.force_n,
                });
            }
        }
        state.time_s += dt;
        state.step_count += 1;
        // Watchdog.
        let every = self.params.watchdog_interval_steps;
        if stats.non_finite {
            return Err(self.blow_up(state, "non-finite position or velocity".into()));
        }
        if every > 0 && state.step_count.is_multiple_of(every) {
            let vmax = stats.max_speed2.sqrt();
            if vmax > self.max_speed_m_s {
                return Err(self.blow_up(
                    state,
                    format!(
                        "a clump moves at {vmax:.3e} m/s, above the watchdog limit {:.3e} m/s",
                        self.max_speed_m_s
                    ),
                ));
            }
            let en = &state.energy;
            let growth = en.residual_j() - en.initial_residual_j;
            // Energy that legitimately entered: initial mechanical energy and work inputs. A
            // stable run keeps the residual within O(dt²) of its start; a blow-up creates energy
            // from nothing, exponentially.
            let legit = en.initial_residual_j.abs()
                + en.gravity_work_j.abs()
                + en.probe_work_j.abs()
                + en.wall_work_j.abs()
                + en.kinematic_work_j.abs();
            // Absolute floor: round-off when almost no energy has entered yet (a sample at rest,
            // no gravity, probe not in contact) must not count as a blow-up. 1e-9 of the kinetic
            // energy of all clumps moving at the watchdog speed is far below any real blow-up.
            let dynamic_mass_kg: f64 = (0..state.clumps.len())
                .filter(|&c| !state.clumps.kinematic[c])
                .map(|c| state.clumps.mass_kg[c])
                .sum();
            let floor_j = 1e-9 * 0.5 * dynamic_mass_kg * self.max_speed_m_s * self.max_speed_m_s;
            if growth > floor_j && growth > ENERGY_GROWTH_FACTOR * legit {
                return Err(self.blow_up(
                    state,
                    format!(
                        "mechanical energy grew by {growth:.3e} J without work input (initial energy + work in: {legit:.3e} J)"
                    ),
                ));
            }
        }
        Ok(())
    }

    pub(super) fn blow_up(&self, state: &State, symptom: String) -> DemError {
        let est = self.critical_time_step(state);
        let dt = state.time_step_s;
        let mut max_rel_overlap: f64 = 0.0;
        for k in 0..state.contacts.len() {
            if state.contacts.state[k].flags & FLAG_ACTIVE != 0 {
                let (i, j) = (
                    state.contacts.body1[k] as usize,
                    state.contacts.body2[k] as usize,
                );
                let r = state.spheres.radius_m[i].min(state.spheres.radius_m[j]);
                let o = state.contacts.output[k].overlap_m
                    - state.contacts.state[k].reference_overlap_m;
                max_rel_overlap = max_rel_overlap.max(o / r);
            }
        }
        let diagnosis = if dt > est.critical_s || dt.is_nan() {
            format!(
                "the time step {dt:e} s is above the critical step {:e} s; {}",
                est.critical_s,
                self.timestep_diagnosis(state, &est)
            )
        } else if max_rel_overlap > 0.1 {
            format!(
                "elastic overlaps reach {:.0} % of a sphere radius: the packing starts (or became) heavily overlapping or the load is far too high for young_modulus_pa; relax the initial packing, bond overlapping pairs (bonds start force-free) or raise young_modulus_pa",
                100.0 * max_rel_overlap
            )
        } else {
            "energy is injected faster than it is dissipated: a kinematic body (probe, wall, kinematic clump) moves too fast, or damping is 0 with an unstable configuration; lower the prescribed speeds or time_step_safety".to_string()
        };
        DemError::BlowUp {
            step: state.step_count,
            time_s: state.time_s,
            symptom,
            diagnosis,
        }
    }
}
