"""Connectivity and bonds of matched synthetic samples against a CTAn report (docs/validation-snowex.md).

    python3 snowex_sample_connectivity.py CTAN_REPORT.txt WORKDIR [WORKDIR ...]

WORKDIR is a `snowpen demo` run directory (its `results/synth`, `segment`, `grains`, `packing`).
Prints, per sample:
- the Betti numbers of the ice of the generator's truth and of the segmentation (objects b0 with
  26-connectivity, closed pores b2 with 6-connectivity that do not touch the box, Euler number χ of
  scikit-image with connectivity 3) and CTAn's connectivity Conn = b0 + b2 − χ per volume, on the
  whole box and on central sub-boxes (the box faces cut loops);
- the grain graphs (truth, grains stage, packing): grains N, bonds B, coordination 2B/N, graph
  cycles B − N + C (C components), total and mean bond area, σ·A at 1 MPa;
- the packing's overlapping sphere pairs of different clumps, and how many of them carry no bond
  (those would push the sample apart at the first step);
- the grains and grain bonds in the cylinder the probe sweeps (radius R + 0.1 mm around the axis,
  from the surface under the probe to 0.8 mm below it; `--probe-radius-mm`, default 0.2).
Needs numpy, scipy and scikit-image.
"""
import csv
import json
import math
import sys
from collections import defaultdict

import numpy as np
from scipy import ndimage
from scipy.spatial import cKDTree
from skimage.measure import euler_number


def ctan_field(path, name):
    with open(path, encoding="latin-1") as f:
        for line in f:
            parts = line.strip().split(",")
            if len(parts) >= 3 and parts[0] == name:
                return float(parts[2])
    sys.exit(f"{path}: no field {name}")


def betti(ice):
    chi = euler_number(ice, connectivity=3)
    _, b0 = ndimage.label(ice, structure=np.ones((3, 3, 3)))
    lab, npore = ndimage.label(~ice)
    faces = np.concatenate([a.ravel() for a in (lab[0], lab[-1], lab[:, 0], lab[:, -1], lab[:, :, 0], lab[:, :, -1])])
    b2 = npore - len(set(np.unique(faces)) - {0})
    return chi, b0, b2, b0 + b2 - chi


def components(nodes, edges):
    parent = {n: n for n in nodes}

    def find(x):
        while parent[x] != x:
            parent[x] = parent[parent[x]]
            x = parent[x]
        return x

    for a, b in edges:
        ra, rb = find(a), find(b)
        if ra != rb:
            parent[ra] = rb
    return len({find(n) for n in nodes})


def graph_line(name, n, edges, areas, nodes, vol):
    c = components(nodes, edges)
    b = len(edges)
    a = np.array(areas)
    return (
        f"  {name}: N {n}, B {b}, 2B/N {2 * b / n:.2f}, components {c}, B − N + C {b - n + c} "
        f"({(b - n + c) / vol:.2f} /mm³), bond area {a.sum() * 1e6:.2f} mm², mean {a.mean() * 1e12:.0f} µm² "
        f"(σ·A at 1 MPa {a.mean() * 1e9:.1f} mN)"
    )


