"""Verification report: JSON round trip, determinism, self-contained HTML, verdicts with witnesses, atomic writes."""

from __future__ import annotations

import base64
import dataclasses
import io
import os
import enum
import html
import json
import re
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
from hypothesis import given, settings, strategies as st
from matplotlib.colors import to_hex
from matplotlib.patches import Polygon

from rapq_verify import palette
from rapq_verify import report as rpt
from rapq_verify.campaign.aggregate import wilson_interval as scipy_wilson
from rapq_verify.errors import ConfigError
from rapq_verify.highway import Vehicle, paper_highway
from rapq_verify.overtaking import OvertakingConfig, build_overtaking, run_overtaking
from rapq_verify.plugins.highway import HighwayResult
from rapq_verify.pipeline import HighwaySettings, run_many

SHORT = 3.0
ROOT = Path(__file__).resolve().parents[2]


def highway_results(seed: int, scenario=None) -> HighwayResult:
    return HighwayResult.of(run_many(2, seed, HighwaySettings(horizon_s=SHORT), scenario),
                            run_many(2, seed, HighwaySettings(alpha=0.0, horizon_s=SHORT), scenario))


def without_timings(report: dict) -> str:
    return rpt.report_json({k: v for k, v in report.items() if k != "timings"})


@pytest.fixture(scope="module")
def highway() -> dict:
    return rpt.build_report(None, highway_results(0))


@pytest.fixture(scope="module")
def overtaking_result():
    return run_overtaking(build_overtaking(OvertakingConfig()))


@pytest.fixture(scope="module")
def overtaking(overtaking_result) -> dict:
    return rpt.build_report(None, overtaking_result)


@pytest.fixture(scope="module")
def written(highway, overtaking, tmp_path_factory) -> dict[str, Path]:
    out = {}
    for name, report in (("highway", highway), ("overtaking", overtaking)):
        out[name] = tmp_path_factory.mktemp(name) / "nested" / "out"   # created by write_report
        rpt.write_report(out[name], report)
    return out


# ------------------------------------------------------------------------------------ JSON data

@pytest.mark.parametrize("kind", ["highway", "overtaking"])
def test_json_round_trips(kind, written, highway, overtaking) -> None:
    report = {"highway": highway, "overtaking": overtaking}[kind]
    text = (written[kind] / "report.json").read_text(encoding="utf-8")
    assert text == rpt.report_json(report)
    loaded = rpt.load_report(written[kind])
    assert loaded == report
    assert rpt.report_json(loaded) == text
    # strict JSON: no NaN/Infinity tokens, keys sorted
    json.loads(text, parse_constant=lambda c: pytest.fail(f"non-standard constant {c}"))
    assert list(loaded) == sorted(loaded)


def test_contents_of_the_highway_report(highway) -> None:
    assert highway["schema_version"] == rpt.SCHEMA_VERSION
    assert (highway["kind"], highway["name"]) == ("highway", "highway")
    assert highway["seeds"] == {"averse": [0, 1], "neutral": [0, 1]}
    assert set(highway["packages"]) == set(rpt.PACKAGES)
    assert highway["packages"]["numpy"] == np.__version__
    resolved = highway["config"]["resolved"]
    assert highway["config"]["scenario_file"] is None
    assert resolved["settings"]["averse"]["alpha"] == 0.2 and resolved["settings"]["neutral"]["alpha"] == 0.0
    assert resolved["settings"]["averse"]["horizon_s"] == SHORT
    assert resolved["settings"]["averse"]["thresholds"]["tau_p"] > 0
    assert resolved["road_scenario_source"] == "result"            # the road the runs carry
    assert set(highway["figures"]) == {"road", "paths", "collision_probability", "events", "witnesses"}
    road = highway["figures"]["road"]
    assert np.array(road["safety"]).shape == (11, 39) and road["safety"][5][38] == "tg"
    paths = highway["figures"]["paths"]["averse"]
    n = len(paths["time_s"])
    assert len(paths["y_q10_m"]) == len(paths["y_q90_m"]) == len(paths["runs"][0]["y_m"]) == n
    assert np.all(np.array(paths["y_q10_m"]) <= np.array(paths["y_q90_m"]))
    assert highway["verdict"]["status"] == "verified" and highway["verdict"]["witness"] is None
    # every figure's time-independent part holds no wall-clock measurement
    assert "solve_s" not in rpt.report_json(highway["figures"]) and "check_s" not in without_timings(highway)
    assert set(highway["timings"]["mean_per_run"]["averse"]) == {"rau", "plan", "fcu", "total"}


