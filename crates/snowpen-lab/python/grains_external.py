"""PoreSpy side of `cargo xtask bench grains-external` (issue 21).

`generate OUT --size N --seed S`: microstructures from PoreSpy's generators, each written as
raw little-endian C-order (z, y, x) grids:

- `NAME.ice.u8`: the generator's own image, 1 = ice (the solid phase), 0 = pore;
- `NAME.truth.u32` (where the generator has a sphere list): every ice voxel labelled with the
  generating sphere of least power distance |x − c|² − r² (ties: lower index), spheres that own
  no voxel dropped, labels 1..n in the order of the sphere list;
- `NAME.spheres.csv`: the sphere list (z, y, x, r in voxels).

The sphere lists are PoreSpy's own: the generators are run unchanged while their sphere
insertion (random_spheres) or their centre mask (overlapping_spheres, also inside
polydisperse_spheres) is recorded, and the union of the recorded balls is checked voxel by voxel
against the returned image before anything is written.

`snow2 FILE.u8 …`: PoreSpy's `snow2` partition of the ice of each grid (shape from
`shape.json` in the same folder), written beside it as `FILE.snow2.u32`.

Writes `OUT/samples.json` (names, shape, sphere counts, generator calls).
"""

import json
import sys
import time
from pathlib import Path

import numpy as np
import porespy as ps
import porespy.generators._imgen as imgen
import scipy.stats


def union_of_balls(shape, spheres, strict):
    """Boolean union of balls (z, y, x, r), by brute force over each ball's bounding box."""
    out = np.zeros(shape, dtype=bool)
    for z, y, x, r in spheres:
        lo = [max(0, int(np.floor(c - r))) for c in (z, y, x)]
        hi = [min(n, int(np.ceil(c + r)) + 1) for c, n in zip((z, y, x), shape)]
        zz, yy, xx = np.ogrid[lo[0]:hi[0], lo[1]:hi[1], lo[2]:hi[2]]
        d2 = (zz - z) ** 2 + (yy - y) ** 2 + (xx - x) ** 2
        out[lo[0]:hi[0], lo[1]:hi[1], lo[2]:hi[2]] |= (d2 < r * r) if strict else (d2 <= r * r)
    return out


def power_labels(ice, spheres, chunk=8192):
    """Each ice voxel -> 1 + index of the sphere of least power distance; 0 off the ice."""
    c = np.array([s[:3] for s in spheres], dtype=np.float64)
    r2 = np.array([s[3] ** 2 for s in spheres], dtype=np.float64)
    idx = np.argwhere(ice)
    lab = np.empty(len(idx), dtype=np.int64)
    for k in range(0, len(idx), chunk):
        p = idx[k:k + chunk].astype(np.float64)
        d = ((p[:, None, :] - c[None, :, :]) ** 2).sum(axis=2) - r2[None, :]
        lab[k:k + chunk] = np.argmin(d, axis=1)  # first minimum: lower index on ties
    used = np.unique(lab)
    remap = np.zeros(len(spheres), dtype=np.uint32)
    remap[used] = np.arange(1, len(used) + 1, dtype=np.uint32)
    out = np.zeros(ice.shape, dtype=np.uint32)
    out[tuple(idx.T)] = remap[lab]
    return out, len(used)


class OverlappingRecorder:
    """Records the centre mask and radius of every overlapping_spheres call."""

    def __init__(self):
        self.calls = []
        self._edt = imgen.edt
        self._overlapping = imgen.overlapping_spheres

    def __enter__(self):
        last = {}

        def edt(a, *args, **kw):
            last["mask"] = a
            return self._edt(a, *args, **kw)

        def overlapping(shape, r=5, porosity=0.5, **kw):
            im = self._overlapping(shape, r=r, porosity=porosity, **kw)
            centres = np.argwhere(~last["mask"])
            self.calls.append((float(r), centres, im))
            return im

        imgen.edt = edt
        imgen.overlapping_spheres = overlapping
        return self

    def __exit__(self, *exc):
        imgen.edt = self._edt
        imgen.overlapping_spheres = self._overlapping

    def spheres(self):
        return [(float(z), float(y), float(x), r) for r, cs, _ in self.calls for z, y, x in cs]


class InsertionRecorder:
    """Records the ball centres random_spheres inserts (its calls with v=True)."""

    def __init__(self):
        self.centres = []
        self.radii = set()
        self._insert = imgen._insert_disk_at_points

    def __enter__(self):
        def insert(im, coords, r, v, smooth=True, overwrite=False):
            if v is True and not overwrite:
                for k in range(coords.shape[1]):
                    self.centres.append(tuple(int(c) for c in coords[:, k]))
                self.radii.add((int(r), bool(smooth)))
            return self._insert(im, coords, r, v, smooth=smooth, overwrite=overwrite)

        imgen._insert_disk_at_points = insert
        return self

    def __exit__(self, *exc):
        imgen._insert_disk_at_points = self._insert


def matched_union(ice, spheres, radius_options):
    """The ball rasterisation (radius shift, strict or not) that reproduces `ice` exactly."""
    for dr, strict in radius_options:
        s = [(z, y, x, r + dr) for z, y, x, r in spheres]
        u = union_of_balls(ice.shape, s, strict)
        if np.array_equal(u, ice):
            return s, (dr, strict)
    raise SystemExit("recorded spheres do not reproduce the generator's image")


