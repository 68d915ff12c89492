"""Rerun recordings: every file passes ``rerun rrd verify`` and reads back to the runs it records."""

from __future__ import annotations

import dataclasses
import inspect
import subprocess
import sys
from collections import defaultdict
from pathlib import Path
from statistics import NormalDist
from typing import Any

import numpy as np
import pyarrow as pa
import pytest
from rerun.chunk import RrdReader

import hybrid
from rapq_verify.errors import ConfigError
from rapq_verify.highway import HighwayScenario, paper_highway
from rapq_verify.overtaking import (
    OvertakingConfig,
    OvertakingResult,
    build_overtaking,
    run_overtaking,
)
from rapq_verify.plugins.highway import HighwayResult
from rapq_verify.pipeline import (
    HighwaySettings,
    assess_risk,
    plan_mdp,
    run_highway,
    run_many,
)
from rapq_verify.planner import solve
from rapq_verify.plugins import _highway_recording, _overtaking_recording
from rapq_verify.rau import PredictedVehicle
from rapq_verify.recording import run_path, write_recording
from rapq_verify.safety import SafetyState
from rapq_verify.scenario_files import load

RERUN = Path(sys.executable).parent / "rerun"
SMALL_OVERTAKING: dict[str, Any] = {"horizon_s": 4.0, "preview_s": 2.0, "tau_env_s": 0.5, "plan_columns": 4}


@pytest.fixture(scope="module")
def highway() -> HighwayResult:
    return HighwayResult.of(run_many(2, settings=HighwaySettings(horizon_s=3.0)),
                            run_many(2, settings=HighwaySettings(horizon_s=3.0, alpha=0.0)))


@pytest.fixture(scope="module")
def highway_with_replan() -> HighwayResult:
    """Seed 0 up to just past its first replan (t = 3.8 s: the FCU finds the plan infeasible)."""
    return HighwayResult.of(run_many(1, settings=HighwaySettings(horizon_s=4.2)),
                            run_many(1, settings=HighwaySettings(horizon_s=4.2, alpha=0.0)))


@pytest.fixture(scope="module")
def overtaking() -> OvertakingResult:
    return run_overtaking(build_overtaking(OvertakingConfig(**SMALL_OVERTAKING), use_cache=False))


@pytest.fixture(scope="module")
def overtaking_with_replans() -> OvertakingResult:
    """Althoff's 16 m/s ego: the feasibility check rejects two plans."""
    return run_overtaking(build_overtaking(OvertakingConfig(ego_speed_mps=16.0), use_cache=False))


@pytest.fixture(scope="module")
def highway_file(tmp_path_factory: pytest.TempPathFactory, highway: HighwayResult) -> Path:
    path = tmp_path_factory.mktemp("highway") / "run.rrd"
    write_recording(path, None, highway)
    return path


@pytest.fixture(scope="module")
def highway_chunks(highway_file: Path) -> dict[str, list[pa.RecordBatch]]:
    return _read(highway_file)


def _verify(path: Path) -> None:
    done = subprocess.run([str(RERUN), "rrd", "verify", str(path)], capture_output=True, text=True, timeout=60,
                          check=False)
    assert done.returncode == 0, done.stderr
    assert "verified without error" in done.stderr


def _read(path: Path) -> dict[str, list[pa.RecordBatch]]:
    chunks: dict[str, list[pa.RecordBatch]] = defaultdict(list)
    for chunk in RrdReader(path).store().stream():
        chunks[chunk.entity_path].append(chunk.to_record_batch())
    return chunks


def _temporal(batches: list[pa.RecordBatch], component: str) -> tuple[np.ndarray, np.ndarray, list[Any]]:
    """``(sim_time [s], step, values)`` of every row holding ``component``, in time order."""
    t: list[np.ndarray] = []
    step: list[np.ndarray] = []
    values: list[Any] = []
    for rb in batches:
        if component in rb.schema.names and "sim_time" in rb.schema.names:
            t.append(rb.column("sim_time").cast(pa.int64()).to_numpy() / 1e9)
            step.append(rb.column("step").to_numpy())
            values += rb.column(component).to_pylist()
    assert t, f"no temporal {component}"
    t_all, step_all = np.concatenate(t), np.concatenate(step)
    order = np.argsort(t_all, kind="stable")
    return t_all[order], step_all[order], [values[i] for i in order]