def test_certificates_one_per_plan(highway) -> None:
    certs = highway["certificates"]
    n_plans = sum(len(r["plans"]) for v in highway["figures"]["paths"].values() for r in v["runs"])
    assert len(certs) == n_plans > 0
    for c in certs:
        assert {"time_s", "solver", "status", "residual", "bound", "relative"} <= set(c)
        assert c["solver"] == "value-iteration" and c["status"] == "converged"
        assert 0 <= c["residual"] <= c["bound"] and c["relative"] <= 1e-8


def test_floats_have_fixed_significant_digits(highway, overtaking) -> None:
    def floats(x):
        if isinstance(x, float):
            yield x
        elif isinstance(x, dict):
            for v in x.values():
                yield from floats(v)
        elif isinstance(x, list):
            for v in x:
                yield from floats(v)

    values = list(floats(highway)) + list(floats(overtaking))
    assert len(values) > 1000
    assert all(float(f"{v:.{rpt.SIGNIFICANT_DIGITS}g}") == v for v in values)


# ----------------------------------------------------------------------------------- determinism

def test_same_seeds_give_byte_identical_json_outside_timings(highway) -> None:
    again = rpt.build_report(None, highway_results(0))
    assert without_timings(again) == without_timings(highway)
    assert again["timings"].keys() == highway["timings"].keys()


def test_same_seed_in_another_process_gives_the_same_bytes(highway) -> None:
    code = (f"import sys; sys.path.insert(0, {str(Path(__file__).parent)!r})\n"
            "from test_report import highway_results, without_timings\n"
            "from rapq_verify.report import build_report\n"
            "sys.stdout.write(without_timings(build_report(None, highway_results(0))))\n")
    out = subprocess.run([sys.executable, "-c", code], check=True, capture_output=True, text=True, timeout=120)
    assert out.stdout == without_timings(highway)


def test_overtaking_report_is_reproducible(overtaking) -> None:
    again = rpt.build_report(None, run_overtaking(build_overtaking(OvertakingConfig())))
    assert without_timings(again) == without_timings(overtaking)


def test_another_seed_changes_the_stochastic_figures(highway) -> None:
    other = rpt.build_report(None, highway_results(5))
    assert other["seeds"]["averse"] == [5, 6]
    for variant in ("averse", "neutral"):
        a, b = highway["figures"]["paths"][variant], other["figures"]["paths"][variant]
        assert a["y_mean_m"] != b["y_mean_m"] and a["runs"][0]["y_m"] != b["runs"][0]["y_m"]
    # the road at t = 0 does not depend on the seed
    assert other["figures"]["road"]["safety"] == highway["figures"]["road"]["safety"]


# -------------------------------------------------------------------------------------- the HTML

@pytest.mark.parametrize("kind, n_figures", [("highway", 8), ("overtaking", 5)])
def test_html_is_self_contained_with_every_figure(kind, n_figures, written) -> None:
    text = (written[kind] / "report.html").read_text(encoding="utf-8")
    assert text.startswith("<!DOCTYPE html>") and text.rstrip().endswith("</html>")
    refs = re.findall(r"""(?:src|href)\s*=\s*["']([^"']*)["']""", text)
    assert refs and all(r.startswith("data:image/png;base64,") for r in refs), [r[:40] for r in refs]
    assert "<script" not in text and "@import" not in text and "url(" not in text
    assert text.count("<img ") == text.count("data:image/png;base64,") == n_figures
    report = rpt.load_report(written[kind])
    figures = rpt.draw_figures(report)
    assert len(figures) == n_figures
    for key, title, _fig, caption, axes in figures:
        assert f"id='fig-{key}'" in text and html.escape(title) in text
        assert caption.endswith(".") and html.escape(caption) in text, (key, caption)
        assert axes.startswith("axes: ") and re.search(r"\[(s|m|-)\]", axes), axes


