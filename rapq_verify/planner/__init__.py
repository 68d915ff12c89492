"""Risk-averse Q planner: entropic-risk Bellman operators, solvers and certificates.

Entry point :func:`solve`; every solver returns a :class:`QResult` with its
:class:`Certificate`. See docs/planner.md ("three objects") for the three objects hiding behind
"the risk-averse cost" and why the convex program lives in exponential coordinates.
"""

from __future__ import annotations

import dataclasses
import time
from typing import Literal

import numpy as np

from ..errors import SolverError
from ..mdp import LocalMDP
from ._kernel import FORMS, VARIANTS, Form, Kernel, Variant, check_alpha, check_choice
from .convex import ConvexProgram, ConvexSettings, cached_programs, install_programs, program_for
from .models import PreviewSamples, draw_preview_samples, kernel_of
from .operators import bellman, greedy
from .policy import Move, Plan, Shield, plan_path, plan_reference, shield_of
from .result import Certificate, QResult, certify
from .replan import shifted_q
from .value_iteration import value_iteration

__all__ = [
    "solve", "Method", "QResult", "Certificate", "certify", "Kernel", "kernel_of", "bellman", "greedy",
    "value_iteration", "shifted_q", "ConvexProgram", "ConvexSettings", "program_for", "cached_programs", "install_programs", "PreviewSamples", "draw_preview_samples",
    "Move", "Plan", "Shield", "shield_of", "plan_path", "plan_reference",
]

Method = Literal["vi", "convex"]


def solve(model: LocalMDP | PreviewSamples, alpha: float, *, method: Method = "vi",
          variant: Variant = "nested", form: Form = "exact", rtol: float = 1e-10,
          convex: ConvexSettings = ConvexSettings(), fallback: bool = False,
          warm_start: np.ndarray | None = None) -> QResult:
    """Solve the risk-averse planning problem of ``model``.

    Parameters
    ----------
    model : LocalMDP or PreviewSamples
        The exact model, or Algorithm 1's imagined samples of one.
    alpha : float
        Risk factor, ``alpha >= 0``; ``0`` is risk neutral.
    method : {"vi", "convex"}
        Log-space value iteration (default) or the convex program (LP when ``alpha = 0``).
    variant : {"nested", "paper"}
        Nested entropic risk (default) or the paper's decomposition, eq. (13)
        (docs/theory.md, section 1).
    form : {"exact", "relaxed"}
        Minimum over the next action inside the expectation (exact) or the paper's
        relaxation with one next action for all next states (Problem 2 as written), an
        upper bound on the exact optimum (docs/theory.md, section 4).
    rtol : float
        Value iteration's target certificate, relative to ``||Q||_inf``.
    convex : ConvexSettings
        Range limit, certificate tolerance and Clarabel settings of the convex solver.
    fallback : bool
        With ``method="convex"``: when the convex solver refuses or fails (range,
        status other than ``optimal``, certificate above tolerance, a Clarabel error),
        solve by value iteration instead and record it: the result's ``solver`` is
        value iteration's and ``fallback_reason`` names the convex solver's failure.
        Never silent, never without a certificate. Without it the
        :class:`~rapq_verify.errors.SolverError` propagates.
    warm_start : ndarray, shape (S, A), optional
        Where value iteration starts (default 0), e.g. the previous plan's Q moved by the
        columns travelled (:func:`shifted_q`). It changes the number of sweeps, not what is
        certified: the stopping rule holds from any start and the certificate is computed
        on the result. The convex program ignores it.
    """
    alpha = check_alpha(alpha)
    check_choice("method", method, ("vi", "convex"))
    check_choice("variant", variant, VARIANTS)
    check_choice("form", form, FORMS)
    t0 = time.perf_counter()
    kernel = kernel_of(model, alpha, variant)
    build_s = time.perf_counter() - t0
    seed = model.seed if isinstance(model, PreviewSamples) else None
    kind = "sampled" if isinstance(model, PreviewSamples) else "exact"
    if method == "vi":
        result = value_iteration(kernel, form=form, rtol=rtol, seed=seed, model=kind, q0=warm_start)
    else:
        try:
            program = program_for(kernel, form, convex)
            result = program.solve(kernel, seed=seed, model=kind)
        except SolverError as err:
            if not fallback:
                raise
            result = value_iteration(kernel, form=form, rtol=rtol, seed=seed, model=kind, q0=warm_start)
            result = dataclasses.replace(result, fallback_reason=str(err))
    timings = dict(result.timings_s)
    timings["kernel"] = build_s
    return dataclasses.replace(result, timings_s=timings)
