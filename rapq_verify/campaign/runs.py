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
* reach transition matrices, one per participant model and partition (Example 2's take
  about 80 ms per run to build without the on-disk cache, as on a fresh Dask worker).

What a variant shares, how its one run is made and what its record holds are its kind's
(:class:`rapq_verify.kinds.CampaignPart`: ``share``, ``run``, ``record``).

A worker installs them once (:func:`install`), and each record counts what the run had
to build itself (``programs_built``, ``reach_matrices_built``: 0 when sharing worked).
The grid transitions (0.3 ms) and LQR gains are cheaper to recompute than to ship.
"""

from __future__ import annotations

import time
import traceback
from dataclasses import dataclass, field
from typing import Any, Mapping

from reach import TransitionMatrices

from .._json import plain
from .._provenance import versions
from ..errors import VerifyError
from ..kinds import kind_named
from ..planner import ConvexProgram, install_programs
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

    Each variant's kind says what its runs can share (:attr:`~rapq_verify.kinds.CampaignPart.share`):
    e.g. the planner problem at the initial state of a ``method = "convex"`` variant, solved
    once so that cvxpy compiles it, or Example 2's transition matrices of a new prediction.
    What fails to build is left out: the variant's runs build it (or fail and record why).
    """
    matrices: dict[str, TransitionMatrices] = {}
    seen: set[str] = set()
    programs: list[ConvexProgram] = []
    for variant in variants:
        sf = variant.scenario
        shared = kind_named(sf.kind).campaign.share(sf)
        if shared is None or shared[0] in seen:
            continue
        seen.add(shared[0])
        try:
            built_programs, built_matrices = shared[1]()
        except Exception:                # the variant's runs fail and record why
            continue
        programs += [p for p in built_programs if all(p is not q for q in programs)]
        matrices.update(built_matrices)
    return SharedArtefacts(token, tuple(programs), matrices)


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
        result, extra = task_result(task)
        judged = judge(result)
        fields, timings = kind_named(task.scenario_file().kind).campaign.record(result)
        record = {**base, **extra, **fields, "status": judged.status, "summary": judged.summary,
                  "witness": judged.witness}
    except Exception as err:  # recorded, never lost: the campaign reports it
        kind = "package error" if isinstance(err, VerifyError) else "unexpected error"
        record = {**base, "status": "failed", "summary": f"failed: {kind}: {type(err).__name__}: {err}",
                  "witness": {"type": "error", "error": type(err).__name__, "message": str(err),
                              "traceback": traceback.format_exc(limit=-3) if kind == "unexpected error" else None}}
        timings = {}
    record["programs_built"] = _convex.programs_built() - built0
    record["timings_s"] = {**timings, "wall": time.perf_counter() - t0}
    return plain(record)


def task_result(task: RunTask) -> tuple[Any, dict[str, Any]]:
    """The result of the one run ``task`` names, and the record fields the run adds.

    The run is the kind's (:attr:`~rapq_verify.kinds.CampaignPart.run`), with the
    coordinator's shared artefacts when installed (Example 1: one seeded run at the
    variant's alpha; Example 2: the planner and both baselines, and how many transition
    matrices the run built). The campaign's record and ``rapq-verify replay`` come from
    this one function.
    """
    sf = task.scenario_file()
    return kind_named(sf.kind).campaign.run(sf, task.seed, _REACH)