_CATEGORICAL = {"module", "run (variant, seed)", "lane"}


@pytest.mark.parametrize("kind", ["highway", "overtaking"])
def test_every_axis_is_labelled_with_units(kind, highway, overtaking) -> None:
    report = {"highway": highway, "overtaking": overtaking}[kind]
    for key, title, fig, _caption, _axes in rpt.draw_figures(report):
        assert title and fig.get_suptitle() == title
        plots = [ax for ax in fig.axes if ax.get_label() != "<colorbar>"]
        assert plots, key
        xlabels = [ax.get_xlabel() for ax in plots if ax.get_xlabel()]
        assert xlabels, key          # stacked panels share the bottom one's x label
        for label in xlabels + [ax.get_ylabel() for ax in plots]:
            assert label in _CATEGORICAL or re.search(r"\[[^\]]+\]", label), (key, label)
        for ax in fig.axes:
            if ax.get_label() == "<colorbar>":
                assert re.search(r"\[-\]", ax.get_ylabel()), key


_PNG = re.compile(r"data:image/png;base64,([^'\"]+)")


def _pixels(page: str) -> list[np.ndarray]:
    """Every figure of a report page decoded to its RGBA pixels (independent of the encoder's bytes)."""
    from matplotlib.image import imread

    return [imread(io.BytesIO(base64.b64decode(data)), format="png") for data in _PNG.findall(page)]


def test_rerender_from_json_alone(written) -> None:
    """report.json alone re-renders the page: the same text and, figure by figure, the same pixels."""
    for out in written.values():
        page = rpt.render_html(rpt.load_report(out))
        original = (out / "report.html").read_text(encoding="utf-8")
        assert _PNG.sub("", page) == _PNG.sub("", original)
        again, before = _pixels(page), _pixels(original)
        assert len(again) == len(before) == original.count("<img ") > 0
        for i, (a, b) in enumerate(zip(again, before, strict=True)):
            assert a.shape == b.shape and a.shape[2] in (3, 4), i
            assert np.array_equal(a, b), f"figure {i}: {np.count_nonzero(np.any(a != b, axis=-1))} pixels differ"


def test_pixel_comparison_sees_one_changed_pixel(written) -> None:
    """The comparison above can fail: one pixel changed in one figure is seen."""
    from matplotlib.image import imread, imsave

    page = (written["highway"] / "report.html").read_text(encoding="utf-8")
    first = _PNG.search(page)
    assert first is not None
    image = imread(io.BytesIO(base64.b64decode(first.group(1))), format="png").copy()
    image[0, 0, :3] = 1.0 - image[0, 0, :3]
    buf = io.BytesIO()
    imsave(buf, image, format="png")
    changed = page.replace(first.group(1), base64.b64encode(buf.getvalue()).decode("ascii"), 1)
    a, b = _pixels(changed)[0], _pixels(page)[0]
    assert np.count_nonzero(np.any(a != b, axis=-1)) == 1


def test_figures_drawn_from_the_dict_only(highway) -> None:
    # a dict that went through JSON text (no result objects anywhere) draws every figure
    import matplotlib.pyplot as plt  # python-control imports it anyway; the report must not use its state

    before = plt.get_fignums()
    report = json.loads(rpt.report_json(highway))
    figures = rpt.draw_figures(report)
    assert [key for key, *_ in figures] == [
        "road", "paths", "averse_vs_neutral", "progress", "tracking", "collision_probability", "events", "timings"]
    assert plt.get_fignums() == before == []
    assert all(type(fig.canvas).__name__ == "FigureCanvasBase" for _k, _t, fig, _c, _a in figures)


