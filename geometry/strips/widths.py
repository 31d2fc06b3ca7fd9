"""A minimum strip width: where a family's leaves crowd, strips end in pairs and their neighbours widen.

A conformal map shrinks lengths by its conformal factor, so strips between evenly placed cut lines
get narrow where the factor is small (the Kitten's thin handle: 0.14 mm). No placement of the cut
lines cures it, since a leaf runs through wide and narrow parts alike. Here a family's strips are
regrouped along their length: in a *group* of four neighbouring strips ``k .. k + 3``, over the
crossing columns where one of them is narrower than the minimum, the two inner strips ``k + 1``
and ``k + 2`` end in tapered tips side by side, and the outer two widen to take their place:
``k`` across ``k, k + 1`` and ``k + 3`` across ``k + 2, k + 3`` (T-junctions, as in stripe patterns
with singularities). The cut lines ``k + 1`` and ``k + 3`` stop there; line ``k + 2`` goes on.

Why four, in pairs: in a plain weave every strip alternates over and under. A strip that ends alone
(or two strips that merge into one piece) leaves a cycle of an odd number of crossings around the
junction (the crossing strips on either side of it see one strip fewer), and an odd cycle cannot
alternate. Two strips ending side by side take one crossing from each cycle's two sides: every
cycle stays even, and over/under alternates along every strip, through the junction too.

Where a widened strip is still too narrow, the block of eight around it regroups the same way
(its outer two strips take four strips' width each, the six inside end), up to a set number of
levels, and one more for strips under the paper's minimum alone. No strip is widened where it
would stand further off the surface than the sag tolerance (measured: :func:`half_sag`) or grow
wider than a cap: there the narrow strip stays (eased apart where the strips beside it can give
it the width, :mod:`geometry.strips.pinches`), or is reported.

Even widths (:func:`even_plan`): the same regrouping, below a threshold higher than the paper's
minimum, evens a family's widths: strips narrower than ``a`` regroup, none widens past about three
times ``a``, and ``a`` is the lowest of a few tried that keeps the 95th percentile of the rungs
within three times the 5th (else the one with the least spread). Where the asked count cannot get
there (the Kitten: strips the sag keeps at 3 mm on its round parts, 30 mm ones on its flat body),
the family gets a line halfway between each two (:func:`finer_levels`): in blocks of four from an
even line these regroup into the asked strips, and where a block stays apart, an asked strip too
wide for even widths is split in two: two strips begin side by side, the mirror of two ending.

The taper: in the first sub-quad of a run the widening strip's quad goes from its narrow rung to
its wide one, and the ending strip's last quad is the triangle left beside it (a tip); in the last
sub-quad of the run the same backwards. Every piece of the surface stays covered once per family.

Everything is on a family's grid of crossing points ``G[i, line]``: ``i`` the refined levels along
the strips (the sub-quads' rungs), ``line`` the family's cut lines.
"""
from __future__ import annotations

import string

import numpy as np

__all__ = ["cell_widths", "half_sag", "plan_merges", "square_blocks", "strip_lines", "strip_segments", "merged_cells",
           "family_chains", "regroup", "inner_rungs", "width_figures", "rung_widths", "even_plan", "finer_levels",
           "merged_subdivision", "beyond_tapers", "tip_rungs", "narrowest_beyond_tapers",
           "DEFAULT_MIN_WIDTH_MM", "SPREAD_TARGET", "WIDTH_MARGIN"]

# Paper strips narrower than about 3 mm tear when woven and lose a good part of their width to the
# kerf (0.1-0.2 mm a side) and to the engraved marks (a 1 mm tick at each edge): 3 mm is the
# narrowest that weaves reliably in 80-160 g/m2 paper and card.
DEFAULT_MIN_WIDTH_MM = 3.0

# Even widths: within a family, the 95th percentile of the strips' rung widths at most this many
# times the 5th (issue 15). The regrouping aims for it; where it cannot, it takes the least spread.
SPREAD_TARGET = 3.0
# The regrouping plans on the crossing grid's chords; the rungs cut are the flattened sub-quads,
# which come out up to a few percent narrower where a cell's width varies along it (the dumbbell's
# neck: 2.96 mm rungs from cells planned at 3): so it plans for this much more than the minimum.
# At 1.06 the dumbbell's and the Sophie face's rungs under 3 mm went 2 -> 0 and 1 -> 0, nothing
# else changed by more than the figures' noise.
WIDTH_MARGIN = 1.06
# A plan's spread is measured on its rungs before the two families' blocks are made to meet and
# the quads are cut again for the widened strips; those moved it by up to 12% (the Kitten's h
# strips: 2.97 planned, 3.31 cut). Plans aim this much below the target.
PLAN_MARGIN = 0.85


def cell_widths(P, off, periodic_along: bool, periodic_across: bool):
    """The narrowest rung of every strip in every crossing column.

    Parameters
    ----------
    P : (A, L, 3) float
        The family's grid of points: ``A`` rungs along the strips (refined levels), ``L`` cut lines.
    off : (n_cols + 1,) int
        ``off[j]``: the first rung of crossing column ``j`` (:func:`geometry.strips.levels.refine_levels`).
    periodic_along, periodic_across : bool
        Closed strips; a closed family (the lines wrap around).

    Returns
    -------
    w : (n_cols, n_strips) float
        The shortest rung between each column's rungs ``off[j] .. off[j + 1]`` (inclusive). At a
        boundary (open strips) the end rung is left out where the column has others: a strip meets
        a boundary at a slant and tapers to a tip there, which is allowed.
    """
    P = np.asarray(P, float)
    A, L = P.shape[:2]
    nxt = np.roll(P, -1, axis=1) if periodic_across else P[:, 1:]
    rung = np.linalg.norm(nxt - P[:, :nxt.shape[1]], axis=-1)  # (A, n_strips)
    n_cols = len(off) - 1
    w = np.empty((n_cols, rung.shape[1]))
    for j in range(n_cols):
        r = np.arange(off[j], off[j + 1] + 1)
        r = r % A if periodic_along else r[r < A]
        if not periodic_along and len(r) > 1:
            r = r[(r != 0) & (r != A - 1)] if len(r) > 2 else r
        w[j] = rung[r].min(axis=0)
    return w


