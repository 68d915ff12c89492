"""Campaigns: the file format, the statistics, and the same aggregate on every backend, resumable."""

from __future__ import annotations

import json
import math
import os
import signal
import subprocess
import sys
import time
from pathlib import Path
from typing import Any

import numpy as np
import pytest
from hypothesis import given, settings, strategies as st

from rapq_verify import cli
from rapq_verify.campaign import (
    OUTPUTS,
    load_campaign,
    parse_campaign,
    replay,
    run_campaign,
    wilson_interval,
)
from rapq_verify.plugins import highway as highway_plugin
from rapq_verify.campaign.aggregate import aggregate
from rapq_verify.errors import ConfigError, SolverError
from rapq_verify.scenario_files import ScenarioFileError
from rapq_verify.verdict import judge

PROPERTY = settings(derandomize=True, deadline=None, max_examples=100)

#: 2 x 2 variants x 10 seeds = 40 runs of 3 s each (about 0.1 s a run).
FORTY = """
name = "forty"
description = "the judged 40-run campaign"
scenario = "highway"
first_seed = 5
seeds = 10
[sweep]
alpha = [0.0, 0.2]
"settings.speed_walk_mps" = [0.15, 0.6]
"settings.horizon_s" = [3.0]
"""


def _write(tmp: Path, text: str, name: str = "c.toml") -> Path:
    path = tmp / name
    path.write_text(text, encoding="utf-8")
    return path


@pytest.fixture(scope="module")
def forty_file(tmp_path_factory) -> Path:
    return _write(tmp_path_factory.mktemp("forty"), FORTY)


@pytest.fixture(scope="module")
def serial(forty_file: Path, tmp_path_factory):
    out = tmp_path_factory.mktemp("serial") / "out"
    return run_campaign(load_campaign(forty_file), out, backend="serial")


def _bytes(out: Path, name: str = "report.json") -> bytes:
    return (out / name).read_bytes()


# ------------------------------------------------------------------------------------ campaign files

def test_the_forty_run_file_expands_in_index_order(forty_file: Path) -> None:
    spec = load_campaign(forty_file)
    tasks = spec.tasks()
    assert spec.n_runs == len(tasks) == 40 and len(spec.variants) == 4
    assert [t.index for t in tasks] == list(range(40))
    assert [t.seed for t in tasks[:10]] == list(range(5, 15)) and tasks[10].seed == 5
    assert len({t.key for t in tasks}) == 40 and all(t.key.startswith(f"{t.index:05d}-") for t in tasks)
    assert spec.variants[1].label == "alpha=0, settings.speed_walk_mps=0.6, settings.horizon_s=3"
    sf = spec.variants[3].scenario
    assert sf.alpha == sf.config.settings.alpha == 0.2 and sf.config.settings.speed_walk_mps == 0.6
    assert tasks[0].scenario_file() == spec.variants[0].scenario
    assert load_campaign(forty_file).tasks() == tasks          # keys are a pure function of the file


