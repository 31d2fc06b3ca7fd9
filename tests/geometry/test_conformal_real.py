"""The shared real meshes: every one maps, with the topology and case of index.json."""

import numpy as np
import pytest

from geometry.conformal import conformal_map
from geometry.quality import conformality
from tests.shared_data import mesh_index, needs_shared_meshes, shared_mesh

INDEX = mesh_index()
CASE = {(0, 1): "quad", (0, 2): "annulus", (1, 0): "torus", (0, 0): "sphere"}


@needs_shared_meshes
@pytest.mark.parametrize("name", sorted(INDEX))
def test_real_mesh(name):
    entry = INDEX[name]
    V, F, _ = shared_mesh(name)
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
