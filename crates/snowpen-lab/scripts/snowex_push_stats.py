"""Statistics of simulated pushes over a window of tip depth (docs/validation-snowex.md).

    python3 snowex_push_stats.py [--window LO_MM HI_MM] [--reference-kpa P] RUN_DIR [RUN_DIR ...]

RUN_DIR holds `dem/probe_force_binned.csv` (`distance_mm,force_N`: the axial force on the
probe against the tip depth below the surface under it), `dem/penetration_summary.json` and,
if present, `dem/broken_bonds.csv` (a `snowpen demo`/`run` directory's `results`, or a copy).
Prints one Markdown row per run: mean and SD of the force over the window (default 0.35–0.8 mm:
a 0.2 mm cone is fully embedded from R / tan 30° = 0.346 mm), the mean pressure F / πR², the
bonds broken with their break depth in the window (tension / shear), the mean |normal force| of
those breaks, the mean lateral over the mean axial force of the whole push (summary), the mean
force over the first and the second half of the window, and the run's user CPU time if its
`stderr.txt` holds `/usr/bin/time -v` output. With `--reference-kpa P` (a measured pressure,
e.g. 0.345 N / π (2.5 mm)² = 17.57 kPa), a last line: over the runs, the mean pressure, its SD,
median, the 95 % interval of the mean (± t₀.₉₇₅,ₙ₋₁ SD / √n) and the same divided by P, and a
sign test of the runs' median against P.
Standard library only.
"""
import csv
import json
import math
import os
import sys


# Two-sided 95 % quantiles of Student's t, t_0.975 for 1..30 degrees of freedom.
T975 = [12.706, 4.303, 3.182, 2.776, 2.571, 2.447, 2.365, 2.306, 2.262, 2.228, 2.201, 2.179,
        2.160, 2.145, 2.131, 2.120, 2.110, 2.101, 2.093, 2.086, 2.080, 2.074, 2.069, 2.064,
        2.060, 2.056, 2.052, 2.048, 2.045, 2.042]


def main(argv):
    lo, hi, ref = 0.35, 0.8, None
    while argv and argv[0] in ("--window", "--reference-kpa"):
        if argv[0] == "--window":
            lo, hi = float(argv[1]), float(argv[2])
            argv = argv[3:]
        else:
            ref = float(argv[1])
            argv = argv[2:]
    pressures = []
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
        pressures.append(m / (math.pi * r * r) / 1e3)
        print(
            f"| {name} | {n} | {m * 1e3:.3f} | {sd * 1e3:.3f} | {m / (math.pi * r * r) / 1e3:.2f} | "
            f"{len(breaks)} ({tension}/{len(breaks) - tension}) | {fn * 1e3:.2f} | {lateral:.2f} | "
            f"{sum(sel[:h]) / h * 1e3:.3f} / {sum(sel[h:]) / (n - h) * 1e3:.3f} | {cpu} |"
        )

    if ref is not None and len(pressures) >= 2:
        k = len(pressures)
        mean = sum(pressures) / k
        sd = math.sqrt(sum((p - mean) ** 2 for p in pressures) / (k - 1))
        half = T975[min(k - 1, len(T975)) - 1] * sd / math.sqrt(k)
        med = sorted(pressures)[k // 2] if k % 2 else sum(sorted(pressures)[k // 2 - 1 : k // 2 + 1]) / 2
        print(
            f"{k} runs: pressure mean {mean:.2f} kPa, SD {sd:.2f}, median {med:.2f}, 95 % interval of "
            f"the mean {mean - half:.2f} to {mean + half:.2f} kPa; / {ref} kPa: mean {mean / ref:.3f}, "
            f"median {med / ref:.3f}, interval {(mean - half) / ref:.3f} to {(mean + half) / ref:.3f}"
        )
        # Sign test (no assumption on the shape of the seed distribution): the chance of at most
        # `above` of k runs at or above P if the runs' median were P.
        above = sum(1 for p in pressures if p >= ref)
        tail = sum(math.comb(k, i) for i in range(above + 1)) / 2**k
        print(f"{above} of {k} runs at or above {ref} kPa; sign test, one-sided: p = {tail:.4f}")


if __name__ == "__main__":
    main(sys.argv[1:])
