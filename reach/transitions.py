"""Offline transition matrices ``Phi(T)`` and ``Phi([0, T])`` of the (s, v) abstraction.

For every input cell ``alpha`` the matrices map the distribution over state cells (incl.
the absorbing outside cell) at ``t_k`` to the distribution at ``t_{k+1} = t_k + T`` and
to the distribution at a uniformly chosen instant of ``[t_k, t_{k+1}]``. Two methods:

``"simulation"``
    From a ``n x n`` grid of cell-centred initial states and ``m`` cell-centred input
    values per input cell, the share of end states in each cell (``Phi(T)``) and the share
    of states at the ``n_substeps + 1`` instants ``j T / n_substeps``, ``j = 0..n_substeps``
    (``Phi([0, T])``).
``"overapprox"``
    For models whose exact solution is monotone in ``(s0, v0, u)``, the box spanned by the
    solutions from the lower and the upper corner of cell x input cell encloses every state
    the continuous model can reach, for any input signal in the input cell (comparison
    principle). ``Phi_ji = V(B_i ∩ X_j) / V(B_i)`` with ``B_i`` this box (for ``[0, T]``
    the hull with the initial cell), slightly enlarged so that boundary points are
    covered. The support of every column contains every reachable cell (sound for
    occupancy).

Translation invariance: when the model does not depend on ``s``, only the first position
cell of each speed is computed; column ``(i_s, i_v)`` is column ``(0, i_v)`` shifted by
``i_s`` position cells, with mass beyond the last cell moved to the outside cell.
"""

from __future__ import annotations

import hashlib
import json
import os
import tempfile
import zipfile
from dataclasses import asdict, dataclass
from pathlib import Path as FsPath
from typing import Literal

import numpy as np
import scipy.sparse as sp
from numpy.typing import NDArray

from reach._validate import check_count, check_positive
from reach.errors import ReachConfigError
from reach.markov import as_column_stochastic
from reach.models import AlthoffLongitudinalModel, Example2EgoModel
from reach.partition import InputPartition, StatePartition, centred_samples, interval_fractions
from reach.path import Path

__all__ = [
    "Method",
    "TransitionSpec",
    "TransitionMatrices",
    "build_transition_matrices",
    "build_instant_matrices",
    "cache_key",
    "default_cache_dir",
    "save_transition_matrices",
    "load_transition_matrices",
    "cached_transition_matrices",
    "cached_transition_matrices_with_record",
    "CacheRecord",
    "content_digest",
    "input_digest",
]

Method = Literal["simulation", "overapprox"]
Conventions = Literal["default", "cora"]
CACHE_FORMAT = 2
"""Version of the cache files: 2 records the content and input digests of every entry."""
N_VERIFY_COLUMNS = 3
"""Start columns (per input cell) that :func:`load_transition_matrices` recomputes and compares exactly."""
OVERAPPROX_BLOAT = 1e-7
"""Enlargement of the over-approximating boxes [m, m/s]: covers boundary points and rounding."""