def half_sag(P, off, periodic_along: bool, periodic_across: bool, k0: int, u: int):
    """How far the surface stands off a widened strip's rungs, per column.

    The strip ``k0 .. k0 + u - 1`` widened into one: its rungs are chords from line ``k0`` to
    line ``k0 + u``; the lines between cross the surface at the same rungs. Their greatest distance
    from the chords, over the rungs of each column, is the widened strip's sag there (measured on
    the surface's own points, not estimated).

    Returns
    -------
    sag : (n_cols,) float
    """
    A, L = P.shape[:2]
    lines = np.arange(k0, k0 + u + 1)
    lines = lines % L if periodic_across else np.clip(lines, 0, L - 1)
    a, b = P[:, lines[0]], P[:, lines[-1]]
    d = b - a
    dd = np.maximum((d * d).sum(-1), 1e-300)
    r = P[:, lines[1:-1]] - a[:, None]
    along = (r * d[:, None]).sum(-1)
    dist = np.sqrt(np.maximum((r * r).sum(-1) - along ** 2 / dd[:, None], 0.0)).max(axis=1) if u > 1 else np.zeros(A)
    return _column_max(dist, off, periodic_along)


def _column_max(x, off, periodic_along):
    """The largest of ``x`` over each column's rungs ``off[j] .. off[j + 1]`` (both ends)."""
    A = len(x)
    off = np.asarray(off, np.int64)
    inner = np.maximum.reduceat(x, np.minimum(off[:-1], A - 1))
    last = x[off[1:] % A] if periodic_along else x[np.minimum(off[1:], A - 1)]
    return np.maximum(inner, last)


def plan_merges(w, min_width: float, m, periodic_along: bool, periodic_across: bool, levels: int = 2,
                max_width: float | None = None, sag=None, floor: float | None = None, phase_step: int = 1,
                trusted: int = 0, rescue: bool = True):
    """Which blocks of strips regroup over which columns (see the module docstring).

    Level 1 blocks are four strips ``k0 .. k0 + 3``: where one is narrower than ``min_width``, the
    inner two end and the outer two take a half each. Where a half is still too narrow, the block
    of eight around it (level 2) regroups the same way (its outer two strips take four strips'
    width each, the inner six end), and so on up to ``levels`` (blocks of ``2 ** (levels + 1)``).
    Blocks start at ``phase + size * q``; in a closed family that a size does not divide, they go
    on round past the last line as long as they stay clear of the first one (one block of 32 in
    48 lines: the Kitten's v strips round its tail, all narrow). The phase is the one that leaves
    the fewest cells narrower than ``min_width``, then merges the fewest. A run of one column
    whose single sub-quad could not taper both ways is widened by a column.

    Parameters
    ----------
    w : (n_cols, n_strips) float
        :func:`cell_widths`.
    min_width : float
    m : (n_cols,) int
        Sub-quads per column.
    periodic_along, periodic_across : bool
    levels : int
    max_width : float, optional
        No block regroups a column where one of its widened strips would be wider (default: three
        times ``min_width`` or twice the median of ``w``, whichever is more).
    sag : tuple, optional
        ``(sag(k0, u) -> (n_cols,), tolerance)``: nor where a widened strip would stand further
        off the surface (:func:`half_sag`).
    floor : float, optional
        The width ``narrow_cells`` and ``still_narrow`` count against (default ``min_width``):
        :func:`even_plan` regroups below a higher threshold than the paper's minimum.
    phase_step : int
        Phases tried: multiples of it (2 for a family with a line halfway between each two given
        ones, :func:`finer_levels`: its blocks of four then regroup into the given strips).
    trusted : int
        Blocks of this size skip the sag check: they regroup into the strips the placement chose
        (blocks of four from an even line, on lines halfway between the asked ones), whose sag it
        already measured its own way.
    rescue : bool
        One level more, whose blocks regroup only cells narrower than ``floor`` (the paper's
        minimum), within the looser bounds such a cell has: the sixteen strips round the Kitten's
        tail that blocks of 16 leave as halves of 2.4 mm merge in a block of 32.

    Returns
    -------
    plan : dict
        ``blocks``: list of ``(size, k0, active (n_cols,) bool)``, smallest first; ``phase``;
        ``narrow_cells`` (cells narrower than ``min_width``); ``still_narrow`` (cells whose strip,
        widened as far as the blocks go, is still narrower).
    """
    w = np.asarray(w, float)
    n_cols, n = w.shape
    sizes = [4 * 2 ** lv for lv in range(levels + bool(rescue)) if 4 * 2 ** lv <= n]
    rescuing = rescue and len(sizes) == levels + 1  # the last size only takes cells under the floor
    floor = min_width if floor is None else float(floor)
    narrow = w < min_width
    if not sizes or not narrow.any():
        few = int((w < floor).sum())
        return {"blocks": [], "phase": 0, "narrow_cells": few, "still_narrow": few}
    # The widest a widened strip may get: three times the minimum, or twice the family's median
    # width where that is more.
    cap = float(max_width) if max_width is not None else max(3.0 * min_width, 2.0 * float(np.median(w)))
    # A cell under the paper's floor regroups up to twice the even-width cap: a strip too narrow to
    # weave is worse than one a little too wide, and in a block of four the narrow strip's pair
    # across the middle line may be wide (the Kitten's 2.4 mm h strip beside 8 and 11 mm ones:
    # 25 rungs under 3 mm at one cap, 1 at twice; the Bimba's 66 -> 34, the Sophie's 18 -> 15).
    floor_cap = max(2.0 * cap, 3.0 * floor, 2.0 * float(np.median(w)))
    if sag is not None:
        sag, sag_tol = sag
    # The blocks of a size start at ``phase % size``, so what the sizes up to one do depends only on
    # the phase modulo it: each size regroups from the states of the one before, once per residue.
    # In a closed family whose count a size does not divide, the blocks start at the phase and go
    # round as long as they stay clear of the first (past the last line too): there every phase
    # up to the count gives other blocks.
    # The state: the blocks so far, the width each strip's cell has (0: ended), the cells merged.
    states, mod = {0: ([], w.copy(), 0)}, phase_step
    for size in sizes:
        half = size // 2
        grown = {}
        modulus = n if periodic_across and n % size else size
        only_floor = rescuing and size == sizes[-1]
        for residue in range(0, modulus, phase_step):
            blocks, width, merged = states[residue % mod]
            if only_floor and not ((width > 0) & (width < floor)).any():
                grown[residue] = (blocks, width, merged)
                continue
            if periodic_across:
                starts = list(range(residue, residue + n - size + 1, size))
            else:
                starts = list(range(residue, n - size + 1, size))
            if not starts:
                grown[residue] = (blocks, width, merged)
                continue
            ks = (np.asarray(starts, np.int64)[:, None] + np.arange(size)) % n  # (blocks, size)
            total = w[:, ks]  # (n_cols, blocks, size)
            lo_half, hi_half = total[:, :, :half].sum(axis=2), total[:, :, half:].sum(axis=2)
            # Not where a half would come out wider than the cap: strips that wide stand off
            # a curved surface (a block across a body's flank next to a thin handle).
            halves = np.maximum(lo_half, hi_half)
            # Nor where a widened strip would stand off the surface; but the blocks that
            # regroup into the asked strips (``trusted``) make the placement's own strips.
            if sag is not None and size != trusted:
                flat = np.stack([np.maximum(sag(k0 % n, half), sag((k0 + half) % n, half)) <= sag_tol
                                 for k0 in starts], axis=1)
            else:
                flat = np.ones((n_cols, len(starts)), bool)
            # The blocks of one size and phase are disjoint: all at once.
            sub = width[:, ks]
            active = ((sub > 0) & (sub < min_width)).any(axis=2)
            too_narrow = ((sub > 0) & (sub < floor)).any(axis=2)
            if only_floor:
                active &= too_narrow & (halves <= floor_cap) & flat
            else:
                active &= ((halves <= cap) | (too_narrow & (halves <= floor_cap))) & flat
            if not active.any():
                grown[residue] = (blocks, width, merged)
                continue
            blocks = list(blocks)
            for q in np.flatnonzero(active.any(axis=0)):
                active[:, q] = _widen_single_runs(active[:, q], m, periodic_along)
                blocks.append((size, int(starts[q] % n), active[:, q].copy()))
            sub = np.where(active[:, :, None], 0.0, sub)
            sub[:, :, 0] = np.where(active, lo_half, sub[:, :, 0])
            sub[:, :, -1] = np.where(active, hi_half, sub[:, :, -1])
            width = width.copy()
            width[:, ks] = sub
            grown[residue] = (blocks, width, merged + size * int(active.sum()))
        states, mod = grown, modulus
    best = None
    for phase in range(0, mod, phase_step):
        blocks, width, merged = states[phase]
        still = int(((width > 0) & (width < min_width)).sum())
        cost = (still, merged)
        if best is None or cost < best[0]:
            best = (cost, phase, blocks, int(((width > 0) & (width < floor)).sum()))
    _, phase, blocks, still = best
    return {"blocks": blocks, "phase": int(phase), "narrow_cells": int((w < floor).sum()), "still_narrow": still}


