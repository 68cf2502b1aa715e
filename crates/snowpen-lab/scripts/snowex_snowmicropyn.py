"""Independent check of `validation_snowex` against snowmicropyn (SLF's SMP reader): surface and
ground detection (snowmicropyn's surface against our `surface_snowmicropyn_mm`, the same rule;
our `surface_mm` is the air-level rule's, which differs on S19M1257), and the per-layer means of
snowmicropyn's own shot-noise and P2015 / CR2020 outputs (`calc_derivatives(snowpack_only=True)`,
with our surface and ground set as the profile's markers, as an SMP user sets them by hand) over
the depth ranges of `docs/data/snowex_2s7_smp_layers.csv`. Prints the largest differences; the
pytest suite of snowpen-py runs `compare` on a fresh output of the example.

    pip install snowmicropyn==1.4.0 pandas scipy   # (--no-deps avoids its GUI dependency)
    python crates/snowpen-lab/scripts/snowex_snowmicropyn.py [DATA_DIR] [DOCS_DIR]
"""

import csv
import pathlib
import sys

import numpy as np


def rows(path):
    with open(path, newline="") as f:
        return list(csv.DictReader(f))


def compare(data, docs):
    """Returns `(markers, worst, skipped)`: per profile (ours by snowmicropyn's rule,
    snowmicropyn's) surface and ground;
    per quantity the largest (absolute, relative) difference of the layer means; the layers not
    compared, as (profile, top, bottom, parameterisation, windows zeroed by snowmicropyn)."""
    import snowmicropyn
    from snowmicropyn import detection

    data, docs = pathlib.Path(data), pathlib.Path(docs)
    ours_markers = {r["profile"]: r for r in rows(docs / "data/snowex_2s7_smp_markers.csv")}
    ours_layers = rows(docs / "data/snowex_2s7_smp_layers.csv")
    markers, worst, skipped = {}, {}, set()

    def note(name, ours, theirs):
        if ours == "" and (theirs is None or np.isnan(theirs)):
            return
        d = abs(float(ours) - theirs)
        rel = d / max(abs(theirs), 1e-300)
        w = worst.get(name, (0.0, 0.0))
        worst[name] = (max(w[0], d), max(w[1], rel))

    for pnt in sorted((data / "SMP").glob("*.PNT")):
        p = snowmicropyn.Profile.load(pnt)
        s, g = float(detection.detect_surface(p)), float(detection.detect_ground(p))
        m = ours_markers[pnt.stem]
        markers[pnt.stem] = ((float(m["surface_snowmicropyn_mm"]), float(m["ground_mm"])), (s, g))
        p.set_marker("surface", float(m["surface_mm"]))
        p.set_marker("ground", float(m["ground_mm"]))
        derivs = {par: p.calc_derivatives(snowpack_only=True, parameterization=par, names_with_units=False)
                  for par in ("P2015", "CR2020")}
        for r in (r for r in ours_layers if r["profile"] == pnt.stem and r["z_top_mm"] != ""):
            z0, z1 = float(r["z_top_mm"]), float(r["z_bottom_mm"])
            for par, cols in (("P2015", [("L2012_lambda", "lambda_per_mm"), ("L2012_f0", "f0_N"),
                                         ("L2012_delta", "delta_mm"), ("P2015_density", "P2015_density_kg_m3"),
                                         ("P2015_ssa", "P2015_ssa_m2_per_kg")]),
                              ("CR2020", [("CR2020_density", "CR2020_density_kg_m3"),
                                          ("CR2020_ssa", "CR2020_ssa_m2_per_kg")])):
                d = derivs[par]
                inside = d[(d.distance >= z0) & (d.distance < z1)]
                # snowmicropyn >= 1.3 returns lambda = f0 = delta = 0 (no density) for a window
                # whose mean force is below 1 mN; snowpen keeps the estimate (as snowmicropyn's
                # golden outputs of 2025 do). Layers holding such windows are listed, not compared.
                zeroed = int((inside.L2012_lambda == 0).sum())
                if zeroed:
                    skipped.add((pnt.stem, r["top_cm"], r["bottom_cm"], par, zeroed))
                    continue
                for theirs, ours in cols:
                    note(ours, r[ours], float(inside[theirs].mean()))
    return markers, worst, skipped


if __name__ == "__main__":
    data = sys.argv[1] if len(sys.argv) > 1 else "../shared/data/snowex_2s7_smp_microct"
    docs = sys.argv[2] if len(sys.argv) > 2 else "docs"
    markers, worst, skipped = compare(data, docs)
    for name, (ours, theirs) in markers.items():
        print(f"{name}: surface (snowmicropyn's rule), ground ours {ours}, snowmicropyn {theirs}")
    for k in sorted(skipped):
        print("not compared (windows below 1 mN in snowmicropyn): %s %s-%s cm %s, %d windows" % k)
    print("largest difference per quantity (absolute, relative), over all profiles and layers:")
    for k, (a, rel) in worst.items():
        print(f"  {k}: {a:.3g}, {rel:.3g}")
