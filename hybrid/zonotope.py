r"""Zonotopes :math:`Z = \{c + G\beta : \|\beta\|_\infty \le 1\}`, the set representation of reach tubes.

Laws (tested): :math:`M(Z_1 \oplus Z_2) = MZ_1 \oplus MZ_2`; the interval hull of :math:`Z` is
:math:`c \pm \sum_j |g_j|`; a point lies in :math:`Z` iff its zonotope norm
:math:`\min\{\|\beta\|_\infty : G\beta = p - c\}` is at most 1.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import numpy.typing as npt
import scipy.optimize

from hybrid._checks import array_of
from hybrid.errors import HybridConfigError, MembershipError

__all__ = ["Zonotope"]


@dataclass(frozen=True, slots=True)
class Zonotope:
    """A zonotope with centre ``center`` (n,) and generators ``generators`` (n, p), p >= 0."""

    center: np.ndarray
    generators: np.ndarray

    def __post_init__(self) -> None:
        c = array_of("center", self.center, (None,))
        object.__setattr__(self, "center", c)
        object.__setattr__(self, "generators", array_of("generators", self.generators, (c.size, None)))

    @classmethod
    def box(cls, center: npt.ArrayLike, radius: npt.ArrayLike) -> Zonotope:
        """The axis-aligned box :math:`c \\pm r` (``radius`` >= 0; zero radii add no generator)."""
        c = array_of("center", center, (None,))
        r = array_of("radius", radius, (c.size,))
        if np.any(r < 0.0):
            raise HybridConfigError("radius", radius, "radii >= 0")
        keep = r > 0.0
        return cls(c, np.diag(r)[:, keep])

    @property
    def dim(self) -> int:
        """Dimension n."""
        return self.center.size

    def linear_map(self, matrix: np.ndarray) -> Zonotope:
        """:math:`MZ = \\{Mc + MG\\beta\\}`."""
        M = array_of("matrix", matrix, (None, self.dim))
        return Zonotope(M @ self.center, M @ self.generators)

    def minkowski_sum(self, other: Zonotope) -> Zonotope:
        """:math:`Z_1 \\oplus Z_2`: centres add, generators concatenate."""
        if other.dim != self.dim:
            raise HybridConfigError("other", f"zonotope of dimension {other.dim}", f"dimension {self.dim}")
        return Zonotope(self.center + other.center, np.hstack([self.generators, other.generators]))

    def interval_hull(self) -> tuple[np.ndarray, np.ndarray]:
        """Lower and upper corners of the smallest box containing :math:`Z`."""
        radius = np.abs(self.generators).sum(axis=1)
        return self.center - radius, self.center + radius

    def norm_of(self, point: npt.ArrayLike) -> float:
        """Zonotope norm :math:`\\min\\{\\|\\beta\\|_\\infty : G\\beta = p - c\\}` (``inf`` if unreachable).

        Solved as a linear program with HiGHS: minimise :math:`s` subject to
        :math:`G\\beta = p - c`, :math:`-s \\le \\beta_j \\le s`.
        """
        d = array_of("point", point, (self.dim,)) - self.center
        G = self.generators
        p = G.shape[1]
        if p == 0:
            return 0.0 if np.allclose(d, 0.0, atol=1e-12) else np.inf
        eye = np.eye(p)
        result = scipy.optimize.linprog(
            np.r_[np.zeros(p), 1.0],
            A_ub=np.block([[eye, -np.ones((p, 1))], [-eye, -np.ones((p, 1))]]),
            b_ub=np.zeros(2 * p),
            A_eq=np.hstack([G, np.zeros((self.dim, 1))]),
            b_eq=d,
            bounds=[(None, None)] * p + [(0.0, None)],
            method="highs",
        )
        if result.status == 2:
            return np.inf
        if result.status != 0:
            raise MembershipError(f"membership LP failed: {result.message}", result.status)
        return float(result.x[-1])

    def contains(self, point: npt.ArrayLike, tol: float = 1e-9) -> bool:
        """Whether ``point`` lies in :math:`Z` (zonotope norm <= 1 + ``tol``)."""
        return self.norm_of(point) <= 1.0 + tol