def main(argv):
    probe_r = 0.2e-3
    if "--probe-radius-mm" in argv:
        i = argv.index("--probe-radius-mm")
        probe_r = float(argv[i + 1]) * 1e-3
        argv = argv[:i] + argv[i + 2 :]
    report, works = argv[0], argv[1:]
    tv, eun = ctan_field(report, "Total VOI volume"), ctan_field(report, "Euler number")
    conn = ctan_field(report, "Connectivity")
    print(f"CTAn: TV {tv:.1f} mm³, Eu.N {eun:.0f} ({eun / tv:.2f} /mm³), Conn {conn:.0f} ({conn / tv:.2f} /mm³)")
    for w in works:
        r = f"{w}/results"
        with open(f"{r}/synth/truth_phases.json") as f:
            g = json.load(f)
        vox = g["voxel_size_m"][0] * 1e3
        shape = g["shape_zyx"]
        vol = float(np.prod(shape)) * vox**3
        print(f"{w}: {shape} voxels of {vox * 1e3:.2f} µm = {vol:.2f} mm³")
        for name, path in [("truth ice", f"{r}/synth/truth_phases.npy"), ("segmented ice", f"{r}/segment/phases.npy")]:
            ice = np.load(path) == 1
            for frac in ([0.6, 0.8, 1.0] if name == "truth ice" else [1.0]):
                sub = tuple(slice((n - int(n * frac)) // 2, (n - int(n * frac)) // 2 + int(n * frac)) for n in ice.shape)
                s = ice[sub]
                v = s.size * vox**3
                chi, b0, b2, b1 = betti(s)
                print(
                    f"  {name}, central {frac:.0%} box ({v:.1f} mm³): φ {s.mean():.4f}, χ {chi} ({chi / v:.2f} /mm³), "
                    f"b0 {b0}, b2 {b2}, Conn {b1} ({b1 / v:.2f} /mm³)"
                )
        tl = np.load(f"{r}/synth/truth_labels.npy")
        with open(f"{r}/synth/truth_bonds.json") as f:
            tb = json.load(f)
        tn = set(np.unique(tl).tolist()) - {0}
        print(graph_line("truth grains", len(tn), [(b["a"], b["b"]) for b in tb], [b["area_m2"] for b in tb], tn, vol))
        with open(f"{r}/grains/bonds.csv", newline="") as f:
            gb = list(csv.DictReader(f))
        with open(f"{r}/grains/summary.json") as f:
            gn = json.load(f)["grains"]
        print(graph_line("grains stage", gn, [(int(b["a"]), int(b["b"])) for b in gb], [float(b["area_m2"]) for b in gb], set(range(1, gn + 1)), vol))
        with open(f"{r}/packing/clumps.csv", newline="") as f:
            ids = {int(c["id"]) for c in csv.DictReader(f)}
        with open(f"{r}/packing/bonds.csv", newline="") as f:
            pb = list(csv.DictReader(f))
        edges = [(int(b["clump_a"]), int(b["clump_b"])) for b in pb]
        print(graph_line("packing", len(ids), edges, [float(b["area_m2"]) for b in pb], ids, vol))
        deg = defaultdict(int)
        for a, b in edges:
            deg[a] += 1
            deg[b] += 1
        print(f"  packing: grains without a bond {sum(1 for i in ids if deg[i] == 0)}, with one {sum(1 for i in ids if deg[i] == 1)}")
        # Overlapping sphere pairs of different clumps, bonded or not.
        with open(f"{r}/packing/spheres.csv", newline="") as f:
            sp = list(csv.DictReader(f))
        x = np.array([[float(s["x_m"]), float(s["y_m"]), float(s["z_m"])] for s in sp])
        rad = np.array([float(s["r_m"]) for s in sp])
        cl = np.array([int(s["clump"]) for s in sp])
        with open(f"{r}/packing/bond_pairs.csv", newline="") as f:
            bp = {(int(b["sphere_i"]), int(b["sphere_j"])) for b in csv.DictReader(f)}
        bp |= {(j, i) for i, j in bp}
        pairs = cKDTree(x).query_pairs(2 * rad.max(), output_type="ndarray")
        i, j = pairs[:, 0], pairs[:, 1]
        ov = rad[i] + rad[j] - np.linalg.norm(x[i] - x[j], axis=1)
        sel = (ov > 0) & (cl[i] != cl[j])
        unbonded = sum(1 for a, b in zip(i[sel], j[sel]) if (a, b) not in bp)
        print(f"  packing: overlapping sphere pairs of different clumps {int(sel.sum())}, of which without a bond {unbonded}")
        # The cylinder the probe sweeps.
        ax = [0.5 * ((x[:, k] - rad).min() + (x[:, k] + rad).max()) for k in (0, 1)]
        rr = np.hypot(x[:, 0] - ax[0], x[:, 1] - ax[1])
        surf = (x[:, 2] + rad)[rr < probe_r + rad].max()
        rc = probe_r + 1e-4
        inside = set(cl[(rr < rc + rad) & (x[:, 2] > surf - 8e-4 - rad)].tolist())
        nb, area = 0, 0.0
        for b in gb:
            c = [float(b[k]) for k in ("centroid_x_m", "centroid_y_m", "centroid_z_m")]
            if math.hypot(c[0] - ax[0], c[1] - ax[1]) < rc and surf - 8e-4 < c[2] < surf:
                nb += 1
                area += float(b["area_m2"])
        print(
            f"  swept cylinder (r < {rc * 1e3:.1f} mm, 0.8 mm): grains {len(inside)}, their mean bond count "
            f"{sum(deg[c] for c in inside) / max(len(inside), 1):.2f}, grain bonds {nb}, Σ σ·A at 1 MPa {area * 1e9:.0f} mN"
        )


if __name__ == "__main__":
    main(sys.argv[1:])