@dataclass(frozen=True, slots=True)
class TransitionSpec:
    """Everything that determines the offline transition matrices.

    Parameters
    ----------
    model : AlthoffLongitudinalModel or Example2EgoModel
        Longitudinal dynamics.
    partition : StatePartition
        (s, v) cells.
    inputs : InputPartition
        Input cells.
    dt_s : float
        Time step ``T`` [s], > 0.
    n_substeps : int
        Instants per step used for ``Phi([0, T])`` (spacing ``dt_s / n_substeps``).
    n_state_samples : int
        Sample points per cell and dimension (simulation method).
    n_input_samples : int
        Input values per input cell (simulation method).
    method : {"simulation", "overapprox"}
        How the matrices are computed (module docstring).
    conventions : {"default", "cora"}
        ``"cora"`` reproduces CORA's Markov-chain conventions (``carReach``,
        ``findSegment``): ``Phi([0, T])`` from the instants ``T/n, ..., T`` (not 0) and
        cells ``(lo, hi]`` (``ceil``); the default uses ``0, T/n, ..., T`` and ``[lo, hi)``.
    """

    model: AlthoffLongitudinalModel | Example2EgoModel
    partition: StatePartition = StatePartition()
    inputs: InputPartition = InputPartition()
    dt_s: float = 0.5
    n_substeps: int = 5
    n_state_samples: int = 5
    n_input_samples: int = 5
    method: Method = "simulation"
    conventions: Conventions = "default"

    def __post_init__(self) -> None:
        if self.conventions not in ("default", "cora"):
            raise ReachConfigError("conventions", self.conventions, "'default' or 'cora'")
        if not isinstance(self.model, (AlthoffLongitudinalModel, Example2EgoModel)):
            raise ReachConfigError("model", self.model, "an AlthoffLongitudinalModel or Example2EgoModel")
        if not isinstance(self.partition, StatePartition):
            raise ReachConfigError("partition", self.partition, "a StatePartition")
        if not isinstance(self.inputs, InputPartition):
            raise ReachConfigError("inputs", self.inputs, "an InputPartition")
        check_positive("dt_s", self.dt_s)
        check_count("n_substeps", self.n_substeps)
        check_count("n_state_samples", self.n_state_samples)
        check_count("n_input_samples", self.n_input_samples)
        if self.method not in ("simulation", "overapprox"):
            raise ReachConfigError("method", self.method, "'simulation' or 'overapprox'")
        if self.method == "overapprox" and not self.model.exact_monotone:
            raise ReachConfigError("method", self.method, "'simulation' for a model without exact monotone solution")


@dataclass(frozen=True, slots=True, eq=False)  # holds arrays: identity equality
class TransitionMatrices:
    """Offline transition matrices of one road-user type, one pair per input cell.

    Attributes
    ----------
    spec : TransitionSpec
        Settings that produced the matrices.
    phi_time : tuple of scipy.sparse.csc_array
        ``Phi^alpha(T)``, each (n_cells + 1) x (n_cells + 1), column-stochastic.
    phi_interval : tuple of scipy.sparse.csc_array
        ``Phi^alpha([0, T])``, same shapes, column-stochastic.
    key : str
        :func:`cache_key` of ``spec`` (and of the path when the model depends on it).
    provenance : CacheRecord, optional
        Whether the matrices were built or loaded from the cache, with their digests (set
        by :func:`cached_transition_matrices`; None for matrices built in memory).
    """

    spec: TransitionSpec
    phi_time: tuple[sp.csc_array, ...]
    phi_interval: tuple[sp.csc_array, ...]
    key: str
    provenance: "CacheRecord | None" = None

    def __post_init__(self) -> None:
        n_u = self.spec.inputs.n_u
        n = self.spec.partition.n_cells + 1
        for name in ("phi_time", "phi_interval"):
            mats = tuple(getattr(self, name))
            if len(mats) != n_u:
                raise ReachConfigError(name, len(mats), f"{n_u} matrices (one per input cell)")
            checked = tuple(as_column_stochastic(f"{name}[{a}]", m) for a, m in enumerate(mats))
            if any(m.shape != (n, n) for m in checked):
                raise ReachConfigError(name, [m.shape for m in checked], f"shape ({n}, {n})")
            object.__setattr__(self, name, checked)


def _expand(
    partition: StatePartition, start: NDArray[np.int64], target: NDArray[np.int64], weight: NDArray[np.float64],
    invariant: bool,
) -> sp.csc_array:
    """Assemble one matrix from triplets (start cell, target cell, weight), adding the outside column.

    With ``invariant``, the start cells are first-position cells and every triplet is
    replicated for all position shifts.
    """
    n = partition.n_cells + 1
    out = partition.outside
    if invariant:
        shifts = np.arange(partition.n_s)
        j_s, j_v = np.divmod(target, partition.n_v)
        new_s = j_s[None, :] + shifts[:, None]
        rows = np.where((target[None, :] == out) | (new_s >= partition.n_s), out, partition.index(new_s, j_v[None, :]))
        cols = start[None, :] + shifts[:, None] * partition.n_v
        vals = np.broadcast_to(weight, rows.shape)
        rows, cols, vals = rows.ravel(), cols.ravel(), vals.ravel()
    else:
        rows, cols, vals = target, start, weight
    rows = np.concatenate([rows, [out]])
    cols = np.concatenate([cols, [out]])
    vals = np.concatenate([vals, [1.0]])
    matrix = sp.csc_array(sp.coo_array((vals, (rows, cols)), shape=(n, n)))
    matrix.sum_duplicates()
    np.clip(matrix.data, 0.0, 1.0, out=matrix.data)  # summed shares may round to 1 + 1 ulp
    return matrix