# -------------------------------------------------------------------------------------- verdicts

def test_a_vehicle_overlapping_the_ego_at_t0_is_a_violation_with_a_witness(tmp_path) -> None:
    base = paper_highway()
    scenario = dataclasses.replace(base, vehicles=(Vehicle(0.0, 1.0, 16.75),) + base.vehicles[1:])
    results = highway_results(3, scenario)
    assert all(r.collided for runs in results.variants.values() for r in runs.runs)
    report = rpt.build_report(scenario, results)
    verdict = report["verdict"]
    assert verdict["status"] == "violated"
    w = verdict["witness"]
    assert (w["type"], w["variant"], w["seed"], w["time_s"]) == ("collision", "averse", 3, 0.0)
    assert w["ego"]["x_m"] == pytest.approx(0.0) and w["ego"]["y_m"] == pytest.approx(1.0)
    assert w["nearest_vehicle"] == 0 and w["vehicles"][0] == {"index": 0, "x_m": 0.0, "y_m": 1.0}
    assert w["min_clearance_m"] < 0
    first = verdict["first_infeasible"]
    assert first["time_s"] == 0.0 and first["p_violation"] > first["p_threshold"]
    assert first["witness"]["p_collision"] > first["p_threshold"] and len(first["witness"]["cell"]) == 2
    # the scenario passed as scenario_file is recorded; the road figure is the runs' road
    assert report["config"]["resolved"]["road_scenario_source"] == "scenario_file"
    assert report["figures"]["road"]["vehicles"][0]["x_m"] == 0.0
    assert report["config"]["scenario_file"]["vehicles"][0] == {
        "x_m": 0.0, "y_m": 1.0, "speed_mps": 16.75, "length_m": 7.0, "width_m": 4.0}
    rpt.write_report(tmp_path, report)
    text = (tmp_path / "report.html").read_text(encoding="utf-8")
    assert "Verdict: <b>VIOLATED</b>" in text and "Witness of the violation" in text
    assert text.index("VIOLATED") < text.index("<img ")


def test_overtaking_verdicts(overtaking, overtaking_result) -> None:
    verdict = overtaking["verdict"]
    assert verdict["status"] == "verified" and verdict["witness"] is None
    assert "tau_p = 0.01" in verdict["property"]
    # the planner driving the always-overtake run exceeds tau_p: violated, witness = first such interval
    runs = dict(overtaking_result.runs)
    runs["planner"] = dataclasses.replace(runs["always_overtake"], policy="planner")
    bad = rpt.build_report(None, dataclasses.replace(overtaking_result, runs=runs))
    w = bad["verdict"]["witness"]
    p = runs["planner"].p_collision_sum
    k = int(np.argmax(p > 0.01))
    assert bad["verdict"]["status"] == "violated"
    assert (w["interval"], w["interval_start_s"]) == (k, k * 0.5)
    assert w["p_collision_sum"] == pytest.approx(p[k], rel=1e-7) and w["p_collision_sum"] > 0.01
    assert set(w["p_collision"]) == {"bicycle", "side_car"}
    assert w["ego"]["s_m"] == pytest.approx(np.interp(k * 0.5, runs["planner"].times_s, runs["planner"].s_m))


def test_overtaking_contents(overtaking) -> None:
    fig = overtaking["figures"]
    assert set(fig["paths"]) == {"planner", "always_overtake", "never_overtake"}
    prob = fig["collision_probability"]
    assert len(prob["interval_start_s"]) == 20 and prob["participants"] == ["bicycle", "side_car"]
    assert all(len(v["p_collision_sum"]) == 20 for v in prob["policies"].values())
    assert len(fig["events"]) == OvertakingConfig().n_updates
    for window in fig["road"]["windows"]:
        p = np.array(window["p_conflict_max"])
        assert p.ndim == 2 and np.all((p >= 0) & (p <= 1)) and p.max() > 0.1
    assert overtaking["config"]["resolved"]["overtaking"]["alpha"] == 0.25
    certs = overtaking["certificates"]
    assert certs and all(c["solver"] == "value-iteration" and c["relative"] <= 1e-8 for c in certs)
    assert set(overtaking["timings"]["modules"]) == {"rau", "plan", "planner_total", "baselines", "evaluate", "total"}


