"""The convex program of the paper's Problem 2 (eq. (25)), solved with cvxpy + Clarabel.

Why it is convex only in exponential coordinates, and its numerical range: docs/theory.md,
sections 3 and 5.

In Q coordinates the constraint :math:`Q \\le g + \\frac1\\alpha\\log\\mathbb{E}e^{\\alpha\\gamma Q'}`
is "affine <= convex" and not convex. After the change of variables
:math:`U = e^{\\alpha (Q - q_0)}`, :math:`W = e^{\\alpha (V - q_0)}` (``q_0`` a global shift,
below) it is:

*exact form* (the minimum over the next action inside the expectation, via ``W``)

.. math::

    \\max \\sum_{s,a} U(s,a) + \\sum_s W(s) + \\text{(power-cone auxiliaries)} \\quad\\text{s.t.}\\quad
    W(s) \\le U(s,a),\\qquad
    U(s,a) \\le \\sum_k C_k\\, W(s'_k)^\\gamma + D(s,a),

*relaxed form* (the paper's: one next action for all next states, every ``a'``)

.. math::

    U(s,a) \\le \\sum_k C_k\\, U(s'_k, a')^\\gamma + D(s,a)\\quad\\forall a',

with :math:`C_k = e^{w_k + \\alpha(\\gamma - 1) q_0}` for continuing successors and
:math:`D(s,a) = \\sum_{k\\,\\text{ends}} e^{w_k - \\alpha q_0}` for successors that end the run.
:math:`W^\\gamma` (``0 < gamma <= 1``) is concave: power cones, native in Clarabel. Any
strictly increasing objective has the fixed point as its optimum; a linear one needs no
exponential cones (the paper's :math:`\\sum c \\log U` would). Any feasible ``U`` satisfies
:math:`U \\le \\tilde T U` for a monotone contraction :math:`\\tilde T`, hence
:math:`U \\le U^*`; the optimum is the fixed point (Proposition 3 / Corollary 1 for the
exact form, the fixed point of the relaxed operator for the relaxed form).

Risk neutral (``alpha = 0``): the linear program of de Farias & Van Roy, the same two
forms with :math:`Q \\le \\sum_k p_k(\\ell_k + \\gamma V(s'_k))`.

**Numerical range.** Exponential coordinates span :math:`e^{\\alpha(\\max Q - \\min Q)}`.
``q_0`` centres the a-priori range :math:`[Q_{lo}, Q_{hi}]` (from
:meth:`Kernel.q_bounds`), which is a provably equivalent rescaling (the ``C``, ``D``
above absorb it exactly). If :math:`\\alpha(Q_{hi} - Q_{lo})` still exceeds
``max_log_range`` the instance is refused with :class:`~rapq_verify.errors.RangeError`
naming the range; with the paper's magnitudes (costs ``1e4``, ``alpha = 0.2``) it is
about ``e^5700``, which no floating-point conic solver can represent. Every answer is then
certified (:func:`~rapq_verify.planner.result.certify`); a solver status other than
``optimal`` or a certificate above ``certificate_rtol`` raises
:class:`~rapq_verify.errors.SolverError`. The program is built once per structure and
re-solved through cvxpy Parameters when only costs (and safety states) change.
"""

from __future__ import annotations

import hashlib
import threading
import time
import warnings
from collections import OrderedDict
from dataclasses import dataclass

import cvxpy as cp
import numpy as np

from ..errors import ConfigError, RangeError, SolverError
from ._kernel import Form, Kernel, _present
from .result import QResult, finish

__all__ = ["ConvexProgram", "ConvexSettings", "program_for", "cached_programs", "install_programs",
           "programs_built"]

#: Clarabel settings used unless overridden (its own defaults: tolerances 1e-8; tighter ones stall).
CLARABEL_DEFAULTS: dict[str, float] = {}


@dataclass(frozen=True, slots=True)
class ConvexSettings:
    """Settings of the convex solver.

    Parameters
    ----------
    max_log_range : float
        Largest :math:`\\alpha(Q_{hi} - Q_{lo})` accepted before solving (natural log of the
        ratio between the largest and the smallest exponential coordinate).
    certificate_rtol : float
        Largest accepted certificate, relative to :math:`\\|Q\\|_\\infty`.
    clarabel : tuple of (name, value)
        Extra Clarabel settings, overriding ``CLARABEL_DEFAULTS``.
    """

    max_log_range: float = 20.0
    certificate_rtol: float = 1e-6
    clarabel: tuple[tuple[str, float], ...] = ()

    def __post_init__(self) -> None:
        if not (isinstance(self.max_log_range, (int, float)) and 0 < self.max_log_range <= 700):
            raise ConfigError("max_log_range", self.max_log_range, "a number in (0, 700]")
        if not (isinstance(self.certificate_rtol, (int, float)) and 0 < self.certificate_rtol < 1):
            raise ConfigError("certificate_rtol", self.certificate_rtol, "a relative tolerance in (0, 1)")


