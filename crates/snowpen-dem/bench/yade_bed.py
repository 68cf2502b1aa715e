# Yade timing of the same bonded bed as `cargo run --release -p snowpen-dem --example bench_dem`
# (benchmark only, never in CI). Same lattice, jitter (same splitmix64 stream), clumps of 2x2
# spheres, CohFrictMat + Law2_ScGeom6D_CohFrictPhys_CohesionMoment (moments off), per-contact
# strength 2e-3 N (normalCohesion = strength / r^2, Yade's a = C min(R)^2), bonded force-free
# (unp = initial penetration), FrictMat walls, NewtonIntegrator damping 0.2, gravity, same dt.
# The probe is not modelled here (it touches a handful of spheres; see docs/dem.md).
#
# usage: yade -jTHREADS -n -x yade_bed.py NX NY NZ STEPS DT
import sys, time, math

nx, ny, nz, steps = [int(a) for a in sys.argv[1:5]]
dt = float(sys.argv[5])
r, frac, jitf, rho, E, strength = 5e-5, 0.98, 0.005, 917.0, 1e9, 2e-3
a = 2.0 * r * frac
MASK = (1 << 64) - 1
state = [1]


def splitmix():
    state[0] = (state[0] + 0x9E3779B97F4A7C15) & MASK
    z = state[0]
    z = ((z ^ (z >> 30)) * 0xBF58476D1CE4E5B9) & MASK
    z = ((z ^ (z >> 27)) * 0x94D049BB133111EB) & MASK
    z ^= z >> 31
    return (z >> 11) / float(1 << 53)


def jit():
    return (splitmix() - 0.5) * 2.0 * jitf * a


mat = O.materials.append(CohFrictMat(young=E, poisson=0.3, frictionAngle=math.atan(0.2), density=rho,
                                     isCohesive=True, normalCohesion=strength / r ** 2,
                                     shearCohesion=strength / r ** 2, momentRotationLaw=False,
                                     fragile=True))
wmat = O.materials.append(FrictMat(young=E, poisson=0.3, frictionAngle=math.atan(0.2), density=rho))
nsph = 0
for k in range(nz):
    for j in range(0, ny, 2):
        for i in range(0, nx, 2):
            members = []
            for dj in range(2):
                for di in range(2):
                    if i + di < nx and j + dj < ny:
                        x = r + (i + di) * a + jit()
                        y = r + (j + dj) * a + jit()
                        z = r + k * a + jit()
                        members.append(sphere((x, y, z), r, material=mat))
            O.bodies.appendClumped(members)
            nsph += len(members)
lx = (nx - 1) * a + 2 * r
ly = (ny - 1) * a + 2 * r
pad = 0.02 * r
for (pos, axis, sense) in [((0, 0, -pad), 2, 1), ((-pad, 0, 0), 0, 1), ((lx + pad, 0, 0), 0, -1),
                           ((0, -pad, 0), 1, 1), ((0, ly + pad, 0), 1, -1)]:
    O.bodies.append(utils.wall(pos, axis, sense, material=wmat))

ig_ss = Ig2_Sphere_Sphere_ScGeom6D(interactionDetectionFactor=1.01)
bo_s = Bo1_Sphere_Aabb(aabbEnlargeFactor=1.01)
O.engines = [
    ForceResetter(),
    InsertionSortCollider([bo_s, Bo1_Wall_Aabb()], verletDist=0.2 * r),
    InteractionLoop([ig_ss, Ig2_Wall_Sphere_ScGeom()],
                    [Ip2_CohFrictMat_CohFrictMat_CohFrictPhys(setCohesionNow=True, setCohesionOnNewContacts=False),
                     Ip2_FrictMat_FrictMat_FrictPhys()],
                    [Law2_ScGeom6D_CohFrictPhys_CohesionMoment(), Law2_ScGeom_FrictPhys_CundallStrack()]),
    NewtonIntegrator(damping=0.2, gravity=(0, 0, -9.81)),
]
O.dt = dt
O.step()
ig_ss.interactionDetectionFactor = 1.0
bo_s.aabbEnlargeFactor = 1.0
nb = 0
for i in O.interactions:
    if isinstance(i.phys, CohFrictPhys):
        i.phys.unp = i.geom.penetrationDepth
        nb += 1
# The first step ran with unp = 0 (repulsive bonds); undo its velocity kick.
for b in O.bodies:
    b.state.vel = Vector3(0, 0, 0)
    b.state.angVel = Vector3(0, 0, 0)
    b.state.angMom = Vector3(0, 0, 0)
O.run(20, True)
t = time.time()
c = time.process_time()
O.run(steps, True)
wall = time.time() - t
cpu = time.process_time() - c
load = open('/proc/loadavg').read().split()[0]
ninter = len([i for i in O.interactions if i.isReal])
print("YADE spheres=%d bonds=%d interactions=%d threads=%d steps=%d wall_s=%.3f ns_per_sphere_step=%.1f cpu_ns_per_sphere_step=%.1f load=%s"
      % (nsph, nb, ninter, O.numThreads, steps, wall, 1e9 * wall / (steps * nsph), 1e9 * cpu / (steps * nsph), load))