def _static(batches: list[pa.RecordBatch], component: str) -> Any:
    """The static value (all instances) of ``component``."""
    for rb in batches:
        if component in rb.schema.names and "sim_time" not in rb.schema.names:
            (row,) = rb.column(component).to_pylist()
            return row
    raise AssertionError(f"no static {component}")


def _at(batches: list[pa.RecordBatch], component: str, time_s: float) -> Any:
    t, _step, values = _temporal(batches, component)
    i = int(np.argmin(np.abs(t - time_s)))
    assert abs(t[i] - time_s) < 1e-9
    return values[i]


def _image(batches: list[pa.RecordBatch], archetype: str, time_s: float, dtype: type) -> np.ndarray:
    fmt = _at(batches, f"{archetype}:format", time_s)[0]
    data = bytes(_at(batches, f"{archetype}:buffer", time_s)[0])
    image: np.ndarray = np.frombuffer(data, dtype=dtype).reshape(fmt["height"], fmt["width"], -1)
    return image[..., 0] if image.shape[-1] == 1 else image


# ------------------------------------------------------------------------------------------------------ Example 1


def test_highway_file_passes_rerun_verify(highway_file: Path) -> None:
    _verify(highway_file)


def test_highway_entities_exist(highway_chunks: dict, highway: HighwayResult) -> None:
    expected = {"/road/lane_lines", "/road/edges", "/scenario", "/bands/averse/y_mean_m", "/bands/neutral/y_q90_m"}
    for mode, runs in highway.variants.items():
        for run in runs.runs:
            base = run_path(mode, run.seed)
            expected |= {f"{base}/{e}" for e in (
                "ego", "ego/heading", "traffic", "tracked", "plan/waypoints", "plan/path", "grid/safety", "grid/occupancy",
                "grid/occupancy/p", "occupancy_now", "rh", "fcu/witness_cells", "fcu/witness_ego", "fcu/reach_tube", "events",
                "series/y_m", "series/yaw_rad", "series/speed_mps", "series/p_violation", "series/p_violation_tube")}
    assert expected <= set(highway_chunks), sorted(expected - set(highway_chunks))


def test_ego_and_traffic_read_back_equal_the_runs(highway_chunks: dict, highway: HighwayResult) -> None:
    for mode, runs in highway.variants.items():
        for run in runs.runs:
            base = run_path(mode, run.seed)
            t, step, centres = _temporal(highway_chunks[f"{base}/ego"], "Boxes2D:centers")
            np.testing.assert_allclose(t, run.time_s, atol=1e-9)
            np.testing.assert_array_equal(step, np.arange(run.time_s.size))
            xy = np.array(centres, dtype=np.float32)[:, 0, :]
            np.testing.assert_array_equal(xy, np.column_stack([run.x_m, run.y_m]).astype(np.float32))
            assert _static(highway_chunks[f"{base}/ego"], "Boxes2D:half_sizes") == [[highway.scenario.ego_length_m / 2,
                                                                             highway.scenario.ego_width_m / 2]]
            _t, _s, vectors = _temporal(highway_chunks[f"{base}/ego/heading"], "Arrows2D:vectors")
            np.testing.assert_allclose(np.arctan2(*np.array(vectors)[:, 0, ::-1].T), run.yaw_rad, atol=1e-6)
            _t, _s, centres = _temporal(highway_chunks[f"{base}/traffic"], "Boxes2D:centers")
            traffic = np.array(centres, dtype=np.float32)                        # (T, V, 2)
            np.testing.assert_array_equal(traffic[..., 0], run.traffic_x_m.astype(np.float32))
            np.testing.assert_array_equal(traffic[..., 1], run.traffic_y_m.astype(np.float32))
            _t, _s, y = _temporal(highway_chunks[f"{base}/series/y_m"], "Scalars:scalars")
            np.testing.assert_array_equal(np.array(y)[:, 0], run.y_m)


