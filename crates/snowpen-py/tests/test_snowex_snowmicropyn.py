"""issue #22 item 2 against an independent program: the `validation_snowex` example (built by
`cargo test`) run afresh on the SnowEx pit 2S7 data, its SMP surface/ground and per-layer
statistics compared with snowmicropyn's own detection (against the example's
`surface_snowmicropyn_mm`, the same rule) and derivatives (with the example's markers)
(`crates/snowpen-lab/scripts/snowex_snowmicropyn.py`)."""

import importlib.util
import os
import pathlib
import subprocess

import pytest

from conftest import REPO, SHARED_DATA, need

pytest.importorskip("snowmicropyn")


def test_snowex_markers_and_layer_statistics_are_snowmicropyn_s(tmp_path):
    target = pathlib.Path(os.environ.get("CARGO_TARGET_DIR", REPO / "target"))
    exe = target / "debug" / "examples" / "validation_snowex"
    if not exe.exists():
        pytest.fail(f"{exe} not built: cargo build -p snowpen-lab --example validation_snowex")
    data = need(SHARED_DATA / "snowex_2s7_smp_microct")
    subprocess.run([str(exe), "--data", str(data), "--docs", str(tmp_path)], check=True,
                   capture_output=True)
    spec = importlib.util.spec_from_file_location(
        "snowex_snowmicropyn", REPO / "crates/snowpen-lab/scripts/snowex_snowmicropyn.py")
    mod = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(mod)
    markers, worst, skipped = mod.compare(data, tmp_path)
    assert len(markers) == 3
    for name, (ours, theirs) in markers.items():
        assert ours == theirs, name
    # snowmicropyn >= 1.3 zeroes windows below 1 mN; with the sustained surface no layer holds
    # one (from snowmicropyn's surface the top 30 mm of 1257, in air, did).
    assert skipped == set(), skipped
    assert set(worst) >= {"lambda_per_mm", "f0_N", "delta_mm", "P2015_density_kg_m3",
                          "P2015_ssa_m2_per_kg", "CR2020_density_kg_m3", "CR2020_ssa_m2_per_kg"}
    for name, (_, rel) in worst.items():
        assert rel < 1e-9, (name, rel)
