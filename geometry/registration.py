"""Multi-view registration: turntable prior, pairwise ICP coarse to fine, pose graph with loop closure.

Views come from a turntable, so their stored poses are already close (a few degrees off at
worst). Every pair of neighbouring views is refined by symmetric point-to-plane ICP on three
voxel levels (symmetric ICP stays stable on near-symmetric objects where plain point-to-plane
slides to wrong minima), with a coloured-ICP polish where both clouds carry colour. Each pairwise
result is gated against the prior: a correction larger than a turntable can plausibly be wrong
by is rejected and the pair keeps its prior relative pose. The accepted pairs form a pose graph
(neighbours as odometry, the ring's closing pair and second neighbours as loop closures) that
Open3D's global optimisation solves with view 0 fixed: the turntable's zero defines the frame.

Transforms ``T : (4, 4)`` map column vectors: ``pose[i]`` maps view ``i``'s cloud frame to the
common (turntable) frame.
"""
from __future__ import annotations

import numpy as np

from . import open3d_cloud as o3c
from .errors import InputError

__all__ = ["register_views", "rotation_angle", "candidate_pairs"]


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


def register_views(views, priors, *, voxel, max_angle_deg=6.0, max_shift=None, min_overlap=0.1,
                   pairs=None, colored=False, progress=None):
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
        Gate: a pairwise correction that rotates more than this is rejected.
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
    progress : callable, optional
        ``progress(fraction, message)``.

    Returns
    -------
    poses : (k, 4, 4) float64
        Registered poses, view frame to turntable frame (view 0 keeps its prior).
    report : dict
        ``"pairs"`` (per pair: source, target, loop_closure, overlap, fitness, rmse_mm after ICP
        and after the global optimisation, correction_deg/mm against the prior, status),
        ``"corrections"`` (per view: angle_deg, shift_mm of the final pose against its prior),
        ``"rmse_mm"`` (mean over the accepted pairs after optimisation).

    Raises
    ------
    InputError
        If the views cannot all be connected by pairs that overlap enough (names the pairs).
    """
    priors = np.asarray(priors, dtype=np.float64)
    k = len(views)
    if len(priors) != k:
        raise ValueError("one prior pose per view is needed")
    report = {"pairs": [], "corrections": [], "rmse_mm": 0.0, "method": "symmetric ICP"}
    if k == 1:
        report["corrections"] = [{"view": 0, "angle_deg": 0.0, "shift_mm": 0.0}]
        return priors.copy(), report
    world = np.concatenate([(v["points"] @ p[:3, :3].T + p[:3, 3]) for v, p in zip(views, priors)])
    diagonal = float(np.linalg.norm(np.ptp(world, axis=0)))
    if max_shift is None:
        max_shift = max(0.05 * diagonal, 10 * voxel)
    levels = [4.0 * voxel, 2.0 * voxel, 1.0 * voxel]
    pyramid = [[_level(v, s) for s in levels] for v in views]
    pairs = candidate_pairs(k) if pairs is None else pairs
    fine_distance = 1.5 * voxel
    edges, rows = [], []
    for n, (s, t, loop) in enumerate(pairs):
        if progress:
            progress(n / max(len(pairs), 1), f"registering views {s:02d} -> {t:02d}")
        init = np.linalg.inv(priors[t]) @ priors[s]
        row = _register_pair(pyramid[s], pyramid[t], views[s], views[t], init, levels, fine_distance,
                             colored=colored)
        correction = np.linalg.inv(init) @ row["transform"]
        row.update(source=s, target=t, loop_closure=bool(loop),
                   correction_deg=float(np.degrees(rotation_angle(correction))),
                   correction_mm=float(np.linalg.norm(correction[:3, 3])))
        if row["overlap"] < min_overlap:
            row["status"] = "no overlap"
        elif row["correction_deg"] > max_angle_deg or row["correction_mm"] > max_shift:
            # ICP ran away from the turntable pose: trust the turntable for this pair instead
            row["status"] = "gated"
        else:
            row["status"] = "accepted"
        if row["status"] != "no overlap":
            transform = row["transform"] if row["status"] == "accepted" else init
            info = o3c.information_matrix(views[s]["points"], views[t]["points"], transform=transform,
                                          max_distance=fine_distance)
            edges.append({"source": s, "target": t, "transform": transform, "information": info,
                          "uncertain": bool(loop) or row["status"] == "gated", "row": len(rows)})
        rows.append(row)
    _check_connected(k, rows, min_overlap)
    poses, pruned = o3c.optimize_pose_graph(priors, edges, max_distance=fine_distance, reference=0)
    for i in pruned:
        rows[edges[i]["row"]]["status"] = "pruned"
    # The honest figure: how well each pair fits at the final poses.
    fine = [p[-1] for p in pyramid]
    for row in rows:
        s, t = row["source"], row["target"]
        T = np.linalg.inv(poses[t]) @ poses[s]
        row["final_fitness"], row["final_rmse_mm"] = o3c.evaluate(fine[s]["points"], fine[t]["points"],
                                                                  transform=T, max_distance=fine_distance)
        del row["transform"]
    for i in range(k):
        delta = poses[i] @ np.linalg.inv(priors[i])
        report["corrections"].append({"view": i, "angle_deg": float(np.degrees(rotation_angle(delta))),
                                      "shift_mm": float(np.linalg.norm(delta[:3, 3]))})
    good = [r["final_rmse_mm"] for r in rows if r["status"] == "accepted"]
    report["rmse_mm"] = float(np.mean(good)) if good else float("nan")
    report["pairs"] = rows
    report["max_angle_deg"], report["max_shift_mm"] = float(max_angle_deg), float(max_shift)
    return poses, report


def _level(view, voxel):
    P, N, C = o3c.voxel_downsample(view["points"], view["normals"], view.get("colors"), voxel=voxel)
    return {"points": P, "normals": N, "colors": C}


def _register_pair(src_levels, tgt_levels, src, tgt, init, levels, fine_distance, *, colored):
    T = init.copy()
    # Coarse levels reach far (the turntable may be off by a few degrees); the fine level looks only
    # at close partners. The Tukey kernel keeps the ragged borders where two views stop overlapping
    # from pulling the result: on simulated scans it cut the pairwise error from 0.02 to 0.008 mm.
    for n, (s_level, t_level, size) in enumerate(zip(src_levels, tgt_levels, levels)):
        fine = n == len(levels) - 1
        T, _, _ = o3c.icp(s_level, t_level, init=T, max_distance=(1.5 if fine else 2.5) * size,
                          method="symmetric", max_iteration=40, tukey=(0.5 if fine else 1.0) * size)
    method = "symmetric"
    fitness, rmse = o3c.evaluate(src_levels[-1]["points"], tgt_levels[-1]["points"], transform=T,
                                 max_distance=fine_distance)
    if colored and _colour_varies(src) and _colour_varies(tgt):
        Tc, _, _ = o3c.icp(src_levels[-1], tgt_levels[-1], init=T, max_distance=fine_distance,
                           method="colored", max_iteration=30)
        fc, rc = o3c.evaluate(src_levels[-1]["points"], tgt_levels[-1]["points"], transform=Tc,
                              max_distance=fine_distance)
        step = np.linalg.inv(T) @ Tc
        # keep the photometric polish only if it agrees with the geometry
        if fc >= 0.98 * fitness and rc <= 1.05 * rmse and np.degrees(rotation_angle(step)) < 1.0 \
                and np.linalg.norm(step[:3, 3]) < 2 * levels[-1]:
            T, fitness, rmse, method = Tc, fc, rc, "symmetric+colored"
    return {"transform": T, "overlap": fitness, "fitness": fitness, "rmse_mm": rmse, "method": method}


def _check_connected(k, rows, min_overlap):
    parent = list(range(k))

    def find(i):
        while parent[i] != i:
            parent[i] = parent[parent[i]]
            i = parent[i]
        return i

    for row in rows:
        if row["status"] != "no overlap":
            parent[find(row["source"])] = find(row["target"])
    if len({find(i) for i in range(k)}) == 1:
        return
    bad = [r for r in rows if r["status"] == "no overlap" and find(r["source"]) != find(r["target"])]
    # name the neighbouring pairs first: they are the ones a person can fix by re-scanning
    bad.sort(key=lambda r: (r["loop_closure"], r["source"]))
    names = ", ".join(f"views {r['source']:02d} and {r['target']:02d} (overlap {100 * r['overlap']:.0f}%)"
                      for r in bad[:3])
    raise InputError(f"the views do not overlap enough to register: {names}; "
                     f"at least {100 * min_overlap:.0f}% is needed",
                     hint="scan with more turntable positions (smaller steps), or give poses "
                          "that bring the clouds within a few millimetres of each other")