class _Mode(enum.Enum):
    FAST = "fast"


@dataclasses.dataclass(frozen=True)
class _ScenarioFile:
    name: str
    path: Path
    mode: _Mode
    window_s: tuple[float, float]
    weights: np.ndarray
    table: dict


def test_scenario_file_recorded_as_data(overtaking_result) -> None:
    cfg = _ScenarioFile("t-intersection", Path("scenarios/overtaking.toml"), _Mode.FAST, (0.1, 1 / 3),
                        np.array([0.5, 0.25]), {_Mode.FAST: object()})
    report = rpt.build_report(cfg, overtaking_result)
    assert report["name"] == "t-intersection"
    assert report["config"]["scenario_file"] == {
        "name": "t-intersection", "path": "scenarios/overtaking.toml", "mode": "fast",
        "window_s": [0.1, 0.33333333], "weights": [0.5, 0.25], "table": {"fast": {"type": "builtins.object"}}}


# ------------------------------------------------------------------------------------ error paths

@pytest.mark.parametrize("results, match", [
    ({}, r"results = 'dict': expected HighwayResult or OvertakingResult"),
    ([1, 2], r"results = 'list'"),
    ({"averse": 1.0}, r"results = 'dict'"),
    (None, r"results = 'NoneType'"),
])
def test_bad_results(results, match) -> None:
    with pytest.raises(ConfigError, match=match):
        rpt.build_report(None, results)


@pytest.mark.parametrize("variants", [{}, {"averse": 1.0}, {1: None}, [("averse", None)]])
def test_a_highway_result_holds_highway_runs(variants) -> None:
    with pytest.raises(ConfigError, match="expected a non-empty mapping of variant names to HighwayRuns"):
        HighwayResult(variants)


def test_load_report_errors(tmp_path) -> None:
    with pytest.raises(ConfigError, match=r"report\.json = 'missing'"):
        rpt.load_report(tmp_path)
    (tmp_path / "report.json").write_text("{not json", encoding="utf-8")
    with pytest.raises(ConfigError, match="JSONDecodeError"):
        rpt.load_report(tmp_path)
    (tmp_path / "report.json").write_text('{"schema_version": 99}', encoding="utf-8")
    with pytest.raises(ConfigError, match=r"schema_version = 99: expected schema version 1"):
        rpt.load_report(tmp_path)


# --------------------------------------------------------------------------------- atomic writes

def test_a_failing_renderer_leaves_no_report(highway, tmp_path, monkeypatch) -> None:
    def broken(_report):
        raise RuntimeError("injected renderer failure")

    monkeypatch.setattr(rpt, "render_html", broken)
    out = tmp_path / "out"
    with pytest.raises(RuntimeError, match="injected renderer failure"):
        rpt.write_report(out, highway)
    assert not out.exists()          # rendered in memory first: not even the directory


def test_a_failure_midway_keeps_nothing_partial(highway, tmp_path, monkeypatch) -> None:
    calls = []
    real_replace = rpt.os.replace

    def replace_then_fail(src, dst):
        calls.append(Path(dst).name)
        if len(calls) == 2:
            raise KeyboardInterrupt  # as a SIGINT between the two renames
        real_replace(src, dst)

    monkeypatch.setattr(rpt.os, "replace", replace_then_fail)
    with pytest.raises(KeyboardInterrupt):
        rpt.write_report(tmp_path, highway)
    assert calls == ["report.json", "report.html"]
    assert list(tmp_path.iterdir()) == []


