"""One campaign run, as a worker executes it, and the artefacts its runs share.

:func:`execute` is a top-level function of plain data (a :class:`~.spec.RunTask` and
:class:`SharedArtefacts`), so a process pool or a Dask worker on another machine can run
it; it returns the run's record, a JSON-ready dict (canonical floats, see
:mod:`rapq_verify._json`). Its wall-clock measurements sit under ``"timings_s"`` only.

Shared artefacts
----------------
What runs of a campaign would otherwise rebuild in every worker is built once by the
coordinator (:func:`prepare_artefacts`) and shipped:

* the planner's compiled convex programs, one per problem structure (grid, discount,
  form; with ``method = "convex"``, cvxpy's compile of the 11 x 39 program takes
  0.2-0.5 s, a re-solve 50 ms);
* Example 2's reach transition matrices, one per participant model and partition
  (:func:`rapq_verify.overtaking.transition_matrices`; building them takes about 80 ms
  per run without the on-disk cache, as on a fresh Dask worker).

A worker installs them once (:func:`install`), and each record counts what the run had
to build itself (``programs_built``, ``reach_matrices_built``: 0 when sharing worked).
The grid transitions (0.3 ms) and LQR gains are cheaper to recompute than to ship.
"""

from __future__ import annotations

import time
import traceback
from dataclasses import dataclass, field
from typing import Any, Mapping

import numpy as np

from reach import TransitionMatrices, cache_key

from .._json import plain
from .._provenance import versions
from ..errors import SolverError, VerifyError
from ..overtaking import POLICIES, OvertakingConfig, OvertakingResult, build_overtaking, run_overtaking, \
    transition_matrices
from ..kinds import HighwayResult
from ..pipeline import HighwayRun, plan_mdp, run_many
from ..planner import ConvexProgram, draw_preview_samples, install_programs, kernel_of, program_for
from ..planner import convex as _convex
from ..verdict import judge
from .spec import RunTask, Variant

__all__ = ["SharedArtefacts", "prepare_artefacts", "install", "execute", "package_versions", "RECORD_VERSION"]

RECORD_VERSION = 3
#: The packages whose versions a run's numbers depend on; stamped into every record.
VERSIONED = ("rapq-verify", "numpy", "scipy", "cvxpy", "clarabel", "control", "python-fcl")


def package_versions() -> dict[str, str | None]:
    """This process's versions of :data:`VERSIONED`."""
    return versions(VERSIONED)


@dataclass(frozen=True, slots=True)
class SharedArtefacts:
    """Offline artefacts built once per campaign; ``token`` identifies them in a worker."""

    token: str
    programs: tuple[ConvexProgram, ...] = ()
    reach_matrices: Mapping[str, TransitionMatrices] = field(default_factory=dict)

    @property
    def n_programs(self) -> int:
        return len(self.programs)


def prepare_artefacts(variants: tuple[Variant, ...], token: str) -> SharedArtefacts:
    """Build the campaign's shared artefacts in this process (see the module docstring).

    For every variant planning with ``method = "convex"``: its planner problem at the
    initial state, solved once so that cvxpy compiles it (an instance the program refuses,
    e.g. out of range, compiles nothing and falls back at run time as it would anyway).
    For every Example 2 variant with a new prediction: its transition matrices.
    """
    matrices: dict[str, TransitionMatrices] = {}
    seen: set[str] = set()
    programs: list[ConvexProgram] = []
    for variant in variants:
        sf = variant.scenario
        if sf.kind == "overtaking":
            key = _prediction_key(sf.overtaking)
            if key not in seen:
                seen.add(key)
                try:
                    matrices.update(transition_matrices(build_overtaking(sf.overtaking)))
                except Exception:        # noqa: BLE001 - the variant's runs fail and record why
                    pass
            continue
        if sf.settings.method != "convex":
            continue
        try:
            program = _compiled_program(sf)
        except Exception:                # noqa: BLE001 - as above
            continue
        if program.solves > 0 and all(program is not p for p in programs):
            programs.append(program)
    return SharedArtefacts(token, tuple(programs), matrices)


def _compiled_program(sf: Any) -> ConvexProgram:
    """Example 1's planner program at the initial state, solved once (compiled unless refused)."""
    hw, settings = sf.highway, sf.settings
    ego = hw.initial_state()
    vehicles = hw.predicted(np.array([v.x_m for v in hw.vehicles]), np.array([v.y_m for v in hw.vehicles]),
                            np.array([v.speed_mps for v in hw.vehicles]))
    mdp, _cell, _controller = plan_mdp(hw, settings, ego, vehicles)
    model = mdp if settings.n_samples is None else draw_preview_samples(mdp, settings.n_samples,
                                                                        np.random.default_rng(0))
    kernel = kernel_of(model, settings.alpha, "nested")      # the structure the pipeline's plans solve
    program = program_for(kernel)
    try:
        program.solve(kernel)
    except SolverError:
        pass                          # refused or failed: nothing compiled to share, the runs fall back
    return program


_INSTALLED: set[str] = set()
_REACH: dict[str, TransitionMatrices] = {}


def install(artefacts: SharedArtefacts | None) -> None:
    """Make ``artefacts`` this process's (once per token; a no-op for ``None``)."""
    if artefacts is None or artefacts.token in _INSTALLED:
        return
    install_programs(artefacts.programs)
    _REACH.update(artefacts.reach_matrices)
    _INSTALLED.add(artefacts.token)


