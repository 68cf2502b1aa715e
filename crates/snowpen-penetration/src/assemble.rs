//! Assembly of a DEM [`State`] from a [`Packing`]: clumps, σ·A/N bonds, walls and the probe.

use crate::push::spheres_of;
use crate::surface::surface_under_probe_z_m;
use crate::{SceneError, ValidSceneParams};
use snowpen_core::Packing;
use snowpen_dem::{BondSpec, ClumpSpec, PeriodicCell, Probe, State, Wall};
use std::collections::BTreeMap;

/// A scene ready to run, with the bookkeeping the outputs need.
#[derive(Debug, Clone, PartialEq)]
pub struct Scene {
    /// The DEM state (clumps, spheres, walls, bonds, probe above the surface).
    pub state: State,
    /// Packing clump id of each DEM clump (per stacked copy the same ids repeat).
    pub clump_ids: Vec<u32>,
    /// Stack copy index of each DEM clump.
    pub clump_copy: Vec<u32>,
    /// The bonded sphere pairs (DEM sphere indices, smaller first), in creation order.
    pub bond_pairs: Vec<(u32, u32)>,
    /// Lateral position of the probe axis `[x, y]` [m].
    pub axis_xy_m: [f64; 2],
    /// Height of the sample top (highest sphere top) [m].
    pub top_z_m: f64,
    /// Height of the snow surface under the probe (the tip's height at its first touch of the
    /// sample, [`crate::surface`]) [m]: depth 0 of the push.
    pub surface_z_m: f64,
    /// Height of the sample bottom (lowest sphere bottom, the bottom wall) [m].
    pub bottom_z_m: f64,
    /// Lateral extents `[x_min, x_max, y_min, y_max]` of the spheres [m].
    pub lateral_extent_m: [f64; 4],
    /// Lateral periodic cell (with `lateral_periodic`; origin at `[x_min, y_min]`).
    pub periodic: Option<PeriodicCell>,
    /// Probe base radius used [m].
    pub probe_radius_m: f64,
    /// Gap between the tip and the surface under the probe at the start of the push [m].
    pub start_gap_m: f64,
    /// Push depth below the surface under the probe [m].
    pub target_depth_m: f64,
    /// Mean sphere radius [m].
    pub mean_sphere_radius_m: f64,
}

fn bad(message: String) -> SceneError {
    SceneError::Packing(message)
}