def test_tracked_path_grows_to_the_whole_trajectory(highway_chunks: dict, highway: HighwayResult) -> None:
    run = highway.variants["averse"].runs[0]
    t, _s, strips = _temporal(highway_chunks[f"{run_path('averse', run.seed)}/tracked"], "LineStrips2D:strips")
    assert t[-1] == pytest.approx(run.time_s[-1])
    assert [len(s[0]) for s in strips] == sorted(len(s[0]) for s in strips)
    np.testing.assert_array_equal(np.array(strips[-1][0], dtype=np.float32),
                                  np.column_stack([run.x_m, run.y_m]).astype(np.float32))


def test_safety_map_is_the_mdp_the_planner_solved(highway_chunks: dict, highway: HighwayResult) -> None:
    """The recorded map is each plan's; the first plan's MDP, rebuilt from t = 0, has it and gives its values."""
    scenario = paper_highway()
    for mode, runs in highway.variants.items():
        run = runs.runs[0]
        chunks = highway_chunks[f"{run_path(mode, run.seed)}/grid/safety"]
        for plan in run.plans:
            z = _image(chunks, "SegmentationImage", plan.time_s, np.uint8)
            assert z.shape == (scenario.grid.rows, scenario.grid.cols)
            i = int(np.argmin(np.abs(run.time_s - plan.time_s)))
            x_min, y_min, _z = _at(chunks, "Transform3D:translation", plan.time_s)[0]
            assert (x_min, y_min) == pytest.approx((run.x_m[i] - scenario.grid.cell_length_m / 2, scenario.grid.y_min_m),
                                                   abs=1e-4)
            assert _at(chunks, "Transform3D:scale", plan.time_s)[0] == [scenario.grid.cell_length_m,
                                                                        scenario.grid.cell_width_m, 1.0]
            ego_row = int(np.floor((run.y_m[i] - scenario.grid.y_min_m) / scenario.grid.cell_width_m))
            assert z[ego_row, 0] == SafetyState.CP.code
            np.testing.assert_array_equal(z, plan.safety_map)
    # the first plan's MDP, rebuilt from the scenario at t = 0, is the one solved, and its cells are the map
    run = highway.variants["averse"].runs[0]
    mdp, _cell, _controller = plan_mdp(scenario, run.settings, scenario.initial_state(), scenario.predicted())
    np.testing.assert_array_equal(mdp.safety_map(), run.plans[0].safety_map)
    np.testing.assert_allclose(solve(mdp, run.settings.alpha).values, run.plans[0].result.values, rtol=1e-12)


def test_waypoints_are_the_plans_centre_line(highway_chunks: dict, highway: HighwayResult) -> None:
    grid = paper_highway().grid
    run = highway.variants["averse"].runs[1]
    plan = run.plans[0]
    points = np.array(_at(highway_chunks[f"{run_path('averse', run.seed)}/plan/waypoints"], "Points2D:positions",
                          plan.time_s))
    np.testing.assert_allclose(points, plan.waypoints_m, atol=1e-4)
    i = int(np.argmin(np.abs(run.time_s - plan.time_s)))
    # one point per column from the ego on, on the plan's reference, which starts where the ego is
    np.testing.assert_allclose(points[0], (run.x_m[i], run.y_m[i]), atol=1e-4)
    np.testing.assert_allclose(np.diff(points[:, 0]), grid.cell_length_m, atol=1e-4)