def generate(out, n, seed):
    shape = [n, n, n]
    samples = []

    def write(name, ice, spheres, call, rule):
        ice = ice.astype(np.uint8)
        (out / f"{name}.ice.u8").write_bytes(np.ascontiguousarray(ice).tobytes())
        entry = {"name": name, "call": call, "ice_fraction": float(ice.mean())}
        if spheres is not None:
            lab, used = power_labels(ice.astype(bool), spheres)
            (out / f"{name}.truth.u32").write_bytes(lab.astype("<u4").tobytes())
            with open(out / f"{name}.spheres.csv", "w") as f:
                f.write("z,y,x,r\n")
                for z, y, x, r in spheres:
                    f.write(f"{z},{y},{x},{r}\n")
            entry.update(spheres=len(spheres), grains=used, ball_rule=rule)
        samples.append(entry)
        print(f"{name}: ice fraction {ice.mean():.3f}, "
              f"{'no truth' if spheres is None else f'{len(spheres)} spheres, {used} own voxels'}",
              file=sys.stderr)

    # 1. Random sequential addition with overlap allowed (clearance < 0): every contact is a neck
    # of overlap depth at most 3 voxels between balls of radius 7.
    call = f"random_spheres(shape={shape}, r=7, clearance=-3, edges='extended', phi=0.3, seed={seed})"
    with InsertionRecorder() as rec:
        im = ps.generators.random_spheres(shape=shape, r=7, clearance=-3, edges="extended", phi=0.3,
                                          seed=seed)
    ice = im.astype(bool)
    (r_int, _smooth), = rec.radii
    sph, rule = matched_union(ice, [(*c, float(r_int)) for c in rec.centres],
                              [(0, True), (0, False), (-1, True), (-1, False)])
    write("rsa_necked", ice, sph, call, {"radius_shift_vox": rule[0], "strict": rule[1]})

    # 2. Overlapping spheres (Boolean model), one radius: neighbours fused far beyond a neck.
    call = f"overlapping_spheres(shape={shape}, r=7, porosity=0.7, seed={seed})"
    with OverlappingRecorder() as rec:
        im = imgen.overlapping_spheres(shape=shape, r=7, porosity=0.7, seed=seed)
    ice = ~im
    sph, rule = matched_union(ice, rec.spheres(), [(0, True), (0, False)])
    write("overlapping", ice, sph, call, {"radius_shift_vox": rule[0], "strict": rule[1]})

    # 3. Polydisperse overlapping spheres (radii from a normal distribution, 5 bins).
    call = (f"polydisperse_spheres(shape={shape}, porosity=0.7, "
            f"dist=scipy.stats.norm(loc=7, scale=1.5), nbins=5, r_min=4, seed={seed})")
    with OverlappingRecorder() as rec:
        im = ps.generators.polydisperse_spheres(shape=shape, porosity=0.7,
                                                dist=scipy.stats.norm(loc=7, scale=1.5),
                                                nbins=5, r_min=4, seed=seed)
    ice = ~im
    sph, rule = matched_union(ice, rec.spheres(), [(0, True), (0, False)])
    write("polydisperse", ice, sph, call, {"radius_shift_vox": rule[0], "strict": rule[1]})

    # 4. Blobs: no sphere list, a stress case only.
    call = f"blobs(shape={shape}, porosity=0.7, blobiness=0.5, seed={seed})"
    im = ps.generators.blobs(shape=shape, porosity=0.7, blobiness=0.5, seed=seed)
    write("blobs", ~im.astype(bool), None, call, None)

    (out / "samples.json").write_text(json.dumps(
        {"shape_zyx": shape, "seed": seed, "porespy": ps.__version__, "samples": samples},
        indent=1))


def snow2(paths):
    for p in paths:
        p = Path(p)
        shape = json.loads((p.parent / "samples.json").read_text())["shape_zyx"]
        ice = np.frombuffer(p.read_bytes(), dtype=np.uint8).reshape(shape)
        t = time.process_time()
        res = ps.networks.snow2(ice.astype(int), voxel_size=1, boundary_width=0)
        regions = np.asarray(res.regions)
        if regions.shape != ice.shape:
            raise SystemExit(f"snow2 regions shape {regions.shape} != {ice.shape}")
        regions = np.where(ice > 0, regions, 0).astype("<u4")
        stem = p.name[: -len(".u8")]
        (p.parent / f"{stem}.snow2.u32").write_bytes(regions.tobytes())
        print(f"{p.name}: snow2 {len(np.unique(regions)) - 1} regions, "
              f"{time.process_time() - t:.1f} s CPU", file=sys.stderr)


def main():
    args = sys.argv[1:]
    if args[:1] == ["generate"]:
        out = Path(args[1])
        out.mkdir(parents=True, exist_ok=True)
        n = int(args[args.index("--size") + 1]) if "--size" in args else 96
        seed = int(args[args.index("--seed") + 1]) if "--seed" in args else 1
        generate(out, n, seed)
    elif args[:1] == ["snow2"]:
        snow2(args[1:])
    else:
        raise SystemExit("usage: grains_external.py generate OUT [--size N] [--seed S] | "
                         "snow2 FILE.u8 …")


if __name__ == "__main__":
    main()
