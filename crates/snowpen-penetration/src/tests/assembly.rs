//! Assembly of a packing into the scene: walls, periodic cell, anchored layers, the probe's start at the snow surface.

use super::*;

#[test]
fn assembly_follows_the_packing() {
    let r = 1e-4;
    let p = lattice(r, 3);
    let params = SceneParams {
        stack_copies: 2,
        ..small_params()
    }
    .check()
    .unwrap();
    let s = assemble(&p, &params).unwrap();
    assert_eq!(s.state.clumps.len(), 54);
    assert_eq!(s.state.spheres.len(), 54);
    // 54 bonds per copy, none across copies; each with σ·A/N.
    assert_eq!(s.bond_pairs.len(), 108);
    assert_eq!(s.state.contacts.bonded_count(), 108);
    let k = s.state.contacts.find(0, 1).unwrap();
    assert_eq!(
        s.state.contacts.state[k].normal_strength_n,
        1e5 * 0.1 * r * r
    );
    // Bonds start force-free: reference overlap equals the current overlap (0 for touching).
    assert!(s.state.contacts.state[k].reference_overlap_m.abs() < 1e-18);
    assert!((s.top_z_m - 12.0 * r).abs() < 1e-15);
    assert_eq!(s.state.walls.len(), 5);
    assert_eq!(s.axis_xy_m, [3.0 * r, 3.0 * r]);
    let probe = s.state.probe.unwrap();
    // A sphere lies straight under the axis: the surface under the probe is the top.
    assert!((s.surface_z_m - s.top_z_m).abs() < 1e-15);
    assert_eq!(probe.tip_position_m[2], s.surface_z_m + 5e-6);
    // Bad inputs are refused with a reason.
    let mut bad = p.clone();
    bad.spheres[3].clump = 999;
    let e = assemble(&bad, &params).unwrap_err().to_string();
    assert!(e.contains("clump 999"), "{e}");
    let e = SceneParams {
        periodic_cell_m: Some([1e-3, 1e-3]),
        ..SceneParams::default()
    }
    .check()
    .unwrap_err()
    .to_string();
    assert!(
        e.contains("periodic_cell_m") && e.contains("lateral_periodic"),
        "{e}"
    );
    let e = SceneParams {
        probe_speed_m_per_s: 0.0,
        ..SceneParams::default()
    }
    .check()
    .unwrap_err()
    .to_string();
    assert!(e.contains("probe_speed_m_per_s"), "{e}");
}

#[test]
fn periodic_assembly_uses_the_sphere_extent_and_no_side_walls() {
    let r = 1e-4;
    let p = lattice(r, 3);
    let params = SceneParams {
        lateral_periodic: true,
        ..small_params()
    }
    .check()
    .unwrap();
    let s = assemble(&p, &params).unwrap();
    // Periods = sphere lateral extent 6 r, origin at the lower extent; bottom wall only.
    let cell = s.periodic.unwrap();
    assert_eq!(s.state.periodic, Some(cell));
    assert!(
        (cell.length_m[0] - 6.0 * r).abs() < 1e-18 && (cell.length_m[1] - 6.0 * r).abs() < 1e-18
    );
    assert_eq!(cell.origin_m, [0.0, 0.0]);
    assert_eq!(s.state.walls.len(), 1);
    assert_eq!(s.state.walls[0].normal, snowpen_dem::V3::new(0.0, 0.0, 1.0));
    // Bonds as in the packing (none across the seam), force-free.
    assert_eq!(s.state.contacts.bonded_count(), 54);
    // After the first broad phase the seam pairs are candidates: the faces x = 0 / x = 6r and
    // y = 0 / y = 6r touch through the seam, 9 pairs per direction, unbonded, at distance 2 r.
    let mut state = s.state.clone();
    let mut solver = Solver::new(params.dem());
    solver.prepare(&mut state).unwrap();
    let mut seam = 0;
    for k in 0..state.contacts.len() {
        let (i, j) = (
            state.contacts.body1[k] as usize,
            state.contacts.body2[k] as usize,
        );
        let d = state.spheres.position_m[j] - state.spheres.position_m[i];
        if d.x.abs() > 3.0 * r || d.y.abs() > 3.0 * r {
            seam += 1;
            assert_eq!(state.contacts.state[k].flags & snowpen_dem::FLAG_BONDED, 0);
            let img = cell.minimum_image(d);
            assert!((img.norm() - 2.0 * r).abs() < 1e-15, "{img}");
        }
    }
    assert_eq!(seam, 18);
    // An override of the periods, and one shorter than the extent refused.
    let wide = SceneParams {
        lateral_periodic: true,
        periodic_cell_m: Some([8.0 * r, 7.0 * r]),
        ..small_params()
    }
    .check()
    .unwrap();
    assert_eq!(
        assemble(&p, &wide).unwrap().periodic.unwrap().length_m,
        [8.0 * r, 7.0 * r]
    );
    let short = SceneParams {
        lateral_periodic: true,
        periodic_cell_m: Some([5.0 * r, 7.0 * r]),
        ..small_params()
    }
    .check()
    .unwrap();
    let e = assemble(&p, &short).unwrap_err().to_string();
    assert!(
        e.contains("periodic_cell_m") && e.contains("along x") && e.contains("extent"),
        "{e}"
    );
}