def _widen_single_runs(active, m, periodic_along):
    """Columns of a run: a run of one column with a single sub-quad takes its next column too
    (the previous one at an open strip's end)."""
    a = np.asarray(active, bool)
    short = np.asarray(m) < 2
    if not (a & short).any() or a.all():
        return a.copy()
    n = len(a)
    if periodic_along:
        prev = np.concatenate([a[-1:], a[:-1]])
        nxt = np.concatenate([a[1:], a[:1]])
    else:
        prev = np.concatenate([[False], a[:-1]])
        nxt = np.concatenate([a[1:], [False]])
    j = np.flatnonzero(a & ~prev & ~nxt & short)
    out = a.copy()
    if periodic_along:
        out[(j + 1) % n] = True
    else:
        out[j[j + 1 < n] + 1] = True
        out[j[(j + 1 >= n) & (j > 0)] - 1] = True
    return out


def strip_lines(blocks, n_strips: int, col, periodic_along: bool, periodic_across: bool):
    """The two cut lines bounding every strip at every rung, after the regrouping.

    Parameters
    ----------
    blocks : list of (size, k0, active (n_cols,) bool)
        Smallest first (:func:`plan_merges`).
    n_strips : int
    col : (Q,) int
        The crossing column of each sub-quad along the strips (``Q = A`` closed, ``A - 1`` open).
    periodic_along, periodic_across : bool

    Returns
    -------
    lo, hi : (n_strips, A) int
        Line indices (modulo ``n_strips`` for a closed family, whose line after the last is line 0).
        A strip absent at a rung (collapsed onto its block's middle line) has ``lo == hi``.
    """
    Q = len(col)
    A = Q if periodic_along else Q + 1
    k = np.arange(n_strips)[:, None]
    lo = np.repeat(k, A, axis=1)
    hi = lo + 1
    for size, k0, active in blocks:
        run = active[col]  # (Q,) sub-quads in the run
        if periodic_along:
            wide = run & np.roll(run, 1)  # rung r between quads r - 1 and r
        else:
            wide = np.zeros(A, bool)
            wide[1:-1] = run[:-1] & run[1:]
            wide[0], wide[-1] = run[0], run[-1]  # a run reaching the boundary ends there, wide
        mid = k0 + size // 2
        # The first strip widens up to the block's middle line, the last down to it; the inner
        # ones collapse onto it (their tips, where the run starts and ends).
        for t in range(size):
            kk = (k0 + t) % n_strips
            if t > 0:
                lo[kk, wide] = mid
            if t < size - 1:
                hi[kk, wide] = mid
    if not periodic_across:
        return lo, hi
    return lo % n_strips, hi % n_strips


def strip_segments(lo, hi, periodic_along: bool):
    """The pieces of each strip: runs of sub-quads where it has some width at one rung at least.

    Returns
    -------
    segments : list of list of (start, stop, closed)
        Per strip, sub-quad ranges ``start .. stop - 1`` (``stop`` may pass ``Q`` for a closed strip
        cut open at an absent stretch: indices are taken modulo ``Q``).
    """
    n, A = lo.shape
    Q = A if periodic_along else A - 1
    out = []
    for k in range(n):
        has = lo[k] != hi[k]  # rung with width
        nxt = np.roll(has, -1) if periodic_along else has[1:]
        present = has[:Q] | nxt[:Q]  # a quad exists unless both its rungs collapsed
        if has.all():
            out.append([(0, Q, bool(periodic_along))])
            continue
        # A closed strip is read from just after an absent quad (or from a rung with no width),
        # so no piece runs across the start.
        first = (int(np.argmin(present)) if not present.all() else int(np.argmin(has))) if periodic_along else 0
        order = (first + np.arange(Q)) % Q
        segs = []
        for i, j in _runs(present[order]):
            # A rung with no width between two quads (a run of blocks two sub-quads long, or two
            # runs meeting) is a tip of both: the piece ends there and the next one starts.
            cuts = [c for c in range(i + 1, j) if not has[order[c]]]
            for a, b in zip([i] + cuts, cuts + [j]):
                segs.append((int(order[a]), int(order[a]) + (b - a), False))
        out.append(segs)
    return out


def _runs(mask):
    """``(start, stop)`` of every run of True in a boolean array."""
    m = np.concatenate([[False], np.asarray(mask, bool), [False]])
    edges = np.flatnonzero(np.diff(m.astype(np.int8)))
    return list(zip(edges[0::2].tolist(), edges[1::2].tolist()))


