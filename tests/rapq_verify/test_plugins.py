"""The scenario protocol: kinds are plug-ins, the output modules dispatch through the registry only,
and a third scenario (the lane closure) works end to end through the command line as a plug-in alone."""

from __future__ import annotations

import ast
import json
import subprocess
import sys
import types
from pathlib import Path

import numpy as np
import pytest
from hypothesis import given, settings, strategies as st

from rapq_verify import kinds
from rapq_verify.errors import ConfigError
from rapq_verify.pipeline import HighwayRun
from rapq_verify.plugins.lane_closure import LaneClosure, LaneClosureConfig, merge_distance_m
from rapq_verify.scenario_files import SHIPPED, ScenarioFileError, load

ROOT = Path(__file__).resolve().parents[2]
PACKAGE = ROOT / "rapq_verify"
#: The output modules: they may dispatch on a scenario only through the registry.
OUTPUT_MODULES = sorted([PACKAGE / "report.py", PACKAGE / "recording.py", PACKAGE / "verdict.py", PACKAGE / "cli.py",
                         *(PACKAGE / "campaign").glob("*.py")])
#: The command line's ``plan`` command plans on Example 1's grid alone (no scenario file): exempt.
EXEMPT_FUNCTIONS = {("cli.py", "_plan")}
KIND_MODULES = {"highway", "overtaking", "pipeline", "plugins", "lane_closure"}


def _docstrings(tree: ast.AST) -> set[int]:
    out = set()
    for node in ast.walk(tree):
        if isinstance(node, (ast.Module, ast.FunctionDef, ast.AsyncFunctionDef, ast.ClassDef)) and node.body:
            first = node.body[0]
            if isinstance(first, ast.Expr) and isinstance(first.value, ast.Constant):
                out.add(id(first.value))
    return out


def _mentions(path: Path, names: set[str]) -> list[str]:
    """Every identifier, import and non-docstring string of ``path`` naming a kind, with its line."""
    tree = ast.parse(path.read_text(encoding="utf-8"))
    exempt: set[int] = set()
    for node in ast.walk(tree):
        if isinstance(node, ast.FunctionDef) and (path.name, node.name) in EXEMPT_FUNCTIONS:
            exempt |= {id(n) for n in ast.walk(node)}
    docs = _docstrings(tree)
    found = []
    for node in ast.walk(tree):
        if id(node) in exempt:
            continue
        texts: list[str] = []
        if isinstance(node, ast.Constant) and isinstance(node.value, str) and id(node) not in docs:
            texts.append(node.value)
        elif isinstance(node, ast.Name):
            texts.append(node.id)
        elif isinstance(node, ast.Attribute):
            texts.append(node.attr)
        elif isinstance(node, (ast.FunctionDef, ast.ClassDef)):
            texts.append(node.name)
        elif isinstance(node, ast.ImportFrom):
            module = node.module or ""
            if set(module.split(".")) & KIND_MODULES:
                found.append(f"{path.name}:{node.lineno}: imports {module}")
            texts += [a.name for a in node.names]
        for text in texts:
            if isinstance(node, ast.Constant):
                hit = text in names or any(f"'{n}'" in text or f'"{n}"' in text for n in names)
            else:
                hit = any(n in text.lower() for n in names)
            if hit:
                found.append(f"{path.name}:{getattr(node, 'lineno', '?')}: {text!r}")
    return found


def test_the_output_modules_name_no_kind() -> None:
    """Report, recording, verdict, CLI and campaign know no kind: no kind name in an identifier, an import
    or a string (a dict key, a comparison), so the next plug-in needs no edit there."""
    names = set(kinds.kinds())
    assert {"highway", "overtaking", "lane_closure"} <= names
    found = [m for path in OUTPUT_MODULES for m in _mentions(path, names)]
    assert not found, found


def test_the_check_finds_a_kind_dispatch(tmp_path: Path) -> None:
    """The check above can fail: a dict keyed by a kind name, a comparison and an import are found."""
    bad = tmp_path / "report.py"
    bad.write_text('"""Docstrings may say highway."""\nfrom .overtaking import X\n'
                   'RATES = {"highway": 1}\n\ndef f(r):\n    return r["kind"] == "lane_closure"\n', encoding="utf-8")
    found = _mentions(bad, set(kinds.kinds()))
    assert len(found) == 3, found


