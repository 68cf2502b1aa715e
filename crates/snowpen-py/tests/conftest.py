"""Shared fixtures: the repository, the CLI binary, and one CLI run on fixtures/synth64 that the
Python calls are compared with."""

import os
import pathlib
import shutil
import subprocess

import pytest

REPO = pathlib.Path(__file__).resolve().parents[3]
SYNTH64 = REPO / "fixtures" / "synth64" / "ct.tif"
VOXEL_UM = 10.0
# Shared reference data (a copy of shared/ lies beside the repository, in CI too).
SHARED_DATA = REPO.parent / "shared" / "data"

# The run configuration of the comparison: the demo's packing and push (a short, fast push).
CONFIG = {
    "packing": {"r_min_vox": 3.0},
    "dem": {"probe_speed_m_per_s": 0.5, "target_depth_m": 3.0e-4, "snapshot_count": 4},
}


def config_toml(cfg):
    lines = []
    for section, values in cfg.items():
        lines.append(f"[{section}]")
        lines.extend(f"{k} = {v!r}" for k, v in values.items())
    return "\n".join(lines) + "\n"


def cli_binary():
    """The `snowpen` CLI: $SNOWPEN_CLI, else the workspace's debug build."""
    env = os.environ.get("SNOWPEN_CLI")
    if env:
        return pathlib.Path(env)
    target = pathlib.Path(os.environ.get("CARGO_TARGET_DIR", REPO / "target"))
    return target / "debug" / "snowpen"


@pytest.fixture(scope="session")
def cli():
    exe = cli_binary()
    if not exe.exists():
        pytest.fail(f"snowpen CLI not found at {exe}: build it (cargo build -p snowpen) or set SNOWPEN_CLI")
    return exe


@pytest.fixture(scope="session")
def config_file(tmp_path_factory):
    p = tmp_path_factory.mktemp("cfg") / "snowpen.toml"
    p.write_text(config_toml(CONFIG))
    return p


@pytest.fixture(scope="session")
def cli_run(cli, config_file, tmp_path_factory):
    """A `snowpen run` of fixtures/synth64 (the whole chain); returns its run directory."""
    wd = tmp_path_factory.mktemp("cli-run")
    subprocess.run(
        [str(cli), "--quiet", "--workdir", str(wd), "run", str(SYNTH64),
         "--voxel-size-um", str(VOXEL_UM), "--config", str(config_file)],
        check=True,
        cwd=REPO,
    )
    return wd


@pytest.fixture(scope="session")
def results(cli_run):
    """`<workdir>/results/<stage>` of the CLI run."""
    return lambda stage: cli_run / "results" / stage


@pytest.fixture()
def in_repo(monkeypatch):
    monkeypatch.chdir(REPO)
    return REPO


def need(path):
    if not path.exists():
        pytest.fail(f"reference data missing: {path} (see shared/data/SOURCES.md)")
    return path


__all__ = ["REPO", "SYNTH64", "VOXEL_UM", "CONFIG", "SHARED_DATA", "need", "shutil"]