def merged_cells(nv: int, nh: int, blocks_h, blocks_v):
    """The crossing cell each cell becomes part of, once both families regrouped.

    Parameters
    ----------
    nv, nh : int
    blocks_h : list of (size, k0, active (nv,) bool)
        The h family's blocks over v columns ``j``.
    blocks_v : list of (size, j0, active (nh,) bool)
        The v family's blocks over h rows ``k``.

    Returns
    -------
    rep : (nv * nh,) int
        For cell ``j * nh + k``: the cell it is merged into (its own id if none); a block's half
        is represented by the cell of the strip that widens over it.
    """
    parent = np.arange(nv * nh)

    def find(x):
        root = x
        while parent[root] != root:
            root = parent[root]
        while parent[x] != root:
            parent[x], x = root, parent[x]
        return root

    def union(keep, other):
        a, b = find(keep), find(other)
        if a != b:
            parent[b] = a

    for blocks, n, cell in ((blocks_h, nh, lambda j, k: j * nh + k), (blocks_v, nv, lambda k, j: j * nh + k)):
        for size, k0, active in blocks:
            half = size // 2
            for j in np.flatnonzero(active):
                for t in range(1, half):
                    union(cell(j, k0 % n), cell(j, (k0 + t) % n))
                for t in range(half, size - 1):
                    union(cell(j, (k0 + size - 1) % n), cell(j, (k0 + t) % n))
    return np.array([find(x) for x in range(nv * nh)], np.int64)



def square_blocks(blocks_h, blocks_v, nv: int, nh: int, ps: bool, pt: bool, may_widen=None, exposes=None):
    """Make the two families' regroupings meet in whole blocks.

    Where an h block (strips ``k0 ..``, over columns) is active on one of a v block's columns
    (its strips) and the v block on one of the h block's rows, both are made active over the
    other's whole range: merged cells then are products of a block's halves, each crossed by one
    h and one v strip. An L-shaped merge would leave a crossing between one v strip and two h
    strips. Where making them whole would widen a strip beyond what ``may_widen`` allows (too
    wide, or too far off the surface), the block that regroups fewer cells there gives up the
    overlap instead.

    Parameters
    ----------
    blocks_h, blocks_v : list of (size, k0, active)
    nv, nh : int
    ps, pt : bool
    may_widen : callable, optional
        ``may_widen(family, size, k0, columns (c,) int, floor=False) -> (c,) bool``: whether the
        block may regroup over those columns (rows); ``floor``: within the looser bounds of a
        strip under the paper's minimum. Default: anywhere.
    exposes : callable, optional
        ``exposes(family, size, k0, columns) -> int``: how many cells too narrow to weave the
        block would leave if it gave up those columns. Where both blocks would leave some, both
        grow if ``may_widen(..., floor=True)`` lets them (the Kitten's h rungs under 3 mm 5 -> 1,
        the Bimba's v 12 -> 8, the Sophie's v 3 -> 0); otherwise the block that leaves fewer
        gives way (then the one that regroups fewer cells there).

    Returns
    -------
    blocks_h, blocks_v : lists of (size, k0, active) with the activity made whole (copies).
    """
    def spans(blocks, n, periodic):
        # (blocks, n) bool: the strips each block regroups (its rows, for an h block).
        cover = np.zeros((len(blocks), n), bool)
        for b, (size, k0, _) in enumerate(blocks):
            cover[b, np.arange(k0, k0 + size) % n if periodic else np.arange(k0, min(k0 + size, n))] = True
        return cover

    act_h = np.array([a for _, _, a in blocks_h], bool).reshape(len(blocks_h), nv)
    act_v = np.array([a for _, _, a in blocks_v], bool).reshape(len(blocks_v), nh)
    rows_of_h, cols_of_v = spans(blocks_h, nh, pt), spans(blocks_v, nv, ps)
    n_rows, n_cols = rows_of_h.sum(1), cols_of_v.sum(1)
    # The pairs are visited in the same order as a double loop over (h block, v block), with the
    # test for each pair made on the activity as the pairs before it have left it; the test is
    # vectorized over the v blocks still to come and redone after each change.
    # A block can grow for one block of the other family and give way to another in turn (a block
    # nested in a larger one that grows): where the sweeps come back to a state seen before, the
    # rest is settled by giving way alone, which only takes activity away and so ends (as it does
    # after as many sweeps as four times the blocks' columns and rows).
    seen, growing = set(), True
    while True:
        state = act_h.tobytes() + act_v.tobytes()
        if state in seen or len(seen) > 4 * (nv + nh):
            growing = False
        seen.add(state)
        changed = False
        for h, (sh, k0, _) in enumerate(blocks_h):
            rows = np.flatnonzero(rows_of_h[h])
            v = 0
            while v < len(blocks_v):
                on_h = (cols_of_v[v:] & act_h[h]).sum(1)  # the h block's active columns in each v block
                on_v = act_v[v:, rows].sum(1)             # each v block's active rows in the h block
                meet = (on_h > 0) & (on_v > 0) & ~((on_h == n_cols[v:]) & (on_v == n_rows[h]))
                hit = np.flatnonzero(meet)
                if not len(hit):
                    break
                v += int(hit[0])
                sv, j0, _ = blocks_v[v]
                cols = np.flatnonzero(cols_of_v[v])
                ah, av = act_h[h], act_v[v]
                grow_h, grow_v = cols[~ah[cols]], rows[~av[rows]]
                cost_h = cost_v = None
                grow = growing and (may_widen is None or (may_widen("h", sh, k0, grow_h).all()
                                                          and may_widen("v", sv, j0, grow_v).all()))
                if growing and not grow and exposes is not None:
                    cost_h = (exposes("h", sh, k0, cols[ah[cols]]), ah[cols].sum() * sh)
                    cost_v = (exposes("v", sv, j0, rows[av[rows]]), av[rows].sum() * sv)
                    # Either way a strip would stay narrower than the paper's minimum: grow both
                    # if that keeps within the looser bounds a strip too narrow to weave may take.
                    grow = (min(cost_h[0], cost_v[0]) > 0 and may_widen("h", sh, k0, grow_h, True).all()
                            and may_widen("v", sv, j0, grow_v, True).all())
                if grow:
                    ah[cols] = True
                    av[rows] = True
                else:
                    if cost_h is None:
                        cost_h = (exposes("h", sh, k0, cols[ah[cols]]) if exposes else 0, ah[cols].sum() * sh)
                        cost_v = (exposes("v", sv, j0, rows[av[rows]]) if exposes else 0, av[rows].sum() * sv)
                    if cost_h <= cost_v:
                        ah[cols] = False  # the h block gives up the v block's columns
                    else:
                        av[rows] = False
                changed = True
                v += 1
        if not changed:
            break
    return ([(size, k0, act_h[b].copy()) for b, (size, k0, _) in enumerate(blocks_h)],
            [(size, j0, act_v[b].copy()) for b, (size, j0, _) in enumerate(blocks_v)])


