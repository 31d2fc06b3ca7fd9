"""Coarse alignment of two views without any prior: FPFH features, then RANSAC over their matches.

Views scanned without a turntable (one camera, the object moved by hand between views) come each
in its own camera frame, tens of degrees and millimetres apart: ICP cannot start from there.
:func:`coarse_align` finds a starting pose from the geometry alone. Both clouds are voxel-averaged
at a coarse voxel chosen from the cloud's size, described by Open3D's FPFH histograms, matched
by mutual nearest neighbours in feature space, and RANSAC draws triples of matches, keeps those
whose triangles have the same side lengths in both clouds (a rigid motion keeps them), fits a
rotation and a shift to each (Kabsch) and scores it.

Why not Open3D's own ``registration_ransac_based_on_feature_matching``: it scores a hypothesis by
the share of the whole source cloud that lands near the target, and on the smooth, rounded
partial views of a scan the wrong poses that lay one cap over another score higher than the true
one, whose overlap is only partial (measured on 6 views of the test's lumpy mesh, with its
edge-length, distance and normal checkers and mutual filter: 0 of 15 pairs within 10 degrees at
an inlier distance of 1.5 voxels, 2 of 15 at 0.5 voxel; the shared notes saw 1 of 6 on turntable
views). Here a
hypothesis is scored by the feature matches it explains (with their normals agreeing), the
classic RANSAC score, which the true pose wins; and several distinct hypotheses are kept, so that
the caller can let a fine ICP decide between the best few. This sampler also draws from a numpy
generator with a fixed seed and is the same on every run, which Open3D's multi-threaded sampler
is not even with ``o3d.utility.random.seed`` (isl-org/Open3D#7475).

Transforms ``T : (4, 4)`` map column vectors of the source frame to the target frame.
"""
from __future__ import annotations

import numpy as np
from scipy.spatial import cKDTree

from . import open3d_cloud as o3c

__all__ = ["coarse_voxel", "describe", "coarse_align", "kabsch", "distinct_poses"]


def coarse_voxel(points, *, target_points=1500):
    """A voxel edge (mm) that leaves about ``target_points`` points of one view for the features.

    Relative to the cloud's size, not fixed in millimetres: FPFH needs each neighbourhood to hold
    a few dozen points and to span a good part of a bump, whatever the object's scale. The view's
    area is estimated as its two largest extents (a partial view of a compact object is about as
    large as its silhouette).
    """
    P = np.asarray(points, dtype=np.float64)
    a, b, _ = np.sort(np.ptp(P, axis=0))[::-1]
    return float(np.sqrt(max(a * b, 1e-12) / target_points))


def describe(view, *, voxel, radius_factor=5.0):
    """Voxel-average a filtered view and compute its FPFH features.

    Parameters
    ----------
    view : dict
        ``"points"`` (n, 3), ``"normals"`` (n, 3) oriented toward the camera.
    voxel : float
        Coarse voxel edge (mm).
    radius_factor : float
        Feature radius in voxels (5: Open3D's tutorial value; 8 and 12 matched worse on the test
        views, fewer true matches among the mutual ones).

    Returns
    -------
    dict
        ``"points"`` (m, 3), ``"normals"`` (m, 3), ``"features"`` (m, 33), ``"voxel"``.
    """
    P, N, _ = o3c.voxel_downsample(view["points"], view["normals"], voxel=voxel)
    keep = np.linalg.norm(N, axis=1) > 0.5  # opposite normals averaged away in one voxel
    P, N = P[keep], N[keep]
    return {"points": P, "normals": N, "voxel": float(voxel),
            "features": o3c.fpfh_features(P, N, radius=radius_factor * voxel, max_nn=100)}


