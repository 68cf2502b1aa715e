//! Stepping benchmark on a saved DEM state (a checkpoint JSON, e.g. the one a `snowpen
//! penetrate` run keeps in `stages/dem/.partial-<key>/checkpoint/`): runs the same steps with 1
//! and 2 threads, prints ns per sphere-step and per contact-step, the share of time per phase,
//! and checks that both thread counts give the same bits.
//!
//! `cargo run --release -p snowpen-dem --example bench_dem_state -- STATE.json [STEPS] [REPEATS]
//! [PARAMS_JSON] [THREADS]` (THREADS: comma-separated thread counts, default `1,2`; with `1`
//! alone, `valgrind --tool=callgrind --toggle-collect='snowpen_dem::solver::Solver<L>::step'`
//! counts exactly the steps' instructions).
//!
//! The state holds no parameters: the solver uses `DemParams::default()` (the penetration
//! scene's defaults) with the state's own time step, overridden by the fields of PARAMS_JSON
//! (e.g. `'{"young_modulus_pa": 1e8}'` for a state saved from a run at that modulus).

use std::time::Instant;

use snowpen_dem::{DemParams, Solver, State};

/// Process CPU time (user, system) [s] from /proc/self/stat (10 ms ticks).
fn cpu_times_s() -> (f64, f64) {
    let stat = std::fs::read_to_string("/proc/self/stat").unwrap_or_default();
    let after = stat.rsplit(')').next().unwrap_or("");
    let f: Vec<&str> = after.split_whitespace().collect();
    let tick = |i: usize| f.get(i).and_then(|x| x.parse::<f64>().ok()).unwrap_or(0.0) / 100.0;
    (tick(11), tick(12))
}

/// FNV-1a over the state's JSON: equal digests mean equal bits.
fn digest(state: &State) -> u64 {
    let json = state.to_json().expect("serialise");
    json.bytes().fold(0xcbf2_9ce4_8422_2325u64, |h, b| {
        (h ^ b as u64).wrapping_mul(0x0100_0000_01b3)
    })
}

fn main() {
    let args: Vec<String> = std::env::args().collect();
    let Some(path) = args.get(1) else {
        eprintln!("usage: bench_dem_state STATE.json [STEPS] [REPEATS] [PARAMS_JSON] [THREADS]");
        std::process::exit(2);
    };
    let steps: u64 = args.get(2).and_then(|x| x.parse().ok()).unwrap_or(2000);
    let repeats: usize = args.get(3).and_then(|x| x.parse().ok()).unwrap_or(1);
    let thread_counts: Vec<usize> = match args.get(5) {
        Some(t) => t
            .split(',')
            .map(|x| match x.trim().parse::<usize>() {
                Ok(n) if n > 0 => n,
                _ => {
                    eprintln!("THREADS: `{t}` is not a comma-separated list of thread counts ≥ 1");
                    std::process::exit(2);
                }
            })
            .collect(),
        None => vec![1, 2],
    };
    let base = State::load_checkpoint(std::path::Path::new(path)).expect("read the state");
    let overrides: DemParams = match args.get(4) {
        Some(json) => {
            serde_json::from_str(json).expect("PARAMS_JSON: a JSON object of DemParams fields")
        }
        None => DemParams::default(),
    };
    let params = DemParams {
        time_step_s: Some(base.time_step_s),
        ..overrides
    }
    .check()
    .expect("params");
    println!(
        "state {path}: {} spheres, {} clumps, {} pair candidates ({} active), {} boundary candidates ({} active), dt {:e} s, step {}",
        base.spheres.len(),
        base.clumps.len(),
        base.contacts.len(),
        base.contacts.active_count(),
        base.boundary_contacts.len(),
        base.boundary_contacts.active_count(),
        base.time_step_s,
        base.step_count
    );
    println!(
        "kernels: {} (set {}=baseline for the baseline copy)",
        Solver::new(&params).kernel_isa().name(),
        snowpen_dem::solver::KERNELS_ENV
    );
    println!("| threads | steps | wall ns/sphere-step | CPU ns/sphere-step | ns/contact-step | user s | sys s | broad % | contacts % | bodies % | other % | pair rebuilds | digest |");
    println!("|---|---|---|---|---|---|---|---|---|---|---|---|---|");
    let mut digests = Vec::new();
    for _ in 0..repeats {
        for &threads in &thread_counts {
            let pool = rayon::ThreadPoolBuilder::new()
                .num_threads(threads)
                .build()
                .expect("pool");
            let (st, wall, user, sys, times) = pool.install(|| {
                let mut st = base.clone();
                let mut s = Solver::new(&params);
                s.set_profiling(true);
                let (u0, s0) = cpu_times_s();
                let t = Instant::now();
                s.run(&mut st, steps).expect("run");
                let wall = t.elapsed().as_secs_f64();
                let (u1, s1) = cpu_times_s();
                (st, wall, u1 - u0, s1 - s0, s.phase_times())
            });
            let ns = st.spheres.len() as f64 * steps as f64;
            let active = (st.contacts.active_count() + st.boundary_contacts.active_count()).max(1);
            let tot = times.total_s();
            let pc = |x: f64| 100.0 * x / tot.max(1e-300);
            let d = digest(&st);
            digests.push(d);
            println!(
                "| {threads} | {steps} | {:.1} | {:.1} | {:.1} | {user:.2} | {sys:.2} | {:.1} | {:.1} | {:.1} | {:.1} | {} | {d:016x} |",
                1e9 * wall / ns,
                1e9 * (user + sys) / ns,
                1e9 * wall / (active as f64 * steps as f64),
                pc(times.broad_phase_s),
                pc(times.contacts_s),
                pc(times.bodies_s),
                pc(times.other_s),
                st.verlet.pair_builds - base.verlet.pair_builds,
            );
        }
    }
    let same = digests.windows(2).all(|w| w[0] == w[1]);
    println!(
        "\nsame bits for every run: {}",
        if same { "yes" } else { "NO" }
    );
    if !same {
        std::process::exit(1);
    }
}
