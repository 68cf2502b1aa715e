"""Measured SMP statistics of SnowEx 2S7 layers with the surface searched after a given distance.

    snowpen smp ../shared/data/snowex_2s7_smp_microct/SMP --out SMP_OUT
    python3 snowex_surface_check.py SMP_OUT [--after PROFILE=MM ...] [--layers 62-60,64-62]
        [--rule snowmicropyn|sustained]

For each profile of SMP_OUT (`<stem>_samples.csv`, `_shotnoise.csv`, `_P2015.csv` of `snowpen smp`)
the surface is snowmicropyn's rule (docs/validation-snowex.md: the centre of the first 2 mm window,
50 % overlap, whose mean force exceeds the previous window's by more than 1 mN), searched from the
start of the record or, with `--after S19M1257=130`, from that distance on. `--rule sustained`:
the rule of `snowpen_smp::markers::detect_surface_sustained` instead (the rising window is kept if
the next 10 windows are all above the air level, the median of the windows centred in the first
10 mm, by more than 10 % of it, at least 1 mN), an independent re-implementation of it. Height above ground =
740 mm (field notes) - depth below the surface, as validation_snowex does. Prints the surface, the
samples below -0.5 N before it (a force excursion in air), and per layer the mean force, the mean
shot-noise f0 and P2015 density of the windows whose start lies in the layer. Standard library only.
"""
import bisect
import csv
import glob
import os
import sys

SNOW_DEPTH_MM = 740.0


def read_samples(path):
    with open(path, newline="") as f:
        rows = list(csv.reader(f))[1:]
    return [(float(r[0]), float(r[1])) for r in rows]


def surface_mm(samples, start_mm, rule="snowmicropyn"):
    """snowmicropyn's surface rule (or the sustained rule) on the samples at distance >= start_mm."""
    d = [s for s in samples if s[0] >= start_mm]
    zs = [s[0] for s in d]
    z, means = zs[0], []
    while z + 2.0 < zs[-1]:
        i, j = bisect.bisect_left(zs, z), bisect.bisect_left(zs, z + 2.0)
        means.append((z + 1.0, sum(f for _, f in d[i:j]) / max(j - i, 1)))
        z += 1.0
    air = sorted(m for c, m in means if c <= zs[0] + 10.0)
    n = len(air)
    air = air[n // 2] if n % 2 else 0.5 * (air[n // 2 - 1] + air[n // 2])
    above = air + max(0.1 * abs(air), 1e-3)
    for k in range(1, len(means)):
        if means[k][1] - means[k - 1][1] > 1e-3:
            nxt = means[k + 1 : k + 11]
            if rule != "sustained" or (len(nxt) == 10 and all(m > above for _, m in nxt)):
                return means[k][0]
    return None


def window_mean(path, column, lo, hi):
    with open(path, newline="") as f:
        rows = list(csv.DictReader(f))
    v = [float(r[column]) for r in rows if lo <= float(r["distance"]) < hi]
    return sum(v) / len(v) if v else float("nan")


def main(argv):
    out, after, layers, rule = argv[0], {}, [(62.0, 60.0)], "snowmicropyn"
    i = 1
    while i < len(argv):
        if argv[i] == "--after":
            k, v = argv[i + 1].split("=")
            after[k] = float(v)
        elif argv[i] == "--rule":
            rule = argv[i + 1]
            if rule not in ("snowmicropyn", "sustained"):
                sys.exit(f"--rule: snowmicropyn or sustained, got {rule}")
        elif argv[i] == "--layers":
            layers = [tuple(float(x) for x in s.split("-")) for s in argv[i + 1].split(",")]
        else:
            sys.exit(f"unknown argument {argv[i]}")
        i += 2
    print("| profile | search from [mm] | surface [mm] | samples < -0.5 N before it | layer [cm] | mean F [N] | f0 [N] | P2015 density [kg/m³] |")
    print("|---|---|---|---|---|---|---|---|")
    for path in sorted(glob.glob(os.path.join(out, "*_samples.csv"))):
        stem = os.path.basename(path)[: -len("_samples.csv")]
        start = next((v for k, v in after.items() if k in stem), 0.0)
        samples = read_samples(path)
        s = surface_mm(samples, start, rule)
        neg = sum(1 for z, f in samples if z < s and f < -0.5)
        for top, bottom in layers:
            lo, hi = s + SNOW_DEPTH_MM - 10 * top, s + SNOW_DEPTH_MM - 10 * bottom
            sel = [f for z, f in samples if lo <= z < hi]
            f0 = window_mean(os.path.join(out, stem + "_shotnoise.csv"), "L2012_f0", lo, hi)
            rho = window_mean(os.path.join(out, stem + "_P2015.csv"), "P2015_density", lo, hi)
            print(
                f"| {stem} | {start:.0f} | {s:.1f} | {neg} | {top:g}–{bottom:g} | "
                f"{sum(sel) / len(sel):.3f} | {f0:.4f} | {rho:.0f} |"
            )


if __name__ == "__main__":
    main(sys.argv[1:])