def _plain_occupancy(scenario: HighwayScenario, ego_x_m: float, speed_mps: float,
                     vehicles: tuple[PredictedVehicle, ...], interval: int | None) -> np.ndarray:
    """Oracle, from the model's definition (docs/pipeline.md, the RAU) in plain Python, sharing no code
    with the pipeline: the (rows, cols) occupancy of the ego-centred grid during time interval
    ``interval`` (``None``: each column during its own interval, the diagonal the recording draws).

    Column ``c`` is centred ``c`` cells ahead of the ego and reached at ``t_c = c * dt`` with
    ``dt = cell_length / speed``; a vehicle occupies a cell during ``[t - dt/2, t + dt/2]`` when its
    centre, normal about ``(x + v t, y)`` with standard deviations ``(sigma_x + sigma_v |t|, sigma_y)``,
    lies in the cell grown by half its footprint and, along the road, by ``|v| dt / 2``; vehicles
    are independent: ``1 - prod (1 - p_x p_y)``.
    """
    grid = scenario.grid
    dt = grid.cell_length_m / speed_mps
    out = np.zeros((grid.rows, grid.cols))
    for row in range(grid.rows):
        y_lo = grid.y_min_m + row * grid.cell_width_m
        for col in range(grid.cols):
            x_lo = ego_x_m - grid.cell_length_m / 2 + col * grid.cell_length_m
            t = (col if interval is None else interval) * dt
            free = 1.0
            for v in vehicles:
                sweep = abs(v.speed_mps) * dt / 2
                along = NormalDist(v.x_m + v.speed_mps * t, v.sigma_x_m + v.sigma_speed_mps * abs(t))
                across = NormalDist(v.y_m, v.sigma_y_m)
                p_x = along.cdf(x_lo + grid.cell_length_m + v.length_m / 2 + sweep) \
                    - along.cdf(x_lo - v.length_m / 2 - sweep)
                p_y = across.cdf(y_lo + grid.cell_width_m + v.width_m / 2) - across.cdf(y_lo - v.width_m / 2)
                free *= 1.0 - p_x * p_y
            out[row, col] = 1.0 - free
    return out


def test_occupancy_and_risk_set_at_t0_are_the_raus(highway_chunks: dict, highway: HighwayResult) -> None:
    """At t = 0 the traffic is the scenario's: the recorded occupancy against the plain-Python oracle."""
    scenario = paper_highway()
    settings = highway.variants["averse"].runs[0].settings
    ego = hybrid.TABLE_II_INITIAL_STATE
    base = run_path("averse", 0)
    p_read = _image(highway_chunks[f"{base}/grid/occupancy/p"], "Image", 0.0, np.float32)
    expected = _plain_occupancy(scenario, ego.x_m, ego.speed_mps, scenario.predicted(), None)
    grid = scenario.grid
    assert p_read.shape == expected.shape == (grid.rows, grid.cols)
    np.testing.assert_allclose(p_read, expected, rtol=1e-6, atol=1e-7)       # float32 in the file
    rgba = _image(highway_chunks[f"{base}/grid/occupancy"], "Image", 0.0, np.uint8)
    assert rgba.shape == (grid.rows, grid.cols, 4)
    visible = expected > settings.thresholds.p_negligible
    assert visible.any() and not visible.all()
    np.testing.assert_array_equal(rgba[..., 3] > 0, visible)
    assert np.all(np.diff(rgba[..., 3][visible][np.argsort(expected[visible])].astype(int)) >= 0)
    risk = assess_risk(scenario, settings, 0.0, ego, scenario.predicted())
    now = (risk.t_start_s < settings.tau_env_s) & (risk.t_end_s > 0.0)
    centres = np.array(_at(highway_chunks[f"{base}/rh"], "Boxes2D:centers", 0.0))
    assert len(centres) == int(now.sum()) > 0
    want = np.column_stack([(risk.x_min_m + risk.x_max_m)[now] / 2, (risk.y_min_m + risk.y_max_m)[now] / 2])
    np.testing.assert_allclose(centres, want, atol=1e-4)


