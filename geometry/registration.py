"""Multi-view registration: turntable prior (or none), pairwise ICP coarse to fine, pose graph.

Views come from a turntable, so their stored poses are already close (a few degrees off at
worst). Every pair of neighbouring views is refined by symmetric point-to-plane ICP (Gauss-Newton
on Rusinkiewicz's symmetric objective, a Tukey kernel, three voxel levels coarse to fine) with
the turntable pose as a prior term: on a surface of revolution Open3D's own symmetric ICP slid
20 to 80 degrees along the symmetry (measured on the simulator's ring), where the prior term
keeps the pose; elsewhere the points decide. A coloured-ICP polish is optional. Each pairwise
result is also gated: a correction larger than a turntable can plausibly be off by is rejected.
The accepted pairs form a pose graph (neighbours, the ring's closing pair and second neighbours as
loop closures) weighted by point-to-plane information matrices, together with the turntable poses
as weak edges to a fixed node that stands for the turntable frame, and Open3D's global
optimisation solves it: the result sits where the turntable's angles agree best.

Views without a turntable (each in its own camera frame) have no prior to start from:
:func:`register_views_free` finds the starting poses from the geometry
(:mod:`geometry.coarse_registration`: FPFH features and RANSAC), refines them with the same
symmetric ICP without the prior term, and joins the views by a spanning tree of the pairs that fit
to the noise and a pose graph, in the first view's frame.

Transforms ``T : (4, 4)`` map column vectors: ``pose[i]`` maps view ``i``'s cloud frame to the
common (turntable, or first view's) frame.
"""
from __future__ import annotations

import numpy as np
from scipy.spatial import cKDTree
from scipy.spatial.transform import Rotation

from . import open3d_cloud as o3c
from .coarse_registration import coarse_align, coarse_voxel, describe, distinct_poses
from .errors import InputError

__all__ = ["register_views", "register_views_free", "free_pairs", "rotation_angle", "candidate_pairs",
           "prior_icp", "prior_information"]


def rotation_angle(T):
    """The rotation angle (rad) of a rigid transform's rotation part."""
    R = np.asarray(T)[:3, :3]
    return float(np.arccos(np.clip((np.trace(R) - 1) / 2, -1.0, 1.0)))


def candidate_pairs(k):
    """Pairs ``(source, target, loop_closure)`` of a turntable ring of ``k`` views.

    Neighbours ``(i + 1, i)`` are odometry; the ring's closing pair ``(0, k - 1)`` and the second
    neighbours ``(i + 2, i)`` are loop closures (uncertain edges the optimiser may prune).
    """
    pairs = [(i + 1, i, False) for i in range(k - 1)]
    if k > 2:
        pairs.append((0, k - 1, True))
    if k > 4:
        pairs += [((i + 2) % k, i, True) for i in range(k)]
    return pairs


def _colour_varies(view):
    C = view.get("colors")
    return C is not None and len(C) > 0 and float(np.std(C, axis=0).max()) > 0.03


