"""The shared real meshes: every one maps, with the topology and case of index.json."""
import json
from pathlib import Path

import numpy as np
import pytest

from geometry.conformal import conformal_map
from geometry.mesh_io import read_mesh
from geometry.quality import conformality

MESHES = Path(__file__).resolve().parents[2] / ".." / "shared" / "data" / "meshes"
INDEX = json.loads((MESHES / "index.json").read_text()) if (MESHES / "index.json").exists() else {}
CASE = {(0, 1): "quad", (0, 2): "annulus", (1, 0): "torus", (0, 0): "sphere"}


@pytest.mark.skipif(not INDEX, reason="shared meshes not present")
@pytest.mark.parametrize("name", sorted(INDEX))
def test_real_mesh(name):
    entry = INDEX[name]
    V, F = read_mesh(MESHES / entry["file"])
    cm = conformal_map(V, F, corners=entry.get("corners"))
    t = cm.info["topology"]
    assert (t["vertices"], t["faces"], t["euler"], t["boundaries"], t["genus"]) == (
        entry["vertices"], entry["faces"], entry["euler"], entry["boundaries"], entry["genus"])
    g, b = entry["genus"], entry["boundaries"]
    assert cm.case == CASE.get((g, b), "higher_genus" if b == 0 else "bordered")
    if cm.case == "higher_genus":
        assert int(cm.zero_multiplicities.sum()) == 2 * g - 2
    if "corners" in entry:
        assert sorted(cm.corners.tolist()) == sorted(entry["corners"])
    res = cm.info["residuals"]
    assert res["closed"] < 1e-9 and res["harmonic"] < 1e-9
    q = conformality(cm.V, cm.F, cm.uv)
    assert q["qc_median"] < 1.1
    assert np.isfinite(cm.uv).all()