/// Builds the scene (see the module docs of [`super`] for the rules).
pub fn assemble(packing: &Packing, params: &ValidSceneParams) -> Result<Scene, SceneError> {
    let p = params.get();
    if packing.spheres.is_empty() || packing.clumps.is_empty() {
        return Err(bad(format!(
            "packing has {} spheres and {} clumps; need at least one of each",
            packing.spheres.len(),
            packing.clumps.len()
        )));
    }
    // Group spheres by clump id (packing order kept inside a clump).
    let mut clump_index: BTreeMap<u32, usize> = BTreeMap::new();
    for (k, c) in packing.clumps.iter().enumerate() {
        if clump_index.insert(c.id, k).is_some() {
            return Err(bad(format!("clump id {} appears twice", c.id)));
        }
    }
    let mut members: Vec<Vec<usize>> = vec![Vec::new(); packing.clumps.len()];
    for (i, s) in packing.spheres.iter().enumerate() {
        let k = *clump_index.get(&s.clump).ok_or_else(|| {
            bad(format!(
                "sphere {i} belongs to clump {} which is not in the clump table",
                s.clump
            ))
        })?;
        if !(s.radius_m.is_finite() && s.radius_m > 0.0 && s.center_m.iter().all(|x| x.is_finite()))
        {
            return Err(bad(format!(
                "sphere {i}: centre {:?}, radius {} m: need finite values and r > 0",
                s.center_m, s.radius_m
            )));
        }
        members[k].push(i);
    }
    if let Some(k) = members.iter().position(|m| m.is_empty()) {
        return Err(bad(format!("clump {} has no sphere", packing.clumps[k].id)));
    }
    // Extents of one copy.
    let (mut lo, mut hi) = ([f64::INFINITY; 3], [f64::NEG_INFINITY; 3]);
    for s in &packing.spheres {
        for a in 0..3 {
            lo[a] = lo[a].min(s.center_m[a] - s.radius_m);
            hi[a] = hi[a].max(s.center_m[a] + s.radius_m);
        }
    }
    let height = hi[2] - lo[2];
    let copies = p.stack_copies as usize;
    let mean_r =
        packing.spheres.iter().map(|s| s.radius_m).sum::<f64>() / packing.spheres.len() as f64;

    let mut state = State::new();
    // The periodic cell must exist before the bonds (their reference geometry uses it).
    let periodic = if p.lateral_periodic {
        let extent = [hi[0] - lo[0], hi[1] - lo[1]];
        let length = p.periodic_cell_m.unwrap_or(extent);
        for a in 0..2 {
            // A relative hair of tolerance for the extent's own rounding.
            if length[a] < extent[a] * (1.0 - 1e-12) {
                return Err(SceneError::Param {
                    field: "periodic_cell_m",
                    message: format!(
                        "period {:e} m along {} is shorter than the sphere lateral extent {:e} m: spheres would overlap their periodic images",
                        length[a],
                        ["x", "y"][a],
                        extent[a]
                    ),
                });
            }
        }
        let cell = PeriodicCell::new(length, [lo[0], lo[1]])?;
        state.set_periodic_cell(cell)?;
        Some(cell)
    } else {
        None
    };
    let mut clump_ids = Vec::new();
    let mut clump_copy = Vec::new();
    // DEM sphere index of (copy, packing sphere index).
    let mut dem_sphere = vec![vec![u32::MAX; packing.spheres.len()]; copies];
    let mut next_sphere = 0u32;
    for (copy, map) in dem_sphere.iter_mut().enumerate() {
        let dz = copy as f64 * height;
        for (k, c) in packing.clumps.iter().enumerate() {
            let spheres: Vec<([f64; 3], f64)> = members[k]
                .iter()
                .map(|&i| {
                    let s = &packing.spheres[i];
                    (
                        [s.center_m[0], s.center_m[1], s.center_m[2] + dz],
                        s.radius_m,
                    )
                })
                .collect();
            let com = [
                c.center_of_mass_m[0],
                c.center_of_mass_m[1],
                c.center_of_mass_m[2] + dz,
            ];
            // Anchored clumps (frozen to the snow beyond a cut face) are kinematic, at rest.
            let (ab, as_) = (p.anchor_bottom_layer_m, p.anchor_side_layer_m);
            let anchored = spheres.iter().any(|&(x, r)| {
                (ab > 0.0 && copy == 0 && x[2] - r < lo[2] + ab)
                    || (as_ > 0.0
                        && (x[0] - r < lo[0] + as_
                            || x[0] + r > hi[0] - as_
                            || x[1] - r < lo[1] + as_
                            || x[1] + r > hi[1] - as_))
            });
            let mut spec = ClumpSpec::new(c.mass_kg, com, c.principal_moments_kg_m2, spheres)
                .with_principal_axes(c.principal_axes);
            if anchored {
                spec = spec.kinematic();
            }
            state
                .add_clump(&spec)
                .map_err(|e| bad(format!("clump id {}: {e}", c.id)))?;
            for &i in &members[k] {
                map[i] = next_sphere;
                next_sphere += 1;
            }
            clump_ids.push(c.id);
            clump_copy.push(copy as u32);
        }
    }
    // Bonds: σ·A/N per sphere pair, within each copy.
    let mut specs = Vec::new();
    let mut bond_pairs = Vec::new();
    for b in &packing.bonds {
        if b.sphere_pairs.is_empty() {
            continue;
        }
        if !(b.area_m2.is_finite() && b.area_m2 >= 0.0) {
            return Err(bad(format!(
                "bond ({}, {}): area {} m² must be finite and ≥ 0",
                b.a, b.b, b.area_m2
            )));
        }
        let n = b.sphere_pairs.len() as f64;
        let normal = p.cohesion_pa * b.area_m2 / n;
        let shear = p.shear_cohesion_ratio * normal;
        for map in &dem_sphere {
            for &(i, j) in &b.sphere_pairs {
                let (Some(&di), Some(&dj)) = (map.get(i as usize), map.get(j as usize)) else {
                    return Err(bad(format!(
                        "bond ({}, {}): sphere pair ({i}, {j}) out of range ({} spheres)",
                        b.a,
                        b.b,
                        packing.spheres.len()
                    )));
                };
                specs.push(BondSpec {
                    sphere_a: di,
                    sphere_b: dj,
                    normal_strength_n: normal,
                    shear_strength_n: shear,
                });
                bond_pairs.push((di.min(dj), di.max(dj)));
            }
        }
    }
    state
        .add_bonds(&specs)
        .map_err(|e| bad(format!("bonds: {e}")))?;

    let top = lo[2] + copies as f64 * height;
    let bottom = lo[2];
    state.add_wall(Wall::fixed([0.0, 0.0, bottom], [0.0, 0.0, 1.0]))?;
    if p.side_walls && !p.lateral_periodic {
        state.add_wall(Wall::fixed([lo[0], 0.0, 0.0], [1.0, 0.0, 0.0]))?;
        state.add_wall(Wall::fixed([hi[0], 0.0, 0.0], [-1.0, 0.0, 0.0]))?;
        state.add_wall(Wall::fixed([0.0, lo[1], 0.0], [0.0, 1.0, 0.0]))?;
        state.add_wall(Wall::fixed([0.0, hi[1], 0.0], [0.0, -1.0, 0.0]))?;
    }
    let axis = [0.5 * (lo[0] + hi[0]), 0.5 * (lo[1] + hi[1])];
    let half_width = 0.5 * (hi[0] - lo[0]).min(hi[1] - lo[1]);
    let probe_radius = p.probe_radius_m.unwrap_or((0.25 * half_width).min(2.5e-3));
    let apex_radius = p.probe_apex_radius_m.unwrap_or(1e-3 * mean_r);
    let gap = p.start_gap_m.unwrap_or(0.05 * mean_r);
    let total_height = top - bottom;
    let target = p.target_depth_m.unwrap_or(0.5 * total_height);
    let apex = p.probe_apex_angle_deg.to_radians();
    let cone_h = probe_radius / (0.5 * apex).tan();
    let shaft = (total_height + gap + target - cone_h).max(0.0) + 2.0 * mean_r;
    let mut probe = Probe::smp_like(
        [axis[0], axis[1], top + gap],
        [0.0, 0.0, -p.probe_speed_m_per_s],
        probe_radius,
        shaft,
        apex_radius,
    );
    probe.apex_angle_rad = apex;
    let surface = surface_under_probe_z_m(&probe, &spheres_of(&state), periodic.as_ref())
        .ok_or_else(|| {
            bad(format!(
                "no sphere lies within the probe's footprint (radius {probe_radius:e} m around x = {:e} m, y = {:e} m): the probe would never touch the sample",
                axis[0], axis[1]
            ))
        })?;
    probe.tip_position_m[2] = surface + gap;
    state.set_probe(probe)?;
    // The scene records the probe force itself every step (streamed to disk).
    state.probe_log_interval_steps = 0;
    Ok(Scene {
        state,
        clump_ids,
        clump_copy,
        bond_pairs,
        axis_xy_m: axis,
        top_z_m: top,
        surface_z_m: surface,
        bottom_z_m: bottom,
        lateral_extent_m: [lo[0], hi[0], lo[1], hi[1]],
        periodic,
        probe_radius_m: probe_radius,
        start_gap_m: gap,
        target_depth_m: target,
        mean_sphere_radius_m: mean_r,
    })
}