def register_views(views, priors, *, voxel, max_angle_deg=8.0, max_shift=None, min_overlap=0.1,
                   pairs=None, colored=False, prior_sigma_deg=(0.5, 0.5, 2.0), prior_sigma_mm=1.0,
                   names=None, progress=None, calibrated=False):
    """Register filtered views to each other, starting from their prior (turntable) poses.

    Parameters
    ----------
    views : list of dict
        Filtered views (``"points"``, ``"normals"``, optional ``"colors"``), each in its own frame.
    priors : (k, 4, 4) float
        Prior poses, view frame to turntable frame.
    voxel : float
        The finest voxel (mm); ICP runs at ``4, 2, 1`` times it.
    max_angle_deg : float
        Gate: a pairwise correction that rotates more than this is rejected (two views each a
        few degrees off can be 8 apart; runaway ICP slides tens of degrees).
    max_shift : float, optional
        Gate: a pairwise correction that shifts more than this (mm) is rejected. Default 5% of the
        object's diagonal, at least 10 voxels.
    min_overlap : float
        A pair whose share of source points with a partner within 1.5 fine voxels is below
        this does not overlap enough to register.
    pairs : list of (int, int, bool), optional
        ``(source, target, loop_closure)``; default :func:`candidate_pairs`.
    colored : bool
        Polish with coloured ICP where both views carry colour and keep the polish where it agrees
        with the geometry. Off by default: on simulated scans with a smooth albedo it made the
        pairwise error worse (0.03 to 0.4 mm) than symmetric ICP alone.
    prior_sigma_deg : (3,) float
        How far (standard deviation, degrees) the turntable poses may be off about the x, y and z
        (turntable) axes; the priors enter the pose graph with this weight.
    prior_sigma_mm : float
        The same for their translation.
    names : list of str, optional
        How errors name the views (default ``view 00``, ``view 01``, ...).
    progress : callable, optional
        ``progress(fraction, message)``.
    calibrated : bool
        The priors are a calibrated turntable's poses (``rig scan`` on a rig that knows its
        turntable axis), right to the turntable's accuracy whatever the views' overlap. Views
        that overlap too little (below ``min_overlap``) to be refined are then merged on their
        priors as they are, and the report says so (``"unrefined"``, ``"warnings"``), instead of
        being refused. Without it (priors that only start the search: identities, poses from
        elsewhere) such views are refused.

    Returns
    -------
    poses : (k, 4, 4) float64
        Registered poses, view frame to turntable frame.
    report : dict
        ``"pairs"`` (per pair: source, target, loop_closure, overlap, fitness and rmse_mm
        (point-to-plane) after pairwise ICP, final_fitness and final_rmse_mm at the optimised
        poses, correction_deg/mm against the prior, status: accepted, gated or no overlap),
        ``"corrections"`` (per view: angle_deg, about_z_deg, shift_mm of the final pose against
        its prior), ``"rmse_mm"`` (mean final RMSE over the accepted pairs), ``"unrefined"``
        (None when the pairs join every view; else the groups of views, as lists of indices,
        that no pair overlapping enough joins: each group is placed by the calibrated priors
        alone), ``"warnings"`` (what a person should know: a merge on the priors, with the
        overlaps).

    Raises
    ------
    InputError
        If the views cannot all be connected by pairs that overlap enough (names the pairs),
        unless ``calibrated``.
    """
    priors = np.asarray(priors, dtype=np.float64)
    k = len(views)
    if len(priors) != k:
        raise ValueError("one prior pose per view is needed")
    report = {"pairs": [], "corrections": [], "rmse_mm": 0.0, "unrefined": None, "warnings": []}
    if k == 1:
        report["corrections"] = [{"view": 0, "angle_deg": 0.0, "about_z_deg": 0.0, "shift_mm": 0.0}]
        report["rmse_mm"] = None  # nothing to register against
        return priors.copy(), report
    # Work in the common frame: every view moved by its prior, so that the prior's uncertainty (a
    # turntable angle is a rotation about the turntable's z axis) is expressed where it lives.
    moved = [_moved(v, T) for v, T in zip(views, priors)]
    world = np.concatenate([v["points"] for v in moved])
    diagonal = float(np.linalg.norm(np.ptp(world, axis=0)))
    if max_shift is None:
        max_shift = max(0.05 * diagonal, 10 * voxel)
    levels = [4.0 * voxel, 2.0 * voxel, 1.0 * voxel]
    pyramid = [[_level(v, size) for size in levels] for v in moved]
    trees = [[cKDTree(level["points"]) for level in view] for view in pyramid]
    pairs = candidate_pairs(k) if pairs is None else pairs
    fine_distance = 1.5 * voxel
    view_prior = prior_information(prior_sigma_deg, prior_sigma_mm)
    pair_prior = view_prior / 2.0  # both views of a pair carry a turntable error
    edges, rows = [], []
    for n, (s, t, loop) in enumerate(pairs):
        if progress:
            progress(n / max(len(pairs), 1), f"registering views {s:02d} -> {t:02d}")
        row = _register_pair(pyramid[s], pyramid[t], trees[t], views[s], views[t], levels, pair_prior,
                             colored=colored)
        correction = row["transform"]
        row.update(source=s, target=t, loop_closure=bool(loop),
                   correction_deg=float(np.degrees(rotation_angle(correction))),
                   correction_mm=float(np.linalg.norm(correction[:3, 3])))
        if row["overlap"] < min_overlap:
            row["status"] = "no overlap"
        elif row["correction_deg"] > max_angle_deg or row["correction_mm"] > max_shift:
            # the pair wants a correction no turntable is off by (a wrong minimum): leave it out
            row["status"] = "gated"
        else:
            row["status"] = "accepted"
        if row["status"] == "accepted":
            edges.append({"source": s, "target": t, "transform": correction, "information": row["information"],
                          "uncertain": False})
        del row["information"]
        rows.append(row)
    groups = _groups(k, rows)
    if len(groups) > 1:
        if not calibrated:
            _refuse_apart(rows, groups, min_overlap, names)
        # A calibrated turntable places the views already: what the overlap cannot refine stays
        # where the turntable put it (the prior edges below hold each group there), and it is said.
        report["unrefined"] = groups
        report["warnings"].append(_unrefined_warning(rows, groups, min_overlap, names))
    # The turntable poses enter the graph as well, as edges from every view to an extra, fixed
    # node: the turntable frame itself, with a turntable's uncertainty. They hold the directions
    # pairwise ICP cannot see, barely pull elsewhere, and fix the frame where the turntable's
    # angles agree best (anchoring it to view 0 would hand view 0's own angle error to every view).
    for i in range(k):
        edges.append({"source": i, "target": k, "transform": np.eye(4), "information": view_prior,
                      "uncertain": False})
    graph, _ = o3c.optimize_pose_graph(np.stack([np.eye(4)] * (k + 1)), edges, max_distance=fine_distance,
                                       reference=k)
    graph = graph[:k]
    poses = np.einsum("kij,kjl->kil", graph, priors)
    _final_fits(rows, graph, pyramid, trees, voxel)
    for row in rows:
        del row["transform"]
    for i in range(k):
        report["corrections"].append({"view": i, "angle_deg": float(np.degrees(rotation_angle(graph[i]))),
                                      "about_z_deg": float(np.degrees(np.arctan2(graph[i][1, 0], graph[i][0, 0]))),
                                      "shift_mm": float(np.linalg.norm(graph[i][:3, 3]))})
    good = [r["final_rmse_mm"] for r in rows if r["status"] == "accepted"]
    report["rmse_mm"] = float(np.mean(good)) if good else None
    # JSON has no NaN or infinity: a figure that could not be measured is None
    report["pairs"] = [{key: (None if isinstance(v, float) and not np.isfinite(v) else v) for key, v in row.items()}
                       for row in rows]
    report["max_angle_deg"], report["max_shift_mm"] = float(max_angle_deg), float(max_shift)
    return poses, report