def test_the_recording_draws_the_runs_own_risk_assessments(highway_chunks: dict, highway: HighwayResult) -> None:
    """Output code reads results: each update's occupancy image is the run's record, and the record is
    the RAU's preview of the actual traffic at that instant (recomputed here by the plain oracle)."""
    scenario = paper_highway()
    run = highway.variants["averse"].runs[1]
    base = run_path("averse", run.seed)
    thresholds = run.settings.thresholds
    checked = 0
    for rau in run.rau:
        i = int(np.argmin(np.abs(run.time_s - rau.time_s)))
        if i == run.time_s.size - 1:
            continue
        speed = (run.traffic_x_m[i + 1] - run.traffic_x_m[i]) / (run.time_s[i + 1] - run.time_s[i])
        traffic = scenario.predicted(run.traffic_x_m[i], run.traffic_y_m[i], speed)
        ego_x, ego_v = float(run.x_m[i]), float(run.speed_mps[i])
        np.testing.assert_allclose(rau.occupancy_now, _plain_occupancy(scenario, ego_x, ego_v, traffic, 0),
                                   rtol=1e-9, atol=1e-12)
        np.testing.assert_allclose(rau.occupancy_diagonal, _plain_occupancy(scenario, ego_x, ego_v, traffic, None),
                                   rtol=1e-9, atol=1e-12)
        assert rau.x_min_m == pytest.approx(ego_x - scenario.grid.cell_length_m / 2, abs=1e-9)
        rgba = _image(highway_chunks[f"{base}/occupancy_now"], "Image", rau.time_s, np.uint8)
        np.testing.assert_array_equal(rgba[..., 3] > 0, rau.occupancy_now > thresholds.p_negligible)
        checked += 1
    assert checked >= 10


def test_events_hold_the_automatons_transitions(highway_chunks: dict, highway: HighwayResult) -> None:
    run = highway.variants["neutral"].runs[0]
    t, _s, text = _temporal(highway_chunks[f"{run_path('neutral', run.seed)}/events"], "TextLog:text")
    for time_s, label, cause in run.events:
        assert f"{label}: {cause}" in [x[0] for x, tt in zip(text, t, strict=True) if abs(tt - time_s) < 1e-9]
    assert sum(x[0].startswith("plan: ") for x in text) == len(run.plans)


def test_fcu_witness_of_a_replan(tmp_path: Path, highway_with_replan: HighwayResult) -> None:
    run = highway_with_replan.variants["averse"].runs[0]
    bad = run.first_infeasible()
    assert bad is not None and bad.time_s < run.time_s[-1]
    path = tmp_path / "replan.rrd"
    write_recording(path, None, highway_with_replan)
    _verify(path)
    chunks = _read(path)
    base = run_path("averse", run.seed)
    cells = np.array(_at(chunks[f"{base}/fcu/witness_cells"], "Boxes2D:centers", bad.time_s))
    egos = np.array(_at(chunks[f"{base}/fcu/witness_ego"], "Points2D:positions", bad.time_s))
    witnesses = [r.witness for r in (bad.nominal, bad.tube) if r is not None and r.witness is not None]
    assert len(cells) == len(egos) == len(witnesses)
    np.testing.assert_allclose(egos, [w.ego_xy_m for w in witnesses], atol=1e-4)
    grid = paper_highway().grid
    for (_x, y), w in zip(cells, witnesses, strict=True):     # the box lies in the witness cell's row (cut to its high-risk strips)
        assert grid.y_min_m + w.cell[0] * grid.cell_width_m < y < grid.y_min_m + (w.cell[0] + 1) * grid.cell_width_m
    assert len(_at(chunks[f"{base}/fcu/witness_cells"], "Boxes2D:centers", 0.0)) == 0
    tube = np.array(_at(chunks[f"{base}/fcu/reach_tube"], "Boxes2D:centers", bad.time_s))
    expected = [r.tube_footprints for r in run.fcu if r.time_s == bad.time_s and r.tube_footprints is not None]
    assert expected and len(tube) == sum(len(t) for t in expected)
    np.testing.assert_allclose(tube[:len(expected[0])], np.column_stack([expected[0].x_m, expected[0].y_m]), atol=1e-3)
    t, _s, text = _temporal(chunks[f"{base}/events"], "TextLog:text")
    levels = _temporal(chunks[f"{base}/events"], "TextLog:level")[2]
    at_bad = [(x[0], lv[0]) for x, lv, tt in zip(text, levels, t, strict=True) if abs(tt - bad.time_s) < 1e-9]
    assert any(x.startswith("FCU infeasible") and lv == "WARN" for x, lv in at_bad)
    assert any(x.startswith("rpl: ") and lv == "WARN" for x, lv in at_bad)