def _simulated_cells(spec: TransitionSpec, path: Path | None, start: NDArray[np.int64]) -> NDArray[np.int64]:
    """Cells of the simulated samples at the instants ``j T / n_substeps``: shape (n_t, n_u, n_start, n_x^2, n_w)."""
    part, inputs = spec.partition, spec.inputs
    n_x, n_w = spec.n_state_samples, spec.n_input_samples
    s_lo, s_hi, v_lo, v_hi = (b[start] for b in part.bounds())
    s0 = np.repeat(centred_samples(s_lo, s_hi, n_x), n_x, axis=1)  # (n_start, n_x^2)
    v0 = np.tile(centred_samples(v_lo, v_hi, n_x), (1, n_x))
    u_edges = inputs.edges
    u = centred_samples(u_edges[:-1], u_edges[1:], n_w)  # (n_u, n_w)
    shape = (inputs.n_u, start.size, n_x * n_x, n_w)
    s0_b = np.broadcast_to(s0[None, :, :, None], shape)
    v0_b = np.broadcast_to(v0[None, :, :, None], shape)
    u_b = np.broadcast_to(u[:, None, None, :], shape)
    times = spec.dt_s * np.arange(spec.n_substeps + 1) / spec.n_substeps
    s_t, v_t = spec.model.trajectory(s0_b, v0_b, u_b, times, path)
    return part.cell_of(s_t, v_t, upper_closed=spec.conventions == "cora")


def _count_triplets(
    part: StatePartition, start: NDArray[np.int64], cells: NDArray[np.int64]
) -> tuple[NDArray, NDArray, NDArray]:
    """Triplets (start cell, target cell, share) of sample cells of shape (n_t, n_start, ...)."""
    n = part.n_cells + 1
    slot = np.broadcast_to(np.arange(start.size).reshape((1, -1) + (1,) * (cells.ndim - 2)), cells.shape)
    uniq, counts = np.unique(slot.ravel() * n + cells.ravel(), return_counts=True)
    slot_u, target = np.divmod(uniq, n)
    return start[slot_u], target, counts / (cells.size / start.size)


def _simulation_triplets(
    spec: TransitionSpec, path: Path | None, start: NDArray[np.int64]
) -> list[tuple[tuple[NDArray, NDArray, NDArray], tuple[NDArray, NDArray, NDArray]]]:
    cells = _simulated_cells(spec, path, start)  # (n_t, n_u, n_start, n_x^2, n_w)
    first = 1 if spec.conventions == "cora" else 0  # CORA's time interval: the instants T/n .. T
    return [
        (_count_triplets(spec.partition, start, cells[-1:, a]), _count_triplets(spec.partition, start, cells[first:, a]))
        for a in range(spec.inputs.n_u)
    ]


def build_instant_matrices(spec: TransitionSpec, path: Path | None = None) -> tuple[tuple[sp.csc_array, ...], ...]:
    """Simulated ``Phi^alpha(j T / n_substeps)`` for every instant ``j = 0 .. n_substeps`` and input cell.

    ``Phi([0, T])`` of the simulation method is their mean; they give the distribution at
    each instant of a step (for a time-resolved collision estimate). Built by simulation
    whatever ``spec.method`` is.

    Parameters
    ----------
    spec : TransitionSpec
        Model, cells, step and sampling.
    path : Path, optional
        Needed only for a model that depends on the position along the path.

    Returns
    -------
    tuple of tuple of scipy.sparse.csc_array
        ``out[j][alpha]``, each (n_cells + 1) x (n_cells + 1), column-stochastic.
    """
    part = spec.partition
    invariant = not spec.model.depends_on_position(path)
    start = part.index(0, np.arange(part.n_v)) if invariant else np.arange(part.n_cells)
    cells = _simulated_cells(spec, None if invariant else path, start)
    return tuple(
        tuple(_expand(part, *_count_triplets(part, start, cells[j : j + 1, a]), invariant) for a in range(spec.inputs.n_u))
        for j in range(cells.shape[0])
    )