def test_a_failed_rewrite_keeps_the_previous_report(overtaking, written, monkeypatch) -> None:
    out = written["overtaking"]
    before = {p.name: p.read_bytes() for p in out.iterdir()}
    def disk_full(_report):
        raise OSError("injected: no space left on device")

    monkeypatch.setattr(rpt, "render_html", disk_full)
    with pytest.raises(OSError, match="no space left"):
        rpt.write_report(out, overtaking)
    assert {p.name: p.read_bytes() for p in out.iterdir()} == before
    assert sorted(before) == ["report.html", "report.json"]


# ------------------------------------------------------------------ the controller and the plan fidelity

def test_report_states_the_controller_model_and_how_closely_the_car_followed_its_plans(highway, written) -> None:
    rows = highway["controllers"]
    assert rows and sum(r["plans"] for r in rows) == sum(s["plans"] for s in highway["summary"].values())
    for row in rows:
        assert row["source"] == "measured" and row["lane_change_columns"] > 1
        lo, hi = row["p_turn_interval"]
        assert 0.0 <= lo <= row["p_turn_success"] <= hi <= 1.0 and row["runs_per_action"] > 0
    for summary in highway["summary"].values():
        assert 0.0 <= summary["plan_deviation_median_m"] <= summary["plan_deviation_max_m"]
        assert 0 <= summary["plans_infeasible_when_made"] <= summary["plans"]
        assert 0 < summary["plans_clear_of_high_risk"] <= summary["plans"]
    page = (written["highway"] / "report.html").read_text()
    assert "Low-level controller in the local MDP" in page and "p_turn_interval" in page


def _legend_texts(report: dict) -> set[str]:
    return {t.get_text() for _key, _title, fig, _caption, _axes in rpt.draw_figures(report)
            for legend in [ax.get_legend() for ax in fig.axes] + list(fig.legends) if legend is not None
            for t in legend.get_texts()}


def test_example_2_legends_name_the_planners_real_alpha(overtaking) -> None:
    assert "planner, risk averse (α = 0.25)" in _legend_texts(overtaking)
    neutral = json.loads(json.dumps(overtaking))
    neutral["config"]["resolved"]["overtaking"]["alpha"] = 0.0
    texts = _legend_texts(neutral)
    assert "planner, risk neutral (α = 0)" in texts and not any("averse" in t for t in texts)


# ------------------------------------------------------------------- the verdict as a safety case

@settings(derandomize=True, deadline=None, max_examples=200)
@given(n=st.integers(0, 5000), frac=st.floats(0.0, 1.0), conf=st.sampled_from([0.8, 0.9, 0.95, 0.99]))
def test_wilson_interval_equals_scipys(n, frac, conf) -> None:
    k = round(frac * n)
    low, high = rpt.wilson_interval(k, n, conf)
    ref_low, ref_high = scipy_wilson(k, n, conf)            # scipy.stats.binomtest(...).proportion_ci
    assert low == pytest.approx(ref_low, abs=1e-12) and high == pytest.approx(ref_high, abs=1e-12)
    assert 0.0 <= low <= (k / n if n else 0.0) <= high <= 1.0 or n == 0


def test_wilson_interval_of_zero_in_ten_and_bad_counts() -> None:
    low, high = rpt.wilson_interval(0, 10)
    assert low == 0.0 and high == pytest.approx(0.2775, abs=1e-4)     # the "about 0.28"
    for k, n in ((3, 2), (-1, 4), (1.5, 4)):
        with pytest.raises(ConfigError, match="expected integers with 0 <= k <= n"):
            rpt.wilson_interval(k, n)  # type: ignore[arg-type]  # 1.5: the wrong type is the point


def test_the_verdict_states_its_runs_collisions_and_interval(highway, written) -> None:
    q = highway["verdict"]["qualification"]
    assert q["confidence"] == rpt.CONFIDENCE == 0.95
    for name in ("averse", "neutral"):
        row = q["variants"][name]
        assert (row["runs"], row["collisions"]) == (2, 0) == (highway["summary"][name]["runs"], 0)
        assert (row["wilson_low"], row["wilson_high"]) == pytest.approx(rpt.wilson_interval(0, 2), rel=1e-7)
    assert highway["verdict"]["summary"].startswith("verified: no collision in 4 runs")
    page = (written["highway"] / "report.html").read_text(encoding="utf-8")
    verdict = page[page.index("<div class='verdict"):page.index("</div>", page.index("<div class='verdict"))]
    assert "risk averse: 0 of 2 runs collided, collision rate in [0, 0.6576]" in verdict
    assert "rapq-verify campaign" in verdict and "Wilson" in verdict


