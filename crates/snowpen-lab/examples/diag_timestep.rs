//! What sets the critical time step of a saved DEM state: the limiting clump and the stiffness
//! its Verlet candidates add (sphere pairs by kind, walls, probe, the virtual probe contact),
//! and the earlier every-candidate estimate for comparison.
//!
//! `cargo run --release -p snowpen-lab --example diag_timestep -- STATE.json`

use snowpen_dem::{DemParams, Solver, State, FLAG_BONDED};

fn main() {
    let path = std::env::args()
        .nth(1)
        .expect("usage: diag_timestep STATE.json");
    let mut state = State::load_checkpoint(std::path::Path::new(&path)).expect("read the state");
    let params = DemParams::default().check().expect("defaults");
    let mut solver = Solver::new(&params);
    state.time_step_s = 0.0;
    let est = solver.prepare(&mut state).expect("prepare");
    let e = params.get().young_modulus_pa;
    let every = solver.critical_time_step_every_candidate(&state);
    println!(
        "E = {e:e} Pa, skin {:e} m: critical step {:e} s (pairs within {:e} m, boundary within {:e} m, clump {:?}); every candidate counted: {:e} s (clump {:?}); ratio {:.3}",
        state.verlet.skin_m,
        est.critical_s,
        est.pair_gap_m,
        est.boundary_gap_m,
        est.limiting_clump,
        every.critical_s,
        every.limiting_clump,
        est.critical_s / every.critical_s
    );
    let Some(c) = est.limiting_clump.map(|c| c as usize) else {
        println!("no limiting clump; critical {:e} s", est.critical_s);
        return;
    };
    let cl = &state.clumps;
    let sp = &state.spheres;
    let (a, b) = (cl.first_sphere[c] as usize, cl.first_sphere[c + 1] as usize);
    println!(
        "critical {:e} s ({}), clump {c}: mass {:e} kg, {} spheres, inertia {:?}",
        est.critical_s,
        if est.limited_by_rotation {
            "rotation"
        } else {
            "translation"
        },
        cl.mass_kg[c],
        b - a,
        cl.principal_inertia_kg_m2[c]
    );
    let (mut bonded, mut touching, mut candidate) = ((0, 0.0), (0, 0.0), (0, 0.0));
    for k in 0..state.contacts.len() {
        let (i, j) = (
            state.contacts.body1[k] as usize,
            state.contacts.body2[k] as usize,
        );
        if !(a..b).contains(&i) && !(a..b).contains(&j) {
            continue;
        }
        let (ri, rj) = (sp.radius_m[i], sp.radius_m[j]);
        let kn = 2.0 * e * ri * rj / (ri + rj);
        let gap = (sp.position_m[j] - sp.position_m[i]).norm() - ri - rj;
        let slot = if state.contacts.state[k].flags & FLAG_BONDED != 0 {
            &mut bonded
        } else if gap <= 0.0 {
            &mut touching
        } else {
            &mut candidate
        };
        slot.0 += 1;
        slot.1 += kn;
    }
    let mut boundary = (0, 0.0);
    for k in 0..state.boundary_contacts.len() {
        let s = state.boundary_contacts.body1[k] as usize;
        if (a..b).contains(&s) {
            boundary.0 += 1;
            boundary.1 += e * sp.radius_m[s];
        }
    }
    let virtual_probe: f64 = sp.radius_m[a..b].iter().map(|r| e * r).sum();
    let mass = cl.mass_kg[c];
    let dt = |k: f64| std::f64::consts::SQRT_2 * (mass / k).sqrt();
    println!(
        "  sphere pairs bonded:   {:4}  Σkn {:e} N/m",
        bonded.0, bonded.1
    );
    println!(
        "  sphere pairs touching: {:4}  Σkn {:e} N/m",
        touching.0, touching.1
    );
    println!(
        "  sphere pairs in skin:  {:4}  Σkn {:e} N/m",
        candidate.0, candidate.1
    );
    println!(
        "  walls and probe:       {:4}  Σkn {:e} N/m",
        boundary.0, boundary.1
    );
    println!("  virtual probe:               Σkn {virtual_probe:e} N/m");
    let all = bonded.1 + touching.1 + candidate.1 + boundary.1 + virtual_probe;
    println!(
        "  √2·√(m/Σkn): all {:e} s; without the skin candidates {:e} s; without the virtual probe {:e} s",
        dt(all),
        dt(all - candidate.1),
        dt(all - virtual_probe)
    );
}