def _box_triplets(
    part: StatePartition, start: NDArray[np.int64], s_lo: NDArray, s_hi: NDArray, v_lo: NDArray, v_hi: NDArray
) -> tuple[NDArray, NDArray, NDArray]:
    """Triplets of the volume fractions of boxes (one per start cell) over the cells.

    The boxes are enlarged by :data:`OVERAPPROX_BLOAT`, except below the start cell's own
    position (positions never decrease) and outside the speed range (speeds are clipped
    into it, as by :meth:`StatePartition.cell_of`).
    """
    v_range = part.v_range_mps
    v_lo = np.clip(v_lo - OVERAPPROX_BLOAT, *v_range)
    v_hi = np.clip(v_hi + OVERAPPROX_BLOAT, *v_range)
    s_floor = part.bounds()[0][start]
    fs = interval_fractions(part.s_edges_m, np.maximum(s_lo - OVERAPPROX_BLOAT, s_floor), s_hi + OVERAPPROX_BLOAT)
    fv = interval_fractions(part.v_edges_mps, v_lo, v_hi)
    frac = np.einsum("ks,kv->ksv", fs, fv).reshape(start.size, part.n_cells)
    full = np.concatenate([frac, np.clip(1.0 - frac.sum(axis=1, keepdims=True), 0.0, None)], axis=1)
    full /= full.sum(axis=1, keepdims=True)
    slot, target = np.nonzero(full)
    return start[slot], target, full[slot, target]


def _overapprox_triplets(
    spec: TransitionSpec, start: NDArray[np.int64]
) -> list[tuple[tuple[NDArray, NDArray, NDArray], tuple[NDArray, NDArray, NDArray]]]:
    part, model = spec.partition, spec.model
    s_lo, s_hi, v_lo, v_hi = (b[start] for b in part.bounds())
    u_edges = spec.inputs.edges
    result = []
    for a in range(spec.inputs.n_u):
        (s_min,), (v_min,) = model.trajectory(s_lo, v_lo, u_edges[a], [spec.dt_s])
        (s_max,), (v_max,) = model.trajectory(s_hi, v_hi, u_edges[a + 1], [spec.dt_s])
        time = _box_triplets(part, start, s_min, s_max, v_min, v_max)
        interval = _box_triplets(part, start, s_lo, s_max, np.minimum(v_lo, v_min), np.maximum(v_hi, v_max))
        result.append((time, interval))
    return result


def build_transition_matrices(spec: TransitionSpec, path: Path | None = None) -> TransitionMatrices:
    """Compute ``Phi^alpha(T)`` and ``Phi^alpha([0, T])`` for every input cell.

    Parameters
    ----------
    spec : TransitionSpec
        Model, cells, step and method.
    path : Path, optional
        Needed only when the model depends on the position along the path (the
        Example 2 ego on a curved path); then every position cell is computed.

    Returns
    -------
    TransitionMatrices
    """
    part = spec.partition
    invariant = not spec.model.depends_on_position(path)
    start = part.index(0, np.arange(part.n_v)) if invariant else np.arange(part.n_cells)
    if spec.method == "simulation":
        triplets = _simulation_triplets(spec, None if invariant else path, start)
    else:
        triplets = _overapprox_triplets(spec, start)
    phi_time = tuple(_expand(part, *time, invariant) for time, _ in triplets)
    phi_interval = tuple(_expand(part, *interval, invariant) for _, interval in triplets)
    return TransitionMatrices(spec, phi_time, phi_interval, cache_key(spec, path))


