"""Cone-size scaling of simulated SMP forces (issue #22 item 4; docs/validation-snowex.md).

    python3 cone_scaling.py R1_MM:CURVE1.csv R2_MM:CURVE2.csv [...] [--window LO_MM HI_MM]

Each CURVE is a `probe_force_binned.csv` (`distance_mm,force_N`, depth below the snow surface
under the probe) of a push with a 60° cone of base radius R. Prints, per curve, the mean and SD
of the force and the mean pressure F / A(z) over the depth window (default: from the depth at
which the largest cone is fully embedded, R_max / tan 30°, to the shortest curve's end), with
A(z) = π min(z tan 30°, R)² the cone's projected area at tip depth z; then the ratios of each
curve to the first against the ratio of projected areas (R / R_1)². Standard library only.
"""
import csv
import math
import sys

TAN30 = math.tan(math.radians(30.0))


def read(path):
    with open(path, newline="") as f:
        rows = list(csv.DictReader(f))
    return [(float(r["distance_mm"]), float(r["force_N"])) for r in rows]


def stats(values):
    n = len(values)
    m = sum(values) / n
    sd = math.sqrt(sum((v - m) ** 2 for v in values) / (n - 1))
    return m, sd


def main(argv):
    window = None
    if "--window" in argv:
        i = argv.index("--window")
        window = (float(argv[i + 1]), float(argv[i + 2]))
        argv = argv[:i] + argv[i + 3 :]
    runs = []
    for a in argv:
        r, path = a.split(":", 1)
        runs.append((float(r), path, read(path)))
    if len(runs) < 2:
        sys.exit("give at least two R_MM:CURVE.csv")
    r_max = max(r for r, _, _ in runs)
    if window is None:
        window = (r_max / TAN30, min(c[-1][0] for _, _, c in runs))
    lo, hi = window
    if not hi > lo:
        sys.exit(f"empty window {lo}–{hi} mm")
    print(f"window {lo:.3f}–{hi:.3f} mm of tip depth below the surface")
    print("| R [mm] | bins | mean F [N] | SD F [N] | mean F/A [kPa] | F ratio | SD ratio | area ratio |")
    print("|---|---|---|---|---|---|---|---|")
    first = None
    for r, path, c in runs:
        sel = [(z, f) for z, f in c if lo <= z < hi]
        if len(sel) < 2:
            sys.exit(f"{path}: fewer than 2 bins in the window")
        m, sd = stats([f for _, f in sel])
        p = sum(f / (math.pi * min(z * TAN30, r) ** 2) for z, f in sel) / len(sel) * 1e6 / 1e3
        if first is None:
            first = (r, m, sd)
        print(
            f"| {r} | {len(sel)} | {m:.5f} | {sd:.5f} | {p:.1f} | {m / first[1]:.3f} | "
            f"{sd / first[2]:.3f} | {(r / first[0]) ** 2:.3f} |"
        )


if __name__ == "__main__":
    main(sys.argv[1:])
