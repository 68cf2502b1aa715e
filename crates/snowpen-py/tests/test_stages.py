"""Each Python function on fixtures/synth64 against the CLI's artifacts of the same run: the
arrays bit for bit (the CLI writes NPY), tables and reports exactly (the CLI writes shortest
round-trip floats, which Python parses back to the same bits)."""

import csv
import json

import numpy as np
import pytest

import snowpen
import snowpen.smp
from conftest import CONFIG, SYNTH64, VOXEL_UM


def read_csv(path):
    """Columns of a CSV as float64 arrays (exact: Python's float() parses the shortest form)."""
    with open(path, newline="") as f:
        rows = list(csv.reader(f))
    header, body = rows[0], rows[1:]
    return {h: np.array([float(r[i]) if r[i] != "" else np.nan for r in body]) for i, h in enumerate(header)}


def same_bits(a, b):
    a, b = np.asarray(a, np.float64), np.asarray(b, np.float64)
    assert a.shape == b.shape, (a.shape, b.shape)
    assert np.array_equal(a.view(np.uint64), b.view(np.uint64)), "values differ in their bits"


@pytest.fixture(scope="module")
def chain():
    """The stages called one by one from Python with the CLI run's parameters."""
    grey, voxel_um = snowpen.read_volume(SYNTH64, voxel_size_um=VOXEL_UM, progress=False)
    phases, seg_summary = snowpen.segment(grey, voxel_um, progress=False)
    labels, grains, bonds = snowpen.split_grains(phases, voxel_um, progress=False)
    packing, pack_report = snowpen.pack(labels, grains, bonds, voxel_um, progress=False, **CONFIG["packing"])
    force, pen_summary = snowpen.penetrate(packing, progress=False, **CONFIG["dem"])
    return dict(grey=grey, voxel_um=voxel_um, phases=phases, seg_summary=seg_summary, labels=labels,
                grains=grains, bonds=bonds, packing=packing, pack_report=pack_report, force=force,
                pen_summary=pen_summary)


def test_read_volume_gives_the_imported_volume(chain, results):
    ref = np.load(results("import") / "volume.npy")
    assert chain["grey"].dtype == ref.dtype == np.uint16
    assert np.array_equal(chain["grey"], ref)
    meta = json.loads((results("import") / "volume.json").read_text())
    assert [v * 1e6 for v in meta["voxel_size_m"]] == [chain["voxel_um"]] * 3


def test_segment_gives_the_cli_phases_and_summary(chain, results):
    ref = np.load(results("segment") / "phases.npy")
    assert chain["phases"].dtype == np.uint8
    assert np.array_equal(chain["phases"], ref)
    assert chain["seg_summary"] == json.loads((results("segment") / "summary.json").read_text())


def test_segment_reads_any_layout_alike(chain):
    """A C-contiguous array is read in place, any other layout through a C-order copy: same
    phases and summary either way (Fortran order, a negative-stride view, a strided slice)."""
    grey = chain["grey"]
    assert grey.flags.c_contiguous
    cases = [np.asfortranarray(grey), np.flip(np.flip(grey, 1).copy(), 1), np.repeat(grey, 2, axis=2)[:, :, ::2]]
    for other in cases:
        assert np.array_equal(other, grey) and not other.flags.c_contiguous
        phases, summary = snowpen.segment(other, chain["voxel_um"], progress=False)
        assert np.array_equal(phases, chain["phases"])
        assert summary == chain["seg_summary"]
    # The input is left as it was.
    assert np.array_equal(grey, snowpen.read_volume(SYNTH64, voxel_size_um=VOXEL_UM, progress=False)[0])


def test_split_grains_gives_the_cli_labels_grains_and_bonds(chain, results):
    d = results("grains")
    assert np.array_equal(chain["labels"], np.load(d / "grains.npy"))
    props = json.loads((d / "grain_props.json").read_text())
    g = chain["grains"]
    assert len(g["id"]) == len(props) > 10
    assert list(g["id"]) == [p["id"] for p in props]
    same_bits(g["mass_kg"], [p["mass_kg"] for p in props])
    same_bits(np.stack([g["com_x_m"], g["com_y_m"], g["com_z_m"]], 1), [p["center_of_mass_m"] for p in props])
    same_bits(g["inertia_xy_kg_m2"], [p["inertia_kg_m2"][0][1] for p in props])
    same_bits(np.stack([g["a3_x"], g["a3_y"], g["a3_z"]], 1), [p["principal_axes"][2] for p in props])
    assert list(g["touches_boundary"]) == [p["touches_boundary"] for p in props]
    ref = read_csv(d / "bonds.csv")
    assert len(ref["a"]) > 10
    for col, values in ref.items():
        same_bits(chain["bonds"][col], values)


