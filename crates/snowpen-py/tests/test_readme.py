"""The README's Python example runs with the installed wheel (in a temporary directory, with the
repository's fixture) and draws its figure."""

import pathlib
import re
import subprocess
import sys

from conftest import REPO


def test_readme_python_example_runs(tmp_path):
    text = (REPO / "README.md").read_text()
    blocks = re.findall(r"```python\n(.*?)```", text, re.S)
    assert len(blocks) == 1, "the README has one complete Python example"
    code = blocks[0].replace('"fixtures/', '"' + str(REPO / "fixtures") + "/")
    out = subprocess.run([sys.executable, "-c", code], cwd=tmp_path, capture_output=True, text=True)
    assert out.returncode == 0, out.stderr
    assert re.search(r"density \d+ kg/m³, \d+ spheres, max force \S+ N", out.stdout), out.stdout
    png = pathlib.Path(tmp_path / "force.png")
    assert png.stat().st_size > 5000 and png.read_bytes()[:4] == b"\x89PNG"
