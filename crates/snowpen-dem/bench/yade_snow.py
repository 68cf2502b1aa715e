# Yade run of a snow-like benchmark scene written by `cargo xtask bench dem-snow` (issue 14):
# the same spheres, clumps, bonds, walls, probe and time step as `snowpen penetrate` on the same
# CSVs. Benchmark only, never in CI.
#
# usage: yade -jTHREADS -n -x yade_snow.py --scene DIR --dt DT (--steps N | --target-depth-m D)
#        [--tolerance-m 1e-9] [--young-pa 1e8] [--start-gap-m G] [--force-csv PATH] [...]
#
# Physics, as snowpen's scene (crates/snowpen-penetration/src/assemble.rs) and yade_bed.py:
# - one clump per clump id of spheres.csv (one-sphere clumps are plain spheres); clump mass and
#   principal moments scaled to the voxelised values of clump_mass.csv (what snowpen computes on
#   import), Yade's own principal axes and centre of mass kept;
# - CohFrictMat + Law2_ScGeom6D_CohFrictPhys_CohesionMoment (moments off, fragile), kn from
#   young and the radii, ks/kn = poisson = 0.3;
# - bonds: every sphere pair (i in a, j in b) of a bond (a, b, A) with gap <= tolerance gets
#   normal and shear strength sigma*A/N and tau*A/N (N pairs of that bond), force-free at the
#   start (unp = initial penetration); other contacts frictional only;
# - friction: ice-ice 0.2, ice-wall 0.2, ice-probe 0.1 (Yade takes the smaller angle of the
#   two materials: walls and probe have their own);
# - Cundall damping 0.2 (NewtonIntegrator, gravity included), gravity 9.81 along -z;
# - walls at the lowest sphere bottom (z) and at the lateral sphere extents (x, y);
# - probe: 60 degree cone (facets, inscribed polygon of --segments sides) + cylindrical shaft,
#   base radius min(2.5 mm, 1/4 of the smaller lateral half-width), sharp apex r_apex below the
#   start tip (snowpen rounds the apex with r_apex = 1e-3 mean radius, so the cone surfaces
#   coincide), tip start_gap above the highest sphere top (or at --start-tip-z-m), moving down at 0.02 m/s. Facet-sphere
#   contacts in Yade use radius1 = 2R, so the probe material has young/2: kn = E R as snowpen's.
# Prints one line `YADE_SNOW_JSON {...}` with counts and timings of the stepping loop alone.
import sys, time, math, json, csv, argparse

ap = argparse.ArgumentParser(prog='yade_snow.py')
ap.add_argument('--scene', required=True)
ap.add_argument('--dt', type=float, required=True)
ap.add_argument('--steps', type=int)
ap.add_argument('--target-depth-m', type=float)
ap.add_argument('--tolerance-m', type=float, default=1e-9)
ap.add_argument('--young-pa', type=float, default=1e8)
ap.add_argument('--poisson', type=float, default=0.3)
ap.add_argument('--friction', type=float, default=0.2)
ap.add_argument('--wall-friction', type=float, default=0.2)
ap.add_argument('--probe-friction', type=float, default=0.1)
ap.add_argument('--cohesion-pa', type=float, default=1e6)
ap.add_argument('--shear-ratio', type=float, default=1.0)
ap.add_argument('--damping', type=float, default=0.2)
ap.add_argument('--gravity', type=float, default=9.81)
ap.add_argument('--density', type=float, default=917.0)
ap.add_argument('--probe-radius-m', type=float)
ap.add_argument('--apex-deg', type=float, default=60.0)
ap.add_argument('--speed', type=float, default=0.02)
ap.add_argument('--start-gap-m', type=float)
ap.add_argument('--start-tip-z-m', type=float,
                help='tip height at the start [m] (default: start gap above the highest sphere top); '
                     'the physics comparison passes snowpen\'s start, the gap above the surface under the probe')
ap.add_argument('--segments', type=int, default=32)
ap.add_argument('--force-csv')
ap.add_argument('--no-side-walls', action='store_true')
ap.add_argument('--no-mass-from-voxels', action='store_true')
args = ap.parse_args(sys.argv[1:])
if (args.steps is None) == (args.target_depth_m is None):
    sys.exit('yade_snow.py: give exactly one of --steps and --target-depth-m')
t_start = time.time()
E = args.young_pa

mat = O.materials.append(CohFrictMat(young=E, poisson=args.poisson, frictionAngle=math.atan(args.friction),
                                     density=args.density, isCohesive=True, normalCohesion=0.0,
                                     shearCohesion=0.0, momentRotationLaw=False, fragile=True))
