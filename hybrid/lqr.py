r"""LQR design with python-control and the lateral tracking controller of Example 1.

The tracking controller of Section V regulates the error
:math:`e = [Y - Y_p, \Psi, \alpha_T, \dot\Psi]^\top` with the steering law
:math:`\delta = -K e`, where :math:`K` minimises

.. math:: J = \int_0^\infty \big(e^\top \mathbf{Q} e + \delta^\top \mathbf{R} \delta\big)\, dt,
          \qquad \mathbf{Q} = \operatorname{diag}(3, 1, 1, 1),\ \mathbf{R} = 1,

for the single-track model of eq. (46) at the current speed:
:math:`K = R^{-1} B^\top S` with :math:`S` the stabilising solution of the continuous
algebraic Riccati equation :math:`A^\top S + S A - S B R^{-1} B^\top S + Q = 0`.
"""

from __future__ import annotations

from dataclasses import dataclass
from functools import lru_cache

import numpy as np
import numpy.typing as npt

from hybrid._checks import array_of
from hybrid.errors import HybridConfigError, LQRDesignError
from hybrid.vehicle import SingleTrackParams, single_track_matrices

__all__ = ["lqr_gain", "LQRWeights", "LateralTracker"]

def lqr_gain(A: npt.ArrayLike, B: npt.ArrayLike, Q: npt.ArrayLike, R: npt.ArrayLike) -> np.ndarray:
    """Stabilising LQR gain of :math:`\\dot x = A x + B u`, computed by ``control.lqr``.

    The problem is checked before the solver runs: ``Q`` symmetric positive semi-definite,
    ``R`` symmetric positive definite, ``(A, B)`` stabilisable and :math:`(Q^{1/2}, A)`
    detectable (Hautus tests on every eigenvalue with :math:`\\operatorname{Re}\\lambda \\ge 0`);
    afterwards the closed loop
    :math:`A - B K` must have all eigenvalues in the open left half-plane.

    Parameters
    ----------
    A : array_like, shape (n, n)
    B : array_like, shape (n, m)
    Q : array_like, shape (n, n)
    R : array_like or float, shape (m, m)

    Returns
    -------
    K : ndarray, shape (m, n)
        The gain of :math:`u = -K x`.

    Raises
    ------
    HybridConfigError
        On a shape mismatch or non-finite entry (names the matrix).
    LQRDesignError
        If ``Q`` or ``R`` is not symmetric / definite as required, ``(A, B)`` is not
        stabilisable, or the solver finds no stabilising solution (names the parameter).
    """
    A = array_of("A", A, (None, None))
    n = A.shape[0]
    if A.shape != (n, n):
        raise HybridConfigError("A", f"array of shape {A.shape}", "a square matrix")
    B = array_of("B", B, (n, None))
    m = B.shape[1]
    Q = array_of("Q", Q, (n, n))
    R = array_of("R", np.atleast_2d(np.asarray(R, dtype=float)), (m, m))
    for name, M in (("Q", Q), ("R", R)):
        if not np.allclose(M, M.T, rtol=1e-10, atol=1e-12):
            raise LQRDesignError(name, M.tolist(), "a symmetric matrix")
    scale = max(1.0, float(np.abs(Q).max()))
    if np.linalg.eigvalsh(Q).min() < -1e-12 * scale:
        raise LQRDesignError("Q", Q.tolist(), "a positive semi-definite matrix")
    r_eigs = np.linalg.eigvalsh(R)
    if r_eigs.min() <= 1e-12 * max(1.0, float(np.abs(R).max())):
        raise LQRDesignError("R", R.tolist(), "a positive definite (non-singular) matrix")
    q_eigs, q_vecs = np.linalg.eigh(Q)
    q_root = (q_vecs * np.sqrt(np.clip(q_eigs, 0.0, None))).T
    for lam in np.linalg.eigvals(A):
        if lam.real >= -1e-12:
            shifted = A - lam * np.eye(n)
            if _rank(np.hstack([shifted, B])) < n:
                raise LQRDesignError("(A, B)", f"uncontrollable eigenvalue {complex(lam):.6g}", "a stabilisable pair")
            if _rank(np.vstack([shifted, q_root])) < n:
                expected = "a detectable pair (Q sees every mode with Re >= 0)"
                raise LQRDesignError("(Q, A)", f"unweighted eigenvalue {complex(lam):.6g}", expected)
    import control     # python-control pulls in scipy.signal and matplotlib: load it when a gain is designed

    try:
        gain, _, eigs = control.lqr(A, B, Q, R)
    except (ValueError, np.linalg.LinAlgError, control.ControlArgument) as exc:
        raise LQRDesignError("(A, B, Q, R)", str(exc), "a problem with a stabilising Riccati solution") from exc
    if not np.all(np.real(eigs) < 0.0):
        raise LQRDesignError("(A, B, Q, R)", f"closed-loop eigenvalues {np.round(eigs, 6)}", "a stabilising gain")
    gain = np.asarray(gain, dtype=float)
    gain.setflags(write=False)
    return gain