class ConvexProgram:
    """Problem 2 for one model structure, built once and re-solved through Parameters.

    The structure is the successor pattern ``next_state`` (S, A, K), the discount
    ``gamma``, the form, and whether the problem is risk averse (``alpha > 0``) or the
    risk-neutral LP. Costs, ``alpha`` and which states are terminal are Parameters.

    Parameters
    ----------
    kernel : Kernel
        Any kernel of the structure; its values are not used until :meth:`solve`.
    form : {"exact", "relaxed"}
    settings : ConvexSettings
    """

    def __init__(self, kernel: Kernel, form: Form = "exact", settings: ConvexSettings = ConvexSettings()) -> None:
        if form not in ("exact", "relaxed"):
            raise ConfigError("form", form, "'exact' or 'relaxed'")
        t0 = time.perf_counter()
        self.form: Form = form
        self.settings = settings
        self.risk_averse = kernel.alpha > 0
        self.gamma = kernel.gamma
        self.discount = tuple(float(d) for d in kernel.fast_discount)
        self._next = np.array(kernel.next_state, copy=True)
        n_s, n_a, n_k = kernel.next_state.shape
        self._shape = (n_s, n_a)
        n_sa = n_s * n_a
        nxt = kernel.next_state.reshape(n_sa, n_k)
        own_state = np.repeat(np.arange(n_s), n_a)
        # one power variable per distinct discount (gamma^k for a manoeuvre of k columns);
        # row (s, a) reads the one of its action
        exponents = sorted(set(self.discount))
        block = np.tile(np.array([exponents.index(d) for d in self.discount]), n_s)[:, None]   # (S*A, 1)
        # one Parameter per successor slot k: sum_k coef_k * x[next_k] needs no summation
        # matrix, which keeps cvxpy's DPP compile small
        self._coefs = [cp.Parameter(n_sa, nonneg=self.risk_averse, name=f"coef{k}") for k in range(n_k)]

        def expectation(x: cp.Expression, index: np.ndarray) -> cp.Expression:
            """sum_k coef_k * x[index[:, k]] (index: (S*A, K) into x)."""
            return cp.sum([cp.multiply(self._coefs[k], x[index[:, k]]) for k in range(n_k)]) + self._const

        self._const = cp.Parameter(n_sa, nonneg=self.risk_averse, name="const")
        # Every auxiliary variable is bounded above by a monotone function of U and
        # enters the objective with a positive weight: the feasible set has a greatest
        # element (the fixed point), which therefore is the unique optimum of any
        # strictly increasing objective. Linear weights avoid exponential cones, and
        # pushing the auxiliaries up removes the degenerate optimal faces that stall
        # interior-point methods.
        if self.risk_averse:
            u = cp.Variable(n_sa, name="U")
            if form == "exact":
                w = cp.Variable(n_s, name="W")
                zw, cons, aux = _powers(w, exponents, "W")
                cons += [w[own_state] <= u,
                         u <= expectation(zw, nxt + block * n_s)]
                aux.append(w)
            else:
                zu, cons, aux = _powers(u, exponents, "U")
                cons += [u <= expectation(zu, nxt * n_a + b + block * n_sa)
                         for b in range(n_a)]
        else:
            u = cp.Variable(n_sa, name="Q")
            if form == "exact":
                v = cp.Variable(n_s, name="V")
                cons = [v[own_state] <= u,
                        u <= expectation(v, nxt)]
                aux = [v]
            else:
                cons = [u <= expectation(u, nxt * n_a + b)
                        for b in range(n_a)]
                aux = []
        objective = cp.Maximize(cp.sum(u) + sum((cp.sum(x) for x in aux), start=cp.Constant(0.0)))
        self._u = u
        self.problem = cp.Problem(objective, cons)
        # cvxpy's compute_once decorator is typed Callable[[T], R], dropping is_dcp's own `dpp: bool = False`
        if not self.problem.is_dcp(dpp=True):  # type: ignore[call-arg]  # pragma: no cover - a construction bug
            raise SolverError("the program is not DPP-convex", solver=self.name, status="build")
        self.build_s = time.perf_counter() - t0
        self.solves = 0
        self._lock = threading.Lock()

    @property
    def key(self) -> tuple:
        """The structure this program solves (see :func:`program_for`)."""
        return _structure(self._next, self.discount, self.risk_averse, self.form, self.settings)

    def _forget_solver(self) -> None:
        """Drop the Clarabel object cvxpy keeps from the previous solve.

        cvxpy reuses it to update the solver's data in place, which makes a re-solve differ
        from a fresh one in the last digits (1e-7 relative, measured): a result would depend
        on what the program solved before, hence on which process of a campaign ran it. The
        compiled problem (the expensive part) is kept; the setup this drops costs < 1 ms.
        """
        cache = getattr(self.problem, "_solver_cache", None)
        if isinstance(cache, dict):
            cache.clear()

    def __getstate__(self) -> dict:
        """Picklable (to share a compiled program with other processes): without the solver object or lock."""
        with self._lock:
            self._forget_solver()
            state = self.__dict__.copy()
        del state["_lock"]
        return state

    def __setstate__(self, state: dict) -> None:
        self.__dict__.update(state)
        self._lock = threading.Lock()

    @property
    def name(self) -> str:
        return ("convex" if self.risk_averse else "lp") + f"-{self.form}/CLARABEL"

    def _check_structure(self, kernel: Kernel) -> None:
        if (kernel.alpha > 0) != self.risk_averse or tuple(kernel.fast_discount) != self.discount \
                or kernel.next_state.shape != self._next.shape or not np.array_equal(kernel.next_state, self._next):
            raise ConfigError("kernel", "another structure",
                              "a model with the successor pattern, gamma and alpha > 0 / = 0 this program was built for")

    def _set_parameters(self, kernel: Kernel) -> float:
        """Load ``kernel`` into the Parameters; return the shift ``q0``."""
        term_rows = np.repeat(kernel.terminal, kernel.shape[1])
        if not self.risk_averse:
            cost = _present("kernel.cost", kernel.cost, "the per-entry costs (alpha = 0)")
            coef = np.where(kernel.cont, kernel.fast_discount[:, None] * kernel.prob, 0.0).reshape(-1, kernel.prob.shape[2])
            const = (kernel.prob * cost).sum(axis=2).ravel()
            coef[term_rows] = 0.0
            const[term_rows] = 0.0
            self._load(coef, const)
            return 0.0
        a, g = kernel.alpha, kernel.fast_discount[:, None]
        logw = _present("kernel.logw", kernel.logw, "the per-entry log weights (alpha > 0)")
        lo, hi = kernel.q_bounds()
        log_range = a * (hi - lo)
        if not log_range <= self.settings.max_log_range:
            raise RangeError(
                f"alpha * (Q_max - Q_min) <= {a:g} * ({hi:.4g} - ({lo:.4g})) = {log_range:.4g}: exponential "
                f"coordinates would span e^{log_range:.4g}, beyond the representable e^{self.settings.max_log_range:g} "
                "(double precision and the solver's tolerance); use value iteration, or a smaller alpha or cost scale",
                solver=self.name, log_range=log_range)
        q0 = 0.5 * (lo + hi)
        with np.errstate(over="ignore"):
            coef = np.where(kernel.cont, np.exp(logw + a * (g - 1.0) * q0), 0.0)
            const = np.where(~kernel.cont & (kernel.prob > 0), np.exp(logw - a * q0), 0.0).sum(axis=2)
        coef = coef.reshape(-1, kernel.prob.shape[2])
        const = const.ravel()
        coef[term_rows] = 0.0
        const[term_rows] = np.exp(-a * q0)
        if not (np.all(np.isfinite(coef)) and np.all(np.isfinite(const))):
            raise RangeError("a coefficient of the exponential-coordinate program overflows",
                             solver=self.name, log_range=log_range)
        self._load(coef, const)
        return q0

    def _load(self, coef: np.ndarray, const: np.ndarray) -> None:
        """Set the Parameters from ``coef`` (S*A, K) and ``const`` (S*A,)."""
        for k, param in enumerate(self._coefs):
            param.value = coef[:, k]
        self._const.value = const

    def solve(self, kernel: Kernel, *, seed: int | None = None, model: str = "exact") -> QResult:
        """Solve for ``kernel`` (same structure), certify, and return the :class:`QResult`.

        Raises
        ------
        RangeError
            The instance's range cannot be represented (before any solve).
        SolverError
            Status other than ``optimal``, a non-positive or non-finite exponential
            coordinate, or a certificate above ``settings.certificate_rtol``.
        """
        with self._lock:                 # Parameters and the cvxpy problem are shared state: one solve at a time
            return self._solve(kernel, seed=seed, model=model)

    def _solve(self, kernel: Kernel, *, seed: int | None, model: str) -> QResult:
        self._check_structure(kernel)
        t0 = time.perf_counter()
        q0 = self._set_parameters(kernel)
        options = dict(CLARABEL_DEFAULTS, **dict(self.settings.clarabel))
        self._forget_solver()
        try:
            with warnings.catch_warnings():
                # the status is checked below and turned into a SolverError
                warnings.filterwarnings("ignore", message="Solution may be inaccurate", category=UserWarning)
                self.problem.solve(solver=cp.CLARABEL, **options)
        except cp.error.SolverError as err:
            raise SolverError(str(err), solver=self.name, status="solver_error") from err
        status = self.problem.status
        if status != cp.OPTIMAL:
            raise SolverError("the solver did not report an optimal solution", solver=self.name, status=str(status))
        raw = np.asarray(self._u.value, dtype=float).reshape(self._shape)
        if self.risk_averse:
            if not np.all(np.isfinite(raw)) or np.any(raw <= 0):
                raise SolverError("non-positive or non-finite exponential coordinate U in the solution",
                                  solver=self.name, status="certificate")
            q = q0 + np.log(raw) / kernel.alpha
        else:
            q = raw
        timings = {"build": self.build_s if self.solves == 0 else 0.0, "solve": time.perf_counter() - t0}
        self.solves += 1
        stats = self.problem.solver_stats
        iters = int(stats.num_iters) if stats is not None and stats.num_iters is not None else 0
        return finish(kernel, q, form=self.form, solver=self.name, status=str(status), iterations=iters,
                      timings_s=timings, seed=seed, model=model, rtol=self.settings.certificate_rtol)