def _final_fits(rows, poses, pyramid, trees, voxel):
    """The honest figure: how well each pair fits at the final poses (``final_fitness`` and
    ``final_rmse_mm`` of every row, at the finest level)."""
    for row in rows:
        s, t = row["source"], row["target"]
        T = np.linalg.inv(poses[t]) @ poses[s]
        _, row["final_fitness"], row["final_rmse_mm"], _ = prior_icp(
            pyramid[s][-1], pyramid[t][-1], tree=trees[t][-1], init=T, max_distance=1.5 * voxel,
            tukey=0.5 * voxel, prior_info=np.zeros((6, 6)), max_iteration=0)


def prior_information(sigma_deg, sigma_mm):
    """Diagonal information of a turntable pose: rotations (rad) about x, y, z, then translations."""
    sigma = np.concatenate([np.radians(np.broadcast_to(np.asarray(sigma_deg, float), 3)),
                            np.broadcast_to(np.asarray(sigma_mm, float), 3)])
    return np.diag(1.0 / sigma ** 2)


def _moved(view, T):
    return {"points": view["points"] @ T[:3, :3].T + T[:3, 3], "normals": view["normals"] @ T[:3, :3].T,
            "colors": view.get("colors")}


def _level(view, voxel):
    P, N, C = o3c.voxel_downsample(view["points"], view["normals"], view.get("colors"), voxel=voxel)
    return {"points": P, "normals": N, "colors": C}


def _twist(delta):
    """(rotation vector, translation) of a small rigid correction, Open3D's order."""
    return np.concatenate([Rotation.from_matrix(delta[:3, :3]).as_rotvec(), delta[:3, 3]])


def _step(xi):
    T = np.eye(4)
    T[:3, :3] = Rotation.from_rotvec(xi[:3]).as_matrix()
    T[:3, 3] = xi[3:]
    return T


def prior_icp(source, target, *, max_distance, tukey, prior_info, tree=None, init=None, max_iteration=30,
              max_points=8000):
    """Symmetric point-to-plane ICP with a Tukey kernel and a pull toward the starting pose.

    Both clouds are in one frame (the turntable's); the result is the correction ``delta`` that
    moves ``source`` onto ``target``. Each Gauss-Newton step minimises
    ``sum_i w_i ((p_i - q_i) . (n_p + n_q))^2 / s^2 + xi^T L xi`` (Rusinkiewicz's symmetric
    objective, ``s = tukey / 2``) where ``xi`` is the twist of ``delta`` and ``L`` the prior's
    information: directions the geometry fixes are decided by the points, directions it cannot see
    (a surface of revolution turning about its axis, along which plain ICP slides tens of degrees)
    stay at the turntable pose.

    Parameters
    ----------
    source, target : dict
        ``"points"``, ``"normals"`` in the common frame.
    max_distance : float
        Correspondence distance (mm).
    tukey : float
        Tukey biweight scale (mm).
    prior_info : (6, 6) float
        Information of the correction's twist (rotation vector in rad, translation in mm).
    tree : scipy.spatial.cKDTree, optional
        A tree over ``target["points"]`` (built if not given).
    init : (4, 4) float, optional
        Starting correction (default identity).

    Returns
    -------
    delta : (4, 4) float64
    fitness : float
        Share of the source points with a target point within ``max_distance`` at the end.
    rmse : float
        RMS point-to-plane residual of those correspondences (mm).
    information : (6, 6) float64
        Point-to-plane information of the final correspondences, scaled by ``1 / s^2``.
    """
    P, NP = source["points"], source["normals"]
    if len(P) > max_points:  # an even subset: the solve needs thousands of rows, not a million
        pick = np.linspace(0, len(P) - 1, max_points).astype(np.int64)
        P, NP = P[pick], NP[pick]
    Q, NQ = target["points"], target["normals"]
    tree = cKDTree(Q) if tree is None else tree
    prior_info = np.asarray(prior_info, dtype=np.float64)
    sigma2 = (0.5 * tukey) ** 2
    delta = np.eye(4) if init is None else np.asarray(init, dtype=np.float64).copy()
    for iteration in range(int(max_iteration) + 1):
        p = P @ delta[:3, :3].T + delta[:3, 3]
        n_p = NP @ delta[:3, :3].T
        d, j = tree.query(p, k=1, distance_upper_bound=max_distance)
        ok = np.isfinite(d)
        fitness = float(ok.mean())
        p, n_p, q, n_q = p[ok], n_p[ok], Q[j[ok]], NQ[j[ok]]
        same_side = np.einsum("ij,ij->i", n_p, n_q) > 0.5  # partners on opposite sides of a thin wall
        p, q, n = p[same_side], q[same_side], n_p[same_side] + n_q[same_side]
        n /= np.linalg.norm(n, axis=1, keepdims=True)
        r = np.einsum("ij,ij->i", p - q, n)
        u = r / tukey
        w = np.where(np.abs(u) < 1, (1 - u ** 2) ** 2, 0.0)
        J = np.concatenate([np.cross(p, n), n], axis=1)
        H = (J * w[:, None]).T @ J / sigma2
        if len(r) < 6:
            return delta, fitness, float("inf"), np.zeros((6, 6))
        good = w > 0
        rmse = float(np.sqrt(np.mean(r[good] ** 2))) if good.any() else float("inf")
        if iteration == max_iteration:
            break
        g = (J.T @ (w * r)) / sigma2
        A = H + prior_info
        pull = prior_info @ _twist(delta) if prior_info.any() else 0.0  # no prior: no pull to compute
        scale = float(np.trace(A))
        if not scale > 0:  # no weighted partner and no prior: nothing to move toward
            break
        # a whisker of damping: without a prior, H alone is singular where the partners cannot fix
        # every direction (a flat patch)
        step = -np.linalg.solve(A + 1e-12 * scale * np.eye(6), g + pull)
        delta = _step(step) @ delta
        if np.linalg.norm(step[:3]) < 1e-7 and np.linalg.norm(step[3:]) < 1e-5:
            break
    return delta, fitness, rmse, H