def test_a_changed_value_changes_only_its_variants_keys(tmp_path: Path) -> None:
    before = parse_campaign(FORTY, "c.toml").tasks()
    after = parse_campaign(FORTY.replace("0.6]", "0.5]"), "c.toml").tasks()
    changed = [a.key != b.key for a, b in zip(before, after, strict=True)]
    assert changed == [i // 10 in (1, 3) for i in range(40)]


def test_an_optional_key_can_be_swept() -> None:
    spec = parse_campaign('name = "x"\nscenario = "highway"\nseeds = 1\n[sweep]\n"settings.n_samples" = [50, 100]',
                          "c.toml")
    assert [v.scenario.config.settings.n_samples for v in spec.variants] == [50, 100]


def test_the_shipped_campaign_loads() -> None:
    spec = load_campaign("highway-sweep")
    assert spec.n_runs == 100 and spec.variants[0].label == "alpha=0, settings.speed_walk_mps=0.15"


def test_no_sweep_is_one_variant_and_scenarios_resolve_relative_to_the_file(tmp_path: Path) -> None:
    from importlib import resources

    text = resources.files("rapq_verify.scenarios").joinpath("highway.toml").read_text()
    (tmp_path / "sub").mkdir()
    (tmp_path / "sub" / "mine.toml").write_text(text.replace("runs = 10", "runs = 3"))
    spec = load_campaign(_write(tmp_path, 'name = "x"\nscenario = "sub/mine.toml"\nseeds = 2\n'))
    assert spec.n_runs == 2 and spec.variants[0].label == "base" and spec.scenario.runs == 3


@pytest.mark.parametrize("text, key, expected", [
    ('name = "x"\nscenario = "highway"\nseeds = 2\nsweeps = {}', "sweeps", "did you mean 'sweep'"),
    ('name = "x"\nscenario = "highway"', "seeds", "required"),
    ('name = "x"\nscenario = "highway"\nseeds = 0', "seeds", ">= 1"),
    ('name = "x"\nscenario = "highway"\nseeds = 2\nconfidence = 1.5', "confidence", "(0, 1)"),
    ('name = "x"\nscenario = "overtaking"\nseeds = 2', "seeds", "draws no random numbers"),
    ('name = "x"\nscenario = "nowhere.toml"\nseeds = 2', "scenario", "does not exist"),
    ('name = "x"\nscenario = "highway"\nseeds = 2\n[sweep]\nalpa = [0.1]', "sweep.alpa", "did you mean 'alpha'"),
    ('name = "x"\nscenario = "highway"\nseeds = 2\n[sweep]\nseed = [1, 2]', "sweep.seed", "owns seeds"),
    ('name = "x"\nscenario = "highway"\nseeds = 2\n[sweep]\n"vehicles[9].x_m" = [1.0]', 'sweep."vehicles[9].x_m"',
     "[0..3]"),
    ('name = "x"\nscenario = "highway"\nseeds = 2\n[sweep]\nalpha = []', "sweep.alpha", "non-empty array"),
    ('name = "x"\nscenario = "highway"\nseeds = 2\n[sweep]\nalpha = [0.1, 0.1]', "sweep.alpha", "repeated"),
    ('name = "x"\nscenario = "highway"\nseeds = 2\n[sweep]\nalpha = [0.1, -1.0]', "alpha", "variant alpha=-1"),
    ('name = "x"\nscenario = "highway"\nseeds = 2\n[sweep]\n"settings.method" = ["lp"]', "settings.method",
     "'vi' or 'convex'"),
    ('name = "x"\nscenario = "highway"\nseeds = = 2', "toml", "valid TOML"),
    ('name = "x"\nscenario = "highway"\nseeds = 2\n[sweep]\n"settings.horizon_s" = [1e-9]', "settings.horizon_s",
     "whole multiple"),
    ('name = "x"\nscenario = "highway"\nseeds = 2\n[sweep]\n"ego.speed_mps" = [1e6]', "ego.speed_mps",
     "a speed in [2.0, 40.0] m/s"),
])
def test_bad_campaign_files_name_the_file_and_key(tmp_path: Path, text: str, key: str, expected: str) -> None:
    path = _write(tmp_path, text)
    with pytest.raises(ScenarioFileError) as info:
        load_campaign(path)
    message = str(info.value)
    assert message.startswith(str(path)) and key in message
    assert expected in message and "\n" not in message


_VALUES = st.one_of(st.none(), st.booleans(), st.integers(-10**6, 10**6), st.floats(), st.text(max_size=5),
                    st.lists(st.one_of(st.floats(), st.integers(-3, 3)), max_size=3),
                    st.dictionaries(st.sampled_from(["x_m", "mean", "a"]), st.floats(), max_size=2))
_KEYS = st.sampled_from(["alpha", "settings.tau_env_s", "settings.n_samples", "ego.y_m", "vehicles[0].speed_mps",
                         "vehicles", "grid.rows", "mdp.gamma", "rewards.sa.std", "thresholds.tau_p", "zeta",
                         "settings", "vehicles[0]", "controller.p_turn_success"])


@PROPERTY
@given(key=_KEYS, values=st.lists(_VALUES, min_size=1, max_size=3), seeds=_VALUES)
def test_fuzzed_campaigns_load_or_raise_one_named_error(key: str, values: list, seeds: Any) -> None:
    body = {"name": "fuzz", "scenario": "highway", "seeds": seeds, "sweep": {key: values}}
    lines = [f"{k} = {json.dumps(v)}" for k, v in body.items() if k != "sweep" and v is not None]
    try:
        sweep = f'"{key}" = {_toml(values)}'
    except ValueError:
        return
    text = "\n".join(lines) + f"\n[sweep]\n{sweep}\n"
    try:
        spec = parse_campaign(text, "fuzz.toml")
    except ScenarioFileError as err:
        assert "\n" not in str(err) and str(err).startswith("fuzz.toml")
    else:
        assert spec.n_runs == spec.seeds * len(spec.variants) and len({t.key for t in spec.tasks()}) == spec.n_runs


def _toml(value: Any) -> str:
    """``value`` as a TOML inline value (ValueError for what TOML cannot write)."""
    if value is None:
        raise ValueError("TOML has no null")
    if isinstance(value, bool):
        return "true" if value else "false"
    if isinstance(value, float):
        return "nan" if math.isnan(value) else ("inf" if value > 0 else "-inf") if math.isinf(value) else repr(value)
    if isinstance(value, (int, str)):
        return json.dumps(value)
    if isinstance(value, list):
        return "[" + ", ".join(_toml(v) for v in value) + "]"
    return "{" + ", ".join(f"{k} = {_toml(v)}" for k, v in value.items()) + "}"


# -------------------------------------------------------------------------------------- statistics

@PROPERTY
@given(n=st.integers(1, 5000), frac=st.floats(0, 1), confidence=st.sampled_from([0.8, 0.9, 0.95, 0.99]))
def test_wilson_interval_is_the_closed_form(n: int, frac: float, confidence: float) -> None:
    from statistics import NormalDist

    k = round(frac * n)
    z = NormalDist().inv_cdf(0.5 + confidence / 2)
    p = k / n
    centre = (p + z * z / (2 * n)) / (1 + z * z / n)
    half = z / (1 + z * z / n) * math.sqrt(p * (1 - p) / n + z * z / (4 * n * n))
    lo, hi = wilson_interval(k, n, confidence)
    assert lo == pytest.approx(max(0.0, centre - half), abs=1e-12)
    assert hi == pytest.approx(min(1.0, centre + half), abs=1e-12)
    assert 0 <= lo <= p <= hi <= 1


def test_wilson_interval_cases() -> None:
    assert wilson_interval(0, 40, 0.95)[1] == pytest.approx(1.96**2 / (40 + 1.96**2), rel=1e-3)   # "rule of 3.84"
    assert wilson_interval(0, 0, 0.95) == (0.0, 1.0)


def _record(index: int, variant: int, status: str = "verified", collided: bool = False, **extra) -> dict:
    return {"index": index, "key": f"{index:05d}-x", "variant": variant, "seed": index, "status": status,
            "summary": status, "collided": collided, "first_collision_s": 1.5 if collided else None,
            "min_clearance_m": -0.1 if collided else 1.0 + index, "n_plans": 3, "n_replans": index % 3,
            "n_infeasible": 1, "first_infeasible_s": 0.4, "progress_m": 100.0, "max_certificate_relative": 1e-11,
            "solvers": {"vi": 3}, "fallbacks": 0, "time_s": [0.0, 1.0, 2.0], "y_m": [0.0, float(index), 1.0],
            **extra}


def test_aggregate_counts_rates_and_the_worst_verdict() -> None:
    spec = parse_campaign(FORTY.replace("seeds = 10", "seeds = 3"), "c.toml")
    records = [_record(i, i // 3) for i in range(12)]
    records[4] = _record(4, 1, "violated", collided=True)
    records[7] = {k: v for k, v in _record(7, 2, "failed").items() if k in ("index", "key", "variant", "seed",
                                                                           "status", "summary")}
    report = aggregate(spec, list(reversed(records)))
    assert report["overall"]["counts"] == {"verified": 10, "violated": 1, "failed": 1}
    assert report["overall"]["collisions"]["k"] == 1 and report["overall"]["collisions"]["n"] == 11   # an error is no trial
    v1 = report["variants"][1]
    assert v1["collisions"]["rate"] == pytest.approx(1 / 3)
    assert (v1["collisions"]["wilson_low"], v1["collisions"]["wilson_high"]) == wilson_interval(1, 3, 0.95)
    assert v1["quantiles"]["min_clearance_m"]["q50"] == pytest.approx(np.quantile([4.0, -0.1, 6.0], 0.5))
    assert report["variants"][0]["lateral_band"]["y_q50_m"][1] == pytest.approx(1.0)
    assert report["verdict"]["status"] == "violated" and report["verdict"]["code"] == 1
    assert "first: run 4" in report["verdict"]["summary"]
    assert [r["index"] for r in report["not_verified"]] == [4, 7]
    with pytest.raises(ValueError, match="all 12 runs"):
        aggregate(spec, records[:-1])


def test_infinite_clearance_without_traffic_is_kept() -> None:
    spec = parse_campaign(FORTY.replace("seeds = 10", "seeds = 1"), "c.toml")
    records = [_record(i, i, min_clearance_m="inf") for i in range(4)]
    q = aggregate(spec, records)["overall"]["quantiles"]["min_clearance_m"]
    assert q["q50"] == math.inf and q["n"] == 4


# ---------------------------------------------------------------------------------- running

def test_forty_runs_serially(serial, forty_file: Path) -> None:
    report = serial.report
    assert serial.executed == 40 and serial.skipped == 0 and report["n_runs"] == 40
    assert sum(report["overall"]["counts"].values()) == 40
    assert serial.code == {"verified": 0, "violated": 1, "failed": 2}[report["verdict"]["status"]]
    assert sorted(p.name for p in serial.out.iterdir()) == sorted(OUTPUTS + ("campaign.json", "runs", ".lock"))
    assert len(list((serial.out / "runs").glob("*.json"))) == 40
    record = json.loads(next((serial.out / "runs").glob("00013-*.json")).read_text())
    assert record["seed"] == 8 and record["variant"] == 1 and len(record["y_m"]) == len(record["time_s"])
    csv_rows = (serial.out / "runs.csv").read_text().splitlines()
    assert len(csv_rows) == 41 and csv_rows[0].startswith("index,key,variant,label,seed,sweep:alpha,")
    html = (serial.out / "report.html").read_text()
    assert html.count("data:image/png;base64,") == 4 and "Wilson" in html
    # the swept values reach the runs: the traffic's speed walk changes what the FCU finds, alpha the
    # planner's Q (its certificate); in 3 s both alphas drive the same path
    runs: dict[int, list[dict]] = {}
    for path in (serial.out / "runs").glob("*.json"):
        run = json.loads(path.read_text())
        runs.setdefault(run["variant"], []).append(run)
    checks = {v: sorted((r["seed"], r["n_fcu_checks"], r["n_infeasible"]) for r in rs) for v, rs in runs.items()}
    certificates = {v: sorted((r["seed"], r["max_certificate_relative"]) for r in rs) for v, rs in runs.items()}
    assert checks[0] != checks[1] and checks[2] != checks[3]
    assert certificates[0] != certificates[2] and certificates[1] != certificates[3]


def test_forty_runs_on_the_process_pool_give_the_same_aggregate_json(serial, forty_file: Path, tmp_path: Path) -> None:
    outcome = run_campaign(load_campaign(forty_file), tmp_path / "out", backend="pool", workers=2)
    assert outcome.executed == 40 and outcome.timings["backend"] == "pool" and outcome.timings["workers"] == 2
    assert _bytes(outcome.out) == _bytes(serial.out)
    for name in ("runs",):
        mine = sorted(p.name for p in (outcome.out / name).iterdir())
        assert mine == sorted(p.name for p in (serial.out / name).iterdir())


def test_forty_runs_on_a_dask_local_cluster_give_the_same_aggregate_json(serial, forty_file: Path,
                                                                         tmp_path: Path) -> None:
    from distributed import LocalCluster

    out = tmp_path / "out"
    with LocalCluster(n_workers=2, threads_per_worker=1, processes=True, dashboard_address=None) as cluster:
        code = cli.main(["campaign", str(forty_file), "--out", str(out), "--scheduler", cluster.scheduler_address])
    timings = json.loads((out / "timings.json").read_text())
    assert code == serial.code and timings["backend"] == "dask" and timings["runs_executed"] == 40
    assert _bytes(out) == _bytes(serial.out)


def test_a_scheduler_that_is_not_there_is_a_named_error_and_nothing_is_written(forty_file: Path, tmp_path: Path,
                                                                               capsys, monkeypatch) -> None:
    import rapq_verify.campaign as campaign

    monkeypatch.setattr(campaign, "CONNECT_TIMEOUT_S", 2.0)
    with pytest.raises(ConfigError, match=r"--scheduler = 'tcp://127.0.0.1:9': expected the address"):
        run_campaign(load_campaign(forty_file), tmp_path / "out", backend="dask", scheduler="tcp://127.0.0.1:9")
    assert cli.main(["campaign", str(forty_file), "--out", str(tmp_path / "out"), "--scheduler",
                     "tcp://127.0.0.1:9"]) == 2
    err = capsys.readouterr().err.strip()
    assert err.startswith("rapq-verify: error: --scheduler = 'tcp://127.0.0.1:9'") and len(err.splitlines()) == 1
    assert not (tmp_path / "out").exists()


def test_the_path_as_typed_does_not_change_the_report(serial, forty_file: Path, tmp_path: Path, monkeypatch) -> None:
    monkeypatch.chdir(forty_file.parent)
    outcome = run_campaign(load_campaign(Path(".") / forty_file.name), tmp_path / "out", backend="serial")
    assert outcome.report["campaign"]["file"] == forty_file.name
    assert _bytes(outcome.out) == _bytes(serial.out)
    assert json.loads(_bytes(outcome.out, "timings.json"))["campaign_file"] == forty_file.name


def test_a_directory_is_held_by_one_coordinator_and_must_be_a_campaigns(forty_file: Path, tmp_path: Path) -> None:
    from rapq_verify.campaign.store import RunStore

    spec = load_campaign(forty_file)
    with RunStore(tmp_path / "busy", spec) as first:
        first.open()
        with pytest.raises(ConfigError, match="no other campaign is running"):
            run_campaign(spec, tmp_path / "busy", backend="serial")
    other = tmp_path / "other"
    other.mkdir()
    (other / "report.json").write_text("{}")                # e.g. a `rapq-verify run` output
    with pytest.raises(ConfigError, match=r"has files but no campaign\.json"):
        run_campaign(spec, other, backend="serial")
    assert sorted(p.name for p in other.iterdir()) == ["report.json"]
    (tmp_path / "file").write_text("")
    with pytest.raises(ConfigError, match="a directory"):
        run_campaign(spec, tmp_path / "file" / "sub", backend="serial")


def test_a_record_from_other_versions_is_refused(forty_file: Path, tmp_path: Path) -> None:
    from rapq_verify.campaign import execute
    from rapq_verify.campaign.store import RunStore

    spec = parse_campaign(FORTY.replace("seeds = 10", "seeds = 1"), "c.toml")
    record = execute(spec.tasks()[0])
    with RunStore(tmp_path / "out", spec) as store:
        store.open()
        with pytest.raises(ConfigError, match="install the same versions on every Dask worker"):
            store.put({**record, "versions": {**record["versions"], "numpy": "0.0"}})
        with pytest.raises(ConfigError, match="one of this campaign's runs"):
            store.put({**record, "seed": 99})
        store.put(record)
    assert len(list((tmp_path / "out" / "runs").glob("*.json"))) == 1


def test_a_lost_worker_is_one_line_that_says_how_to_resume(tmp_path: Path, monkeypatch) -> None:
    import rapq_verify.campaign as campaign

    spec = parse_campaign(FORTY.replace("seeds = 10", "seeds = 1"), "c.toml")
    real = campaign.run_serial

    def dies(tasks, artefacts):
        stream = real(tasks, artefacts)
        yield next(stream)
        raise RuntimeError("A process in the process pool was terminated abruptly")

    monkeypatch.setattr(campaign, "run_serial", dies)
    with pytest.raises(campaign.WorkerError, match=r"1 of 4 runs are stored in .*rerun the same command to resume"):
        run_campaign(spec, tmp_path / "out", backend="serial")
    assert not (tmp_path / "out" / "report.json").exists()
    monkeypatch.setattr(campaign, "run_serial", real)
    assert run_campaign(spec, tmp_path / "out", backend="serial").skipped == 1


def _snapshot(runs: Path) -> dict[str, tuple[int, int]]:
    return {p.name: (p.stat().st_ino, p.stat().st_mtime_ns) for p in runs.glob("*.json")}


def test_a_killed_campaign_resumes_without_redoing_or_losing_runs(serial, forty_file: Path, tmp_path: Path) -> None:
    out = tmp_path / "out"
    proc = subprocess.Popen([sys.executable, "-m", "rapq_verify", "campaign", str(forty_file), "--out", str(out),
                             "--workers", "1"], stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
    deadline = time.monotonic() + 180
    while len(list((out / "runs").glob("*.json"))) < 8 and time.monotonic() < deadline and proc.poll() is None:
        time.sleep(0.02)
    proc.send_signal(signal.SIGKILL)              # no clean-up at all
    proc.wait(timeout=60)
    before = _snapshot(out / "runs")
    assert 8 <= len(before) < 40, "the campaign must be killed midway"
    (out / "runs" / ".00039-stale.json.abc.tmp").write_text("{half a rec")   # what a kill mid-write leaves
    (out / ".report.json.abc.tmp").write_text("{half a rep")
    assert not (out / "report.json").exists()
    outcome = run_campaign(load_campaign(forty_file), out, backend="serial")
    assert outcome.skipped == len(before) and outcome.executed == 40 - len(before)
    after = _snapshot(out / "runs")
    assert len(after) == 40 and all(after[name] == stamp for name, stamp in before.items())   # not redone
    assert not list((out / "runs").glob(".*.tmp")) and not list(out.glob(".*.tmp"))
    assert _bytes(out) == _bytes(serial.out)                                                   # none lost


def test_a_terminated_pool_campaign_keeps_its_runs_and_says_how_to_resume(serial, forty_file: Path,
                                                                         tmp_path: Path) -> None:
    out = tmp_path / "out"
    proc = subprocess.Popen([sys.executable, "-m", "rapq_verify", "campaign", str(forty_file), "--out", str(out),
                             "--workers", "2"], stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    deadline = time.monotonic() + 180
    while len(list((out / "runs").glob("*.json"))) < 4 and time.monotonic() < deadline and proc.poll() is None:
        time.sleep(0.02)
    proc.send_signal(signal.SIGTERM)
    _stdout, stderr = proc.communicate(timeout=60)
    kept = len(list((out / "runs").glob("*.json")))
    assert proc.returncode == 143, stderr
    assert "rapq-verify: interrupted (SIGTERM)" in stderr and "rerun the same command to resume" in stderr
    assert not any((out / name).exists() for name in OUTPUTS)
    code = cli.main(["campaign", str(forty_file), "--out", str(out), "--workers", "1"])
    assert code == serial.code
    assert json.loads((out / "timings.json").read_text())["runs_skipped"] == kept
    assert _bytes(out) == _bytes(serial.out)


def test_another_campaign_in_the_same_directory_is_refused(serial, tmp_path: Path) -> None:
    other = parse_campaign(FORTY.replace("first_seed = 5", "first_seed = 6"), "c.toml")
    with pytest.raises(ConfigError, match=r"campaign.json: digest = .*another sweep, scenario or seeds"):
        run_campaign(other, serial.out, backend="serial")


def test_a_finished_campaign_rerun_executes_nothing_and_rewrites_the_same_report(serial, forty_file: Path) -> None:
    before = _bytes(serial.out)
    outcome = run_campaign(load_campaign(forty_file), serial.out, backend="pool")
    assert outcome.executed == 0 and outcome.skipped == 40 and _bytes(serial.out) == before


def test_a_failing_run_is_recorded_and_the_others_kept(tmp_path: Path, monkeypatch) -> None:
    spec = parse_campaign(FORTY.replace("seeds = 10", "seeds = 2"), "c.toml")
    real = highway_plugin.run_many          # the highway kind's campaign run calls it

    def flaky(n, seed, settings, scenario):
        if seed == 6 and settings.alpha > 0:
            raise SolverError("injected Clarabel failure", solver="convex", status="solver_error")
        return real(n, seed, settings, scenario)

    monkeypatch.setattr(highway_plugin, "run_many", flaky)
    outcome = run_campaign(spec, tmp_path / "out", backend="serial")
    failed = [r for r in outcome.report["not_verified"] if r["status"] == "failed"]
    assert [r["index"] for r in failed] == [5, 7] and "injected Clarabel failure" in failed[0]["summary"]
    assert outcome.report["overall"]["counts"]["failed"] == 2 and outcome.report["overall"]["collisions"]["n"] == 6
    if outcome.report["verdict"]["status"] != "violated":
        assert outcome.code == 2


_SCALED_REWARDS = ("rewards = [{dominance_ratio = 10.0, sa = {mean = 0.0, std = 1e-4}, un = {mean = 10.0, std = 1e-4}, "
                   "hr = {mean = 1.0, std = 1e-3, low = 0.0, high = 10.0}, "
                   "lr = {mean = 5e-3, std = 1e-3, low = 0.0, high = 1e-2}, tg = {mean = -10.0, std = 1e-4}}]")
CONVEX = f"""
name = "convex"
scenario = "highway"
seeds = 4
[sweep]
"settings.method" = ["convex"]
"settings.horizon_s" = [2.0]
{_SCALED_REWARDS}
"""


def test_a_convex_campaign_on_threaded_dask_workers_equals_the_serial_one(tmp_path: Path) -> None:
    """Two threads per worker share the worker's compiled program: its lock keeps each solve whole."""
    from distributed import LocalCluster

    spec = parse_campaign(CONVEX.replace("seeds = 4", "seeds = 6"), "convex.toml")
    serial = run_campaign(spec, tmp_path / "serial", backend="serial")
    with LocalCluster(n_workers=1, threads_per_worker=3, processes=True, dashboard_address=None) as cluster:
        threaded = run_campaign(spec, tmp_path / "dask", backend="dask", scheduler=cluster.scheduler_address)
    assert _bytes(threaded.out) == _bytes(serial.out)


@pytest.mark.parametrize("share", [True, False])
def test_the_compiled_planner_program_is_built_once_and_shared(tmp_path: Path, share: bool) -> None:
    spec = parse_campaign(CONVEX, "convex.toml")
    outcome = run_campaign(spec, tmp_path / "out", backend="pool", workers=2, share_artefacts=share)
    records = [json.loads(p.read_text()) for p in sorted((outcome.out / "runs").glob("*.json"))]
    solved = sum(r["solvers"].get("convex-exact/CLARABEL", 0) for r in records)
    assert solved >= len(records) == 4                 # every run's plans, the first at least, by the program
    assert solved + outcome.report["overall"]["fallbacks"] == sum(r["n_plans"] for r in records)
    built = [r["programs_built"] for r in records]
    if share:
        assert outcome.timings["programs_shared"] == 1 and built == [0, 0, 0, 0]
    else:       # each worker compiles its own: one build per worker that ran something
        assert outcome.timings["programs_shared"] == 0 and 1 <= sum(built) <= 2


def test_cli_campaign_bad_input_exits_2_with_one_line(tmp_path: Path, capsys) -> None:
    path = _write(tmp_path, 'name = "x"\nscenario = "highway"\nseeds = 2\n[sweep]\nalpa = [0.1]')
    assert cli.main(["campaign", str(path), "--out", str(tmp_path / "out")]) == 2
    err = capsys.readouterr().err.strip()
    assert err.startswith("rapq-verify: error: ") and "sweep.alpa" in err and len(err.splitlines()) == 1
    assert not (tmp_path / "out").exists()
    assert cli.main(["campaign", "highway-sweep"]) == 2                  # --out is required
    assert "--out" in capsys.readouterr().err


def test_report_redraws_a_campaigns_html_from_its_json(serial, tmp_path: Path, capsys) -> None:
    import html
    import shutil

    out = tmp_path / "copy"
    shutil.copytree(serial.out, out)
    (out / "report.html").unlink()
    assert cli.main(["report", str(out)]) == 0
    redrawn = (out / "report.html").read_text().replace(html.escape(str(out)), html.escape(str(serial.out)))
    assert redrawn == (serial.out / "report.html").read_text()      # timings.json names the directory
    (out / "timings.json").unlink()
    assert cli.main(["report", str(out)]) == 2
    assert "timings.json = 'missing': expected the file a finished campaign writes" in capsys.readouterr().err
    from rapq_verify.report import load_report

    with pytest.raises(ConfigError, match="a run's report"):
        load_report(out)


def test_cli_campaign_runs_and_reports(tmp_path: Path, capsys) -> None:
    path = _write(tmp_path, FORTY.replace("seeds = 10", "seeds = 1"))
    code = cli.main(["campaign", str(path), "--out", str(tmp_path / "out"), "--workers", "1"])
    text = capsys.readouterr().out
    assert code in (0, 1) and "4 runs (4 variants x 1 seeds) on this process" in text
    assert "report: " in text and text.strip().splitlines()[-1].split(":")[0] in ("verified", "violated")
    assert os.path.exists(tmp_path / "out" / "report.html")


OVERTAKING = """
name = "overtaking"
scenario = "overtaking"
seeds = 1
[sweep]
alpha = [0.0, 0.25]
"overtaking.car_width_m" = [2.0, 2.5]
"""


def test_an_overtaking_campaign_matches_single_runs_on_every_backend(tmp_path: Path) -> None:
    from rapq_verify.overtaking import build_overtaking, run_overtaking
    from rapq_verify.verdict import judge

    spec = parse_campaign(OVERTAKING, "ov.toml")
    serial = run_campaign(spec, tmp_path / "serial", backend="serial")
    pool = run_campaign(spec, tmp_path / "pool", backend="pool", workers=2)
    assert _bytes(serial.out) == _bytes(pool.out)
    assert serial.report["scenario_kind"] == "overtaking" and "violations" in serial.report["overall"]
    assert serial.timings["programs_shared"] == 0
    records = [json.loads(p.read_text()) for p in sorted((pool.out / "runs").glob("*.json"))]
    assert [r["reach_matrices_built"] for r in records] == [0, 0, 0, 0]          # the coordinator's matrices
    for variant, record in zip(spec.variants, records, strict=True):
        alone = run_overtaking(build_overtaking(variant.scenario.config))
        judged = judge(alone)
        assert record["status"] == judged.status and record["summary"] == judged.summary
        assert record["max_p_collision"] == pytest.approx(alone.runs["planner"].max_p_collision, rel=1e-7)
    k = sum(r["status"] == "violated" for r in records)
    assert serial.report["overall"]["violations"]["k"] == k
    assert serial.code == (1 if k else 0)
    assert (serial.out / "report.html").read_text().count("data:image/png;base64,") == 3     # no lateral band


# ------------------------------------------------------------------------------------------ replay

def test_replay_runs_a_stored_run_again_exactly(serial) -> None:
    for key in ("00013", "27"):
        again = replay(serial.out, key)
        stored = json.loads(next((serial.out / "runs").glob(f"{int(key):05d}-*.json")).read_text())
        assert again.task.key == stored["key"] and again.stored == stored
        assert again.scenario.seed == stored["seed"] and again.scenario.runs == 1
        judged = judge(again.result)
        assert (judged.status, judged.summary) == (stored["status"], stored["summary"])
        run = next(iter(again.result.variants.values())).runs[0]
        assert run.y_m.tolist() == pytest.approx(stored["y_m"], rel=1e-6, abs=1e-9)


def test_replay_on_the_command_line_writes_the_runs_report(serial, tmp_path: Path, capsys) -> None:
    stored = json.loads(next((serial.out / "runs").glob("00031-*.json")).read_text())
    out = tmp_path / "replay"
    code = cli.main(["replay", str(serial.out), stored["key"], "--out", str(out)])
    assert code == {"verified": 0, "violated": 1, "failed": 2}[stored["status"]]
    text = capsys.readouterr().out
    assert "the same verdict as the campaign's record" in text and text.splitlines()[-1] == stored["summary"]
    report = json.loads((out / "report.json").read_text())
    assert report["verdict"]["status"] == stored["status"]
    assert report["config"]["scenario_file"]["seed"] == stored["seed"]


@pytest.mark.parametrize("argv, message", [
    (["replay", "{camp}", "99999", "--out", "{tmp}/r"], "expected the key or index of a run of"),
    (["replay", "{tmp}", "1", "--out", "{tmp}/r"], "expected a campaign directory"),
    (["replay", "{camp}", "1", "--out", "{camp}"], "a campaign's directory (it holds campaign.json)"),
    (["run", "highway", "--out", "{camp}"], "a campaign's directory (it holds campaign.json)"),
])
def test_replay_and_run_refuse_what_is_not_theirs(serial, tmp_path: Path, capsys, argv: list[str],
                                                  message: str) -> None:
    argv = [a.format(camp=serial.out, tmp=tmp_path) for a in argv]
    assert cli.main(argv) == 2
    err = capsys.readouterr().err
    assert message in err and len(err.strip().splitlines()) == 1 and not (tmp_path / "r").exists()


def test_a_campaign_refuses_a_runs_report_directory(tmp_path: Path, capsys) -> None:
    out = tmp_path / "run"
    assert cli.main(["run", "highway", "--runs", "1", "--set", "settings.horizon_s=0.6", "--out", str(out)]) == 0
    capsys.readouterr()
    assert cli.main(["campaign", "highway-sweep", "--out", str(out), "--workers", "1"]) == 2
    assert "has files but no campaign.json" in capsys.readouterr().err
    assert sorted(p.name for p in out.iterdir()) == ["report.html", "report.json"]


def test_pool_tasks_are_chunks_of_a_few_runs() -> None:
    from rapq_verify.campaign.backends import MAX_CHUNK, chunk_size
    assert chunk_size(40, 2) == MAX_CHUNK == 4 and chunk_size(10, 2) == 1 and chunk_size(1, 8) == 1
    assert chunk_size(24, 2) == 3 and all(1 <= chunk_size(n, w) <= MAX_CHUNK for n in range(200) for w in (1, 2, 3, 64))


def test_the_forkserver_warms_what_a_first_run_would_fill() -> None:
    # importing the forkserver's warm-up imports python-control (the first LQR gain's lazy import)
    code = ("import sys; assert 'control' not in sys.modules; import rapq_verify.campaign._warm; "
            "assert 'control' in sys.modules; print('ok')")
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=300,
                         cwd=Path(__file__).resolve().parents[2])
    assert out.stdout.strip() == "ok", out.stderr
