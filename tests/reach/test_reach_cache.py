"""Integrity of the cached transition matrices: digests recorded and verified, tampered entries rebuilt."""

from __future__ import annotations

from pathlib import Path as FsPath

import numpy as np
import pytest
import scipy.sparse as sp

from reach import (
    AlthoffLongitudinalModel,
    TransitionSpec,
    build_transition_matrices,
    cache_key,
    cached_transition_matrices,
    cached_transition_matrices_with_record,
    content_digest,
    input_digest,
    load_transition_matrices,
)
from reach.transitions import CacheRecord, TransitionMatrices

SPEC = TransitionSpec(AlthoffLongitudinalModel.bicycle())


def _rewrite(file: FsPath, change, recompute_digest: bool) -> None:
    """Apply ``change(arrays)`` to a cache file's arrays, optionally recomputing its content digest (a forger)."""
    with np.load(file, allow_pickle=False) as data:
        arrays = {k: data[k].copy() for k in data.files}
    change(arrays)
    if recompute_digest:
        n = SPEC.partition.n_cells + 1
        mats = {name: tuple(sp.csc_array((arrays[f"{name}_{a}_data"], arrays[f"{name}_{a}_indices"],
                                          arrays[f"{name}_{a}_indptr"]), shape=(n, n)) for a in range(SPEC.inputs.n_u))
                for name in ("phi_time", "phi_interval")}
        arrays["content_digest"] = np.array(content_digest(TransitionMatrices(SPEC, mats["phi_time"], mats["phi_interval"],
                                                                              cache_key(SPEC))))
    with open(file, "wb") as handle:
        np.savez(handle, **arrays)


def _file_of(record: CacheRecord | None) -> FsPath:
    """The cache file of a record (every record of these tests names the file written or read)."""
    assert record is not None and record.file is not None, record
    return FsPath(record.file)


def _rejected(record: CacheRecord) -> str:
    """Why the record's cache entry was rejected (it must have been)."""
    assert record.status == "rebuilt" and record.rejected is not None, record
    return record.rejected


def _put_matrix(arrays: dict, name: str, a: int, matrix: sp.csc_array) -> None:
    m = sp.csc_array(matrix)
    arrays[f"{name}_{a}_data"], arrays[f"{name}_{a}_indices"], arrays[f"{name}_{a}_indptr"] = m.data, m.indices, m.indptr


def test_first_use_builds_then_loads_with_the_same_digests(tmp_path: FsPath) -> None:
    _, rec1 = cached_transition_matrices_with_record(SPEC, cache_dir=tmp_path)
    second, rec2 = cached_transition_matrices_with_record(SPEC, cache_dir=tmp_path)
    assert (rec1.status, rec2.status) == ("built", "loaded")
    assert rec1.content_digest == rec2.content_digest == content_digest(build_transition_matrices(SPEC))
    assert rec1.input_digest == rec2.input_digest == input_digest(SPEC) and rec1.key == cache_key(SPEC)
    assert second.provenance == rec2 and rec2.file == rec1.file and rec2.rejected is None
    assert build_transition_matrices(SPEC).provenance is None


@pytest.mark.parametrize("forger", [False, True], ids=["digest-kept", "digest-recomputed"])
def test_a_planted_stochastic_matrix_is_rejected_and_rebuilt(tmp_path: FsPath, forger: bool) -> None:
    _, built = cached_transition_matrices_with_record(SPEC, cache_dir=tmp_path)
    n = SPEC.partition.n_cells + 1
    # the identity is column-stochastic and translation invariant: only the digests and the rebuild catch it
    _rewrite(_file_of(built), lambda arr: _put_matrix(arr, "phi_time", 3, sp.eye_array(n, format="csc")), forger)
    assert load_transition_matrices(SPEC, cache_dir=tmp_path) is None
    again, record = cached_transition_matrices_with_record(SPEC, cache_dir=tmp_path)
    assert record.status == "rebuilt" and record.rejected
    assert ("content digest" in record.rejected) != forger
    assert record.content_digest == built.content_digest
    assert (again.phi_time[3] != build_transition_matrices(SPEC).phi_time[3]).nnz == 0
    assert cached_transition_matrices_with_record(SPEC, cache_dir=tmp_path)[1].status == "loaded"  # repaired


def test_a_change_in_a_shifted_column_is_caught_by_the_invariance_check(tmp_path: FsPath) -> None:
    _, built = cached_transition_matrices_with_record(SPEC, cache_dir=tmp_path)
    good = build_transition_matrices(SPEC).phi_interval[2].tolil()
    col = 17 * SPEC.partition.n_v + 3  # not a first-position column
    good[:, col] = 0.0
    good[col, col] = 1.0  # still stochastic
    _rewrite(_file_of(built), lambda arr: _put_matrix(arr, "phi_interval", 2, good.tocsc()), True)
    record = cached_transition_matrices_with_record(SPEC, cache_dir=tmp_path)[1]
    assert "translation invariant" in _rejected(record)


def test_an_entry_of_other_inputs_is_rejected(tmp_path: FsPath) -> None:
    other = TransitionSpec(AlthoffLongitudinalModel.car())
    _, rec_other = cached_transition_matrices_with_record(other, cache_dir=tmp_path)
    target = tmp_path / f"transitions-{cache_key(SPEC)}.npz"
    _file_of(rec_other).rename(target)  # the car's file under the bicycle's name
    _rewrite(target, lambda arr: arr.update(key=np.array(cache_key(SPEC))), False)
    assert load_transition_matrices(SPEC, cache_dir=tmp_path) is None
    record = cached_transition_matrices_with_record(SPEC, cache_dir=tmp_path)[1]
    assert "input digest" in _rejected(record)


def test_a_truncated_entry_is_rebuilt(tmp_path: FsPath) -> None:
    matrices = cached_transition_matrices(SPEC, cache_dir=tmp_path)
    file = _file_of(matrices.provenance)
    file.write_bytes(file.read_bytes()[:200])
    record = cached_transition_matrices_with_record(SPEC, cache_dir=tmp_path)[1]
    assert "unreadable" in _rejected(record)