def other_layouts(a):
    """Arrays equal to the C-contiguous `a` in other memory layouts: Fortran order, a
    negative-stride view, a strided slice."""
    assert a.flags.c_contiguous
    cases = [np.asfortranarray(a), np.flip(np.flip(a, 1).copy(), 1), np.repeat(a, 2, axis=2)[:, :, ::2]]
    for other in cases:
        assert np.array_equal(other, a) and not other.flags.c_contiguous
    return cases


def test_split_grains_reads_any_layout_and_integer_dtype_alike(chain):
    """C-contiguous uint8 is read in place; other layouts (copied to C order) and other integer
    dtypes (converted) give the same labels and tables."""
    phases = chain["phases"]
    for other in other_layouts(phases) + [phases.astype(np.int64), np.asfortranarray(phases.astype(np.uint16))]:
        labels, grains, bonds = snowpen.split_grains(other, chain["voxel_um"], progress=False)
        assert labels.dtype == np.uint32 and np.array_equal(labels, chain["labels"])
        for table, ref in [(grains, chain["grains"]), (bonds, chain["bonds"])]:
            assert list(table) == list(ref)
            for col in ref:
                same_bits(table[col], ref[col])


def test_pack_reads_any_layout_alike(chain):
    labels = chain["labels"]
    for other in other_layouts(labels):
        packing, report = snowpen.pack(other, chain["grains"], chain["bonds"], chain["voxel_um"],
                                       progress=False, **CONFIG["packing"])
        for table, cols in chain["packing"].items():
            for col, ref in cols.items():
                same_bits(packing[table][col], ref)
        assert report == chain["pack_report"]  # wall times are not in reports


# Peak memory of one call in a fresh interpreter (Linux /proc): VmHWM after the call minus
# VmHWM before it, with the input already in memory (VmHWM = VmRSS then, checked).
PEAK_SCRIPT = r"""
import sys, numpy as np, snowpen
def status(field):
    for line in open("/proc/self/status"):
        if line.startswith(field):
            return int(line.split()[1]) * 1024
func, order, n = sys.argv[1], sys.argv[2], int(sys.argv[3])
dtype = np.uint8 if func == "split_grains" else np.uint32
_, no_grains, no_bonds = snowpen.split_grains(np.zeros((2, 2, 2), np.uint8), 10.0, progress=False)
a = np.empty((n, n, n), dtype, order=order)
a.fill(0)  # touch every page: the array is resident before the call
before = status("VmHWM")
assert before - status("VmRSS") < a.nbytes // 8, "an earlier peak hides the call's"
if func == "split_grains":
    labels, grains, _ = snowpen.split_grains(a, 10.0, progress=False)
    assert len(grains["id"]) == 0
else:
    packing, _ = snowpen.pack(a, no_grains, no_bonds, 10.0, progress=False)
    assert len(packing["spheres"]["r_m"]) == 0
print(status("VmHWM") - before)
"""


def call_peak_bytes(func, order, n):
    import subprocess
    import sys

    out = subprocess.run([sys.executable, "-c", PEAK_SCRIPT, func, order, str(n)], capture_output=True,
                         text=True)
    assert out.returncode == 0, out.stderr
    return int(out.stdout.split()[-1])


@pytest.mark.skipif(not __import__("os").path.exists("/proc/self/status"), reason="needs Linux /proc")
def test_c_contiguous_inputs_are_not_copied():
    """Where memory can tell: a Fortran-order input costs one extra copy of itself at the call's
    peak, a C-contiguous one does not (192³ voxels: 7 MiB of uint8 phases, 27 MiB of uint32
    labels)."""
    n = 192
    size = {"split_grains": n**3, "pack": 4 * n**3}
    peaks = {(f, o): call_peak_bytes(f, o, n) for f in size for o in "CF"}
    print(peaks)
    # The copy of a Fortran-order input is the call's only difference.
    for f, nbytes in size.items():
        extra = peaks[(f, "F")] - peaks[(f, "C")]
        assert 0.8 * nbytes < extra < 1.25 * nbytes, (f, extra, nbytes)
    # pack on labels without grains allocates little besides a copy.
    assert peaks[("pack", "C")] < 0.1 * size["pack"], peaks