def _register_pair(src_levels, tgt_levels, tgt_trees, src, tgt, levels, prior_info, *, colored):
    # Coarse levels reach far (the turntable may be off by a few degrees); the fine level looks only
    # at close partners. The Tukey kernel keeps the ragged borders where two views stop overlapping
    # from pulling the result: on simulated scans it cut the pairwise error from 0.02 to 0.008 mm.
    delta = np.eye(4)
    for n, (s_level, t_level, tree, size) in enumerate(zip(src_levels, tgt_levels, tgt_trees, levels)):
        fine = n == len(levels) - 1
        delta, fitness, rmse, info = prior_icp(s_level, t_level, tree=tree, init=delta,
                                               max_distance=(1.5 if fine else 2.5) * size,
                                               tukey=(0.5 if fine else 1.0) * size, prior_info=prior_info,
                                               max_iteration=30 if fine else 20)
    method = "symmetric point-to-plane with turntable prior"
    if colored and _colour_varies(src) and _colour_varies(tgt):
        fine_distance = 1.5 * levels[-1]
        Tc, fc, rc = o3c.icp(src_levels[-1], tgt_levels[-1], init=delta, max_distance=fine_distance,
                             method="colored", max_iteration=30)
        step = np.linalg.inv(delta) @ Tc
        # keep the photometric polish only if it agrees with the geometry
        if fc >= 0.98 * fitness and np.degrees(rotation_angle(step)) < 1.0 \
                and np.linalg.norm(step[:3, 3]) < 2 * levels[-1]:
            delta, method = Tc, method + " + colored ICP"
            _, fitness, rmse, info = prior_icp(src_levels[-1], tgt_levels[-1], tree=tgt_trees[-1], init=delta,
                                               max_distance=fine_distance, tukey=0.5 * levels[-1],
                                               prior_info=prior_info, max_iteration=0)
    return {"transform": delta, "information": info, "overlap": fitness, "fitness": fitness, "rmse_mm": rmse,
            "method": method}


def _union_find(k):
    """``(parent, find)`` of a union-find forest over ``k`` views (``parent[find(a)] = find(b)``
    joins two sets)."""
    parent = list(range(k))

    def find(i):
        while parent[i] != i:
            parent[i] = parent[parent[i]]
            i = parent[i]
        return i

    return parent, find


def _groups(k, rows):
    """The views joined by pairs that overlap enough (any status but "no overlap"), as sorted
    lists of indices, the group of view 0 first."""
    parent, find = _union_find(k)
    for row in rows:
        if row["status"] != "no overlap":
            parent[find(row["source"])] = find(row["target"])
    groups = {}
    for i in range(k):
        groups.setdefault(find(i), []).append(i)
    return sorted(groups.values())


def _across(rows, groups):
    """The pairs between two groups, the neighbouring pairs first (the ones a person can fix by
    re-scanning)."""
    group_of = {i: n for n, group in enumerate(groups) for i in group}
    across = [r for r in rows if group_of[r["source"]] != group_of[r["target"]]]
    return sorted(across, key=lambda r: (r["loop_closure"], r["source"]))


def _refuse_apart(rows, groups, min_overlap, names=None):
    k = sum(len(g) for g in groups)
    names = names or [f"view {i:02d}" for i in range(k)]
    pairs = ", ".join(f"{names[r['source']]} and {names[r['target']]} (overlap {100 * r['overlap']:.0f}%)"
                      for r in _across(rows, groups)[:3])
    raise InputError(f"the views do not overlap enough to register: {pairs}; "
                     f"at least {100 * min_overlap:.0f}% is needed",
                     hint="scan with more turntable positions (smaller steps), or give poses "
                          "that bring the clouds within a few millimetres of each other")