# ------------------------------------------------------------------------------------ program cache

#: Compiled programs by structure, most recently used last (bounded: :data:`MAX_CACHED_PROGRAMS`).
_PROGRAMS: "OrderedDict[tuple, ConvexProgram]" = OrderedDict()
MAX_CACHED_PROGRAMS = 16
_CACHE_LOCK = threading.Lock()
_BUILT = threading.local()


def programs_built() -> int:
    """How many programs :func:`program_for` has built in this thread (cache misses)."""
    return getattr(_BUILT, "count", 0)


def _structure(next_state: np.ndarray, discount: tuple[float, ...], risk_averse: bool, form: str,
               settings: ConvexSettings) -> tuple:
    digest = hashlib.sha256(np.ascontiguousarray(next_state, dtype=np.int64).tobytes()).hexdigest()
    return (next_state.shape, digest, tuple(float(d) for d in discount), bool(risk_averse), form, settings)


def _powers(x: cp.Variable, exponents: list[float], name: str) -> tuple[cp.Expression, list, list]:
    """``x**e`` for every exponent, stacked: auxiliaries ``z_e <= x**e`` (``x`` itself for ``e = 1``).

    Returns the stacked expression, its constraints and the auxiliary variables.
    """
    parts, cons, aux = [], [], []
    for e in exponents:
        if e == 1.0:
            parts.append(x)
            continue
        z = cp.Variable(x.shape[0], name=f"{name}_pow_{e:.6g}")
        cons.append(z <= cp.power(x, e, approx=False))
        parts.append(z)
        aux.append(z)
    return (parts[0] if len(parts) == 1 else cp.hstack(parts)), cons, aux


