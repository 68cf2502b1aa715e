//! Critical time step: the leap-frog stability limit from clump masses and contact stiffnesses.

use super::*;

impl<L: ContactLaw> Solver<L> {
    /// Critical time step from the clump masses and the stiffnesses of all current Verlet
    /// candidates (sphere pairs, walls, probe), and the P-wave bound for comparison.
    pub fn critical_time_step(&self, state: &State) -> TimeStepEstimate {
        let p = &self.params;
        let e = p.young_modulus_pa;
        let sp = &state.spheres;
        let cl = &state.clumps;
        let nc = cl.len();
        let img = Imager::from(state.periodic.as_ref());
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
            let d = img.delta(sp.position_m[j] - sp.position_m[i]);
            let dist = d.norm();
            if dist <= 0.0 {
                continue;
            }
            let n = d / dist;
            let (ri, rj) = (sp.radius_m[i], sp.radius_m[j]);
            let kn = 2.0 * e * ri * rj / (ri + rj);
            let ks = p.stiffness_ratio * kn;
            // Lever arms to each sphere's own surface point (a stretched bond keeps them short).
            add(i, &n, kn, ks, &(sp.position_m[i] + ri * n));
            add(j, &n, kn, ks, &(sp.position_m[j] - rj * n));
            if p.moment_law && state.contacts.state[k].flags & FLAG_BONDED != 0 {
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
            let n = match BoundaryBody::from_code(state.boundary_contacts.body2[k]) {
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
        if state.probe.is_some() {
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
        TimeStepEstimate {
            critical_s: best,
            p_wave_s: pw,
            limiting_clump: who,
            limited_by_rotation: by_rotation,
        }
    }
}