def _key_content(spec: TransitionSpec, path: Path | None) -> str:
    content = {
        "format": CACHE_FORMAT,
        "model": type(spec.model).__name__,
        "spec": asdict(spec),
    }
    if path is not None and spec.model.depends_on_position(path):
        content["path"] = hashlib.sha256(np.ascontiguousarray(path.xy_m).tobytes()).hexdigest()
    return json.dumps(content, sort_keys=True, default=repr)


def input_digest(spec: TransitionSpec, path: Path | None = None) -> str:
    """Full SHA-256 (64 hexadecimal digits) of every input that determines the matrices (:func:`cache_key` is its prefix).

    Parameters
    ----------
    spec : TransitionSpec
        Settings of the matrices.
    path : Path, optional
        The path, for models that depend on the position along it.
    """
    return hashlib.sha256(_key_content(spec, path).encode()).hexdigest()


def cache_key(spec: TransitionSpec, path: Path | None = None) -> str:
    """SHA-256 key of every parameter that affects the matrices.

    Includes the model class and parameters, partition, inputs, step, sampling settings,
    method and a format version; the path's vertices only when the model depends on them.

    Parameters
    ----------
    spec : TransitionSpec
        Settings of the matrices.
    path : Path, optional
        The path, for models that depend on the position along it.

    Returns
    -------
    str
        32 hexadecimal digits (the first of :func:`input_digest`).
    """
    return input_digest(spec, path)[:32]


def content_digest(matrices: TransitionMatrices) -> str:
    """SHA-256 of the matrices' content: shape, dtype and bytes of every CSC array, in a fixed order.

    Parameters
    ----------
    matrices : TransitionMatrices
    """
    return _digest(matrices.phi_time, matrices.phi_interval)


def _digest(phi_time: tuple[sp.csc_array, ...], phi_interval: tuple[sp.csc_array, ...]) -> str:
    h = hashlib.sha256()
    for mats in (phi_time, phi_interval):
        for m in mats:
            h.update(repr(m.shape).encode())
            for arr in (m.indptr, m.indices, m.data):
                a = np.ascontiguousarray(arr)
                h.update(f"{a.dtype.str}{a.shape}".encode())
                h.update(a.tobytes())
    return h.hexdigest()


@dataclass(frozen=True, slots=True)
class CacheRecord:
    """Where a set of transition matrices came from, for a report.

    Attributes
    ----------
    status : {"built", "loaded", "rebuilt"}
        Built (no cache entry), loaded (verified entry), or rebuilt because the entry
        failed verification (``rejected`` says why).
    key : str
        :func:`cache_key` (the file name).
    input_digest : str
        :func:`input_digest` of the spec (and path).
    content_digest : str
        :func:`content_digest` of the matrices used.
    file : str or None
        The cache file (None when nothing was written or read).
    rejected : str or None
        Why an existing entry was not used.
    """

    status: Literal["built", "loaded", "rebuilt"]
    key: str
    input_digest: str
    content_digest: str
    file: str | None = None
    rejected: str | None = None


def default_cache_dir() -> FsPath:
    """``$XDG_CACHE_HOME/rapq-verify/reach``, or ``~/.cache/rapq-verify/reach``."""
    base = os.environ.get("XDG_CACHE_HOME") or os.path.join(os.path.expanduser("~"), ".cache")
    return FsPath(base) / "rapq-verify" / "reach"


def _file(cache_dir: FsPath | str, key: str) -> FsPath:
    return FsPath(cache_dir) / f"transitions-{key}.npz"