def test_blueprint_is_stored_with_the_views(highway_file: Path) -> None:
    reader = RrdReader(highway_file)
    (entry,) = reader.blueprints()
    names, queries = set(), set()
    for chunk in reader.store(store=entry).stream():
        rb = chunk.to_record_batch()
        if "ViewBlueprint:display_name" in rb.schema.names:
            names |= {n for row in rb.column("ViewBlueprint:display_name").to_pylist() for n in row}
        if "ViewContents:query" in rb.schema.names:
            queries |= {q for row in rb.column("ViewContents:query").to_pylist() for q in row}
    assert {"averse seed 0", "neutral seed 1", "all runs", "lateral position y [m]",
            "FCU collision probability with R_h", "events", "scenario"} <= names
    assert {"/runs/averse/seed_0/**", "- /runs/averse/seed_0/grid/occupancy/**",
            "/runs/neutral/seed_1/series/y_m"} <= queries


def test_scenario_file_is_named_and_embedded(tmp_path: Path, highway: HighwayResult) -> None:
    toml = tmp_path / "my_highway.toml"
    toml.write_text('name = "my highway"\n', encoding="utf-8")
    path = tmp_path / "named.rrd"
    write_recording(path, toml, highway)
    _verify(path)
    chunks = _read(path)
    assert _static(chunks["/__properties"], "RecordingInfo:name") == ["my_highway"]
    (doc,) = _static(chunks["/scenario"], "TextDocument:text")
    assert 'name = "my highway"' in doc and "seeds: 0, 1" in doc


def test_scenario_file_supplies_its_highway(tmp_path: Path) -> None:
    """The CLI passes the loaded ScenarioFile (its name and text); the road is the result's (here with
    shorter vehicles and a longer ego)."""
    loaded = load("highway")
    road = loaded.config.scenario
    hw = dataclasses.replace(road, vehicles=tuple(dataclasses.replace(v, length_m=5.0) for v in road.vehicles),
                             ego_length_m=4.0)
    scenario = dataclasses.replace(loaded, config=dataclasses.replace(loaded.config, scenario=hw))
    runs = run_many(1, 0, dataclasses.replace(loaded.config.settings, horizon_s=1.0), hw)
    path = tmp_path / "file.rrd"
    write_recording(path, scenario, HighwayResult.of(runs, scenario=hw))
    _verify(path)
    chunks = _read(path)
    assert _static(chunks["/__properties"], "RecordingInfo:name") == [loaded.name]
    (doc,) = _static(chunks["/scenario"], "TextDocument:text")
    assert 'kind = "highway"' in doc and loaded.source in doc
    assert _static(chunks[f"{run_path('averse', 0)}/traffic"], "Boxes2D:half_sizes") == [
        [2.5, v.width_m / 2] for v in hw.vehicles]
    assert _static(chunks[f"{run_path('averse', 0)}/ego"], "Boxes2D:half_sizes") == [[2.0, 1.0]]   # the road's ego
    with pytest.raises(ConfigError, match=r"expected the bodies \[\[5.0, 4.0\].* of run seed 0"):
        write_recording(tmp_path / "paper.rrd", None, HighwayResult.of(runs, scenario=paper_highway()))  # 7 m bodies
    assert list(tmp_path.iterdir()) == [path]


def test_unnamed_scenario_is_named_after_the_results(highway_chunks: dict) -> None:
    assert _static(highway_chunks["/__properties"], "RecordingInfo:name") == ["highway"]