def execute(task: RunTask, artefacts: SharedArtefacts | None = None) -> dict[str, Any]:
    """Run ``task`` and return its record (never raises for a failure of the run itself).

    A run that raises a package error (a solver failure, a run-time configuration
    error) or any other exception is recorded with ``status = "failed"`` and the error,
    so that one bad run cannot lose a campaign's others.
    """
    install(artefacts)
    t0 = time.perf_counter()
    built0 = _convex.programs_built()
    base: dict[str, Any] = {"record_version": RECORD_VERSION, "index": task.index, "key": task.key,
                            "variant": task.variant, "seed": task.seed, "versions": package_versions()}
    try:
        result, built = task_result(task)
        judged = judge(result)
        if isinstance(result, OvertakingResult):
            base["reach_matrices_built"] = built
            fields, timings = _overtaking_record(result), dict(result.timings_s)
        else:
            run = next(iter(result.variants.values())).runs[0]
            fields, timings = _highway_record(run), dict(run.timings_s)
        record = {**base, **fields, "status": judged.status, "summary": judged.summary, "witness": judged.witness}
    except Exception as err:  # noqa: BLE001 - recorded, never lost: the campaign reports it
        kind = "package error" if isinstance(err, VerifyError) else "unexpected error"
        record = {**base, "status": "failed", "summary": f"failed: {kind}: {type(err).__name__}: {err}",
                  "witness": {"type": "error", "error": type(err).__name__, "message": str(err),
                              "traceback": traceback.format_exc(limit=-3) if kind == "unexpected error" else None}}
        timings = {}
    record["programs_built"] = _convex.programs_built() - built0
    record["timings_s"] = {**timings, "wall": time.perf_counter() - t0}
    return plain(record)


def task_result(task: RunTask) -> tuple[HighwayResult | OvertakingResult, int]:
    """The result of the one run ``task`` names, and (Example 2) how many transition matrices it built.

    Example 1: one seeded run at the variant's alpha, named ``"averse"`` (``"neutral"`` at
    alpha = 0); Example 2: the planner and both baselines, with the coordinator's shared
    transition matrices when installed. The campaign's record and ``rapq-verify replay``
    come from this one function.
    """
    sf = task.scenario_file()
    if sf.kind == "overtaking":
        model = build_overtaking(sf.overtaking, matrices=_REACH)
        built = sum(c[0].matrices is not _REACH.get(cache_key(c[0].matrices.spec)) for c in model.chains)
        return run_overtaking(model), built
    runs = run_many(1, task.seed, sf.settings, sf.highway)
    return HighwayResult({"averse" if sf.alpha > 0 else "neutral": runs}), 0


def _prediction_key(config: OvertakingConfig) -> str:
    """What Example 2's transition matrices depend on (a variant sweeping only the planner shares them)."""
    return repr((config.prediction_dt_s, config.n_prediction_steps, config.p_turn_right, config.p_turn_left,
                 config.bicycle_length_m, config.bicycle_width_m, config.car_length_m, config.car_width_m,
                 config.ego_length_m, config.ego_width_m))


def _overtaking_record(result: OvertakingResult) -> dict[str, Any]:
    plans = [e for e in result.events if e.certificate is not None]
    solvers: dict[str, int] = {}
    for e in plans:
        solvers[e.solver] = solvers.get(e.solver, 0) + 1
    out: dict[str, Any] = {
        "n_plans": len(plans),
        "n_replans": sum(e.kind == "rpl" for e in result.events),
        "first_lane_change_s": next((e.time_s for e in result.events if e.kind == "pl"), None),
        "max_certificate_relative": max((e.certificate.relative for e in plans), default=None),
        "solvers": solvers,
        "fallbacks": 0,
    }
    for policy in POLICIES:
        suffix = "" if policy == "planner" else f"_{policy.replace('-', '_')}"
        out[f"max_p_collision{suffix}"] = result.runs[policy].max_p_collision
        out[f"progress{suffix}_m"] = result.progress_m(policy)
    return out


def _highway_record(run: HighwayRun) -> dict[str, Any]:
    infeasible = run.first_infeasible()
    solvers: dict[str, int] = {}
    for plan in run.plans:
        solvers[plan.result.solver] = solvers.get(plan.result.solver, 0) + 1
    certificates = [p.result.certificate.relative for p in run.plans]
    return {
        "collided": run.collided,
        "first_collision_s": run.first_collision_s,
        "first_off_road_s": run.first_off_road_s,
        "min_clearance_m": run.min_clearance_m,
        "n_plans": len(run.plans),
        "n_replans": int(run.replan_times_s().size),
        "n_fcu_checks": len(run.fcu),
        "n_infeasible": sum(not r.feasible for r in run.fcu),
        "first_infeasible_s": None if infeasible is None else infeasible.time_s,
        "max_certificate_relative": max(certificates) if certificates else None,
        "solvers": solvers,
        "fallbacks": sum(p.result.fallback_reason is not None for p in run.plans),
        "progress_m": float(run.x_m[-1] - run.x_m[0]),
        "final_speed_mps": float(run.speed_mps[-1]),
        "n_infeasible_at_creation": sum(not r.feasible for r in run.fcu if r.time_s == r.plan_created_s),
        "n_clear_of_high_risk": sum(p.shielded for p in run.plans),
        "plan_s": [p.solve_s for p in run.plans],
        "lane_change_columns": [p.controller.turn_columns for p in run.plans],
        "tracking_deviation_m": run.plan_deviation_m,
        "time_s": run.time_s,
        "y_m": run.y_m,
    }