def _rank(matrix: np.ndarray) -> int:
    return int(np.linalg.matrix_rank(matrix, tol=1e-9 * max(1.0, float(np.abs(matrix).max()))))


@dataclass(frozen=True, slots=True)
class LQRWeights:
    """Diagonal LQR weights on :math:`e = [Y - Y_p, \\Psi, \\alpha_T, \\dot\\Psi]` and :math:`\\delta`.

    Parameters
    ----------
    q_diag : tuple of 4 floats
        Diagonal of :math:`\\mathbf{Q}`, each >= 0 (paper: (3, 1, 1, 1)).
    r : float
        :math:`\\mathbf{R}` [1/rad^2], > 0 (paper: 1).
    """

    q_diag: tuple[float, float, float, float] = (3.0, 1.0, 1.0, 1.0)
    r: float = 1.0

    def __post_init__(self) -> None:
        q = array_of("q_diag", self.q_diag, (4,))
        if np.any(q < 0.0):
            raise HybridConfigError("q_diag", self.q_diag, "four entries >= 0")
        object.__setattr__(self, "q_diag", tuple(float(x) for x in q))
        if not np.isfinite(self.r) or self.r <= 0.0:
            raise LQRDesignError("r", self.r, "a finite R > 0 (R = 0 makes the LQR problem singular)")
        object.__setattr__(self, "r", float(self.r))

@dataclass(frozen=True, slots=True)
class LateralTracker:
    """The LQR lane-keeping / tracking controller :math:`\\delta = -K(v)\\,e` of Section V.

    The gain is designed per speed on eq. (46) (gain scheduling) and cached.

    Parameters
    ----------
    params : SingleTrackParams
        Vehicle model.
    weights : LQRWeights
        LQR weights.
    """

    params: SingleTrackParams = SingleTrackParams()
    weights: LQRWeights = LQRWeights()

    def gain(self, speed_mps: float) -> np.ndarray:
        """LQR gain :math:`K(v)`, shape (1, 4), at ``speed_mps`` [m/s] (inside the speed range)."""
        return _tracking_gain(self.params, self.weights, self.params.check_speed(speed_mps))

    def closed_loop_matrix(self, speed_mps: float) -> np.ndarray:
        """:math:`A(v) - B(v) K(v)`, shape (4, 4): the error dynamics with a constant reference."""
        A, B = single_track_matrices(self.params, speed_mps)
        return A - B @ self.gain(speed_mps)

@lru_cache(maxsize=1024)
def _tracking_gain(params: SingleTrackParams, weights: LQRWeights, speed_mps: float) -> np.ndarray:
    A, B = single_track_matrices(params, speed_mps)
    return lqr_gain(A, B, np.diag(weights.q_diag), np.array([[weights.r]]))