wmat = O.materials.append(FrictMat(young=E, poisson=args.poisson, frictionAngle=math.atan(args.wall_friction),
                                   density=args.density))
pmat = O.materials.append(FrictMat(young=0.5 * E, poisson=args.poisson,
                                   frictionAngle=math.atan(args.probe_friction), density=args.density))


def read_csv(path, header):
    with open(path) as f:
        r = csv.reader(f)
        h = [x.strip() for x in next(r)]
        if h != header:
            sys.exit('%s: header %s, expected %s' % (path, ','.join(h), ','.join(header)))
        return [row for row in r if row]


rows = read_csv(args.scene + '/spheres.csv', ['x_m', 'y_m', 'z_m', 'r_m', 'clump'])
by_clump = {}
for k, row in enumerate(rows):
    x, y, z, r = (float(v) for v in row[:4])
    by_clump.setdefault(int(row[4]), []).append((k, (x, y, z), r))
masses = {}
if not args.no_mass_from_voxels:
    for row in read_csv(args.scene + '/clump_mass.csv', ['clump', 'mass_kg', 'i1_kg_m2', 'i2_kg_m2', 'i3_kg_m2']):
        masses[int(row[0])] = float(row[1])
lo = [min(min(s[1][a] - s[2] for s in v) for v in by_clump.values()) for a in range(3)]
hi = [max(max(s[1][a] + s[2] for s in v) for v in by_clump.values()) for a in range(3)]
nsph = len(rows)
mean_r = sum(float(row[3]) for row in rows) / nsph

# Bodies: clump ids in ascending order, file order within a clump (as snowpen's import).
sphere_id = {}   # (clump, member index) -> body id
members = {}     # clump -> [(body id, centre, radius)]
for cid in sorted(by_clump):
    sph = by_clump[cid]
    bodies = [sphere(c, r, material=mat) for (_, c, r) in sph]
    if len(bodies) == 1:
        ids = [O.bodies.append(bodies[0])]
        holder = ids[0]
    else:
        holder, ids = O.bodies.appendClumped(bodies)
    if cid in masses:
        st = O.bodies[holder].state
        scale = masses[cid] / st.mass
        st.mass = masses[cid]
        st.inertia = st.inertia * scale
    members[cid] = [(i, s[1], s[2]) for i, s in zip(ids, sph)]

# Bonds: sphere pairs with gap <= tolerance, sigma*A/N each, force-free.
brows = read_csv(args.scene + '/bonds.csv', ['clump_a', 'clump_b', 'area_m2'])
bond_list = []   # (id1, id2, normal strength, shear strength)
lost = 0
for row in brows:
    a, b, area = int(row[0]), int(row[1]), float(row[2])
    pairs = []
    for (i, ci, ri) in members[a]:
        for (j, cj, rj) in members[b]:
            d = math.sqrt(sum((cj[k] - ci[k]) ** 2 for k in range(3)))
            if d - ri - rj <= args.tolerance_m:
                pairs.append((i, j))
    if not pairs:
        lost += 1
        continue
    fn = args.cohesion_pa * area / len(pairs)
    for (i, j) in pairs:
        bond_list.append((i, j, fn, args.shear_ratio * fn))
nbonds = len(brows) - lost

# Walls as snowpen's scene: bottom at the lowest sphere bottom, sides at the lateral extents.
walls = [((0, 0, lo[2]), 2, 1)]
if not args.no_side_walls:
    walls += [((lo[0], 0, 0), 0, 1), ((hi[0], 0, 0), 0, -1), ((0, lo[1], 0), 1, 1), ((0, hi[1], 0), 1, -1)]
for (pos, axis, sense) in walls:
    O.bodies.append(utils.wall(pos, axis, sense, material=wmat))

# Probe.
top = hi[2]
half_width = 0.5 * min(hi[0] - lo[0], hi[1] - lo[1])
R = args.probe_radius_m if args.probe_radius_m else min(0.25 * half_width, 2.5e-3)
gap = args.start_gap_m if args.start_gap_m is not None else 0.05 * mean_r
r_apex = 1e-3 * mean_r
axis = (0.5 * (lo[0] + hi[0]), 0.5 * (lo[1] + hi[1]))
half = 0.5 * math.radians(args.apex_deg)
cone_h = R / math.tan(half)
tip0 = args.start_tip_z_m if args.start_tip_z_m is not None else top + gap
# Drop of the start below the default one (the shaft must still reach above the sample top).
drop = max(top + gap - tip0, 0.0)
if args.steps is not None:
    steps = args.steps
else:
    steps = int(math.ceil((args.target_depth_m + gap) / (args.speed * args.dt)))