def _unrefined_warning(rows, groups, min_overlap, names=None):
    """What a merge on the calibrated poses says: which views, the overlaps, what to do."""
    k = sum(len(g) for g in groups)
    names = names or [f"view {i:02d}" for i in range(k)]
    overlaps = [100 * r["overlap"] for r in _across(rows, groups)]
    if not overlaps:  # pairs were given, and none between the groups
        figure = "not measured: no pair between them was tried"
    else:
        low, high = min(overlaps), max(overlaps)
        figure = f"{low:.0f}%" if round(low) == round(high) else f"{low:.0f}% to {high:.0f}%"
    if all(len(g) == 1 for g in groups):
        who = "the views overlap"
        what = "every view is merged on its turntable pose"
    else:
        who = "; ".join(" + ".join(names[i] for i in g) for g in groups)
        who = f"the views fall into {len(groups)} groups ({who}) that overlap"
        what = "each group is merged on the turntable's poses"
    return (f"{who} too little to refine the calibrated turntable poses by ICP (overlap {figure}; "
            f"at least {100 * min_overlap:.0f}% is needed): {what} as it is, unrefined, so the merge "
            f"is only as good as the turntable's calibration; scan with more turntable positions "
            f"(smaller steps) to refine it")


# --- views without a turntable: registration alone -------------------------------------------

def free_pairs(k, *, all_pairs_up_to=8):
    """Pairs ``(source, target, loop_closure)`` to try when no turntable says which views meet.

    Views moved by hand need not overlap their neighbours in the order they were taken, so every
    pair is tried while that stays cheap (28 pairs at 8 views); beyond, neighbours in order and
    the pairs :func:`candidate_pairs` adds. ``loop_closure`` here only marks the pairs beyond the
    first neighbours; which edges hold the graph together is decided from the fits.
    """
    if k <= all_pairs_up_to:
        return [(s, t, s != t + 1) for s in range(1, k) for t in range(s)]
    return candidate_pairs(k)


#: Feature scales of the free registration: (voxel as a multiple of the coarse voxel, FPFH radius
#: in voxels). Pooling two scales' RANSAC candidates found the true pose of every neighbouring
#: pair of the test views; each scale alone missed one pair in five (an FPFH radius of 4 to 5
#: voxels matched best, 7 worse).
FEATURE_SCALES = ((1.0, 4.0), (1.3, 5.0))