def test_every_shipped_scenario_has_a_registered_kind_and_round_trips() -> None:
    assert set(SHIPPED) >= {"highway", "overtaking", "lane_closure"}
    for name in SHIPPED:
        sf = load(name)
        kind = kinds.kind_named(sf.kind)
        assert isinstance(sf.config, kind.config_type)
        assert sf.alpha == sf.config.alpha                       # the one place of alpha
        assert kind.parse is not None and set(kind.tables) <= set(sf.to_mapping())


def test_register_kind_refuses_a_second_kind_of_a_name_or_result_type() -> None:
    highway = kinds.kind_named("highway")
    assert kinds.register_kind(highway) is highway               # registering the same kind again is a no-op
    import dataclasses

    with pytest.raises(ConfigError, match=r"kind.name = 'highway': expected a name no other plug-in has"):
        kinds.register_kind(dataclasses.replace(highway, title="another"))
    with pytest.raises(ConfigError, match=r"kind.result_type = 'HighwayResult': expected a result type of its own"):
        kinds.register_kind(dataclasses.replace(highway, name="another_highway"))
    with pytest.raises(ConfigError, match=r"kind = 'nothing': expected 'highway' or 'overtaking' or"):
        kinds.kind_named("nothing")
    with pytest.raises(ConfigError, match=r"results = 'float'"):
        kinds.kind_of(1.0)


def test_a_plug_in_registered_elsewhere_reads_its_files() -> None:
    """A kind outside the package: registered by its module, its files parse and run like the shipped ones."""
    code = '''
import dataclasses, math
from rapq_verify import kinds
from rapq_verify.limits import Estimate
from rapq_verify.scenario_files import parse, POSITION_M
from rapq_verify.verdict import Judgement, judge

@dataclasses.dataclass(frozen=True)
class Toy:
    alpha: float
    gap_m: float

@dataclasses.dataclass(frozen=True)
class ToyResult:
    gap_m: float

def run(sf, on_step, on_done):
    return ToyResult(sf.config.gap_m)

def verdict(result):
    ok = result.gap_m > 0
    return Judgement("verified" if ok else "violated", "gap", "the gap stays open", None if ok else {"gap_m": result.gap_m})

kinds.register_kind(kinds.ScenarioKind(
    name="toy", title="a toy", config_type=Toy, result_type=ToyResult, tables=("toy",),
    parse=lambda r, data, alpha: r.dataclass(Toy, data["toy"], "toy", fixed={"alpha": ("alpha", alpha)}),
    to_mapping=lambda c: {"toy": {"gap_m": c.gap_m}}, with_alpha=lambda c, a: dataclasses.replace(c, alpha=a),
    file_key=lambda f: "toy." + f, ranges={"toy.gap_m": POSITION_M}, estimate=lambda m: Estimate((), ()),
    steps=lambda sf: 1, run=run, judge=verdict, summary=lambda sf, r: [str(r.gap_m)], report=None, figures=None,
    recording=None, check_report=None, campaign=None, run_time_s=lambda sf: 0.0))
text = 'kind = "toy"\\nname = "t"\\ndescription = ""\\nseed = 0\\nruns = 1\\nalpha = 0.5\\n[toy]\\n'
for gap in (2.0, -1.0):
    sf = parse(text + f"gap_m = {gap}\\n", "toy.toml")
    print(sf.alpha, judge(kinds.run_scenario(sf)).status)
try:
    parse(text + "gap_m = 1e9\\n", "toy.toml")
except Exception as err:
    print(err)
'''
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, cwd=ROOT, check=True).stdout
    assert out.splitlines() == ["0.5 verified", "0.5 violated",
                                "toy.toml: toy.gap_m = 1000000000.0: expected a value in [-10000, 10000] m "
                                "(the physical range of toy.gap_m)"]


def test_a_value_that_overflows_a_configs_check_is_named_by_its_range() -> None:
    """A plug-in's config may do arithmetic on a value before the ranges are checked: 1e300 is still named."""
    with pytest.raises(ScenarioFileError, match=r"overtaking.lane_change_s = 1e\+300: expected a value in \[0.01, 600\] s"):
        load("overtaking").with_settings([("overtaking.lane_change_s", 1e300)])


# ------------------------------------------------------------------------------------------ the lane closure

