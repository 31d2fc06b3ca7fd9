"""Harmonic functions and harmonic 1-forms by the cotangent Laplacian.

A harmonic 1-form in a cohomology class is ``omega = eta + d f`` with ``f`` minimising the
Dirichlet energy ``sum_e w_e (eta_e + (d0 f)_e)^2``: the normal equations ``L f = -d0^T W eta``
share one matrix for every class, so one sparse factorization serves all right-hand sides. The
natural boundary condition of the energy makes the forms tangent to the boundary (Neumann).
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import scipy.sparse as sp

from .cut_graph import MeshEdges
from .laplacian import cotan_weights, incidence, laplacian
from .sparse_solve import Factor, factorize

__all__ = ["MeshOperators", "mesh_operators", "harmonic_forms", "dirichlet_harmonic",
           "coclosed_residual", "closed_residual"]


@dataclass
class MeshOperators:
    """The Laplacian of a mesh and its pieces, built once per mesh."""

    n: int
    w: np.ndarray          # (e,) cotangent weights
    d0: sp.csr_matrix      # (e, n) coboundary
    L: sp.csc_matrix       # (n, n) cotangent Laplacian d0^T W d0

    _neumann: Factor | None = None
    _pin: int = 0

    def neumann_factor(self, pin: int = 0) -> Factor:
        """Factor of ``L + c e_pin e_pin^T``, positive definite on a connected mesh.

        For a right-hand side orthogonal to the constants (every ``d0^T`` of something), its
        solution is exactly the solution of ``L f = b`` with ``f[pin] = 0``: no row or column has
        to be cut out of the matrix.
        """
        if self._neumann is None or self._pin != pin:
            c = float(self.L[pin, pin]) or 1.0
            self._neumann = factorize(self.L + sp.csc_matrix(([c], ([pin], [pin])), shape=self.L.shape))
            self._pin = pin
        return self._neumann


def mesh_operators(V, F, me: MeshEdges) -> MeshOperators:
    """Cotangent weights, coboundary and Laplacian of a mesh."""
    n = len(V)
    w = cotan_weights(V, F, me.E, me.FE)
    d0 = incidence(me.E, n)
    L = laplacian(V, F, me.E, me.FE, w)  # = d0^T W d0, assembled directly
    return MeshOperators(n=n, w=w, d0=d0, L=L)


def harmonic_forms(ops: MeshOperators, eta, pin: int = 0):
    """Harmonic representatives ``eta + d f`` of closed forms (Neumann on a boundary).

    Parameters
    ----------
    ops : MeshOperators
    eta : (e, k) float
        Closed forms.
    pin : int
        Vertex where ``f`` is held at 0.

    Returns
    -------
    omega : (e, k) float
    """
    eta = np.asarray(eta, dtype=np.float64)
    if eta.shape[1] == 0:
        return eta.copy()
    rhs = -(ops.d0.T @ (ops.w[:, None] * eta))
    f = ops.neumann_factor(pin).solve(rhs)
    return eta + ops.d0 @ f


def dirichlet_harmonic(ops: MeshOperators, fixed, values):
    """Harmonic function with ``u[fixed] = values`` and Neumann conditions elsewhere.

    Returns
    -------
    u : (n,) float
    """
    fixed = np.asarray(fixed, dtype=np.int64)
    free = np.ones(ops.n, bool)
    free[fixed] = False
    u = np.zeros(ops.n)
    u[fixed] = values
    rows = ops.L.tocsr()[free].tocsc()
    Lff = rows[:, free]
    rhs = -(rows[:, fixed] @ u[fixed])
    u[free] = factorize(Lff).solve(rhs)
    return u


def coclosed_residual(ops: MeshOperators, omega, skip=None) -> float:
    """Relative co-closedness ``|d0^T W omega| / (|d0|^T |W omega|)`` (0 for a harmonic form).

    ``skip`` lists vertices to leave out (where Dirichlet values were imposed).
    """
    omega = np.asarray(omega, dtype=np.float64)
    if omega.ndim == 1:
        omega = omega[:, None]
    Wo = ops.w[:, None] * omega
    num = ops.d0.T @ Wo
    den = abs(ops.d0).T @ np.abs(Wo)
    if skip is not None:
        num[skip] = 0
        den[skip] = 0
    return float(np.linalg.norm(num) / max(np.linalg.norm(den), 1e-300))


def closed_residual(me: MeshEdges, omega) -> float:
    """Relative closedness: largest face circulation over the mean edge value (0 if closed)."""
    omega = np.asarray(omega)
    if omega.ndim == 1:
        omega = omega[:, None]
    circ = np.abs(np.einsum("fs,fsk->fk", me.S, omega[me.FE]))
    return float(circ.max() / max(np.abs(omega).mean(), 1e-300))