def program_for(kernel: Kernel, form: Form = "exact", settings: ConvexSettings = ConvexSettings()) -> ConvexProgram:
    """The process's compiled program for ``kernel``'s structure, built on first use.

    The structure is what :class:`ConvexProgram` fixes (successor pattern, discount,
    ``alpha > 0`` or not, form, settings); everything else is a Parameter. cvxpy compiles a
    program on its first solve (about 0.2-0.5 s for the 11 x 39 grid); later plans of the
    same structure re-solve it (about 50 ms), with results identical to a fresh program's.
    """
    key = _structure(kernel.next_state, tuple(kernel.fast_discount), kernel.alpha > 0, form, settings)
    with _CACHE_LOCK:                   # threads (e.g. of one Dask worker) share the cache
        program = _PROGRAMS.get(key)
        if program is None:
            program = ConvexProgram(kernel, form, settings)
            _BUILT.count = programs_built() + 1
            _PROGRAMS[key] = program
            while len(_PROGRAMS) > MAX_CACHED_PROGRAMS:
                _PROGRAMS.popitem(last=False)
        else:
            _PROGRAMS.move_to_end(key)
        return program


def cached_programs() -> tuple[ConvexProgram, ...]:
    """The programs :func:`program_for` holds (to ship to other processes, e.g. a campaign's workers)."""
    with _CACHE_LOCK:
        return tuple(_PROGRAMS.values())


def install_programs(programs: tuple[ConvexProgram, ...]) -> None:
    """Make ``programs`` (e.g. unpickled from the process that compiled them) :func:`program_for`'s."""
    for program in programs:
        if not isinstance(program, ConvexProgram):
            raise ConfigError("programs", type(program).__name__, "ConvexProgram objects")
    with _CACHE_LOCK:
        for program in programs:
            _PROGRAMS[program.key] = program
        while len(_PROGRAMS) > MAX_CACHED_PROGRAMS:
            _PROGRAMS.popitem(last=False)