#[test]
fn near_axis_uses_the_minimum_image_and_keeps_displacements() {
    let r = 1e-4;
    let params = SceneParams {
        lateral_periodic: true,
        ..small_params()
    }
    .check()
    .unwrap();
    let scene = assemble(&lattice(r, 3), &params).unwrap();
    let l = 6.0 * r;
    // A grain that drifted one period and a bit beyond the axis along x (unwrapped position).
    let a = [
        scene.axis_xy_m[0] + 0.7 * l,
        scene.axis_xy_m[1] - 1.2 * l,
        5e-4,
    ];
    let b = [a[0] + 1e-6, a[1] - 2e-6, a[2] - 3e-6];
    let (ai, bi) = crate::run::near_axis(&scene, &[a], &[b]);
    let dx = ai[0][0] - scene.axis_xy_m[0];
    let dy = ai[0][1] - scene.axis_xy_m[1];
    assert!(
        (dx + 0.3 * l).abs() < 1e-15 && (dy + 0.2 * l).abs() < 1e-15,
        "{dx} {dy}"
    );
    for k in 0..3 {
        assert!(((bi[0][k] - ai[0][k]) - (b[k] - a[k])).abs() < 1e-18);
    }
    let d = crate::analysis::radial_displacements(&ai, &bi, scene.axis_xy_m);
    assert!((d[0].r_m - (0.09f64 + 0.04).sqrt() * l).abs() < 1e-15);
}

/// Anchored layers: exactly the clumps reaching into a layer are kinematic, they do not move
/// during a push, and the rest of the lattice does.
#[test]
fn anchored_layers_hold_exactly_the_boundary_clumps_fixed() {
    let r = 1e-4;
    let packing = lattice(r, 3);
    // Bottom layer 0.5 r: the 9 grains of the lowest row (sphere bottoms at z = 0).
    let bottom = SceneParams {
        anchor_bottom_layer_m: 0.5 * r,
        ..small_params()
    }
    .check()
    .unwrap();
    let scene = assemble(&packing, &bottom).unwrap();
    let kin = &scene.state.clumps.kinematic;
    assert_eq!(kin.iter().filter(|&&k| k).count(), 9);
    for (k, &is_kin) in kin.iter().enumerate() {
        let z = packing.clumps[k].center_of_mass_m[2];
        assert_eq!(is_kin, z < 2.0 * r, "clump {k} at z = {z}");
    }
    // Bottom and sides: everything except the central column above the bottom row.
    let both = SceneParams {
        anchor_bottom_layer_m: 0.5 * r,
        anchor_side_layer_m: 0.5 * r,
        ..small_params()
    }
    .check()
    .unwrap();
    let scene = assemble(&packing, &both).unwrap();
    assert_eq!(
        scene.state.clumps.kinematic.iter().filter(|&&k| k).count(),
        25
    );
    // Side anchoring makes no sense in a periodic sample.
    let err = SceneParams {
        lateral_periodic: true,
        anchor_side_layer_m: 0.5 * r,
        ..small_params()
    }
    .check()
    .unwrap_err()
    .to_string();
    assert!(err.contains("anchor_side_layer_m"), "{err}");
    // A push: anchored grains stay exactly in place, the grain under the probe moves.
    let dir = tempfile::tempdir().unwrap();
    run_penetration(&packing, &bottom, dir.path(), &NoProgress).unwrap();
    let text = std::fs::read_to_string(dir.path().join(files::DISPLACEMENT)).unwrap();
    let mut moved_free = 0;
    for (k, line) in text.lines().skip(1).enumerate() {
        let f: Vec<f64> = line.split(',').map(|v| v.parse().unwrap()).collect();
        let (radial, vertical) = (f[4], f[5]);
        if packing.clumps[k].center_of_mass_m[2] < 2.0 * r {
            assert_eq!((radial, vertical), (0.0, 0.0), "anchored clump {k} moved");
        } else if radial != 0.0 || vertical != 0.0 {
            moved_free += 1;
        }
    }
    assert!(moved_free > 0, "the push moved no free grain");
}