def register_views_free(views, *, voxel, coarse_voxel_mm=None, min_overlap=0.15, max_rmse=None,
                        pairs=None, seed=0, names=None, progress=None, feature_scales=FEATURE_SCALES):
    """Register views that carry no pose prior: FPFH + RANSAC, fine ICP, a pose graph.

    Each view is in its own frame (a camera's, as ``rig scan`` writes views taken without a
    turntable). For every pair of :func:`free_pairs`, :func:`geometry.coarse_registration.coarse_align`
    proposes a few poses from feature matches; each is refined by symmetric point-to-plane ICP
    (:func:`prior_icp` with no prior pull, three voxel levels) and the one whose points then fit
    best wins. A pair is accepted if it overlaps by ``min_overlap`` and fits to ``max_rmse``. A
    maximum spanning tree of the accepted pairs (by overlap) gives every view a starting pose;
    pairs off the tree that disagree with it by more than a wrong minimum would are left out, and
    Open3D's pose-graph optimisation spreads what remains. The first view's frame is the common
    frame (its pose is the identity).

    Parameters
    ----------
    views : list of dict
        Filtered views (``"points"`` (n, 3), ``"normals"`` (n, 3) oriented toward the camera),
        each in its own frame.
    voxel : float
        The merge's voxel (mm). ICP runs at ``4, 2, 1`` times the larger of it and half the
        coarse voxel: finer samples than that only cost time (a RANSAC start refined at half its
        voxel already fits to a few hundredths of a millimetre).
    coarse_voxel_mm : float, optional
        Voxel of the features; default from the views' size (the median of
        :func:`geometry.coarse_registration.coarse_voxel` over the views), at least twice ``voxel``.
    min_overlap : float
        Least share of a view's fine points that must fit the other view's surface (within 1.5
        voxels, point-to-plane within half a voxel, normals agreeing) for the pair to count.
    max_rmse : float, optional
        Largest point-to-plane RMSE (mm) of an accepted pair; default the pair's on-surface
        tolerance, three standard deviations of the two views' own noise (on the test scans
        right pairs fit to 0.02 to 0.05 mm with a tolerance of 0.09 mm, wrong ones to 0.2 to
        0.3 mm).
    pairs : list of (int, int, bool), optional
        Default :func:`free_pairs`.
    seed : int
        Seed of the RANSAC sampler: the same views register the same way on every run.
    names : list of str, optional
        How errors name the views.
    progress : callable, optional
        ``progress(fraction, message)``.
    feature_scales : sequence of (float, float)
        ``(voxel factor, radius factor)`` per feature scale; the RANSAC candidates of all scales
        compete in the fine ICP.

    Returns
    -------
    poses : (k, 4, 4) float64
        View frame to the first view's frame; ``poses[0]`` is the identity.
    report : dict
        ``"method"`` ("free"), ``"frame"`` (the first view's), ``"pairs"`` (per pair: source, target,
        loop_closure, coarse (per feature scale: voxel_mm, matches, hypotheses, candidates with
        their inliers, fitness, rmse_mm; ``starts``, the distinct poses of all scales refined by
        ICP, and ``chosen``: the start that won, its scale, candidate index and RANSAC figures
        inliers, fitness, rmse_mm; None without any), overlap, fitness, rmse_mm after fine ICP,
        final_fitness, final_rmse_mm at the optimised poses, angle_deg (the relative turn) and
        shift_mm (how far the source's centroid lands from the target's), on_surface_tolerance_mm,
        in_tree, status: accepted, no overlap, poor fit or inconsistent), ``"corrections"`` (per
        view: angle_deg, shift_mm: its turn against the first view and the distance of the
        centroids),
        ``"rmse_mm"``, ``"timings_s"`` (features, coarse, fine, graph).

    Raises
    ------
    InputError
        If the accepted pairs do not join all views (names the views left apart and the pairs
        that came closest).
    """
    import time

    k = len(views)
    names = names or [f"view {i:02d}" for i in range(k)]
    report = {"method": "free", "frame": f"{names[0]} (its camera frame)", "pairs": [], "corrections": [],
              "rmse_mm": None, "timings_s": {}}
    if k == 1:
        report["corrections"] = [{"view": 0, "angle_deg": 0.0, "shift_mm": 0.0}]
        return np.eye(4)[None].copy(), report
    timings = dict.fromkeys(("features", "coarse", "fine", "graph"), 0.0)
    clock = time.perf_counter()
    if coarse_voxel_mm is None:
        coarse_voxel_mm = max(float(np.median([coarse_voxel(v["points"]) for v in views])), 2.0 * voxel)
    voxel = max(float(voxel), 0.5 * coarse_voxel_mm)
    # Work with every view centred on its own centroid: a camera frame's origin is hundreds of
    # millimetres from the points, where ICP's rotation columns (p x n) dwarf its shift columns and
    # the normal equations lose digits; and the relative shifts reported then mean something.
    centres = [np.mean(v["points"], axis=0) for v in views]
    views = [_moved(v, _shift(-c)) for v, c in zip(views, centres)]
    described = [[describe(v, voxel=factor * coarse_voxel_mm, radius_factor=radius) for v in views]
                 for factor, radius in feature_scales]
    levels = [4.0 * voxel, 2.0 * voxel, 1.0 * voxel]
    pyramid = [[_level(v, size) for size in levels] for v in views]
    trees = [[cKDTree(level["points"]) for level in view] for view in pyramid]
    noise = [[_roughness(level, tree) for level, tree in zip(view, view_trees)]
             for view, view_trees in zip(pyramid, trees)]
    timings["features"] = time.perf_counter() - clock
    pairs = free_pairs(k) if pairs is None else pairs
    rows, results = [], {}
    for n, (s, t, loop) in enumerate(pairs):
        if progress:
            progress(n / max(len(pairs), 1), f"registering views {s:02d} -> {t:02d} (no turntable)")
        clock = time.perf_counter()
        found = [coarse_align(scale[s], scale[t], seed=seed) for scale in described]
        starts = np.concatenate([f[0] for f in found])
        origin = [(scale, c) for scale, f in enumerate(found) for c in range(len(f[0]))]
        # the scales often find the same pose: refine each pose once
        keep = distinct_poses(starts, centre=np.zeros(3), shift=3.0 * coarse_voxel_mm)
        starts, origin = starts[keep], [origin[i] for i in keep]
        coarse = {"scales": [f[1] for f in found], "starts": int(len(starts))}
        timings["coarse"] += time.perf_counter() - clock
        clock = time.perf_counter()
        best = _best_start(starts, pyramid[s], pyramid[t], trees[t], levels, noise[s], noise[t],
                           max_rmse=max_rmse)
        timings["fine"] += time.perf_counter() - clock
        row = {"source": s, "target": t, "loop_closure": bool(loop), "coarse": coarse,
               "method": "FPFH + RANSAC, then symmetric point-to-plane ICP without a prior"}
        if best is None:
            row.update(overlap=0.0, fitness=0.0, rmse_mm=None, angle_deg=None, shift_mm=None, status="no overlap")
            coarse["chosen"] = None
        else:
            c, delta, fit, info = best
            scale, candidate = origin[c]
            # the RANSAC figures of the start that won, beside the fine ones of the row
            coarse["chosen"] = {"scale": scale, "candidate": candidate,
                                **found[scale][1]["candidates"][candidate]}
            row.update(overlap=fit["overlap"], fitness=fit["fitness"], rmse_mm=fit["rmse_mm"],
                       on_surface_tolerance_mm=fit["tolerance_mm"],
                       angle_deg=float(np.degrees(rotation_angle(delta))),
                       shift_mm=float(np.linalg.norm(delta[:3, 3])))
            if fit["overlap"] < min_overlap:
                row["status"] = "no overlap"
            elif not fit["rmse_mm"] <= (fit["tolerance_mm"] if max_rmse is None else max_rmse):
                row["status"] = "poor fit"
            else:
                row["status"] = "accepted"
                results[(s, t)] = (delta, info)
        rows.append(row)
    clock = time.perf_counter()
    tree_edges = _spanning_tree(k, rows)
    _check_joined(k, rows, tree_edges, min_overlap, names)
    initial = _tree_poses(k, tree_edges, results)
    edges = []
    fine_distance = 1.5 * voxel
    for row in rows:
        s, t = row["source"], row["target"]
        row["in_tree"] = (s, t) in tree_edges
        if row["status"] != "accepted":
            continue
        delta, info = results[(s, t)]
        if not row["in_tree"]:
            # a pair off the tree must agree with the tree's poses up to the drift a few pairs
            # can gather; a wrong minimum disagrees by tens of degrees
            off = np.linalg.inv(initial[t] @ delta) @ initial[s]
            if np.degrees(rotation_angle(off)) > 5.0 or np.linalg.norm(off[:3, 3]) > 10 * voxel:
                row["status"] = "inconsistent"
                continue
        edges.append({"source": s, "target": t, "transform": delta, "information": info,
                      "uncertain": not row["in_tree"]})
    poses, _ = o3c.optimize_pose_graph(initial, edges, max_distance=fine_distance, reference=0)
    poses = np.einsum("ij,kjl->kil", np.linalg.inv(poses[0]), poses)  # the first view's frame, exactly
    _final_fits(rows, poses, pyramid, trees, voxel)
    timings["graph"] = time.perf_counter() - clock
    report["corrections"] = [{"view": i, "angle_deg": float(np.degrees(rotation_angle(T))),
                              "shift_mm": float(np.linalg.norm(T[:3, 3]))} for i, T in enumerate(poses)]
    # back from the centred frames: x_0 = c_0 + pose (x_i - c_i)
    poses = np.stack([_shift(centres[0]) @ T @ _shift(-c) for T, c in zip(poses, centres)])
    poses[0] = np.eye(4)  # exactly: c_0 - c_0 leaves a rounding residue
    good = [r["final_rmse_mm"] for r in rows if r["status"] == "accepted"]
    report["rmse_mm"] = float(np.mean(good)) if good else None
    report["pairs"] = [_json_clean(row) for row in rows]
    report["min_overlap"] = float(min_overlap)
    report["max_rmse_mm"] = None if max_rmse is None else float(max_rmse)
    report["coarse_voxel_mm"], report["seed"] = float(coarse_voxel_mm), int(seed)
    report["icp_voxel_mm"] = float(voxel)
    report["timings_s"] = {key: round(v, 3) for key, v in timings.items()}
    return poses, report


