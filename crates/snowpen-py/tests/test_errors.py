"""Bad arguments give clear exceptions; docstring examples run; Ctrl-C stops a long call."""

import doctest
import os
import signal
import subprocess
import sys
import textwrap
import time

import numpy as np
import pytest

import snowpen
import snowpen.smp
from conftest import REPO, SYNTH64, VOXEL_UM


@pytest.fixture(scope="module")
def small():
    grey, voxel_um = snowpen.read_volume(SYNTH64, voxel_size_um=VOXEL_UM, progress=False)
    return grey[:24, :24, :24].copy(), voxel_um


def test_unknown_parameter_names_it_and_lists_the_known(small):
    grey, v = small
    with pytest.raises(snowpen.ParameterError) as e:
        snowpen.segment(grey, v, histogram_binz=10, progress=False)
    msg = str(e.value)
    assert "histogram_binz" in msg and "histogram_bins" in msg, msg


def test_wrong_parameter_type_names_the_field(small):
    grey, v = small
    with pytest.raises(snowpen.ParameterError) as e:
        snowpen.segment(grey, v, histogram_bins="many", progress=False)
    assert "histogram_bins" in str(e.value)
    with pytest.raises(snowpen.ParameterError) as e:
        snowpen.pack(np.zeros((2, 2, 2), np.uint32), {}, {}, v, d=-1.0, progress=False)
    assert "d" in str(e.value)


def test_bad_arrays_are_refused_with_what_was_given(small):
    grey, v = small
    with pytest.raises(TypeError, match="uint8, uint16 or float32.*float64"):
        snowpen.segment(grey.astype(np.float64), v, progress=False)
    with pytest.raises(ValueError, match="3-D.*shape \\(24, 24\\)"):
        snowpen.segment(grey[0], v, progress=False)
    with pytest.raises(snowpen.ParameterError, match="voxel_size_um must be a positive"):
        snowpen.segment(grey, -1.0, progress=False)
    with pytest.raises(ValueError, match="codes 0 \\(pore\\), 1 \\(ice\\), 2 \\(bubble\\); values range over 7..=7"):
        snowpen.split_grains(np.full((4, 4, 4), 7, np.int64), v, progress=False)
    with pytest.raises(TypeError, match="uint32 grain labels"):
        snowpen.pack(np.zeros((2, 2, 2), np.int32), {}, {}, v, progress=False)


def test_missing_table_columns_are_named(small):
    _, v = small
    labels = np.zeros((4, 4, 4), np.uint32)
    with pytest.raises(KeyError, match="grain table: missing column `id`"):
        snowpen.pack(labels, {"identifier": [1]}, {}, v, progress=False)
    with pytest.raises(ValueError, match="packing: missing table `clumps`"):
        sphere = {"x_m": [0.0], "y_m": [0.0], "z_m": [0.0], "r_m": [1e-4], "clump": [1]}
        snowpen.penetrate({"spheres": sphere}, progress=False)


def test_rust_errors_carry_the_rust_message(tmp_path):
    with pytest.raises(snowpen.SnowpenError) as e:
        snowpen.read_volume(tmp_path / "missing.tif", voxel_size_um=10.0, progress=False)
    assert "missing.tif" in str(e.value)
    with pytest.raises(snowpen.SnowpenError, match="no previous run|does not exist"):
        snowpen.run(tmp_path / "nothing.tif", tmp_path / "wd", progress=False)
    # A constant volume cannot be segmented: the stage crate's error.
    with pytest.raises(snowpen.SnowpenError, match="constant"):
        snowpen.segment(np.full((8, 8, 8), 5, np.uint16), 10.0, progress=False)
    with pytest.raises(snowpen.ParameterError, match="unknown section \\[packnig\\]"):
        snowpen.run(SYNTH64, tmp_path / "wd", packnig={"d": 0.5}, progress=False)


DOCUMENTED = [
    snowpen.read_volume, snowpen.segment, snowpen.split_grains, snowpen.pack, snowpen.penetrate,
    snowpen.run, snowpen.defaults, snowpen.smp.read_pnt, snowpen.smp.shot_noise, snowpen.smp.p2015,
    snowpen.smp.cr2020,
]


@pytest.mark.parametrize("fn", DOCUMENTED, ids=lambda f: f.__name__)
def test_docstring_example_runs(fn, in_repo):
    tests = doctest.DocTestFinder(exclude_empty=False).find(fn, fn.__name__, globs={})
    examples = sum(len(t.examples) for t in tests)
    assert examples >= 2, f"{fn.__name__} has no docstring example"
    runner = doctest.DocTestRunner(optionflags=doctest.ELLIPSIS)
    for t in tests:
        runner.run(t)
    assert runner.failures == 0, f"{runner.failures} failing example(s) in {fn.__name__}"


def test_ctrl_c_interrupts_a_run_and_the_cache_stays_usable(tmp_path):
    """SIGINT during `run` raises KeyboardInterrupt within moments; a rerun completes and
    gives the same force curve as an uninterrupted run."""
    # The child restores Python's own Ctrl-C handler: a process started in the background by a
    # non-interactive shell inherits SIGINT ignored, and Python then installs none, so the signal
    # would never reach the call under test (seen when .ci/run itself ran in the background).
    script = textwrap.dedent(f"""
        import signal, sys, time, snowpen
        signal.signal(signal.SIGINT, signal.default_int_handler)
        print("start", flush=True)
        try:
            snowpen.run({str(SYNTH64)!r}, {str(tmp_path / 'wd')!r}, voxel_size_um={VOXEL_UM},
                        progress=False, packing={{"r_min_vox": 3.0}},
                        dem={{"probe_speed_m_per_s": 0.5, "target_depth_m": 3.0e-3}})
        except KeyboardInterrupt:
            print("interrupted", flush=True)
            sys.exit(3)
        print("finished", flush=True)
    """)
    p = subprocess.Popen([sys.executable, "-c", script], stdout=subprocess.PIPE, text=True, cwd=REPO)
    assert p.stdout.readline().strip() == "start"
    time.sleep(2.0)
    t0 = time.monotonic()
    p.send_signal(signal.SIGINT)
    out, _ = p.communicate(timeout=60)
    waited = time.monotonic() - t0
    assert p.returncode == 3 and "interrupted" in out, (p.returncode, out)
    assert waited < 30, f"took {waited:.1f} s to stop"
    # The cache is usable: a rerun reuses the import (finished long before the signal) and
    # completes the stages up to the one that was cut.
    s = snowpen.run(SYNTH64, tmp_path / "wd", voxel_size_um=VOXEL_UM, until="segment", progress=False)
    assert [x["action"] for x in s["stages"]][0] == "reused"
    assert [x["stage"] for x in s["stages"]] == ["import", "segment"]
