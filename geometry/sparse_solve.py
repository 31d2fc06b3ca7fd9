"""One adapter for sparse symmetric positive definite solves: factor once, solve many.

SuiteSparse CHOLMOD (through ``sksparse.cholmod``) when it imports: on this machine it is 1.5 to 3
times faster than SuperLU on cotangent Laplacians (docs: shared notes). Otherwise scipy's SuperLU
with a symmetric ordering (``MMD_AT_PLUS_A``), which keeps the fill of a Laplacian moderate.
"""
from __future__ import annotations

import os
import time

import numpy as np
import scipy.sparse as sp

__all__ = ["factorize", "Factor", "backend", "factor_seconds", "METIS_FROM"]

_FACTOR_SECONDS = [0.0]


def factor_seconds() -> float:
    """Seconds spent factorizing in this process so far (for per-stage timing reports)."""
    return _FACTOR_SECONDS[0]

#: Matrix size from which CHOLMOD is told to order by METIS instead of its default (AMD).
METIS_FROM = 200_000
#: Matrix size from which CHOLMOD factors supernodally (BLAS blocks pay off on larger fill).
SUPERNODAL_FROM = 100_000

try:  # the optional fast path; see pyproject's [fast] extra
    from sksparse import cholmod as _cholmod
except Exception:  # pragma: no cover - depends on the machine
    _cholmod = None


def backend() -> str:
    """Name of the solver in use: ``"cholmod"`` or ``"superlu"``.

    ``LEAFWEAVE_SOLVER=superlu`` forces the fallback (for benchmarks and tests).
    """
    forced = os.environ.get("LEAFWEAVE_SOLVER", "").strip().lower()
    if forced in ("cholmod", "superlu"):
        if forced == "cholmod" and _cholmod is None:
            raise RuntimeError("LEAFWEAVE_SOLVER=cholmod but scikit-sparse is not installed")
        return forced
    return "cholmod" if _cholmod is not None else "superlu"


class Factor:
    """A factorization of an SPD matrix ``A``; :meth:`solve` takes ``(n,)`` or ``(n, k)`` right sides."""

    def __init__(self, A, method: str | None = None):
        t0 = time.perf_counter()
        A = sp.csc_matrix(A, dtype=np.float64)
        self.shape = A.shape
        self.method = method or backend()
        if self.method == "cholmod":
            # Nested dissection (METIS) costs more to compute than AMD but fills far less on
            # large meshes: measured at 1M vertices 31 s against 55 s (shared notes).
            # Small matrices factor faster without supernodes (about 25% at 21k vertices).
            n = A.shape[0]
            ordering = "metis" if n >= METIS_FROM else "default"
            mode = "simplicial" if n < SUPERNODAL_FROM else "supernodal"
            self._f = _cholmod.cholesky(A, ordering_method=ordering, mode=mode)
        elif self.method == "superlu":
            from scipy.sparse.linalg import splu
            self._f = splu(A, permc_spec="MMD_AT_PLUS_A", diag_pivot_thresh=0.0,
                           options={"SymmetricMode": True})
        else:
            raise ValueError(f"unknown method {method!r}")
        self.seconds = time.perf_counter() - t0
        _FACTOR_SECONDS[0] += self.seconds

    def solve(self, b):
        """Solve ``A x = b``; ``b`` is ``(n,)`` or ``(n, k)``, real or complex."""
        b = np.asarray(b)
        if np.iscomplexobj(b):
            return self.solve(b.real) + 1j * self.solve(b.imag)
        b = np.asarray(b, dtype=np.float64)
        if self.method == "cholmod":
            return self._f(b)
        return self._f.solve(b)


def factorize(A, method: str | None = None) -> Factor:
    """Factor a sparse SPD matrix once for many solves (CHOLMOD if available, else SuperLU)."""
    return Factor(A, method)