def test_ego_body_is_the_roads() -> None:
    """The ego's body is a field of the road (the scenario), not a parameter of the run with a default."""
    params = inspect.signature(run_highway).parameters
    assert "ego_length_m" not in params and "ego_width_m" not in params
    assert (paper_highway().ego_length_m, paper_highway().ego_width_m) == (hybrid.EGO_LENGTH_M, hybrid.EGO_WIDTH_M)


# ------------------------------------------------------------------------------------------------------ Example 2


def test_overtaking_recording(tmp_path: Path, overtaking: OvertakingResult) -> None:
    path = tmp_path / "overtaking.rrd"
    write_recording(path, None, overtaking)
    _verify(path)
    chunks = _read(path)
    assert _static(chunks["/__properties"], "RecordingInfo:name") == ["overtaking"]
    for policy, run in overtaking.runs.items():
        base = f"/runs/{policy}"
        t, step, centres = _temporal(chunks[f"{base}/ego"], "Boxes2D:centers")
        np.testing.assert_allclose(t, run.times_s, atol=1e-9)
        np.testing.assert_array_equal(step, np.arange(run.times_s.size))
        np.testing.assert_array_equal(np.array(centres, dtype=np.float32)[:, 0, :],
                                      np.column_stack([run.s_m, run.d_m]).astype(np.float32))
        t, _s, p = _temporal(chunks[f"{base}/series/p_collision_sum"], "Scalars:scalars")
        np.testing.assert_allclose(t, overtaking.interval_start_s, atol=1e-9)
        np.testing.assert_array_equal(np.array(p)[:, 0], run.p_collision_sum)
        for k, participant in enumerate(overtaking.participants):
            _t, _s, p_k = _temporal(chunks[f"{base}/series/p_collision/{participant}"], "Scalars:scalars")
            np.testing.assert_array_equal(np.array(p_k)[:, 0], run.p_collision[k])
        assert {f"{base}/path", f"{base}/series/d_m", f"{base}/series/s_m", f"{base}/series/speed_mps"} <= set(chunks)
    t, _s, text = _temporal(chunks["/runs/planner/events"], "TextLog:text")
    np.testing.assert_allclose(t, [e.time_s for e in overtaking.events], atol=1e-9)
    assert all(x[0].startswith(f"{e.kind}: {e.cause}") for x, e in zip(text, overtaking.events, strict=True))
    points = _temporal(chunks["/runs/planner/check"], "Points2D:positions")[2]
    assert [len(pt) for pt in points] == [int(e.check is not None) for e in overtaking.events]
    np.testing.assert_allclose([pt[0] for pt in points if pt],
                               [(e.check.s_m, e.check.d_m) for e in overtaking.events if e.check is not None],
                               atol=1e-4)
    rejected = _temporal(chunks["/runs/planner/rejected"], "Points2D:positions")[2]
    assert [len(pt) for pt in rejected] == [int(e.rejected is not None) for e in overtaking.events]
    assert {"/road/lane_lines", "/road/edges", "/scenario"} <= set(chunks)


def test_overtaking_replans_show_the_rejected_checks(tmp_path: Path, overtaking_with_replans: OvertakingResult) -> None:
    result = overtaking_with_replans
    replans = [e for e in result.events if e.kind == "rpl"]
    assert replans and all(e.rejected is not None for e in replans)
    path = tmp_path / "replans.rrd"
    write_recording(path, None, result)
    _verify(path)
    chunks = _read(path)
    for e in replans:
        assert e.rejected is not None
        (point,) = _at(chunks["/runs/planner/rejected"], "Points2D:positions", e.time_s)
        assert point == pytest.approx([e.rejected.s_m, e.rejected.d_m], abs=1e-4)
    t, _s, levels = _temporal(chunks["/runs/planner/events"], "TextLog:level")
    assert [tt for tt, lv in zip(t, levels, strict=True) if lv == ["WARN"]] == pytest.approx([e.time_s for e in replans])


# ------------------------------------------------------------------------------------------------------ writing