def kabsch(A, B, w=None):
    """Least-squares rotations and shifts with ``R a + t = b``, batched.

    Parameters
    ----------
    A, B : (..., n, 3) float
        Corresponding points.
    w : (..., n) float, optional
        Weights.

    Returns
    -------
    T : (..., 4, 4) float64
    """
    A, B = np.asarray(A, np.float64), np.asarray(B, np.float64)
    w = np.ones(A.shape[:-1]) if w is None else np.asarray(w, np.float64)
    w = w / w.sum(-1, keepdims=True)
    ca = np.sum(w[..., None] * A, axis=-2)
    cb = np.sum(w[..., None] * B, axis=-2)
    # matmul, not einsum: numpy's einsum does not batch this product well (5x slower here)
    H = np.swapaxes(w[..., None] * (A - ca[..., None, :]), -1, -2) @ (B - cb[..., None, :])
    U, _, Vt = np.linalg.svd(H)
    d = np.sign(np.linalg.det(np.swapaxes(Vt, -1, -2) @ np.swapaxes(U, -1, -2)))
    D = np.zeros(H.shape)
    D[..., 0, 0] = D[..., 1, 1] = 1.0
    D[..., 2, 2] = np.where(d == 0, 1.0, d)  # no reflections
    R = np.swapaxes(Vt, -1, -2) @ D @ np.swapaxes(U, -1, -2)
    T = np.zeros(H.shape[:-2] + (4, 4))
    T[..., :3, :3] = R
    T[..., :3, 3] = cb - (R @ ca[..., None])[..., 0]
    T[..., 3, 3] = 1.0
    return T


def _mutual_matches(fs, ft):
    """Pairs ``(i, j)`` of source and target points that are each other's nearest in feature space."""
    _, a = cKDTree(ft).query(fs, k=1)
    _, b = cKDTree(fs).query(ft, k=1)
    i = np.flatnonzero(b[a] == np.arange(len(fs)))
    return i, a[i]


