"""Poisson reconstruction's trimming and depth, against known answers."""
from __future__ import annotations

import numpy as np

from geometry.reconstruct import poisson_depth, trim_surface
from geometry.topology import mesh_topology

from . import virtual_scan as vs


def test_trim_cuts_low_density_and_keeps_the_largest_piece():
    V, F = vs.blob(subdivisions=4)
    density = np.where(V[:, 2] < -10, 1.0, 8.0)  # the lower cap "unseen"
    density[np.argmax(V[:, 0])] = 8.0
    W, G, report = trim_surface(V, F, density, V, trim=True)
    assert W[:, 2].min() >= -10.5
    topo = mesh_topology(W, G)
    assert (topo["components"], topo["boundaries"], topo["genus"]) == (1, 1, 0)
    assert report["trimmed_vertices"] == int((V[:, 2] < -10).sum())
    W2, G2, _ = trim_surface(V, F, density, V, trim=False)
    assert len(G2) == len(F)


def test_poisson_depth():
    P = np.array([[0, 0, 0], [100, 10, 10]], float)
    assert poisson_depth(P, 110 / 256) == 8
    assert poisson_depth(P, 110 / 128) == 7
    assert poisson_depth(P, 1e-6) == 10  # capped