def test_failure_midway_leaves_no_file(tmp_path: Path, monkeypatch: pytest.MonkeyPatch,
                                       highway: HighwayResult) -> None:
    calls = []

    def fail_on_second_run(*args: Any) -> None:
        calls.append(args)
        if len(calls) == 2:
            raise RuntimeError("injected")
        real(*args)

    real = _highway_recording._log_highway_run
    monkeypatch.setattr(_highway_recording, "_log_highway_run", fail_on_second_run)
    with pytest.raises(RuntimeError, match="injected"):
        write_recording(tmp_path / "run.rrd", None, highway)
    assert len(calls) == 2
    assert list(tmp_path.iterdir()) == []


def test_failure_keeps_the_previous_file(tmp_path: Path, monkeypatch: pytest.MonkeyPatch,
                                         overtaking: OvertakingResult) -> None:
    path = tmp_path / "run.rrd"
    write_recording(path, None, overtaking)
    before = path.read_bytes()

    def fail(*_args: object) -> None:
        raise KeyboardInterrupt

    monkeypatch.setattr(_overtaking_recording, "_log_overtaking", fail)
    with pytest.raises(KeyboardInterrupt):
        write_recording(path, None, overtaking)
    assert path.read_bytes() == before
    assert list(tmp_path.iterdir()) == [path]


def test_rewriting_replaces_the_file(tmp_path: Path, overtaking: OvertakingResult) -> None:
    path = tmp_path / "run.rrd"
    path.write_bytes(b"old")
    write_recording(str(path), None, overtaking)
    _verify(path)
    assert list(tmp_path.iterdir()) == [path]


@pytest.mark.parametrize("results, match", [
    ({}, r"results = 'dict': expected HighwayResult or OvertakingResult"),
    ({"averse": None, "neutral": None}, r"results = 'dict'"),
    (3, r"results = 'int'"),
    ([1], r"results = 'list'"),
])
def test_bad_results_are_rejected(tmp_path: Path, results: object, match: str) -> None:
    with pytest.raises(ConfigError, match=match):
        write_recording(tmp_path / "x.rrd", None, results)
    assert list(tmp_path.iterdir()) == []


def test_bad_paths_are_rejected(tmp_path: Path, overtaking: OvertakingResult) -> None:
    with pytest.raises(ConfigError, match="a file path, not a directory"):
        write_recording(tmp_path, None, overtaking)
    with pytest.raises(ConfigError, match="an existing directory"):
        write_recording(tmp_path / "missing" / "x.rrd", None, overtaking)
    assert list(tmp_path.iterdir()) == []


def test_rerun_switched_off_is_an_error(tmp_path: Path, monkeypatch: pytest.MonkeyPatch,
                                        overtaking: OvertakingResult) -> None:
    monkeypatch.setenv("RERUN", "off")
    with pytest.raises(ConfigError, match=r"RERUN = 'off': expected Rerun logging enabled"):
        write_recording(tmp_path / "x.rrd", None, overtaking)
    assert list(tmp_path.iterdir()) == []


def test_runs_of_another_scenario_are_rejected(tmp_path: Path, highway: HighwayResult) -> None:
    paper = paper_highway()
    fewer = type(paper)(**{**{f: getattr(paper, f) for f in paper.__slots__}, "vehicles": paper.vehicles[:3]})
    with pytest.raises(ConfigError, match=r"highway\.vehicles = 3: expected the 4 vehicles"):
        write_recording(tmp_path / "x.rrd", None, dataclasses.replace(highway, scenario=fewer))
    longer = type(paper)(**{**{f: getattr(paper, f) for f in paper.__slots__},
                            "vehicles": tuple(type(v)(v.x_m, v.y_m, v.speed_mps, 12.0, v.width_m)
                                              for v in paper.vehicles)})
    with pytest.raises(ConfigError, match=r"highway.vehicles = .*expected the bodies .* of run seed 0"):
        write_recording(tmp_path / "x.rrd", None, dataclasses.replace(highway, scenario=longer))
    assert list(tmp_path.iterdir()) == []