ONCOMING = dataclasses.replace(paper_highway(), vehicles=tuple(
    Vehicle(45.0, 1.0, -20.0) if i == 1 else v for i, v in enumerate(paper_highway().vehicles)))


@pytest.fixture(scope="module")
def oncoming():
    """A vehicle oncoming in the ego's lane: every run collides; the earliest FCU infeasibility over all
    runs is in another run than the verdict's collision (the issue's case)."""
    results = highway_results(0, ONCOMING)
    return results, rpt.build_report(ONCOMING, results)


def test_every_witness_is_read_from_the_run_it_describes(oncoming) -> None:
    results, report = oncoming
    witnesses = report["figures"]["witnesses"]
    for name, runs in results.variants.items():
        for run in runs.runs:
            mine = {w["type"]: w for w in witnesses if (w["variant"], w["seed"]) == (name, run.seed)}
            assert run.collided and "collision" in mine
            c = mine["collision"]
            k = int(np.argmin(np.abs(run.time_s - run.first_collision_s)))
            assert c["time_s"] == pytest.approx(run.first_collision_s)
            assert (c["ego"]["x_m"], c["ego"]["y_m"], c["ego"]["yaw_rad"]) == pytest.approx(
                (run.x_m[k], run.y_m[k], run.yaw_rad[k]), rel=1e-7, abs=1e-9)
            assert [v["x_m"] for v in c["vehicles"]] == pytest.approx(run.traffic_x_m[k], rel=1e-7, abs=1e-9)
            assert all(v["length_m"] == 7.0 and v["width_m"] == 4.0 for v in c["vehicles"])
            rec = run.first_infeasible()
            f = mine["first infeasible FCU check"]
            assert f["time_s"] == pytest.approx(rec.time_s) and f["plan_created_s"] == pytest.approx(rec.plan_created_s)
            bad = rec.nominal if not rec.nominal.feasible else rec.tube
            assert f["p_violation"] == pytest.approx(bad.p_violation, rel=1e-7)
            assert f["conflict"]["cell"] == list(bad.witness.cell)
    w, first = report["verdict"]["witness"], report["verdict"]["first_infeasible"]
    assert (w["variant"], w["seed"]) != (first["variant"], first["seed"])      # the case the issue saw
    page = rpt.render_html(report)
    block = page[page.index("First infeasible FCU check of the same run"):page.index("Earliest infeasible")]
    assert f"(risk {w['variant']}, seed {w['seed']})" in block
    same = next(x for x in witnesses if x["type"] == "first infeasible FCU check"
                and (x["variant"], x["seed"]) == (w["variant"], w["seed"]))
    assert f"<td>{same['time_s']:.4g}</td>" in block and f"<td>{same['conflict']['time_s']:.4g}</td>" in block


def _colours(artist) -> set[str]:
    out = set()
    for get in ("get_color", "get_facecolor", "get_edgecolor", "get_markerfacecolor", "get_markeredgecolor"):
        try:
            value = getattr(artist, get)()
        except (AttributeError, TypeError):
            continue
        try:
            out.add(to_hex(value, keep_alpha=False))
        except ValueError:
            try:
                out.update(to_hex(v, keep_alpha=False) for v in value)
            except (ValueError, TypeError):
                pass
    return out


