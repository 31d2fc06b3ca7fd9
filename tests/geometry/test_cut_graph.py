"""The cut graph on bordered meshes: the shortest-path tree enters each boundary loop once, so the
cut opens the surface into one disk even where the mesh's symmetry ties two paths into a loop."""
from __future__ import annotations

import numpy as np

from geometry.conformal import auto_punctures, split_boundary_chords
from geometry.cut_graph import disk_cut, mesh_edges, tree_cotree
from geometry.topology import boundary_loops, mesh_topology, remove_unreferenced


def _punctured_dome():
    """The dome sample punctured as the sphere case punctures it: two far-apart vertices on its rim,
    where the surface of revolution gives pairs of equally long paths from the root."""
    from sim.samples import sample_object

    V, F = sample_object("dome")
    p = auto_punctures(V, F)
    V, F, _ = remove_unreferenced(V, F[~np.isin(F, p).any(1)])
    return split_boundary_chords(V, F)


def test_the_tree_enters_each_boundary_loop_once():
    V, F = _punctured_dome()
    me = mesh_edges(F)
    tc = tree_cotree(V, F, me)
    loops = boundary_loops(F)
    assert len(loops) == 2
    for loop in loops:
        # the loop's vertices hanging from a vertex off the loop (or the root): one, the entry
        parent = tc.vparent[loop]
        off_loop = (parent < 0) | ~np.isin(parent, loop)
        assert off_loop.sum() == 1, (len(loop), int(off_loop.sum()))


def test_the_punctured_dome_opens_into_one_disk():
    """It raised "the cut graph does not leave a connected disk" (two vertices of each hole were
    reached by interior paths of equal length, and the tree path between them cut a piece off)."""
    V, F = _punctured_dome()
    me = mesh_edges(F)
    cut = disk_cut(V, F, me, tree_cotree(V, F, me))
    assert (cut.fparent >= 0).sum() == len(F) - 1  # every face but the root joined
    # cut open along the seams, the annulus is a disk: chi = 1 with one boundary
    assert mesh_topology(V, F)["euler"] == 0
    assert cut.cut.sum() >= 1