def _shift(t):
    T = np.eye(4)
    T[:3, 3] = t
    return T


def _json_clean(value):
    """JSON has no NaN or infinity: a figure that could not be measured is None."""
    if isinstance(value, dict):
        return {key: _json_clean(v) for key, v in value.items()}
    if isinstance(value, list):
        return [_json_clean(v) for v in value]
    if isinstance(value, float) and not np.isfinite(value):
        return None
    return value


def _roughness(level, tree):
    """Robust standard deviation (mm) of a view's own point-to-plane scatter at one voxel level.

    Each point against its nearest neighbour in the same view, along the neighbour's normal: the
    depth noise left after voxel averaging (the difference of two points, hence the sqrt(2)).
    Where two views are registered right their residuals are at this level; where wrong, far
    above it.
    """
    if len(level["points"]) < 3:
        return 0.0
    _, j = tree.query(level["points"], k=2)
    q, n = level["points"][j[:, 1]], level["normals"][j[:, 1]]
    r = np.einsum("ij,ij->i", level["points"] - q, n)
    return float(1.4826 * np.median(np.abs(r)) / np.sqrt(2.0))


def _on_surface_tolerance(noise_s, noise_t, size):
    """Point-to-plane residual (mm) within which a point counts as lying on the other view's surface:
    three standard deviations of the two views' noise, at least a twentieth of the voxel (the
    curvature between samples) and at most half of it."""
    return float(np.clip(3.0 * np.hypot(noise_s, noise_t), 0.05 * size, 0.5 * size))


def _best_start(starts, src_levels, tgt_levels, tgt_trees, levels, noise_s, noise_t, *, max_rmse=None,
                finalists=2):
    """Refine every RANSAC start and keep the one that lays the source on the target best.

    Every start runs ICP at the coarsest level (a few hundred points: cheap) and is scored there
    by the share of points on the other surface (within three noise standard deviations); the best
    ``finalists`` go on through the finer levels, where a pose that fits to the noise (RMSE within
    the tolerance, or ``max_rmse``) wins over one that does not, and then the same score decides.
    Scoring by closeness alone (within 1.5 voxels) picked the wrong pose on 5 of 15 test pairs: a
    wrong pose laying two rounded patches across each other comes that close over a larger area
    than the true, partial overlap; on the surface, to the noise, it does not.

    Returns
    -------
    (index, delta, fit, information) or None when there is no start.
    """
    zero = np.zeros((6, 6))
    tol = [_on_surface_tolerance(a, b, size) for a, b, size in zip(noise_s, noise_t, levels)]
    rough = []
    for c, start in enumerate(starts):
        # the coarsest level reaches farther: RANSAC's pose is a few degrees off
        delta, _, _, _ = prior_icp(src_levels[0], tgt_levels[0], tree=tgt_trees[0], init=start,
                                   max_distance=4.0 * levels[0], tukey=levels[0], prior_info=zero,
                                   max_iteration=20)
        rough.append((_fit_share(src_levels[0], tgt_levels[0], tgt_trees[0], delta, levels[0], tol[0])["overlap"],
                      c, delta))
    best = None
    fine = len(levels) - 1
    for _, c, delta in sorted(rough, key=lambda item: (-item[0], item[1]))[:finalists]:
        for n in range(1, len(levels)):
            delta, _, _, info = prior_icp(src_levels[n], tgt_levels[n], tree=tgt_trees[n], init=delta,
                                          max_distance=(1.5 if n == fine else 2.5) * levels[n],
                                          tukey=(0.5 if n == fine else 1.0) * levels[n], prior_info=zero,
                                          max_iteration=30 if n == fine else 20)
        fit = _fit_share(src_levels[fine], tgt_levels[fine], tgt_trees[fine], delta, levels[fine], tol[fine])
        # a pose that fits to the noise beats one that does not, whatever their overlaps: a wrong
        # pose can lay a smooth stretch exactly and the rest of the view beside the surface
        key = (fit["rmse_mm"] is not None and fit["rmse_mm"] <= (tol[fine] if max_rmse is None else max_rmse),
               fit["overlap"])
        if best is None or key > best[0]:
            best = (key, c, delta, fit, info)
    return None if best is None else best[1:]