target = steps * args.speed * args.dt - gap
shaft = max(top - lo[2] + gap + drop + target - cone_h, 0.0) + 2.0 * mean_r
apex_z = tip0 - r_apex * (1.0 / math.sin(half) - 1.0)
probe = geom.facetCone((axis[0], axis[1], apex_z + 0.5 * cone_h), R, 0.0, cone_h,
                       segmentsNumber=args.segments, wallMask=4, material=pmat)
probe += geom.facetCylinder((axis[0], axis[1], apex_z + cone_h + 0.5 * shaft), R, shaft,
                            segmentsNumber=args.segments, wallMask=4, material=pmat)
probe_ids = O.bodies.append(probe)
for i in probe_ids:
    O.bodies[i].state.vel = Vector3(0, 0, -args.speed)

force_file = args.force_csv + '.raw' if args.force_csv else '/dev/null'
O.engines = [
    ForceResetter(),
    InsertionSortCollider([Bo1_Sphere_Aabb(), Bo1_Wall_Aabb(), Bo1_Facet_Aabb()], verletDist=0.2 * mean_r),
    InteractionLoop([Ig2_Sphere_Sphere_ScGeom6D(), Ig2_Wall_Sphere_ScGeom(), Ig2_Facet_Sphere_ScGeom()],
                    [Ip2_CohFrictMat_CohFrictMat_CohFrictPhys(setCohesionNow=False, setCohesionOnNewContacts=False),
                     Ip2_FrictMat_FrictMat_FrictPhys()],
                    [Law2_ScGeom6D_CohFrictPhys_CohesionMoment(), Law2_ScGeom_FrictPhys_CundallStrack()]),
    NewtonIntegrator(damping=args.damping, gravity=(0, 0, -args.gravity)),
    ForceRecorder(ids=list(probe_ids), file=force_file, iterPeriod=1),
]
O.dt = args.dt
# Bonded interactions are made with the engines' functors (createInteraction needs them).
for (i, j, fn, fs) in bond_list:
    inter = utils.createInteraction(i, j)
    ph = inter.phys
    ph.cohesionBroken = False
    ph.normalAdhesion = fn
    ph.shearAdhesion = fs
    ph.fragile = True
    ph.unp = inter.geom.penetrationDepth


def bonded_intact():
    n = 0
    for (i, j, _, _) in bond_list:
        try:
            inter = O.interactions[i, j]
        except Exception:
            continue
        if inter.isReal and isinstance(inter.phys, CohFrictPhys) and not inter.phys.cohesionBroken:
            n += 1
    return n


def live_contacts():
    return len([i for i in O.interactions if i.isReal])


bonded0 = bonded_intact()
setup_s = time.time() - t_start
t = time.time()
c = time.process_time()
O.run(steps, True)
wall = time.time() - t
cpu = time.process_time() - c
contacts_end = live_contacts()
bonded1 = bonded_intact()
O.engines[-1].dead = True

out = {
    'yade_version': version, 'threads': O.numThreads, 'spheres': nsph, 'clumps': len(by_clump),
    'bonds_listed': len(brows), 'bonds': nbonds, 'lost_bonds': lost, 'bond_contacts': len(bond_list),
    'bonded_contacts_found': bonded0, 'broken_bond_contacts': bonded0 - bonded1,
    'contacts_end': contacts_end, 'steps': steps, 'dt_s': args.dt, 'probe_radius_m': R,
    'start_gap_m': gap, 'target_depth_m': target, 'top_z_m': top, 'start_tip_z_m': tip0,
    'loop_wall_s': wall, 'loop_cpu_s': cpu, 'setup_wall_s': setup_s,
    'ns_per_sphere_step': 1e9 * wall / (steps * nsph),
    'cpu_ns_per_sphere_step': 1e9 * cpu / (steps * nsph),
    'load': open('/proc/loadavg').read().split()[0],
}
if args.force_csv:
    # ForceRecorder: one line per step, `iter fx fy fz |f|` (forces of the step that starts at
    # that iteration). Depth below the top at the start of the step, as snowpen's force log.
    with open(force_file) as f, open(args.force_csv, 'w') as g:
        g.write('step,depth_m,fx_n,fy_n,fz_n\n')
        for line in f:
            v = line.split()
            if len(v) < 4:
                continue
            k = int(v[0])
            depth = top - (tip0 - k * args.speed * args.dt)
            g.write('%d,%r,%s,%s,%s\n' % (k, depth, v[1], v[2], v[3]))
print('YADE_SNOW_JSON ' + json.dumps(out))
sys.stdout.flush()
