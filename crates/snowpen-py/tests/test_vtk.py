"""The ParaView files of the CLI's dem stage read by VTK itself (the `vtk` package): the `.pvd`
collection with VTK's XML parser, every `.vtu` with `vtkXMLUnstructuredGridReader`; point
counts, cell types, field names (units in the names) and time values checked against the run's
packing and summary."""

import json

import numpy as np
import pytest

vtk = pytest.importorskip("vtk")
from vtk.util.numpy_support import vtk_to_numpy  # noqa: E402

from test_stages import read_csv  # noqa: E402


def read_pvd(path):
    """(timestep, part, file) of every DataSet of a .pvd, parsed by VTK's XML parser."""
    parser = vtk.vtkXMLDataParser()
    parser.SetFileName(str(path))
    assert parser.Parse() == 1, f"VTK cannot parse {path}"
    root = parser.GetRootElement()
    assert root.GetName() == "VTKFile" and root.GetAttribute("type") == "Collection"
    coll = root.GetNestedElement(0)
    assert coll.GetName() == "Collection"
    out = []
    for i in range(coll.GetNumberOfNestedElements()):
        e = coll.GetNestedElement(i)
        assert e.GetName() == "DataSet"
        out.append((float(e.GetAttribute("timestep")), int(e.GetAttribute("part")), e.GetAttribute("file")))
    return out


def read_vtu(path):
    r = vtk.vtkXMLUnstructuredGridReader()
    r.SetFileName(str(path))
    r.Update()
    assert r.GetErrorCode() == 0, f"VTK error reading {path}"
    g = r.GetOutput()
    assert g.GetNumberOfPoints() > 0, f"{path}: no points"
    return g


def arrays(data):
    return {data.GetArrayName(i): data.GetArray(i) for i in range(data.GetNumberOfArrays())}


def test_every_vtu_and_pvd_of_the_dem_stage_reads_in_vtk(results):
    d = results("dem")
    summary = json.loads((d / "penetration_summary.json").read_text())
    entries = read_pvd(d / "penetration.pvd")
    vtus = sorted(p.name for p in d.glob("*.vtu"))
    # The collection lists every VTU written, each once.
    assert sorted(f for _, _, f in entries) == vtus and len(vtus) >= 6

    times = sorted({t for t, _, _ in entries})
    assert len(times) >= 2
    assert times[0] >= 0.0 and times[-1] <= summary["simulated_time_s"] * (1 + 1e-12)
    assert all(b > a for a, b in zip(times, times[1:]))
    for t in times:  # one spheres, bonds and probe part per time
        assert sorted(p for tt, p, _ in entries if tt == t) == [0, 1, 2]

    radii = np.sort(read_csv(results("packing") / "spheres.csv")["r_m"])
    for t, part, f in entries:
        g = read_vtu(d / f)
        n = g.GetNumberOfPoints()
        types = {g.GetCellType(i) for i in range(g.GetNumberOfCells())}
        if part == 0:
            assert n == g.GetNumberOfCells() == summary["spheres"], f
            assert types == {vtk.VTK_VERTEX}
            pd = arrays(g.GetPointData())
            assert set(pd) == {"radius_m", "clump_id", "velocity_m_per_s"}, f
            assert pd["velocity_m_per_s"].GetNumberOfComponents() == 3
            r = np.sort(vtk_to_numpy(pd["radius_m"]))
            # Radii are the packing's [m] (each sphere once per periodic copy).
            copies = len(r) // len(radii)
            assert copies * len(radii) == len(r)
            assert np.array_equal(r, np.sort(np.repeat(radii, copies)))
            pts = vtk_to_numpy(g.GetPoints().GetData())
            assert np.all(np.abs(pts) < 0.1), "positions are in metres"
        elif part == 1:
            assert g.GetNumberOfCells() == summary["bonds"], f
            assert types <= {vtk.VTK_LINE}
            cd = arrays(g.GetCellData())
            assert set(cd) == {"force_n", "state"}, f
            state = vtk_to_numpy(cd["state"])
            assert set(np.unique(state)) <= {0, 1}
            assert np.all(vtk_to_numpy(cd["force_n"]) >= 0)
        else:
            assert types == {vtk.VTK_TRIANGLE} and n >= 4, f
    # Broken bonds at the last time agree with the summary.
    last = [f for t, p, f in entries if p == 1 and t == times[-1]][0]
    state = vtk_to_numpy(arrays(read_vtu(d / last).GetCellData())["state"])
    assert int(state.sum()) == summary["broken_bonds"]