def test_the_witnesses_are_drawn_on_the_road_paths_timeline_and_probability(oncoming) -> None:
    _results, report = oncoming
    w = report["verdict"]["witness"]
    figures = {key: fig for key, _t, fig, _c, _a in rpt.draw_figures(report)}
    for key in ("road", "paths", "progress", "events", "collision_probability"):
        artists = [a for ax in figures[key].axes for a in ax.get_children()]
        assert any(to_hex(palette.WITNESS) in _colours(a) for a in artists), key
    for key in ("road", "paths"):
        texts = [t.get_text() for ax in figures[key].axes for t in ax.texts]
        assert any(f"collision, {w['variant']} seed {w['seed']}, t = {w['time_s']:.2f} s" in t for t in texts), texts
        # the ego's footprint at the collision: a polygon centred on the witness position
        centres = [np.asarray(p.get_xy())[:4].mean(axis=0) for ax in figures[key].axes for p in ax.patches
                   if isinstance(p, Polygon) and to_hex(palette.WITNESS) in _colours(p)]
        assert any(np.allclose(c, (w["ego"]["x_m"], w["ego"]["y_m"]), atol=1e-6) for c in centres), key


def test_the_same_run_from_another_directory_writes_the_same_bytes(tmp_path) -> None:
    """report.json records the scenario by name and content digest: neither the path as typed nor the
    shipped file's install path (issue 15)."""
    copy_dir = tmp_path / "elsewhere" / "deeper"
    copy_dir.mkdir(parents=True)
    shipped_text = (ROOT / "rapq_verify" / "scenarios" / "highway.toml").read_text(encoding="utf-8")
    (copy_dir / "my-highway.toml").write_text(shipped_text, encoding="utf-8")
    env = {**os.environ, "PYTHONPATH": str(ROOT)}
    args = ["--runs", "1", "--alpha", "0", "--set", "settings.horizon_s=2"]
    runs = [(ROOT, "highway", tmp_path / "a"), (tmp_path, "elsewhere/deeper/my-highway.toml", tmp_path / "b"),
            (copy_dir, str(ROOT / "rapq_verify" / "scenarios" / "highway.toml"), tmp_path / "c")]
    texts = []
    for cwd, scenario, out in runs:
        done = subprocess.run([sys.executable, "-m", "rapq_verify", "run", scenario, *args, "--out", str(out)],
                              cwd=cwd, env=env, capture_output=True, text=True, timeout=300)
        assert done.returncode == 0, done.stderr
        texts.append(without_timings(json.loads((out / "report.json").read_text(encoding="utf-8"))))
    assert texts[0] == texts[1] == texts[2]
    report = json.loads(texts[0])
    assert report["scenario"]["name"] == "highway" and re.fullmatch(r"[0-9a-f]{64}", report["scenario"]["digest"])
    assert "source" not in report["config"]["scenario_file"]
    for path in (str(ROOT), str(tmp_path), "scenarios/highway.toml", "my-highway"):
        assert path not in texts[0]


def test_one_palette_for_the_reports_the_recording_and_the_notebooks() -> None:
    literal = re.compile(r"""["'](#[0-9a-fA-F]{6}|tab:\w+|C\d)["']""")
    for path in (ROOT / "rapq_verify" / "report.py", ROOT / "rapq_verify" / "campaign" / "html.py",
                 ROOT / "rapq_verify" / "recording.py"):
        text = path.read_text(encoding="utf-8")
        assert "from . import palette" in text or "from .. import palette" in text, path
        assert literal.findall(text) == [], (path, literal.findall(text))
    for name in ("highway", "overtaking"):
        cells = json.loads((ROOT / "notebooks" / f"{name}.ipynb").read_text(encoding="utf-8"))["cells"]
        code = "\n".join("".join(c["source"]) for c in cells if c["cell_type"] == "code")
        assert "from rapq_verify import palette" in code and literal.findall(code) == [], name
    from rapq_verify.recording import SAFETY_COLOURS
    from rapq_verify.safety import SafetyState

    for state in SafetyState:
        assert SAFETY_COLOURS[state][:3] == palette.rgba(palette.SAFETY[state.value])[:3]
    assert palette.rgba("#0072B2", 7) == (0, 114, 178, 7)
    for bad in ("0072B2", "#0072B", "blue"):
        with pytest.raises(ValueError, match="expected '#rrggbb'"):
            palette.rgba(bad)