def save_transition_matrices(
    matrices: TransitionMatrices, cache_dir: FsPath | str | None = None, path: Path | None = None
) -> FsPath:
    """Write ``matrices`` to ``cache_dir`` (default :func:`default_cache_dir`) atomically.

    The file is written to a temporary file in the same directory and moved into place
    with :func:`os.replace`, so readers never see a partial file.

    The file records the :func:`input_digest` of the spec (and ``path``) and the
    :func:`content_digest` of the matrices; :func:`load_transition_matrices` verifies both.

    Parameters
    ----------
    matrices : TransitionMatrices
    cache_dir : path-like, optional
    path : Path, optional
        The path the matrices were built for (models that depend on the position).

    Returns
    -------
    pathlib.Path
        The written file, named by :attr:`TransitionMatrices.key`.
    """
    if input_digest(matrices.spec, path)[:32] != matrices.key:
        raise ReachConfigError("path", path, "the path the matrices were built for (their key includes it)")
    directory = FsPath(cache_dir) if cache_dir is not None else default_cache_dir()
    directory.mkdir(parents=True, exist_ok=True)
    arrays: dict[str, NDArray] = {
        "key": np.array(matrices.key),
        "input_digest": np.array(input_digest(matrices.spec, path)),
        "content_digest": np.array(content_digest(matrices)),
    }
    for name in ("phi_time", "phi_interval"):
        for a, m in enumerate(getattr(matrices, name)):
            arrays[f"{name}_{a}_data"] = m.data
            arrays[f"{name}_{a}_indices"] = m.indices
            arrays[f"{name}_{a}_indptr"] = m.indptr
    target = _file(directory, matrices.key)
    fd, tmp = tempfile.mkstemp(dir=directory, prefix=".tmp-", suffix=".npz")
    try:
        with os.fdopen(fd, "wb") as handle:
            np.savez(handle, allow_pickle=True, **arrays)  # numpy's default, named: no key of **arrays can stand for it
        os.replace(tmp, target)
    except BaseException:
        if os.path.exists(tmp):
            os.unlink(tmp)
        raise
    return target


def _verify(spec: TransitionSpec, path: Path | None, matrices: TransitionMatrices) -> str | None:
    """Recompute :data:`N_VERIFY_COLUMNS` start columns per input cell and compare them exactly; None when equal.

    The columns are chosen from the content digest, so a modified entry cannot know in
    advance which columns are checked. Only for the simulation method (deterministic
    sample points: the rebuild is bit-identical).
    """
    part = spec.partition
    invariant = not spec.model.depends_on_position(path)
    if invariant:  # every column must be its speed's first-position column, shifted
        base = part.index(0, np.arange(part.n_v))
        for name in ("phi_time", "phi_interval"):
            for a, stored in enumerate(getattr(matrices, name)):
                sub = sp.coo_array(stored[:, base])
                again = _expand(part, base[sub.col], sub.row, sub.data, True)
                again.sort_indices()
                if not (np.array_equal(again.indptr, stored.indptr) and np.array_equal(again.indices, stored.indices)
                        and np.array_equal(again.data, stored.data)):
                    return f"{name}[{a}] is not translation invariant"
    if spec.method != "simulation":
        return None
    candidates = part.index(0, np.arange(part.n_v)) if invariant else np.arange(part.n_cells)
    rng = np.random.default_rng(int(content_digest(matrices)[:16], 16))
    start = np.sort(rng.choice(candidates, size=min(N_VERIFY_COLUMNS, candidates.size), replace=False))
    fresh = _simulation_triplets(spec, None if invariant else path, start)
    for a, (time, interval) in enumerate(fresh):
        for name, (cols, rows, vals) in (("phi_time", time), ("phi_interval", interval)):
            stored = getattr(matrices, name)[a]
            for c in np.unique(cols):
                lo, hi = stored.indptr[c], stored.indptr[c + 1]
                got = dict(zip(stored.indices[lo:hi].tolist(), stored.data[lo:hi].tolist(), strict=True))
                sel = cols == c
                want = dict(zip(rows[sel].tolist(), np.clip(vals[sel], 0.0, 1.0).tolist(), strict=True))
                if got.keys() != want.keys() or any(abs(got[r] - want[r]) > 1e-12 for r in want):
                    return f"{name}[{a}] column {int(c)} differs from a rebuild"
    return None