def _fit_share(source, target, tree, delta, voxel, tolerance):
    """How well ``delta`` lays ``source`` on ``target``.

    ``overlap``: the share of source points with a target point within 1.5 voxels, normals within
    60 degrees and a point-to-plane residual within ``tolerance``; ``fitness``: the share within
    1.5 voxels alone; ``rmse_mm``: the RMS point-to-plane residual of the points within 1.5 voxels
    whose normals agree.
    """
    P = source["points"] @ delta[:3, :3].T + delta[:3, 3]
    N = source["normals"] @ delta[:3, :3].T
    d, j = tree.query(P, k=1, distance_upper_bound=1.5 * voxel)
    near = np.isfinite(d)
    if not near.any():
        return {"overlap": 0.0, "fitness": 0.0, "rmse_mm": None, "tolerance_mm": float(tolerance)}
    q, nq = target["points"][j[near]], target["normals"][j[near]]
    r = np.einsum("ij,ij->i", P[near] - q, nq)
    agree = np.einsum("ij,ij->i", N[near], nq) > 0.5
    on_surface = agree & (np.abs(r) < tolerance)
    return {"overlap": float(on_surface.sum() / len(P)), "fitness": float(near.mean()),
            "rmse_mm": float(np.sqrt(np.mean(r[agree] ** 2))) if agree.any() else None,
            "tolerance_mm": float(tolerance)}


def _spanning_tree(k, rows):
    """Accepted pairs of a maximum spanning forest by overlap (Kruskal): the best-fitting pairs
    that join every view, with no cycle a wrong pair could bend."""
    parent, find = _union_find(k)
    chosen = set()
    for row in sorted((r for r in rows if r["status"] == "accepted"), key=lambda r: -r["overlap"]):
        a, b = find(row["source"]), find(row["target"])
        if a != b:
            parent[a] = b
            chosen.add((row["source"], row["target"]))
    return chosen


def _tree_poses(k, tree_edges, results):
    """Poses (view to the first view's frame) composed along the spanning tree from view 0."""
    poses = [None] * k
    poses[0] = np.eye(4)
    todo = [0]
    while todo:
        i = todo.pop()
        for (s, t) in tree_edges:
            delta = results[(s, t)][0]  # p_t = delta p_s, so pose_s = pose_t delta
            if t == i and poses[s] is None:
                poses[s] = poses[t] @ delta
                todo.append(s)
            elif s == i and poses[t] is None:
                poses[t] = poses[s] @ np.linalg.inv(delta)
                todo.append(t)
    return np.stack(poses)


def _why_apart(row):
    """Why a pair did not join its views, in words: its overlap, and what else was wrong."""
    text = f"overlap {100 * row['overlap']:.0f}%"
    if row["status"] == "poor fit":
        # the overlap of a pose that does not fit says little: say how badly it fits
        text += (f", but its best pose fits only to {row['rmse_mm']:.2f} mm against the "
                 f"{row['on_surface_tolerance_mm']:.2f} mm of the views' noise")
    elif row["status"] == "inconsistent":
        text += ", but its pose disagrees with the other pairs'"
    return text


def _check_joined(k, rows, tree_edges, min_overlap, names):
    """Raise InputError naming the views the accepted pairs leave apart from the first view."""
    joined = {0}
    grew = True
    while grew:
        grew = False
        for s, t in tree_edges:
            if (s in joined) != (t in joined):
                joined |= {s, t}
                grew = True
    if len(joined) == k:
        return
    apart = [i for i in range(k) if i not in joined]
    # the pairs across the split that came closest: the ones to re-scan with more overlap
    across = sorted((r for r in rows if (r["source"] in joined) != (r["target"] in joined)),
                    key=lambda r: -r["overlap"])
    closest = ", ".join(f"{names[r['source']]} and {names[r['target']]} ({_why_apart(r)})" for r in across[:3])
    raise InputError(f"the views do not overlap enough to register without a turntable: "
                     f"{', '.join(names[i] for i in apart)} cannot be joined to {names[0]}; closest pairs: "
                     f"{closest}; at least {100 * min_overlap:.0f}% is needed",
                     hint="take more views, each overlapping another by a third or more of its surface, "
                          "or scan on a calibrated turntable")