def _path(x_m: np.ndarray, y_m: np.ndarray) -> HighwayRun:
    # a stand-in on purpose: merge_distance_m reads only the run's path (x_m, y_m, yaw_rad)
    return types.SimpleNamespace(x_m=x_m, y_m=y_m, yaw_rad=np.zeros_like(x_m))  # type: ignore[return-value]  # a stand-in


CLOSURE = LaneClosure(lane_y_m=0.0, start_x_m=60.0, length_m=60.0, width_m=4.0)


def test_merge_distance_of_hand_made_paths() -> None:
    """Exact values: a 3.5 m x 2 m body is out of the band |y| < 2 once |y| >= 3 (2 + half its width)."""
    x = np.arange(0.0, 200.0, 0.5)
    change = np.clip((x - 30.0) / 10.0, 0.0, 1.0) * 6.0            # y = 0 until 30 m, 6 from 40 m
    # y = 3 at x = 35 m, where the front is at 36.75 m: 60 - 36.75
    assert merge_distance_m(_path(x, change), CLOSURE, 3.5, 2.0) == pytest.approx(23.25)
    back = np.where(x < 50.0, change, 0.0)                          # leaves, then drives back in before the barrier
    assert merge_distance_m(_path(x, back), CLOSURE, 3.5, 2.0) == -60.0
    assert merge_distance_m(_path(x, np.zeros_like(x)), CLOSURE, 3.5, 2.0) == -60.0     # never leaves
    late = np.clip((x - 70.0) / 10.0, 0.0, 1.0) * 6.0                # beside the barrier: negative
    assert merge_distance_m(_path(x, late), CLOSURE, 3.5, 2.0) == pytest.approx(60.0 - (75.0 + 1.75))
    other = np.full_like(x, 6.0)                                    # in another lane all along
    assert merge_distance_m(_path(x, other), CLOSURE, 3.5, 2.0) == pytest.approx(60.0 - 1.75)
    wide = merge_distance_m(_path(x, change), CLOSURE, 3.5, 3.0)      # a wider body leaves later
    assert wide == pytest.approx(60.0 - (35.0 + 0.5 / 6.0 * 10.0 + 1.75), abs=0.5)


@settings(derandomize=True, deadline=None, max_examples=30)
@given(shift=st.floats(0.0, 50.0), start=st.floats(25.0, 35.0))
def test_merge_distance_moves_with_the_closure(shift: float, start: float) -> None:
    """Moving the barrier ahead by ``shift`` adds ``shift`` to the merge distance of a path that leaves before it."""
    x = np.arange(0.0, 300.0, 0.25)
    y = np.clip((x - start) / 10.0, 0.0, 1.0) * 6.0
    near = merge_distance_m(_path(x, y), CLOSURE, 3.5, 2.0)
    far = merge_distance_m(_path(x, y), LaneClosure(0.0, 60.0 + shift, 60.0, 4.0), 3.5, 2.0)
    assert far - near == pytest.approx(shift)


def test_the_closure_is_checked_where_the_file_names_it() -> None:
    base = load("lane_closure")
    assert isinstance(base.config, LaneClosureConfig)
    assert base.config.road().vehicles[-1].length_m == 60.0 and base.config.road().vehicles[-1].speed_mps == 0.0
    with pytest.raises(ScenarioFileError, match=r"closure.start_x_m = 1.0: expected a closure ahead of the ego's front"):
        base.with_settings([("closure.start_x_m", 1.0)])
    with pytest.raises(ScenarioFileError, match=r"closure.lane_y_m = 10.0: expected a barrier of width 4 m on the road"):
        base.with_settings([("closure.lane_y_m", 10.0)])
    with pytest.raises(ScenarioFileError, match=r"closure.width_m = -1.0: expected"):
        base.with_settings([("closure.width_m", -1.0)])
    with pytest.raises(ScenarioFileError, match=r"closure.length_m = 5000.0: expected a value in \[1, 1000\] m"):
        base.with_settings([("closure.length_m", 5000.0)])
    assert base.with_overrides(alpha=0.0).config.highway.settings.alpha == 0.0


def _cli(*args: str, cwd: Path) -> subprocess.CompletedProcess:
    return subprocess.run([sys.executable, "-m", "rapq_verify", *args], capture_output=True, text=True, cwd=cwd,
                          timeout=900, env={"PYTHONPATH": str(ROOT), "PATH": "/usr/bin:/bin",
                                            "HOME": str(cwd)})