def _load(
    spec: TransitionSpec, path: Path | None, cache_dir: FsPath | str | None
) -> tuple[TransitionMatrices | None, FsPath, str | None]:
    """Load and verify an entry: (matrices or None, file, reason for rejecting an existing entry)."""
    key = cache_key(spec, path)
    file = _file(cache_dir if cache_dir is not None else default_cache_dir(), key)
    n = spec.partition.n_cells + 1
    if not file.exists():
        return None, file, None
    try:
        with np.load(file, allow_pickle=False) as data:
            if str(data["key"]) != key:
                return None, file, "key differs from the file name"
            if str(data["input_digest"]) != input_digest(spec, path):
                return None, file, "input digest differs from the spec's"
            stored_digest = str(data["content_digest"])
            mats = {
                name: tuple(
                    sp.csc_array(
                        (data[f"{name}_{a}_data"], data[f"{name}_{a}_indices"], data[f"{name}_{a}_indptr"]),
                        shape=(n, n),
                    )
                    for a in range(spec.inputs.n_u)
                )
                for name in ("phi_time", "phi_interval")
            }
        digest = _digest(mats["phi_time"], mats["phi_interval"])
        if digest != stored_digest:
            return None, file, "content digest differs from the recorded one"
        record = CacheRecord("loaded", key, input_digest(spec, path), digest, str(file))
        matrices = TransitionMatrices(spec, mats["phi_time"], mats["phi_interval"], key, record)
    except (OSError, KeyError, ValueError, zipfile.BadZipFile) as exc:
        return None, file, f"unreadable or invalid entry ({type(exc).__name__}: {str(exc)[:120]})"
    problem = _verify(spec, path, matrices)
    if problem is not None:
        return None, file, problem
    return matrices, file, None


def load_transition_matrices(
    spec: TransitionSpec, path: Path | None = None, cache_dir: FsPath | str | None = None
) -> TransitionMatrices | None:
    """Load the matrices of ``spec`` from the cache, or return None when absent or failing verification.

    An entry is used only when its key, its recorded input digest (:func:`input_digest`)
    and its recorded content digest (:func:`content_digest`) match, the matrices are
    column-stochastic, and :data:`N_VERIFY_COLUMNS` start columns per input cell recomputed
    from the spec equal the stored ones exactly (simulation method). A planted or corrupted
    entry is therefore rejected, never silently used.

    Parameters
    ----------
    spec : TransitionSpec
        Settings of the matrices (they determine the file name via :func:`cache_key`).
    path : Path, optional
        The path, for models that depend on the position along it.
    cache_dir : path-like, optional
        Cache directory (default :func:`default_cache_dir`).
    """
    return _load(spec, path, cache_dir)[0]


def cached_transition_matrices_with_record(
    spec: TransitionSpec, path: Path | None = None, cache_dir: FsPath | str | None = None
) -> tuple[TransitionMatrices, CacheRecord]:
    """Load the verified matrices of ``spec`` from ``cache_dir``, or build and save them; say which.

    Parameters
    ----------
    spec : TransitionSpec
        Settings of the matrices.
    path : Path, optional
        The path, for models that depend on the position along it.
    cache_dir : path-like, optional
        Cache directory (default :func:`default_cache_dir`); the only place written.

    Returns
    -------
    (TransitionMatrices, CacheRecord)
        The record is also the matrices' ``provenance``.
    """
    loaded, _, rejected = _load(spec, path, cache_dir)
    if loaded is not None and loaded.provenance is not None:
        return loaded, loaded.provenance
    built = build_transition_matrices(spec, path)
    target = save_transition_matrices(built, cache_dir, path)
    record = CacheRecord("rebuilt" if rejected else "built", built.key, input_digest(spec, path), content_digest(built),
                         str(target), rejected)
    return TransitionMatrices(spec, built.phi_time, built.phi_interval, built.key, record), record


def cached_transition_matrices(
    spec: TransitionSpec, path: Path | None = None, cache_dir: FsPath | str | None = None
) -> TransitionMatrices:
    """Load the verified matrices of ``spec`` from ``cache_dir``, or build and save them.

    The result's ``provenance`` (:class:`CacheRecord`) says whether they were built, loaded
    or rebuilt, with their digests.

    Parameters
    ----------
    spec : TransitionSpec
        Settings of the matrices.
    path : Path, optional
        The path, for models that depend on the position along it.
    cache_dir : path-like, optional
        Cache directory (default :func:`default_cache_dir`); the only place written.
    """
    return cached_transition_matrices_with_record(spec, path, cache_dir)[0]