def coarse_align(source, target, *, voxel=None, seed=0, iterations=150000, candidates=4,
                 edge_similarity=0.9, inlier_factor=1.5, normal_angle_deg=30.0, batch=2000):
    """FPFH + RANSAC: rigid transforms that may bring ``source`` onto ``target``, best first.

    Parameters
    ----------
    source, target : dict
        Either filtered views (``"points"``, ``"normals"``) or what :func:`describe` returns (then
        ``voxel`` is theirs).
    voxel : float, optional
        Coarse voxel edge (mm); default :func:`coarse_voxel` of the larger cloud.
    seed : int
        Seed of the sampler's numpy generator: the same inputs give the same result on every run.
    iterations : int
        Triples drawn. With a share ``w`` of true matches among the mutual ones, a triple is all
        true with probability ``w^3``; the test views had ``w`` = 8% to 16%, so 150,000 triples
        hold about 80 to 600 all-true ones (and about one triple in 200 passes the edge check).
    candidates : int
        How many distinct hypotheses (at least 10 degrees or 3 voxels apart) to return.
    edge_similarity : float
        A triple is kept only if each side length in one cloud is within this ratio of the other's.
    inlier_factor : float
        A match is explained by a hypothesis when its points land within this many voxels.
    normal_angle_deg : float
        ... and their normals within this angle.
    batch : int
        Hypotheses scored at once (memory: ``batch x matches x 3`` floats).

    Returns
    -------
    transforms : (c, 4, 4) float64
        Up to ``candidates`` hypotheses, best score first, each refitted to the matches it explains.
    report : dict
        ``"voxel_mm"``, ``"matches"`` (mutual feature matches), ``"source_points"``,
        ``"target_points"`` (at the coarse voxel), ``"hypotheses"`` (triples that passed the edge
        check), and per candidate ``"inliers"`` (matches explained), ``"fitness"`` (share of the
        coarse source cloud within the inlier distance) and ``"rmse_mm"``.
    """
    if "features" not in source or "features" not in target:
        if voxel is None:
            voxel = max(coarse_voxel(source["points"]), coarse_voxel(target["points"]))
        source = describe(source, voxel=voxel)
        target = describe(target, voxel=voxel)
    voxel = float(source["voxel"])
    Ps, Ns, Pt, Nt = source["points"], source["normals"], target["points"], target["normals"]
    report = {"voxel_mm": voxel, "source_points": int(len(Ps)), "target_points": int(len(Pt)),
              "matches": 0, "hypotheses": 0, "candidates": []}
    i, j = _mutual_matches(source["features"], target["features"])
    report["matches"] = int(len(i))
    if len(i) < 3:
        return np.zeros((0, 4, 4)), report
    A, B, NA, NB = Ps[i], Pt[j], Ns[i], Nt[j]
    rng = np.random.default_rng(seed)
    pick = rng.integers(0, len(i), size=(int(iterations), 3))
    # triples of distinct, well spread matches whose triangles agree in both clouds
    ok = np.ones(len(pick), dtype=bool)
    for u, v in ((0, 1), (1, 2), (2, 0)):  # side by side: three (n, 3) arrays, not one (n, 3, 3)
        la = np.sqrt(np.sum((A[pick[:, u]] - A[pick[:, v]]) ** 2, axis=1))
        lb = np.sqrt(np.sum((B[pick[:, u]] - B[pick[:, v]]) ** 2, axis=1))
        ok &= (la > 2 * voxel) & (lb > 2 * voxel) & (np.minimum(la, lb) >= edge_similarity * np.maximum(la, lb))
    pick = pick[ok]
    report["hypotheses"] = int(len(pick))
    if not len(pick):
        return np.zeros((0, 4, 4)), report
    T = kabsch(A[pick], B[pick])
    tau2 = (inlier_factor * voxel) ** 2
    cos_max = np.cos(np.radians(normal_angle_deg))
    score = np.empty(len(T), dtype=np.int64)
    for s in range(0, len(T), batch):
        R, t = T[s:s + batch, :3, :3], T[s:s + batch, :3, 3]
        Rt = np.swapaxes(R, 1, 2)
        near = np.sum((A @ Rt + t[:, None, :] - B) ** 2, axis=2) < tau2
        agree = np.sum((NA @ Rt) * NB, axis=2) > cos_max
        score[s:s + batch] = np.sum(near & agree, axis=1)
    order = np.argsort(-score, kind="stable")
    centre = Ps.mean(0)
    tree = cKDTree(Pt)
    out = []
    for h in order[:20 * candidates]:
        if score[h] < 3 or len(out) == candidates:
            break
        # refit to every match the hypothesis explains (three points fix a pose only roughly),
        # then compare: many triples of one true pose score high, and one copy is enough
        Th = T[h]
        for _ in range(3):
            inl = (np.sum((A @ Th[:3, :3].T + Th[:3, 3] - B) ** 2, axis=1) < tau2) \
                & (np.sum((NA @ Th[:3, :3].T) * NB, axis=1) > cos_max)
            if inl.sum() < 3:
                break
            Th = kabsch(A[inl], B[inl])
        if any(_close(Th, other, centre, 10.0, 3 * voxel) for other in out):
            continue
        d, _ = tree.query(Ps @ Th[:3, :3].T + Th[:3, 3], k=1, distance_upper_bound=inlier_factor * voxel)
        near = np.isfinite(d)
        out.append(Th)
        report["candidates"].append({
            "inliers": int(score[h]), "fitness": float(near.mean()),
            "rmse_mm": float(np.sqrt(np.mean(d[near] ** 2))) if near.any() else None})
    return np.asarray(out).reshape(-1, 4, 4), report


def distinct_poses(transforms, *, centre, degrees=10.0, shift):
    """Indices of the transforms that are not the same pose as an earlier one.

    Parameters
    ----------
    transforms : (c, 4, 4) float
    centre : (3,) float
        A point of the source (its centroid): two poses are the same when their rotations agree
        within ``degrees`` and they move ``centre`` to within ``shift`` (mm) of each other.

    Returns
    -------
    keep : list of int
    """
    keep = []
    for n, T in enumerate(transforms):
        if not any(_close(T, transforms[m], centre, degrees, shift) for m in keep):
            keep.append(n)
    return keep


def _close(T1, T2, centre, degrees, shift):
    """Whether two hypotheses are the same pose: the rotations agree and so does where the source's
    centre lands (their shifts alone differ a lot when the frame's origin is far from the points)."""
    R = T1[:3, :3].T @ T2[:3, :3]
    angle = np.degrees(np.arccos(np.clip((np.trace(R) - 1) / 2, -1.0, 1.0)))
    return angle < degrees and np.linalg.norm((T1[:3, :3] - T2[:3, :3]) @ centre + T1[:3, 3] - T2[:3, 3]) < shift
