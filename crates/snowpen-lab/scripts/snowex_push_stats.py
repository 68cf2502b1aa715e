"""Statistics of simulated pushes over a window of tip depth (docs/validation-snowex.md).

    python3 snowex_push_stats.py [--window LO_MM HI_MM] RUN_DIR [RUN_DIR ...]

RUN_DIR holds `dem/probe_force_binned.csv` (`distance_mm,force_N`: the axial force on the
probe against the tip depth below the surface under it), `dem/penetration_summary.json` and,
if present, `dem/broken_bonds.csv` (a `snowpen demo`/`run` directory's `results`, or a copy).
Prints one Markdown row per run: mean and SD of the force over the window (default 0.35–0.8 mm:
a 0.2 mm cone is fully embedded from R / tan 30° = 0.346 mm), the mean pressure F / πR², the
bonds broken with their break depth in the window (tension / shear), the mean |normal force| of
those breaks, the mean lateral over the mean axial force of the whole push (summary), the mean
force over the first and the second half of the window, and the run's user CPU time if its
`stderr.txt` holds `/usr/bin/time -v` output. Standard library only.
"""
import csv
import json
import math
import os
import sys


def main(argv):
    lo, hi = 0.35, 0.8
    if argv and argv[0] == "--window":
        lo, hi = float(argv[1]), float(argv[2])
        argv = argv[3:]
    print(f"window {lo}–{hi} mm of tip depth")
    print(
        "| run | bins | mean F [mN] | SD F [mN] | F / πR² [kPa] | bonds broken in window (tension/shear) "
        "| mean \\|Fn\\| at break [mN] | lateral / axial | F first / second half [mN] | CPU [s] |"
    )
    print("|---|---|---|---|---|---|---|---|---|---|")
    for d in argv:
        name = os.path.basename(d.rstrip("/"))
        with open(f"{d}/dem/probe_force_binned.csv", newline="") as f:
            rows = list(csv.DictReader(f))
        with open(f"{d}/dem/penetration_summary.json") as f:
            summ = json.load(f)
        sel = [float(r["force_N"]) for r in rows if lo <= float(r["distance_mm"]) < hi]
        n = len(sel)
        if n < 4:
            sys.exit(f"{d}: {n} bins in the window")
        m = sum(sel) / n
        sd = math.sqrt(sum((v - m) ** 2 for v in sel) / (n - 1))
        r = summ["probe_radius_m"]
        breaks = []
        if os.path.exists(f"{d}/dem/broken_bonds.csv"):
            with open(f"{d}/dem/broken_bonds.csv", newline="") as f:
                breaks = [b for b in csv.DictReader(f) if lo <= float(b["depth_mm"]) < hi]
        tension = sum(1 for b in breaks if b["mode"] == "tension")
        fn = sum(abs(float(b["normal_force_n"])) for b in breaks) / max(len(breaks), 1)
        axial = summ["force"]["mean_n"]
        lateral = summ["mean_lateral_force_n"] / axial if axial else float("nan")
        cpu = ""
        if os.path.exists(f"{d}/stderr.txt"):
            with open(f"{d}/stderr.txt") as f:
                cpu = next((line.split()[-1] for line in f if "User time" in line), "")
        h = n // 2
        print(
            f"| {name} | {n} | {m * 1e3:.3f} | {sd * 1e3:.3f} | {m / (math.pi * r * r) / 1e3:.2f} | "
            f"{len(breaks)} ({tension}/{len(breaks) - tension}) | {fn * 1e3:.2f} | {lateral:.2f} | "
            f"{sum(sel[:h]) / h * 1e3:.3f} / {sum(sel[h:]) / (n - h) * 1e3:.3f} | {cpu} |"
        )


if __name__ == "__main__":
    main(sys.argv[1:])