@pytest.fixture(scope="module")
def closure_runs(tmp_path_factory: pytest.TempPathFactory) -> Path:
    """The shipped lane closure (shortened) and a variant with the barrier 12 m ahead, through the CLI."""
    out = tmp_path_factory.mktemp("lane_closure")
    for name, extra in (("ok", ()), ("late", ("--set", "closure.start_x_m=12"))):
        (out / name).mkdir()
        done = _cli("run", "lane_closure", "--runs", "1", "--set", "settings.horizon_s=6", *extra,
                    "--out", str(out / name), "--rrd", str(out / name / "run.rrd"), cwd=out)
        (out / f"{name}.rc").write_text(f"{done.returncode}\n{done.stdout}\n{done.stderr}")
    return out


def test_the_lane_closure_runs_reports_and_records_through_the_cli(closure_runs: Path) -> None:
    rc, *output = (closure_runs / "ok.rc").read_text().split("\n")
    assert rc == "0", output
    report = json.loads((closure_runs / "ok" / "report.json").read_text())
    assert report["kind"] == "lane_closure" and report["verdict"]["status"] == "verified"
    assert "barrier of the closed lane" in report["verdict"]["property"]
    distances = report["figures"]["closure"]["merge_distance_m"]
    assert all(d > 0 for d in distances["averse"] + distances["neutral"])  # out of the lane before the barrier
    assert report["summary"]["averse"]["smallest_merge_distance_m"] == min(distances["averse"])
    barrier = report["figures"]["road"]["vehicles"][-1]
    assert (barrier["x_m"], barrier["length_m"], barrier["speed_mps"]) == (90.0, 60.0, 0.0)
    html = (closure_runs / "ok" / "report.html").read_text()
    assert "id='fig-closure'" in html and "The runs past the closed lane" in html
    assert (closure_runs / "ok" / "run.rrd").stat().st_size > 0            # written and verified by the CLI
    again = _cli("report", str(closure_runs / "ok"), cwd=closure_runs)      # re-rendered from report.json alone
    assert again.returncode == 0, again.stderr
    assert "id='fig-closure'" in (closure_runs / "ok" / "report.html").read_text()


def test_a_barrier_too_close_to_merge_is_a_violation(closure_runs: Path) -> None:
    """The verdict is a real one: with the barrier 12 m ahead the ego cannot leave its lane in time."""
    rc, *output = (closure_runs / "late.rc").read_text().split("\n")
    assert rc == "1", output
    report = json.loads((closure_runs / "late" / "report.json").read_text())
    witness = report["verdict"]["witness"]
    assert report["verdict"]["status"] == "violated" and witness["type"] == "collision"
    assert witness["with"] == "the barrier" and witness["min_clearance_m"] < 0
    assert min(report["figures"]["closure"]["merge_distance_m"]["averse"]) < 0
    assert (closure_runs / "late" / "run.rrd").stat().st_size > 0


def test_a_lane_closure_campaign_through_the_cli(tmp_path: Path) -> None:
    """A campaign sweeping the barrier's start: aggregates, runs.csv and the report, unchanged code."""
    (tmp_path / "closure.toml").write_text(
        'name = "closure-sweep"\nscenario = "lane_closure"\nseeds = 1\n'
        '[sweep]\n"closure.start_x_m" = [60.0, 12.0]\n"settings.horizon_s" = [5.0]\n', encoding="utf-8")
    done = _cli("campaign", "closure.toml", "--out", "camp", "--workers", "1", cwd=tmp_path)
    assert done.returncode == 1, done.stderr                      # the 12 m variant collides
    report = json.loads((tmp_path / "camp" / "report.json").read_text())
    assert report["scenario_kind"] == "lane_closure"
    rates = [row["collisions"]["k"] for row in report["variants"]]
    assert rates == [0, 1]
    assert "merge_distance_m" in report["variants"][0]["quantiles"]
    header = (tmp_path / "camp" / "runs.csv").read_text().splitlines()[0]
    assert "merge_distance_m" in header.split(",")
    assert "median merge distance [m]" in (tmp_path / "camp" / "report.html").read_text()
    replay = _cli("replay", "camp", "1", "--out", "again", cwd=tmp_path)
    assert replay.returncode == 1 and "the same verdict as the campaign's record" in replay.stdout, replay.stdout
