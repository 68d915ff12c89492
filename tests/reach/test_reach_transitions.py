"""reach.transitions: stochastic columns, soundness of the over-approximation, translation invariance, cache."""

from __future__ import annotations

import os
from pathlib import Path as FsPath

import numpy as np
import pytest
import scipy.sparse as sp

from reach import (
    AlthoffLongitudinalModel,
    Example2EgoModel,
    InputPartition,
    ReachConfigError,
    StatePartition,
    TransitionSpec,
    build_transition_matrices,
    cache_key,
    cached_transition_matrices,
    load_transition_matrices,
    save_transition_matrices,
)
from reach.transitions import _expand, _simulation_triplets

MODELS = {"car": AlthoffLongitudinalModel.car(), "bicycle": AlthoffLongitudinalModel.bicycle()}
PARTITIONS = {"default": StatePartition(), "fine": StatePartition(ds_m=2.5, dv_mps=1.0)}


@pytest.fixture(scope="module")
def built() -> dict[tuple[str, str, str], object]:
    return {
        (m, p, method): build_transition_matrices(TransitionSpec(MODELS[m], PARTITIONS[p], method=method))
        for m in MODELS
        for p in PARTITIONS
        for method in ("simulation", "overapprox")
    }


@pytest.mark.parametrize("method", ["simulation", "overapprox"])
@pytest.mark.parametrize("model", sorted(MODELS))
def test_columns_are_stochastic_and_outside_absorbs(built, model: str, method: str) -> None:
    mats = built[(model, "default", method)]
    for phi in mats.phi_time + mats.phi_interval:
        assert phi.shape == (401, 401)
        np.testing.assert_allclose(np.asarray(phi.sum(axis=0)).ravel(), 1.0, atol=1e-12)
        assert phi.data.min() >= 0.0 and phi.data.max() <= 1.0
        assert phi[400, 400] == 1.0
        # speeds never leave [0, 20] and positions never decrease
        rows, cols = phi.nonzero()
        inside = (rows < 400) & (cols < 400)
        assert np.all(rows[inside] // 10 >= cols[inside] // 10)


@pytest.mark.parametrize("partition", sorted(PARTITIONS))
@pytest.mark.parametrize("model", sorted(MODELS))
def test_overapprox_support_contains_simulated_support(built, model: str, partition: str) -> None:
    sim, over = built[(model, partition, "simulation")], built[(model, partition, "overapprox")]
    for kind in ("phi_time", "phi_interval"):
        for a, (ps, po) in enumerate(zip(getattr(sim, kind), getattr(over, kind), strict=True)):
            missing = (ps != 0).astype(int) - (po != 0).astype(int)
            assert missing.max() <= 0, f"{kind}[{a}]: simulated transitions outside the over-approximation"
    # and it is strictly larger somewhere (it also covers time-varying inputs)
    assert sum(o.nnz for o in over.phi_time) > sum(s.nnz for s in sim.phi_time)


@pytest.mark.parametrize("model", sorted(MODELS))
def test_overapprox_support_contains_random_time_varying_trajectories(built, model: str) -> None:
    """Sound for occupancy: every state reached with any input signal in the cell lies in the support."""
    rng = np.random.default_rng(7)
    part, inputs, dyn = PARTITIONS["default"], InputPartition(), MODELS[model]
    over = built[(model, "default", "overapprox")]
    n = 100_000
    cell = rng.integers(part.n_cells, size=n)
    alpha = rng.integers(inputs.n_u, size=n)
    s_lo, s_hi, v_lo, v_hi = (b[cell] for b in part.bounds())
    s, v = rng.uniform(s_lo, s_hi), rng.uniform(v_lo, v_hi)
    s[:100], v[:100] = s_hi[:100], v_hi[:100]  # corners are the extreme cases
    edges = inputs.edges
    visited = [part.cell_of(s, v)]
    for _ in range(5):  # five pieces of 0.1 s with independent inputs from the cell
        u = rng.uniform(edges[alpha], edges[alpha + 1])
        (s,), (v,) = dyn.trajectory(s, v, u, [0.1])
        visited.append(part.cell_of(s, v))
    for a in range(inputs.n_u):
        sel = alpha == a
        time_support = over.phi_time[a].toarray() > 0.0
        interval_support = over.phi_interval[a].toarray() > 0.0
        assert np.all(time_support[visited[-1][sel], cell[sel]])
        for cells in visited:
            assert np.all(interval_support[cells[sel], cell[sel]])


def test_translation_invariance_equals_computing_every_cell() -> None:
    spec = TransitionSpec(MODELS["car"], StatePartition(s_range_m=(0.0, 60.0)))
    invariant = build_transition_matrices(spec)
    every = _simulation_triplets(spec, None, np.arange(spec.partition.n_cells))
    for a, (time, interval) in enumerate(every):
        for full, shifted in ((time, invariant.phi_time[a]), (interval, invariant.phi_interval[a])):
            direct = _expand(spec.partition, *full, invariant=False)
            assert abs(direct - shifted).max() < 1e-12


def test_position_dependent_model_builds_every_cell() -> None:
    from reach import Arc, Line, Path

    curved = Path.from_pieces((0.0, 0.0), 0.0, [Line(20.0), Arc(15.0, np.pi / 2, "left"), Line(30.0)])
    spec = TransitionSpec(Example2EgoModel(max_step_s=0.05), StatePartition(s_range_m=(0.0, 60.0)), n_substeps=2)
    mats = build_transition_matrices(spec, curved)
    straight = build_transition_matrices(spec)
    for phi in mats.phi_time:
        np.testing.assert_allclose(np.asarray(phi.sum(axis=0)).ravel(), 1.0, atol=1e-12)
    # the friction circle slows the ego in the curve: matrices differ from the straight road's
    assert max(abs(c - s).max() for c, s in zip(mats.phi_time, straight.phi_time, strict=True)) > 0.0
    assert mats.key != straight.key


def test_cache_round_trip_is_exact_and_atomic(tmp_path: FsPath) -> None:
    spec = TransitionSpec(MODELS["bicycle"])
    assert load_transition_matrices(spec, cache_dir=tmp_path) is None
    first = cached_transition_matrices(spec, cache_dir=tmp_path)
    files = sorted(os.listdir(tmp_path))
    assert files == [f"transitions-{first.key}.npz"]  # no temporary file left behind
    mtime = os.stat(tmp_path / files[0]).st_mtime_ns
    second = cached_transition_matrices(spec, cache_dir=tmp_path)
    assert os.stat(tmp_path / files[0]).st_mtime_ns == mtime  # loaded, not rebuilt
    for a in range(6):
        assert (first.phi_time[a] != second.phi_time[a]).nnz == 0
        assert (first.phi_interval[a] != second.phi_interval[a]).nnz == 0
    assert second.spec == spec


def test_corrupt_cache_file_is_ignored(tmp_path: FsPath) -> None:
    spec = TransitionSpec(MODELS["bicycle"])
    (tmp_path / f"transitions-{cache_key(spec)}.npz").write_bytes(b"not a zip file")
    assert load_transition_matrices(spec, cache_dir=tmp_path) is None
    path = save_transition_matrices(build_transition_matrices(spec), tmp_path)
    assert load_transition_matrices(spec, cache_dir=tmp_path) is not None and path.exists()


def test_cache_key_changes_with_every_parameter() -> None:
    base = TransitionSpec(MODELS["car"])
    variants = [
        TransitionSpec(MODELS["bicycle"]),
        TransitionSpec(AlthoffLongitudinalModel(7.0, 7.32, 19.0)),
        TransitionSpec(MODELS["car"], StatePartition(ds_m=2.5)),
        TransitionSpec(MODELS["car"], inputs=InputPartition(n_u=4)),
        TransitionSpec(MODELS["car"], dt_s=0.25),
        TransitionSpec(MODELS["car"], n_substeps=10),
        TransitionSpec(MODELS["car"], n_state_samples=3),
        TransitionSpec(MODELS["car"], n_input_samples=3),
        TransitionSpec(MODELS["car"], method="overapprox"),
        TransitionSpec(Example2EgoModel()),
    ]
    keys = {cache_key(v) for v in variants}
    assert len(keys) == len(variants) and cache_key(base) not in keys
    assert cache_key(TransitionSpec(AlthoffLongitudinalModel.car())) == cache_key(base)


def test_default_cache_dir_honours_xdg(monkeypatch: pytest.MonkeyPatch, tmp_path: FsPath) -> None:
    from reach import default_cache_dir

    monkeypatch.setenv("XDG_CACHE_HOME", str(tmp_path))
    assert default_cache_dir() == tmp_path / "rapq-verify" / "reach"


@pytest.mark.parametrize("dt", [0.0, -0.5])
def test_non_positive_time_step_is_rejected(dt: float) -> None:
    with pytest.raises(ReachConfigError, match=rf"dt_s = {dt}: expected > 0"):
        TransitionSpec(MODELS["car"], dt_s=dt)


def test_other_bad_specs_are_rejected() -> None:
    with pytest.raises(ReachConfigError, match=r"method = 'exact'"):
        TransitionSpec(MODELS["car"], method="exact")  # type: ignore[arg-type]
    with pytest.raises(ReachConfigError, match=r"method = 'overapprox': expected 'simulation' for a model without"):
        TransitionSpec(Example2EgoModel(), method="overapprox")
    with pytest.raises(ReachConfigError, match=r"n_state_samples = 0"):
        TransitionSpec(MODELS["car"], n_state_samples=0)
    with pytest.raises(ReachConfigError, match=r"model = 'car'"):
        TransitionSpec("car")  # type: ignore[arg-type]


def test_matrices_with_wrong_columns_are_rejected() -> None:
    from reach import TransitionMatrices

    spec = TransitionSpec(MODELS["car"])
    good = build_transition_matrices(spec)
    bad = sp.csc_array(good.phi_time[0] * 0.5)
    with pytest.raises(ReachConfigError, match=r"phi_time\[0\] = 'column 0 sums to 0.5'"):
        TransitionMatrices(spec, (bad,) + good.phi_time[1:], good.phi_interval, good.key)


def test_interval_matrix_is_the_mean_of_the_time_point_matrices() -> None:
    """Phi([0, T]) = (1 / (n + 1)) sum_j Phi(j T / n), j = 0..n (Phi(0) = I), for the simulation method."""
    part = StatePartition(s_range_m=(0.0, 60.0))
    n = 5
    spec = TransitionSpec(MODELS["car"], part, dt_s=0.5, n_substeps=n)
    interval = build_transition_matrices(spec).phi_interval
    points = [build_transition_matrices(TransitionSpec(MODELS["car"], part, dt_s=0.1 * j, n_substeps=1)).phi_time
              for j in range(1, n + 1)]
    for a in range(6):
        mean = (sp.eye_array(part.n_cells + 1) + sum(p[a] for p in points)) / (n + 1)
        assert abs(mean - interval[a]).max() < 1e-12