def family_chains(pid, lo, hi, col, owned, rep, cell_of, periodic_along: bool, periodic_across: bool,
                  flip: bool):
    """The quad chains of one family's strips after the regrouping.

    Parameters
    ----------
    pid : (A, L) int
        Point ids of the family's grid: rung ``i`` along the strips, cut line ``l``.
    lo, hi : (n, A) int
        :func:`strip_lines`.
    col : (Q,) int
        Crossing column (row, for the v family) of every sub-quad.
    owned : (n, n_cols) bool
        Whether strip ``k`` carries the crossing at column ``j`` (False where it ends or is absent).
    rep : (n_cells,) int
        :func:`merged_cells`.
    cell_of : callable
        ``cell_of(k, j) -> cell id`` before merging (``j * nh + k`` for h, ``k * nh + j`` for v).
    periodic_along, periodic_across : bool
    flip : bool
        The v family's corner order: its first long side on the higher line.

    Returns
    -------
    chains : list of dict
        ``strip, name, span (start, stop)`` (sub-quads), ``corners (q, 4) int`` (point ids), ``quad_cell (q,)``, ``cells (c,)``,
        ``mid (c,)``, ``starts (c,)``, ``closed``, ``tips (start, end) bool`` (an end that is a
        junction's tip, not a boundary).
    """
    n, A = lo.shape
    Q = len(col)
    L = pid.shape[1]
    segs = strip_segments(lo, hi, periodic_along)
    out = []
    for k in range(n):
        for si, (a, b, closed) in enumerate(segs[k]):
            i = np.arange(a, b) % Q
            r0, r1 = i, (i + 1) % A
            l0, l1, h0, h1 = lo[k, r0], lo[k, r1], hi[k, r0], hi[k, r1]
            if periodic_across:
                l0, l1, h0, h1 = l0 % L, l1 % L, h0 % L, h1 % L
            P = pid[r0]  # (q, L)
            Pn = pid[r1]
            c_lo0, c_lo1 = P[np.arange(len(i)), l0], Pn[np.arange(len(i)), l1]
            c_hi0, c_hi1 = P[np.arange(len(i)), h0], Pn[np.arange(len(i)), h1]
            corners = (np.stack([c_hi0, c_hi1, c_lo1, c_lo0], 1) if flip
                       else np.stack([c_lo0, c_lo1, c_hi1, c_hi0], 1))
            cols = col[i]
            qcell = rep[np.array([cell_of(k, j) for j in cols])] if len(cols) else np.zeros(0, np.int64)
            own = owned[k, cols]
            # The crossings it carries, in order: consecutive quads of one merged cell are one.
            cells, starts, mids = [], [], []
            q = 0
            while q < len(i):
                e = q
                while e + 1 < len(i) and qcell[e + 1] == qcell[q]:
                    e += 1
                if own[q:e + 1].any():
                    cells.append(int(qcell[q]))
                    starts.append(q)
                    mids.append((q + e + 1) // 2)
                q = e + 1
            if closed and len(cells) > 1 and cells[0] == cells[-1]:
                cells, starts, mids = cells[:-1], starts[:-1], mids[:-1]  # one cell across the seam
            name = f"{k}" if len(segs[k]) == 1 else f"{k}{'-' + str(si + 1)}"
            out.append({"strip": k, "name": name, "span": (a, b), "corners": corners, "quad_cell": qcell,
                        "cells": np.array(cells, np.int64), "mid": np.array(mids, np.int64),
                        "starts": np.array(starts, np.int64), "closed": bool(closed),
                        "tips": (not closed and (periodic_along or a > 0), not closed and (periodic_along or b < Q))})
    return out


def regroup(grid_h, grid_v, off_s, off_t, m_h, m_v, centre_pts, nv: int, nh: int, ps: bool, pt: bool,
            min_width: float, sag_tol: float | None = None, target: float = SPREAD_TARGET, levels: int = 2,
            finer=(False, False), plan=None, chains: bool = True):
    """Both families' quad chains with no strip narrower than ``min_width`` where it can be helped.

    Parameters
    ----------
    grid_h : Crossings
        The h strips' grid: refined ``s`` levels (``len(off_s) - 1`` columns) by the h cut lines.
    grid_v : Crossings
        The v strips' grid: the v cut lines by refined ``t`` levels.
    off_s, off_t : (nv + 1,), (nh + 1,) int
        First refined level of each column (row).
    m_h, m_v : (nv,), (nh,) int
        Sub-quads per column (row).
    centre_pts : (nv * nh, 3) float
        The surface point of every cell's conformal centre (cell ``j * nh + k``).
    nv, nh : int
    ps, pt : bool
        Closed h strips (``s`` periodic), closed v strips (``t`` periodic).
    min_width : float
    sag_tol : float, optional
        No strip widens where its rungs would stand further off the surface (:func:`half_sag`).
    target : float or None
        The spread of widths within a family to aim for (:func:`even_plan`); None: regroup only
        below ``min_width``.
    levels : int
        Blocks of up to ``2 ** (levels + 1)`` strips (and one level more for strips under the
        paper's minimum, :func:`plan_merges`' ``rescue``).
    finer : (str or False, str or False)
        How the h (v) cut lines were made twice as many: ``"halfway"`` (a line halfway between each
        two asked ones, :func:`finer_levels`) or ``"placed"`` (the placement asked for twice the
        strips); their blocks then start at even lines and regroup one level further, and the
        halfway lines' blocks of four, the asked strips again, keep the placement's sag.
    plan : tuple, optional
        ``info["plan"]`` of an earlier call on the same cut lines (with other sub-quads): its
        blocks are used as they are, not planned again.
    chains : bool
        False: plan only, ``raw`` and ``centres`` None and ``info`` per family only ``spread``
        and ``side_by_side`` (and ``plan``): for comparing plans.

    Returns
    -------
    raw : list of tuple
        Chains for :func:`geometry.strips.assembly.assemble`: ``(family, index, quads3d, quad_cell, cells,
        mid, starts, closed, None, name, (start_label, end_label))``.
    centres : (nv * nh, 3) float
        Mark points: a merged cell's is the mean of its cells' centres.
    n_cells : int
    info : dict
        Per family ``narrow_cells``, ``still_narrow``, ``blocks`` (how many of each size),
        ``junctions``, ``phase``, ``threshold_mm`` (:func:`even_plan`'s), ``spread`` (of the
        planned rungs), ``side_by_side`` (the fewest and most strips across); ``merged_cells``;
        ``plan`` (both families' blocks and plans, for a call with other sub-quads).
    """
    Ph = grid_h.points[grid_h.pid]  # (A_s, Lh, 3)
    Pv = grid_v.points[grid_v.pid].transpose(1, 0, 2)  # (A_t, Lv, 3)

    def sag(P, off, pa, pc):
        if sag_tol is None:
            return None
        seen = {}  # the plans for every threshold ask for the same blocks' sag

        def measured(k0, u):
            if (k0, u) not in seen:
                seen[k0, u] = half_sag(P, off, pa, pc, k0, u)
            return seen[k0, u]
        return measured, sag_tol

    if plan is not None:
        gh, gv, plan_h, plan_v = plan
    else:
        w_h = cell_widths(Ph, off_s, ps, pt)  # (nv, nh)
        w_v = cell_widths(Pv, off_t, pt, ps)  # (nh, nv)
        gh, gv, plan_h, plan_v = _plan_both(Ph, Pv, w_h, w_v, off_s, off_t, m_h, m_v, nv, nh, ps, pt, min_width,
                                            sag, target, levels, finer)
    return _chains(grid_h, grid_v, Ph, Pv, gh, gv, plan_h, plan_v, m_h, m_v, centre_pts, nv, nh, ps, pt, chains)


def _plan_both(Ph, Pv, w_h, w_v, off_s, off_t, m_h, m_v, nv, nh, ps, pt, min_width, sag, target, levels, finer):
    """Both families' plans (:func:`even_plan`), their blocks made to meet whole (:func:`square_blocks`)."""
    sag_h, sag_v = sag(Ph, off_s, ps, pt), sag(Pv, off_t, pt, ps)
    plan_h, plan_v = (even_plan(P, off, w, m, min_width, pa, pc, levels + bool(fine), sag=checker, target=target,
                                phase_step=2 if fine else 1, trusted=4 if fine == "halfway" else 0)
                      for P, off, w, m, pa, pc, checker, fine in ((Ph, off_s, w_h, m_h, ps, pt, sag_h, finer[0]),
                                                                  (Pv, off_t, w_v, m_v, pt, ps, sag_v, finer[1])))
    def may_widen(fam, size, k0, cols, floor=False):
        """Whether a block may regroup over more columns: its halves within the plan's cap and
        its widened strips within the sag tolerance there (``floor``: the looser bounds of a
        strip under the paper's minimum)."""
        w, plan, checker = (w_h, plan_h, sag_h) if fam == "h" else (w_v, plan_v, sag_v)
        if not len(cols):
            return np.ones(0, bool)
        n, half = w.shape[1], size // 2
        ks = np.arange(k0, k0 + size) % n
        sub = w[np.ix_(cols, ks)]
        cap = (0.95 * target * plan["threshold"] if target is not None
               else max(3.0 * min_width, 2.0 * float(np.median(w))))
        if floor:  # as plan_merges lets a cell under the minimum regroup
            cap = max(2.0 * cap, 3.0 * min_width, 2.0 * float(np.median(w)))
        ok = np.maximum(sub[:, :half].sum(axis=1), sub[:, half:].sum(axis=1)) <= cap
        if checker is not None:
            measured, tol = checker
            ok &= np.maximum(measured(k0, half), measured(k0 + half, half))[cols] <= tol  # the sag as ever: the quads' distance is no looser
        return ok

    def exposes(fam, size, k0, cols):
        """Cells of the block narrower than the paper's minimum over ``cols``."""
        w = w_h if fam == "h" else w_v
        ks = np.arange(k0, k0 + size) % w.shape[1]
        return int((w[np.ix_(cols, ks)] < min_width).sum())

    gh, gv = square_blocks(plan_h["blocks"], plan_v["blocks"], nv, nh, ps, pt, may_widen, exposes)
    return gh, gv, plan_h, plan_v


def _chains(grid_h, grid_v, Ph, Pv, gh, gv, plan_h, plan_v, m_h, m_v, centre_pts, nv, nh, ps, pt, build=True):
    """The chains of both families for the blocks ``gh, gv`` (see :func:`regroup`); without
    ``build`` only the widths' figures (a plan being compared with others)."""
    def lines(groups, n, col, per_along, per_across, P):
        """A family's strips' lines at every rung, and the figures of their widths."""
        lo, hi = strip_lines(groups, n, col, per_along, per_across)
        across = (lo != hi).sum(axis=0)  # strips side by side at each rung
        return lo, hi, {"spread": round(_spread(rung_widths(P, lo, hi, per_along)), 3),
                        "side_by_side": [int(across.min()), int(across.max())]}

    if not build:
        info = {fam: lines(groups, n, np.repeat(np.arange(n_cols), m), per_along, per_across, P)[2]
                for fam, groups, n, n_cols, m, per_along, per_across, P in (
                    ("h", gh, nh, nv, m_h, ps, pt, Ph), ("v", gv, nv, nh, m_v, pt, ps, Pv))}
        info["plan"] = (gh, gv, plan_h, plan_v)
        return None, None, nv * nh, info
    rep = merged_cells(nv, nh, gh, gv)
    members = np.bincount(rep, minlength=nv * nh).astype(float)
    mean = np.stack([np.bincount(rep, centre_pts[:, d], nv * nh) for d in range(3)], 1)
    mean = mean / np.maximum(members, 1)[:, None]
    # A merged cell's mark: the centre of its member nearest the members' mean (the mean itself
    # lies inside a curved surface, and its nearest surface point may be across a thin part).
    d = np.linalg.norm(centre_pts - mean[rep], axis=1)
    order = np.lexsort((d, rep))
    first = order[np.r_[True, rep[order][1:] != rep[order][:-1]]]
    centres = centre_pts.copy()
    centres[rep[first]] = centre_pts[first]
    raw = []
    info = {}
    for fam, grid_pid, groups, n, n_cols, m, per_along, per_across, flip, cell_of, plan in (
            ("h", grid_h.pid, gh, nh, nv, m_h, ps, pt, False, lambda k, j: j * nh + k, plan_h),
            ("v", grid_v.pid.T, gv, nv, nh, m_v, pt, ps, True, lambda k, j: k * nh + j, plan_v)):
        col = np.repeat(np.arange(n_cols), m)
        lo, hi, figures = lines(groups, n, col, per_along, per_across, Ph if fam == "h" else Pv)
        owned = np.ones((n, n_cols), bool)
        top = {}  # each strip's largest block: tips ending together belong to one
        for size, k0, active in groups:
            for t in range(1, size - 1):
                owned[(k0 + t) % n, active] = False
            for t in range(size):
                top[(k0 + t) % n] = k0
        chains = family_chains(grid_pid, lo, hi, col, owned, rep, cell_of, per_along, per_across, flip)
        Q = len(col)
        # Strips end side by side in pairs at a junction: sorted across the block, consecutive
        # tips share a label (h.T3 at both), so the pieces' labels pair up.
        tips = {}
        for c, ch in enumerate(chains):
            for which, pos in ((0, ch["span"][0]), (1, ch["span"][1])):
                if ch["tips"][which]:
                    tips.setdefault((top.get(ch["strip"], -1), which, pos % Q), []).append((ch["strip"], c, which))
        labels = {}
        junctions = 0
        for key in sorted(tips):
            ends = sorted(tips[key], key=lambda e: (e[0] - key[0]) % n)
            junctions += 1
            for p in range(0, len(ends), 2):
                # A block of 32 ends 30 strips at one junction: 15 pairs, lettered a .. o.
                name = f"{fam}.T{junctions}" + (string.ascii_lowercase[p // 2] if len(ends) > 2 else "")
                for e in ends[p:p + 2]:
                    labels[(e[1], e[2])] = name
        # Names count the strips there are: with lines halfway (``finer``) or strips that end
        # for good, the line indices skip, and an operator looks for h3 after h2.
        rank = {k: i for i, k in enumerate(sorted({ch["strip"] for ch in chains}))}
        for c, ch in enumerate(chains):
            pts = (grid_h if fam == "h" else grid_v).points
            ch["name"] = str(rank[ch["strip"]]) + ch["name"][len(str(ch["strip"])):]
            raw.append((fam, ch["strip"], pts[ch["corners"]], ch["quad_cell"], ch["cells"], ch["mid"],
                        ch["starts"], ch["closed"], None, f"{fam}{ch['name']}",
                        (labels.get((c, 0)), labels.get((c, 1)))))
        info[fam] = {"narrow_cells": plan["narrow_cells"], "still_narrow": plan["still_narrow"],
                     "blocks": {str(sz): sum(1 for b in groups if b[0] == sz) for sz in sorted({b[0] for b in groups})},
                     "junctions": junctions, "phase": plan["phase"], "threshold_mm": round(plan["threshold"], 3),
                     **figures}
    info["merged_cells"] = int((members > 1).sum())
    info["plan"] = (gh, gv, plan_h, plan_v)
    return raw, centres, nv * nh, info


def rung_widths(P, lo, hi, periodic_along: bool):
    """The inner rung widths a family's strips get from the regrouping, before any unfolding.

    Parameters
    ----------
    P : (A, L, 3) float
        The family's grid (:func:`cell_widths`).
    lo, hi : (n, A) int
        :func:`strip_lines`.
    periodic_along : bool

    Returns
    -------
    widths : (r,) float
        The length of every rung a strip has (``lo != hi``), an open strip's end rungs at the
        boundary left out: the rungs :func:`inner_rungs` measures on the flattened strips (the
        unfolding keeps every side within 0.1%; a junction's tips have no width).
    """
    P = np.asarray(P, float)
    r = np.broadcast_to(np.arange(P.shape[0]), lo.shape)
    has = lo != hi
    if not periodic_along:
        has = has.copy()
        has[:, [0, -1]] = False
    return np.linalg.norm(P[r[has], hi[has]] - P[r[has], lo[has]], axis=-1)


def _spread(r):
    if len(r) < 2:
        return 1.0
    p5, p95 = np.percentile(r, [5, 95])
    return float(p95 / p5) if p5 > 0 else float("inf")


def even_plan(P, off, w, m, floor: float, periodic_along: bool, periodic_across: bool, levels: int = 2,
              sag=None, target: float = SPREAD_TARGET, steps: int = 6, phase_step: int = 1, trusted: int = 0):
    """The regrouping that evens a family's widths: the lowest threshold that meets ``target``.

    Strips regroup where narrower than a threshold ``a`` (:func:`plan_merges`, at least
    ``floor``, the paper's minimum), and no widened strip grows wider than ``0.95 target a``: so
    the widths lie between ``a`` and about ``target a`` where the sag lets strips widen. The
    thresholds tried run from ``floor`` up to the family's 95th percentile cell width over 1.5 in
    ``steps`` even ratios; each plan's spread is measured on the rungs it gives
    (:func:`rung_widths`). Rungs under ``floor`` come first: of the plans that leave at most 1% of
    the rungs more under it than the fewest, the lowest threshold whose spread (95th over 5th
    percentile) meets ``PLAN_MARGIN * target`` is taken (the fewest junctions), else the least
    spread.

    Parameters
    ----------
    P : (A, L, 3) float
    off : (n_cols + 1,) int
    w : (n_cols, n_strips) float
        :func:`cell_widths` of ``P``.
    m : (n_cols,) int
    floor : float
    periodic_along, periodic_across : bool
    levels : int
    sag : tuple, optional
    target : float or None
        None: regroup only where strips are narrower than ``floor`` (no evening).
    steps : int
    phase_step, trusted : int
        As for :func:`plan_merges`.

    Returns
    -------
    plan : dict
        :func:`plan_merges`' plan (``narrow_cells`` and ``still_narrow`` against ``floor``) with
        ``threshold`` (``a``), ``spread`` (the planned rungs' p95 / p5) and ``narrow_rungs`` (the
        planned rungs narrower than ``floor``).
    """
    w = np.asarray(w, float)
    n = w.shape[1]
    col = np.repeat(np.arange(len(m)), m)

    def measured(plan, a):
        """The plan with its threshold and the figures of the rungs it gives."""
        r = rung_widths(P, *strip_lines(plan["blocks"], n, col, periodic_along, periodic_across), periodic_along)
        return {**plan, "threshold": float(a), "spread": _spread(r),
                "narrow_rungs": int((r < floor * (1 - 1e-9)).sum()), "rungs": len(r)}

    if target is None:  # only the paper's minimum: regroup below it alone
        return measured(plan_merges(w, floor, m, periodic_along, periodic_across, levels=levels, sag=sag,
                                    phase_step=phase_step, trusted=trusted), floor)
    top = max(float(floor), float(np.percentile(w, 95)) / 1.5)
    thresholds = float(floor) * (top / float(floor)) ** (np.arange(steps) / max(steps - 1, 1))
    plans = []
    def planned(a, rescue):
        return measured(plan_merges(w, a, m, periodic_along, periodic_across, levels=levels,
                                    max_width=0.95 * target * a, sag=sag, floor=floor, phase_step=phase_step,
                                    trusted=trusted, rescue=rescue), a)

    for a in thresholds:
        plan = planned(a, False)
        if plan["spread"] <= PLAN_MARGIN * target and not plan["narrow_rungs"]:
            return plan
        plans.append(plan)
    # Rungs under the paper's floor first: only plans within 1% of the rungs of the fewest any
    # threshold leaves; among them the lowest threshold that meets the target (the fewest
    # junctions), else the least spread.
    fewest = min(p["narrow_rungs"] for p in plans)
    ok = [p for p in plans if p["narrow_rungs"] <= fewest + 0.01 * max(p["rungs"], 1)]
    met = [p for p in ok if p["spread"] <= PLAN_MARGIN * target]
    plan = met[0] if met else min(ok, key=lambda p: p["spread"])
    if not plan["narrow_rungs"]:
        return plan
    # The rescue level (cells under the floor alone) for the plan chosen: once, not per threshold.
    rescued = planned(plan["threshold"], True)
    return rescued if rescued["narrow_rungs"] < plan["narrow_rungs"] else plan


def finer_levels(levels, periodic: bool):
    """A family's cut lines with a line halfway (conformally) between each two: twice the strips.

    Regrouped in blocks of four from line 0 (:func:`plan_merges`), the finer family's strips are
    the given ones again; where a given strip would be too wide for even widths, its two halves
    stay (two strips begin side by side between it and its neighbour, the mirror of two ending).

    Returns
    -------
    finer : (2 n,) or (2 n + 1,) float
        ``levels`` at the even indices.
    """
    from .levels import midpoints
    levels = np.asarray(levels, float)
    mid = midpoints(levels, periodic)
    out = np.empty(len(levels) + len(mid))
    out[0::2] = levels
    out[1::2] = mid
    return out


def merged_subdivision(X, blocks_h, blocks_v, ps: bool, pt: bool, need_len_h, need_len_v, max_sub: int,
                       aspect: float = 1.5):
    """Quads per column (row) for the strips as regrouped: at most ``aspect`` times as long as wide.

    The cells' own subdivision (:func:`geometry.strips.build._subdivision`) is made before the
    regrouping, on the cut lines' cells: where four or eight strips became one, their quads are
    as short as the narrow cells were, many times shorter than the widened strip is wide (and
    needle-thin where a tip tapers to a pole). Here the rule is kept on the strips as they are.

    Parameters
    ----------
    X : (Js, Kt, 3) float
        The crossing points: v line ``j``, h line ``k``.
    blocks_h, blocks_v : lists of (size, k0, active)
    ps, pt : bool
    need_len_h, need_len_v : (nv,), (nh,) float
        Quads the surface's bending asks for per column (row), whatever the width.
    max_sub : int
        At most this many per column.
    aspect : float

    Returns
    -------
    m_h, m_v : (nv,), (nh,) int
        At least 2 where a run of one column (row) must taper both ways.
    """
    X = np.asarray(X, float)
    out = []
    for fam, blocks, need_len, per_along, per_across in (("h", blocks_h, need_len_h, ps, pt),
                                                         ("v", blocks_v, need_len_v, pt, ps)):
        G = X if fam == "h" else X.transpose(1, 0, 2)  # (rungs along, lines, 3)
        A, L = G.shape[:2]
        n = L if per_across else L - 1
        n_cols = A if per_along else A - 1
        lo, hi = strip_lines(blocks, n, np.arange(n_cols), per_along, per_across)
        r = np.broadcast_to(np.arange(A), lo.shape)
        nxt = (r + 1) % A
        width = np.linalg.norm(G[r, hi] - G[r, lo], axis=-1)  # (n, A) at the crossing rungs
        side = 0.5 * (np.linalg.norm(G[nxt, lo] - G[r, lo], axis=-1) + np.linalg.norm(G[nxt, hi] - G[r, hi], axis=-1))
        wide = np.maximum(width, width[:, nxt[0]])[:, :n_cols]
        with np.errstate(divide="ignore", invalid="ignore"):
            need = np.where(wide > 0, side[:, :n_cols] / wide, 0.0) / aspect
        m = np.maximum(np.ceil(need.max(axis=0)), np.ceil(need_len)).astype(np.int64)
        m = np.maximum(m, 1)
        for _, _, active in blocks:  # a run of one column tapers in and out: two quads at least
            for a, b in _runs(active):  # (a run across a closed strip's seam counts as two: harmless)
                if b - a == 1:
                    m[a] = max(m[a], 2)
        out.append(np.minimum(m, max_sub))
    return out[0], out[1]


def _all_rungs(strip):
    """A strip's flattened rung lengths, its ends included, ``(q + 1,)``."""
    q = np.asarray(strip.quads2d, float)
    return np.concatenate([np.linalg.norm(q[:, 3] - q[:, 0], axis=1), np.linalg.norm(q[-1:, 2] - q[-1:, 1], axis=1)])


def inner_rungs(strip):
    """A strip's flattened rung lengths, its tips left out: an open strip's two end rungs (where it
    meets a boundary, a zero or a junction), ``(r,)``."""
    r = _all_rungs(strip)
    return r if strip.closed else r[1:-1]


def beyond_tapers(strip, min_width: float):
    """A strip's rungs narrower than ``min_width`` that are not part of a tapered tip, ``(r,) bool``
    over :func:`inner_rungs`.

    At an open strip's end (a boundary, a zero, a junction) the strip may taper: from the end
    inward its rungs widen up to ``min_width``. Those rungs are its tip (issue 15: "no strip is
    narrower anywhere, except for a tapered tip"); a rung under ``min_width`` after the strip has
    narrowed again or stopped widening (a strip too narrow all along is no taper), or in a closed
    strip, is not.
    """
    r = _all_rungs(strip)
    narrow = r < min_width * (1 - 1e-9)
    if strip.closed:
        return narrow
    return (narrow & ~tip_rungs(r, min_width))[1:-1]


def narrowest_beyond_tapers(strip, min_width: float):
    """A strip's narrowest rung under ``min_width`` outside its tapered tips (:func:`beyond_tapers`),
    or None where it has none."""
    beyond = beyond_tapers(strip, min_width)
    return float(inner_rungs(strip)[beyond].min()) if beyond.any() else None


def tip_rungs(r, min_width: float):
    """The rungs of an open piece's two tapered tips, ``(len(r),) bool`` over its rung widths
    ``r``: each end rung, and from there inward the rungs under ``min_width`` while each is wider
    than the one before (:func:`beyond_tapers`)."""
    r = np.asarray(r, float)
    narrow = r < min_width * (1 - 1e-9)
    tip = np.zeros(len(r), bool)
    for order in (np.arange(len(r)), np.arange(len(r))[::-1]):
        k = 1
        while k < len(r) and narrow[order[k]] and r[order[k]] > r[order[k - 1]] + 1e-9 * min_width:
            k += 1
        tip[order[:k]] = True
    return tip


def width_figures(strips, min_width: float | None = None):
    """Width figures of both families: what issue 15 measures.

    Returns
    -------
    figures : dict
        Per family: ``p5``, ``p95`` (mm) and ``spread`` (p95 / p5) of its inner rungs,
        ``rungs``; with ``min_width``, ``narrow``: how many are narrower, and
        ``narrow_beyond_tapers``: of those, how many are not part of a tapered tip
        (:func:`beyond_tapers`).
    """
    out = {}
    for fam in "hv":
        r = [inner_rungs(s) for s in strips if s.family == fam]
        r = np.concatenate(r) if r else np.zeros(0)
        if not len(r):
            continue
        p5, p95 = np.percentile(r, [5, 95])
        out[fam] = {"p5": float(p5), "p95": float(p95), "spread": float(p95 / p5) if p5 > 0 else float("inf"),
                    "rungs": int(len(r))}
        if min_width is not None:
            out[fam]["narrow"] = int((r < min_width * (1 - 1e-9)).sum())
            out[fam]["narrow_beyond_tapers"] = int(sum(beyond_tapers(s, min_width).sum()
                                                       for s in strips if s.family == fam))
    return out
