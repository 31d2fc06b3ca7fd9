"""The result of a conformal map, as the strips code consumes it."""
from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

CASES = ("quad", "annulus", "torus", "higher_genus", "bordered", "sphere")


@dataclass(frozen=True)
class ConformalMap:
    """A conformal map of a triangle mesh, developed on the mesh cut open to a disk.

    Attributes
    ----------
    case : str
        One of :data:`CASES`.
    V : (n, 3) float
        Vertices of the mesh the map lives on (for ``"sphere"`` the punctured mesh), in the
        input's units.
    F : (m, 3) int
        Faces of that mesh.
    uv : (m, 3) complex
        Conformal coordinate ``phi = u + i v`` of each face corner. Inside the cut-open disk
        neighbouring faces agree on shared vertices; across an edge of the cut graph the two sides
        differ by a translation (a combination of ``periods``). The horizontal foliation is
        ``v = const``, the vertical one ``u = const``.
    periods : (k,) complex
        Translations between the two sides of the cut: the lattice generators (torus: 2,
        annulus: 1, higher genus: the periods of the chosen form, quad: none).
    scale : float
        ``uv`` = ``scale`` * (integral of the form), chosen so the shorter period or side is 1.
    corners : (4,) int or None
        Quad case: the corner vertices in boundary order, mapped to the rectangle's corners.
    zero_vertices : (z,) int
        Vertices at the zeros of the form (higher genus), empty otherwise.
    zero_multiplicities : (z,) int
        Multiplicity of each zero.
    info : dict
        JSON-able facts about the map for reports (modulus, tau, residuals, timings, the chosen
        form, punctures, ...); nothing the strips need.
    """

    case: str
    V: np.ndarray
    F: np.ndarray
    uv: np.ndarray
    periods: np.ndarray = field(default_factory=lambda: np.zeros(0, complex))
    scale: float = 1.0
    corners: np.ndarray | None = None
    zero_vertices: np.ndarray = field(default_factory=lambda: np.zeros(0, np.int64))
    zero_multiplicities: np.ndarray = field(default_factory=lambda: np.zeros(0, np.int64))
    info: dict = field(default_factory=dict)

    def __post_init__(self):
        if self.case not in CASES:
            raise ValueError(f"unknown case {self.case!r}; expected one of {CASES}")
        if self.uv.shape != self.F.shape or not np.iscomplexobj(self.uv):
            raise ValueError(f"uv must be complex with the shape of F {self.F.shape}, got {self.uv.shape}")
