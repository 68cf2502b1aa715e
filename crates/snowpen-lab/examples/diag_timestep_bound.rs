//! How tight the critical-step bound of a saved DEM state is: the solver's bound, the bound of
//! sessions 8–9 (the diagonal of each clump's stiffness, two-body factor √2), and the whole
//! system's limit 2/√λmax, λmax of M⁻¹ᐟ²KM⁻¹ᐟ² from a power iteration over every free clump's
//! six degrees of freedom (bonded and touching sphere pairs, touching walls and probe). The
//! power iteration approaches λmax from below, so its step is an upper bound on the true limit.
//!
//! `cargo run --release -p snowpen-lab --example diag_timestep_bound -- STATE.json [ITERATIONS]`

use nalgebra::{Matrix3, Vector3};
use snowpen_dem::{BoundaryBody, DemParams, Solver, State, FLAG_ACTIVE, FLAG_BONDED};

type V3 = Vector3<f64>;

/// A spring between the contact points of two clumps (`b` None: a wall or the probe), world axes.
struct Spring {
    a: (usize, V3),
    b: Option<(usize, V3)>,
    k: Matrix3<f64>,
}

fn main() {
    let mut args = std::env::args().skip(1);
    let path = args
        .next()
        .expect("usage: diag_timestep_bound STATE.json [ITERATIONS]");
    let iterations: usize = args.next().map_or(3000, |s| s.parse().expect("ITERATIONS"));
    let mut state = State::load_checkpoint(std::path::Path::new(&path)).expect("read the state");
    let params = DemParams::default().check().expect("defaults");
    let mut solver = Solver::new(&params);
    state.time_step_s = 0.0;
    let est = solver.prepare(&mut state).expect("prepare");
    let e = params.get().young_modulus_pa;
    let ratio = params.get().stiffness_ratio;
    let (sp, cl) = (&state.spheres, &state.clumps);
    let nc = cl.len();
    let stiffness = |kn: f64, n: &V3| {
        let ks = ratio * kn;
        Matrix3::identity() * ks + n * n.transpose() * (kn - ks)
    };
    let free = |c: usize| !cl.kinematic[c];
    let mut springs = Vec::new();
    for k in 0..state.contacts.len() {
        if state.contacts.state[k].flags & (FLAG_BONDED | FLAG_ACTIVE) == 0 {
            continue;
        }
        let (i, j) = (
            state.contacts.body1[k] as usize,
            state.contacts.body2[k] as usize,
        );
        let (ci, cj) = (sp.clump[i] as usize, sp.clump[j] as usize);
        if ci == cj || !(free(ci) || free(cj)) {
            continue;
        }
        let (ri, rj) = (sp.radius_m[i], sp.radius_m[j]);
        let n = (sp.position_m[j] - sp.position_m[i]).normalize();
        let pa = (ci, sp.position_m[i] + ri * n - cl.position_m[ci]);
        let pb = (cj, sp.position_m[j] - rj * n - cl.position_m[cj]);
        let k3 = stiffness(2.0 * e * ri * rj / (ri + rj), &n);
        let (a, b) = match (free(ci), free(cj)) {
            (true, true) => (pa, Some(pb)),
            (true, false) => (pa, None),
            _ => (pb, None),
        };
        springs.push(Spring { a, b, k: k3 });
    }
    for k in 0..state.boundary_contacts.len() {
        if state.boundary_contacts.state[k].flags & (FLAG_BONDED | FLAG_ACTIVE) == 0 {
            continue;
        }
        let s = state.boundary_contacts.body1[k] as usize;
        let c = sp.clump[s] as usize;
        if !free(c) {
            continue;
        }
        let n = match BoundaryBody::from_code(state.boundary_contacts.body2[k]) {
            BoundaryBody::Wall(w) => state.walls[w as usize].normal,
            BoundaryBody::Probe => match &state.probe {
                Some(pr) => pr.surface_point(&sp.position_m[s]).normal,
                None => continue,
            },
        };
        let r = sp.radius_m[s];
        springs.push(Spring {
            a: (c, sp.position_m[s] - r * n - cl.position_m[c]),
            b: None,
            k: stiffness(e * r, &n),
        });
    }
    // Degrees of freedom: translation (world) and rotation (principal axes), mass-scaled.
    let inv_sqrt: Vec<[f64; 6]> = (0..nc)
        .map(|c| {
            let m = cl.mass_kg[c];
            let i = cl.principal_inertia_kg_m2[c];
            [m, m, m, i.x, i.y, i.z].map(|x| 1.0 / x.sqrt())
        })
        .collect();
    let point_motion = |v: &[f64], c: usize, arm: &V3| {
        let s = &inv_sqrt[c];
        let u = V3::new(v[6 * c] * s[0], v[6 * c + 1] * s[1], v[6 * c + 2] * s[2]);
        let th = V3::new(
            v[6 * c + 3] * s[3],
            v[6 * c + 4] * s[4],
            v[6 * c + 5] * s[5],
        );
        u + cl.orientation[c].transform_vector(&th).cross(arm)
    };
    let push = |y: &mut [f64], c: usize, arm: &V3, f: &V3| {
        let s = &inv_sqrt[c];
        let tq = cl.orientation[c].inverse_transform_vector(&arm.cross(f));
        for q in 0..3 {
            y[6 * c + q] += f[q] * s[q];
            y[6 * c + 3 + q] += tq[q] * s[3 + q];
        }
    };
    let apply = |v: &[f64]| {
        let mut y = vec![0.0; v.len()];
        for sp in &springs {
            let mut d = point_motion(v, sp.a.0, &sp.a.1);
            if let Some((c, arm)) = &sp.b {
                d -= point_motion(v, *c, arm);
            }
            let f = sp.k * d;
            push(&mut y, sp.a.0, &sp.a.1, &f);
            if let Some((c, arm)) = &sp.b {
                push(&mut y, *c, arm, &(-f));
            }
        }
        y
    };
    let mut v: Vec<f64> = (0..6 * nc)
        .map(|k| 1.0 + ((k * 7919) % 13) as f64 * 0.1)
        .collect();
    let mut lambda = 0.0;
    for _ in 0..iterations {
        let y = apply(&v);
        let num: f64 = y.iter().zip(&v).map(|(a, b)| a * b).sum();
        let den: f64 = v.iter().map(|a| a * a).sum();
        lambda = num / den;
        let norm = y.iter().map(|a| a * a).sum::<f64>().sqrt();
        v = y.iter().map(|a| a / norm).collect();
    }
    let whole = 2.0 / lambda.sqrt();
    println!(
        "{nc} clumps, {} springs; bound {:e} s (clump {:?}, {}); whole system after {iterations} power iterations: limit ≤ {whole:e} s; bound / limit ≥ {:.4}",
        springs.len(),
        est.critical_s,
        est.limiting_clump,
        if est.limited_by_rotation {
            "rotation"
        } else {
            "translation"
        },
        est.critical_s / whole
    );
}
