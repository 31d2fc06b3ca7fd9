"""Triangle quality figures against known triangles."""
from __future__ import annotations

import numpy as np
import pytest

from geometry.mesh_quality import triangle_angles, triangle_quality


def test_angles_of_known_triangles():
    V = np.array([[0, 0, 0], [1, 0, 0], [0.5, np.sqrt(3) / 2, 0], [0, 1, 0]], float)
    A = np.degrees(triangle_angles(V, np.array([[0, 1, 2], [0, 1, 3]])))
    assert A[0] == pytest.approx([60, 60, 60])
    assert A[1] == pytest.approx([90, 45, 45])
    q = triangle_quality(V, np.array([[0, 1, 2]]))
    assert q["min_angle_deg"] == pytest.approx(60)
    assert q["share_all_angles_25"] == 1.0 and q["share_obtuse"] == 0.0 and q["share_angle_below_20"] == 0.0


def test_obtuse_sliver_and_negative_cotan():
    # a flat quad split along its long diagonal: both angles opposite it are 120 degrees
    V = np.array([[0, 0, 0], [2, 0, 0], [1, 0.577, 0], [1, -0.577, 0]], float)
    F = np.array([[0, 1, 2], [1, 0, 3]])
    q = triangle_quality(V, F)
    assert q["share_obtuse"] == 1.0
    assert q["share_negative_cotan"] == 1.0  # the one interior edge: cot 120 + cot 120 < 0
    assert q["min_angle_deg"] == pytest.approx(30, abs=0.1)
    assert q["share_angle_below_20"] == 0.0 and q["share_all_angles_25"] == 1.0