def test_grain_tables_are_dataframes_and_round_trip_into_pack(chain):
    pd = pytest.importorskip("pandas")
    df = pd.DataFrame(chain["grains"])
    assert list(df.columns)[:4] == ["id", "voxel_count", "volume_m3", "mass_kg"]
    # DataFrames go back in and give the same packing.
    packing, _ = snowpen.pack(chain["labels"], df, pd.DataFrame(chain["bonds"]), chain["voxel_um"],
                              progress=False, **CONFIG["packing"])
    same_bits(packing["spheres"]["r_m"], chain["packing"]["spheres"]["r_m"])


def test_pack_gives_the_cli_packing_directory(chain, results):
    d = results("packing")
    p = chain["packing"]
    for table, file in [("spheres", "spheres.csv"), ("bonds", "bonds.csv"), ("clumps", "clumps.csv"),
                        ("bond_pairs", "bond_pairs.csv")]:
        ref = read_csv(d / file)
        assert len(next(iter(ref.values()))) > 0, file
        assert list(p[table]) == list(ref), file
        for col, values in ref.items():
            same_bits(p[table][col], values)
    assert chain["pack_report"] == json.loads((d / "report.json").read_text())


def test_penetrate_gives_the_cli_force_curve(chain, results):
    d = results("dem")
    ref = read_csv(d / "probe_force_binned.csv")
    assert len(ref["distance_mm"]) > 10 and np.nanmax(ref["force_N"]) > 0
    same_bits(chain["force"]["distance_mm"], ref["distance_mm"])
    same_bits(chain["force"]["force_N"], ref["force_N"])
    cli = json.loads((d / "penetration_summary.json").read_text())
    ours = dict(chain["pen_summary"])
    for s in (cli, ours):
        s.pop("files")
        # The cost guard's estimate is measured on the machine (time per sphere-step, memory).
        s.pop("cost_estimate", None)
    assert ours == cli


def test_smp_functions_give_the_cli_post_tables(chain, results):
    d = results("post")
    z, f = chain["force"]["distance_mm"], chain["force"]["force_N"]
    sn = snowpen.smp.shot_noise(z, f)
    ref = read_csv(d / "simulated_shotnoise.csv")
    for ours, theirs in [("distance_mm", "distance"), ("force_median_N", "force_median"),
                         ("lambda_per_mm", "L2012_lambda"), ("f0_N", "L2012_f0"),
                         ("delta_mm", "L2012_delta"), ("element_size_mm", "L2012_L")]:
        same_bits(sn[ours], ref[theirs])
    for fn, name in [(snowpen.smp.p2015, "P2015"), (snowpen.smp.cr2020, "CR2020")]:
        r = fn(z, f)
        ref = read_csv(d / f"simulated_{name}.csv")
        same_bits(r["distance_mm"], ref["distance"])
        same_bits(r["density_kg_m3"], ref[f"{name}_density"])
        same_bits(r["ssa_m2_per_kg"], ref[f"{name}_ssa"])


def test_run_drives_the_cache_as_the_cli_does(cli_run, config_file, tmp_path, cli):
    import subprocess

    s = snowpen.run(SYNTH64, tmp_path, config_file, voxel_size_um=VOXEL_UM, progress=False)
    names = [x["stage"] for x in s["stages"]]
    assert names == ["import", "segment", "grains", "packing", "dem", "post"]
    assert all(x["action"] == "computed" for x in s["stages"])
    # Same cache keys as the CLI's run of the same input and configuration.
    for x in s["stages"]:
        assert (cli_run / "stages" / x["stage"] / x["key"]).is_dir(), x["stage"]
    again = snowpen.run(SYNTH64, tmp_path, config_file, voxel_size_um=VOXEL_UM, progress=False)
    assert [x["action"] for x in again["stages"]] == ["reused"] * 6
    # The CLI sees the recorded run: every stage fresh.
    out = subprocess.run([str(cli), "--workdir", str(tmp_path), "status"], capture_output=True, text=True,
                         check=True).stdout
    assert out.count(" fresh") == 6, out
    # Sections given as dicts act as --set.
    s3 = snowpen.run(SYNTH64, tmp_path, config_file, voxel_size_um=VOXEL_UM, until="packing", progress=False,
                     packing={"r_min_vox": 4.0})
    assert [x["action"] for x in s3["stages"]] == ["reused", "reused", "reused", "computed"]
    assert any("r_min_vox" in r for r in s3["stages"][3]["reasons"])


def test_defaults_are_the_rust_defaults(cli):
    import subprocess
    import tomllib

    text = subprocess.run([str(cli), "config"], capture_output=True, text=True, check=True).stdout
    full = tomllib.loads(text)
    for section in ["segment", "grains", "packing", "dem", "post"]:
        assert snowpen.defaults(section) == full[section], section
