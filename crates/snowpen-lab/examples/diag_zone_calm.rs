//! Why clumps of a packing do or do not fall asleep in the DEM's active zone: runs the dem
//! stage's push on a packing directory for N steps and, every `--every` steps, counts the
//! dynamic clumps asleep and, of the awake ones, those failing each part of the calm test
//! (near the probe, speed, net force, torque), with the mass-scaled clumps apart.
//! `diag_zone_calm PACKING_DIR [--steps 2000] [--every 100] [--edge-vox 500] [--ms 2]
//! [--force-n 1e-6 | --displacement-m 1e-9] [--speed-m-s V] [--young-pa E]`
//! (the run-2 study settings of `snowpen_lab::study_run2`).
use anyhow::{anyhow, Result};
use snowpen_lab::study_run2::{chain_config, dem_params, Layout, PackingChoice, Remedies, Sample};
use snowpen_penetration::{assemble, forcelog::ForceRecord, Pause, Push, PushObserver, SceneError};

struct Obs {
    every: u64,
    /// Stop after this many steps.
    steps: u64,
    n: u64,
    force_n: Option<f64>,
    disp_m: Option<f64>,
    speed_m_s: f64,
    radius_m: f64,
    g: [f64; 3],
}

impl PushObserver for Obs {
    fn pause(&mut self, steps_this_call: u64) -> Pause {
        if steps_this_call >= self.steps {
            Pause::Stop
        } else {
            Pause::No
        }
    }
    fn pushed(&mut self, push: &Push, _r: &ForceRecord) -> Result<(), SceneError> {
        self.n += 1;
        if !self.n.is_multiple_of(self.every) && self.n != 1 {
            return Ok(());
        }
        let st = &push.state;
        let cl = &st.clumps;
        let tip = st.probe.as_ref().map(|p| p.tip_position_m);
        let g = nalgebra::Vector3::from(self.g);
        let (mut asleep, mut dynamic) = (0, 0);
        let mut fail = [[0usize; 4]; 2];
        let mut awake = [0usize; 2];
        let mut vmax: f64 = 0.0;
        for c in 0..cl.len() {
            if cl.kinematic[c] {
                continue;
            }
            dynamic += 1;
            if st.sleep.asleep.get(c).copied().unwrap_or(false) {
                asleep += 1;
                continue;
            }
            let s = cl.mass_scale.get(c).copied().unwrap_or(1.0);
            let k = usize::from(s > 1.0);
            awake[k] += 1;
            let (a, b) = (cl.first_sphere[c] as usize, cl.first_sphere[c + 1] as usize);
            let ext = (a..b)
                .map(|i| st.spheres.offset_body_m[i].norm() + st.spheres.radius_m[i])
                .fold(0.0, f64::max);
            let m = cl.mass_kg[c];
            let near = tip.is_some_and(|t| {
                snowpen_dem::solver::probe_distance(&cl.position_m[c], &t) - ext <= self.radius_m
            });
            let speed = cl.velocity_m_s[c].norm() + cl.angular_velocity_rad_s[c].norm() * ext;
            vmax = vmax.max(speed);
            let f_net = cl.force_n[c] + m * g / s;
            let thr = self.force_n.unwrap_or(0.1 * m * g.norm() / s);
            if near {
                fail[k][0] += 1;
            }
            if speed >= self.speed_m_s {
                fail[k][1] += 1;
            }
            if self.disp_m.is_none() && f_net.norm() >= thr {
                fail[k][2] += 1;
            }
            if self.disp_m.is_none() && cl.torque_n_m[c].norm() >= thr * ext {
                fail[k][3] += 1;
            }
        }
        println!(
            "step {:6} t {:.3e} s: asleep {asleep}/{dynamic}, sleeps {} wakes {}; awake unscaled {} (near {} speed {} force {} torque {}), scaled {} (near {} speed {} force {} torque {}); fastest awake {:.2e} m/s",
            st.step_count, st.time_s, st.sleep.sleep_events, st.sleep.wake_events,
            awake[0], fail[0][0], fail[0][1], fail[0][2], fail[0][3],
            awake[1], fail[1][0], fail[1][1], fail[1][2], fail[1][3], vmax
        );
        Ok(())
    }
}

fn main() -> Result<()> {
    let mut args = std::env::args().skip(1);
    let dir = args
        .next()
        .ok_or_else(|| anyhow!("usage: diag_zone_calm PACKING_DIR [options]"))?;
    let (mut steps, mut every, mut edge, mut ms) = (2000u64, 100u64, 500usize, None);
    let (mut force_n, mut disp_m, mut speed, mut young) = (Some(1e-6), None, None, None);
    while let Some(a) = args.next() {
        let v = args.next().ok_or_else(|| anyhow!("{a} needs a value"))?;
        match a.as_str() {
            "--steps" => steps = v.parse()?,
            "--every" => every = v.parse()?,
            "--edge-vox" => edge = v.parse()?,
            "--ms" => ms = Some(v.parse::<f64>()?),
            "--force-n" => force_n = Some(v.parse()?),
            "--displacement-m" => {
                disp_m = Some(v.parse()?);
                force_n = None
            }
            "--speed-m-s" => speed = Some(v.parse::<f64>()?),
            "--young-pa" => young = Some(v.parse::<f64>()?),
            _ => return Err(anyhow!("unknown option {a}")),
        }
    }
    let sample = Sample {
        edge_vox: edge,
        layout: Layout::Tall,
        seed: 1,
    };
    let config = chain_config(&sample, PackingChoice::Study)?;
    let rem = Remedies {
        mass_scaling_step_factor: ms,
        active_zone: true,
        sleep_force_n: force_n,
        active_zone_radius_factor: None,
    };
    let mut p = dem_params(&config, &rem, Some(steps), 0)?;
    p.sleep_displacement_m = disp_m;
    p.sleep_speed_m_per_s = speed;
    if let Some(e) = young {
        p.young_modulus_pa = e;
    }
    let valid = p.check()?;
    let packing = snowpen_packing::io::read_packing(std::path::Path::new(&dir))?;
    let scene = assemble(&packing, &valid)?;
    let radius_m = valid
        .dem()
        .active_zone_radius_m
        .unwrap_or(valid.dem().active_zone_radius_factor * scene.probe_radius_m);
    let mut push = Push::new(scene, &valid)?;
    let speed_m_s = speed.unwrap_or(if disp_m.is_some() {
        f64::INFINITY
    } else {
        1e-3 * p.probe_speed_m_per_s
    });
    println!(
        "{} spheres, {} clumps ({} mass-scaled), dt {:e} s, zone radius {radius_m:e} m, sleep speed {speed_m_s:e} m/s, g·{}·dt = {:e} m/s",
        push.state.spheres.len(),
        push.state.clumps.len(),
        push.state.clumps.mass_scale.iter().filter(|&&s| s > 1.0).count(),
        push.state.time_step_s,
        valid.dem().sleep_steps,
        9.81 * valid.dem().sleep_steps as f64 * push.state.time_step_s,
    );
    let mut obs = Obs {
        every,
        steps,
        n: 0,
        force_n,
        disp_m,
        speed_m_s,
        radius_m,
        g: p.gravity_m_per_s2,
    };
    push.run(&mut obs)?;
    Ok(())
}