#[test]
fn the_push_starts_at_the_snow_under_the_probe_not_at_the_sample_top() {
    let r = 1e-4;
    let packing = lattice_with_a_corner_tower(r);
    let params = small_params().check().unwrap();
    let scene = assemble(&packing, &params).unwrap();
    // The tower (corner, 2√2 R from the axis) is outside the footprint (1.2 R + R).
    assert!((scene.top_z_m - 8.0 * r).abs() < 1e-15);
    // Under the axis: the middle top sphere, touched first by the (nearly sharp) apex at its
    // top; its neighbours 2R away would meet the cone face only with the tip at
    // 5R − (2R·cos30° − R)/sin30° ≈ 3.5R.
    assert!(
        (scene.surface_z_m - 6.0 * r).abs() < 1e-15,
        "{}",
        scene.surface_z_m
    );
    let tip = scene.state.probe.as_ref().unwrap().tip_position_m[2];
    assert_eq!(tip, scene.surface_z_m + 5e-6);

    let dir = tempfile::tempdir().unwrap();
    let summary = run_penetration(&packing, &params, dir.path(), &NoProgress).unwrap();
    assert_eq!(summary.sample_top_z_m, scene.top_z_m);
    assert_eq!(summary.surface_z_m, scene.surface_z_m);
    // The first force comes within one step's travel of depth 0, not 2R (the old rule's start
    // above the tower) later.
    let step_travel = 0.5 * summary.time_step_s;
    let first = summary
        .first_contact_depth_m
        .expect("the probe touched the sample");
    assert!(
        (0.0..=step_travel + 1e-15).contains(&first),
        "first contact at {first} m, one step moves the tip {step_travel} m"
    );
    // The push ends at the target depth below the surface, so the curve's distance 0 is the
    // snow surface at the probe.
    assert!(
        summary.reached_depth_m >= 1.0e-4 && summary.reached_depth_m < 1.0e-4 + step_travel + 1e-15
    );
    // The time step's limit names a clump of the packing with its mass.
    let limit = summary.time_step_limit.expect("a limiting clump");
    assert!(packing
        .clumps
        .iter()
        .any(|c| c.id == limit.clump_id && c.mass_kg == limit.mass_kg));
    assert!((limit.ice_equivalent_radius_m - r).abs() < 1e-12 * r);
    assert_eq!(limit.sphere_radius_range_m, [r, r]);
}

#[test]
fn a_probe_beside_the_sample_is_refused_with_the_footprint() {
    let r = 1e-4;
    let mut packing = lattice(r, 1);
    // Two grains far apart: the axis (the lateral centre) falls between them.
    packing.spheres[0].center_m = [r, r, r];
    let mut far = packing.spheres[0];
    far.center_m = [41.0 * r, r, r];
    far.clump = 2;
    packing.spheres.push(far);
    let mut c = packing.clumps[0].clone();
    c.id = 2;
    c.center_of_mass_m = [41.0 * r, r, r];
    packing.clumps.push(c);
    packing.bonds.clear();
    let params = SceneParams {
        probe_radius_m: Some(2.0 * r),
        ..small_params()
    }
    .check()
    .unwrap();
    let e = assemble(&packing, &params).unwrap_err().to_string();
    assert!(e.contains("footprint") && e.contains("never touch"), "{e}");
}
