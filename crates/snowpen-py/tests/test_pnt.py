"""The simulated curve in SMP format: `simulated.pnt` of the post stage opened by snowmicropyn
itself (SLF's reader, from PyPI) gives the simulated samples within the file's quantisation, and
its P2015 equals ours; `snowpen smp` on the file gives the same samples."""

import subprocess

import numpy as np
import pytest

import snowpen.smp
from test_stages import read_csv

smp = pytest.importorskip("snowmicropyn")


def test_simulated_pnt_opens_in_snowmicropyn_with_the_simulated_samples(results):
    pnt = results("post") / "simulated.pnt"
    sim = read_csv(results("dem") / "probe_force_binned.csv")
    p = smp.Profile.load(str(pnt))
    theirs = p.samples
    ours = snowpen.smp.read_pnt(pnt)
    h = ours["header"]
    assert len(theirs) == len(sim["force_N"]) == h["force_sample_count"] > 10
    conv = h["force_conversion_n_per_count"]
    # Every force within the file's quantisation (half a count; f32 conversion) of the simulation.
    assert np.abs(theirs["force"].to_numpy() - sim["force_N"]).max() <= 0.5 * conv * (1 + 1e-6)
    assert np.array_equal(theirs["force"].to_numpy(), ours["force_N"])
    assert np.allclose(theirs["distance"].to_numpy(), sim["distance_mm"], rtol=1e-6, atol=1e-9)
    # The meaningful header fields.
    assert p.spatial_resolution == pytest.approx(0.004134, rel=1e-6)
    assert h["speed_mm_per_s"] == pytest.approx(500.0)  # dem.probe_speed_m_per_s = 0.5
    # The simulated probe's diameter (scaled to the sample), from the dem summary.
    import json
    radius_m = json.loads((results("dem") / "penetration_summary.json").read_text())["probe_radius_m"]
    tip_um = int(np.floor(2 * radius_m * 1e6 + 0.5))  # Rust's round(): half away from zero
    assert h["tip_diameter_um"] == tip_um > 0
    header, raw = smp.Pnt.load(pnt)
    H = smp.Pnt.Header
    assert header[H.COMMENT_CONTENT].value.startswith("snowpen simulation, dem ")
    assert header[H.COMMENT_LENGTH].value == len(header[H.COMMENT_CONTENT].value)
    assert header[H.SAMPLES_SPEED].value == pytest.approx(500.0)
    assert header[H.SMP_TIPDIAMETER].value == tip_um
    assert np.array_equal(raw, ours["raw"])


def shot_noise_curve(n, spacing_mm, seed):
    """A shot-noise-like force signal (ruptures of random size at random positions)."""
    rng = np.random.default_rng(seed)
    z = np.arange(n) * spacing_mm
    f = np.full(n, 0.05)
    for k in rng.choice(n, size=n // 8, replace=False):
        w = rng.integers(2, 12)
        f[k:k + w] += rng.exponential(0.08) * np.linspace(0, 1, len(f[k:k + w]))
    return z, f


def test_p2015_of_a_written_pnt_equals_snowmicropyn(tmp_path):
    z, f = shot_noise_curve(6000, 0.004134, seed=7)  # 24.8 mm: 19 P2015 windows
    path = tmp_path / "sim.pnt"
    snowpen.smp.write_pnt(path, z, f, speed_mm_per_s=20.0, comment="snowpen test")
    prof = smp.Profile.load(str(path))
    theirs = smp.params["P2015"].calc(prof.samples)
    back = snowpen.smp.read_pnt(path)
    ours = snowpen.smp.p2015(back["distance_mm"], back["force_N"])
    assert len(theirs) == len(ours["distance_mm"]) >= 15
    assert np.allclose(theirs["distance"].to_numpy(), ours["distance_mm"], rtol=0, atol=1e-9)
    d_theirs = theirs["P2015_density"].to_numpy()
    assert np.all(np.isfinite(d_theirs))
    assert np.abs(d_theirs - ours["density_kg_m3"]).max() <= 1e-6
    # Quantisation moves P2015 little: the unquantised curve gives nearly the same densities.
    direct = snowpen.smp.p2015(z, f)["density_kg_m3"]
    assert np.abs(direct - ours["density_kg_m3"]).max() < 0.5  # kg/m³


def test_snowpen_smp_round_trip_of_the_written_pnt(cli, results, tmp_path):
    pnt = results("post") / "simulated.pnt"
    subprocess.run([str(cli), "--quiet", "smp", str(pnt), "--out", str(tmp_path)], check=True)
    csv = read_csv(tmp_path / "simulated_samples.csv")
    ours = snowpen.smp.read_pnt(pnt)
    cols = list(csv)
    assert np.array_equal(csv[cols[1]], ours["force_N"])
    assert np.array_equal(csv[cols[0]], ours["distance_mm"])
