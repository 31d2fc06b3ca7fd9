"""Poisson reconstruction's trimming and depth, against known answers."""
from __future__ import annotations

import numpy as np
import pytest

from geometry.reconstruct import fair_unseen, poisson_depth, trim_surface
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


@pytest.mark.parametrize("half_u, half_v", [(0.6, 1.0), (1.2, 1.3), (np.pi, 0.9)])
def test_fair_unseen_restores_a_torus_where_no_sample_is(half_u, half_v):
    """A torus (R = 50, r = 22 mm) whose underside no sample supports (a patch, a longer one, a
    band all round) and which a reconstruction guessed 6 mm off there: faired, it is back near the
    analytic torus (measured 0.53, 0.83, 0.92 mm at most, 0.01 to 0.13 mm mean), the supported
    vertices untouched."""
    R, r = 50.0, 22.0
    u, v = (a.reshape(-1) for a in np.meshgrid(np.linspace(-np.pi, np.pi, 160, endpoint=False),
                                               np.linspace(-np.pi, np.pi, 64, endpoint=False), indexing="ij"))
    V = np.stack([(R + r * np.cos(v)) * np.cos(u), (R + r * np.cos(v)) * np.sin(u), r * np.sin(v)], 1)
    F = vs._grid_faces(160, 64)
    hidden = (np.abs(u) < half_u) & (np.abs(v + np.pi / 2) < half_v)
    normal = np.stack([np.cos(v) * np.cos(u), np.cos(v) * np.sin(u), np.sin(v)], 1)
    bulge = 6.0 * np.cos(np.pi / 2 * np.clip(np.abs(v + np.pi / 2) / half_v, 0, 1))
    guessed = V + np.where(hidden, bulge, 0.0)[:, None] * normal

    def off(X):
        return np.abs(np.hypot(np.hypot(X[:, 0], X[:, 1]) - R, X[:, 2]) - r)

    assert off(guessed).max() > 5.9  # the test means something
    X, report = fair_unseen(guessed, F, V[~hidden], max_distance=1.0)
    assert report["faired_vertices"] == hidden.sum()
    assert np.array_equal(X[~hidden], guessed[~hidden])
    assert off(X).max() <= 1.25 and off(X).mean() <= 0.2, (off(X).max(), off(X).mean())
