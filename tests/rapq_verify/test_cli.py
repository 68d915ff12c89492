"""The command line and the README's promise of two set-up commands."""

from __future__ import annotations

import dataclasses
import io
import json
import re
import signal
import subprocess
import sys
from importlib import resources
from pathlib import Path

import numpy as np
import pytest

import rapq_verify
from rapq_verify.cli import Verdict, _Progress, main, run_scenario, verdict
from rapq_verify.plugins.highway import HighwayResult
from rapq_verify.overtaking import OvertakingResult
from rapq_verify.rau import RiskThresholds
from rapq_verify.report import build_report
from rapq_verify.scenario_files import SHIPPED, load, shipped

ROOT = Path(__file__).resolve().parents[2]


def test_plan_prints_the_plan_and_its_certificate(capsys) -> None:
    assert main(["plan"]) == 0
    out = capsys.readouterr().out
    assert "11 x 39 grid" in out and "ends: goal" in out
    found = re.search(r"\(([0-9.e+-]+) relative; operator rounding [0-9.e+-]+ included\)", out)
    assert found is not None
    bound = float(found.group(1))
    assert bound <= 1e-8
    entries = re.search(r"per entry: .* <= ([0-9.e+-]+) \|Q\(s, a\)\| .*; (\d+) entries", out)
    assert entries is not None
    per_entry, unresolved = entries.groups()
    assert bound <= float(per_entry) < 1.0 and int(unresolved) >= 0


def test_convex_at_paper_magnitudes_exits_2_with_the_range(capsys) -> None:
    assert main(["plan", "--solver", "convex"]) == 2
    err = capsys.readouterr().err
    assert err.startswith("rapq-verify: error: convex-exact/CLARABEL (range)") and err.count("\n") == 1


def test_convex_on_a_representable_scale_and_sampled_model(capsys) -> None:
    assert main(["plan", "--solver", "convex", "--cost-scale", "1e-3"]) == 0
    assert "convex-exact/CLARABEL [optimal]" in capsys.readouterr().out
    assert main(["plan", "--samples", "20", "--seed", "3"]) == 0
    assert "model sampled (seed 3)" in capsys.readouterr().out


def test_bad_input_exits_2(capsys) -> None:
    assert main(["plan", "--alpha", "-1"]) == 2
    assert "alpha = -1.0" in capsys.readouterr().err
    assert main(["plan", "--gamma", "1.5"]) == 2
    assert "gamma = 1.5" in capsys.readouterr().err


def test_module_entry_point_runs() -> None:
    done = subprocess.run([sys.executable, "-m", "rapq_verify", "--help"], capture_output=True, text=True, check=True)
    assert "plan" in done.stdout


def test_readme_holds_exactly_two_setup_commands_that_ci_runs() -> None:
    text = (ROOT / "README.md").read_text()
    block = text.split("<!-- setup:begin -->")[1].split("<!-- setup:end -->")[0]
    commands = [line for line in block.splitlines() if line.strip() and not line.startswith("```")]
    assert len(commands) == 2
    assert "rapq-verify run highway --out out/" in commands[0] and "pytest" in commands[1]
    assert "README.md" in (ROOT / ".ci" / "run").read_text()


# --- scenarios, run, report -------------------------------------------------------------------

HIGHWAY_TEXT = resources.files("rapq_verify.scenarios").joinpath("highway.toml").read_text()
OVERTAKING_TEXT = resources.files("rapq_verify.scenarios").joinpath("overtaking.toml").read_text()


def _edit(text: str, old: str, new: str) -> str:
    assert old in text, old
    return text.replace(old, new, 1)


# (kind, file text, the key the one error line must name)
MALFORMED = [
    ("unknown key", _edit(HIGHWAY_TEXT, "dt_s = 0.02\n", "dt_s = 0.02\ndt = 0.02\n"), "settings.dt"),
    ("wrong type", _edit(HIGHWAY_TEXT, "speed_mps = -2.6", 'speed_mps = "fast"'), "vehicles[2].speed_mps"),
    ("missing field", _edit(HIGHWAY_TEXT, "fcu_dt_s = 0.05\n", ""), "settings.fcu_dt_s"),
    ("NaN", _edit(HIGHWAY_TEXT, "lateral_noise = 0.05", "lateral_noise = nan"), "settings.lateral_noise"),
    ("infinity", _edit(HIGHWAY_TEXT, "horizon_s = 12.0", "horizon_s = inf"), "settings.horizon_s"),
    ("probability", _edit(HIGHWAY_TEXT, "p_threshold = 0.1", "p_threshold = 1.5"), "settings.p_threshold"),
    ("unparsable", _edit(HIGHWAY_TEXT, "speed_mps = 16.75", "speed_mps = fast"),
     f"line {HIGHWAY_TEXT.splitlines().index('speed_mps = 16.75') + 1} = 'speed_mps = fast': expected valid TOML"),
    ("overtaking wrong type", _edit(OVERTAKING_TEXT, 'method = "vi"', "method = 3"), "overtaking.method"),
    ("overtaking probability", _edit(OVERTAKING_TEXT, "p_turn_right = 0.5", "p_turn_right = -0.5"),
     "overtaking.p_turn_right"),
    ("overtaking off the road", _edit(OVERTAKING_TEXT, "ego_speed_mps = 5.0", "ego_speed_mps = 20.0"),
     "overtaking.horizon_s"),
]


def _one_error_line(err: str, start: str) -> None:
    assert err.count("\n") == 1 and err.endswith("\n"), err
    assert err.startswith(start), err


@pytest.mark.parametrize(("kind", "text", "key"), MALFORMED, ids=[m[0] for m in MALFORMED])
def test_malformed_scenario_exits_2_with_one_line_and_writes_nothing(tmp_path: Path, capsys, kind: str,
                                                                    text: str, key: str) -> None:
    path = tmp_path / "bad.toml"
    path.write_text(text)
    out, rrd = tmp_path / "out", tmp_path / "run.rrd"
    assert main(["run", str(path), "--runs", "1", "--out", str(out), "--rrd", str(rrd)]) == 2
    captured = capsys.readouterr()
    _one_error_line(captured.err, f"rapq-verify: error: {path}: {key} ")
    assert captured.out == ""
    assert sorted(p.name for p in tmp_path.iterdir()) == ["bad.toml"]


@pytest.mark.parametrize(("argv", "start"), [
    (["run", "nowhere.toml"], "rapq-verify: error: nowhere.toml: scenario = 'nowhere.toml': expected a shipped"),
    (["run", "highway", "--runs", "0"], "rapq-verify: error: argument --runs: 0 is not a number of runs >= 1"),
    (["run", "highway", "--runs", "two"], "rapq-verify: error: argument --runs: 'two' is not an integer"),
    (["run", "highway", "--alpha", "-1"], "rapq-verify: error: argument --alpha: -1 is not a finite risk factor"),
    (["run", "highway", "--alpha", "nan"], "rapq-verify: error: argument --alpha: nan is not a finite risk factor"),
    (["run", "highway", "--seed", "-3"], "rapq-verify: error: argument --seed: -3 is not a seed >= 0"),
    (["run", "overtaking", "--runs", "0"], "rapq-verify: error: argument --runs: 0 is not a number of runs >= 1"),
    (["run"], "rapq-verify: error: the following arguments are required: SCENARIO|FILE"),
    (["launch"], "rapq-verify: error: argument command: invalid choice: 'launch'"),
])
def test_bad_arguments_exit_2_with_one_line(tmp_path: Path, capsys, argv: list[str], start: str) -> None:
    out = tmp_path / "out"
    assert main(argv + ["--out", str(out)] if argv[0] == "run" and len(argv) > 1 else argv) == 2
    captured = capsys.readouterr()
    _one_error_line(captured.err, start)
    assert not out.exists()


def test_bad_output_paths_exit_2_before_running(tmp_path: Path, capsys) -> None:
    a_file = tmp_path / "taken"
    a_file.write_text("")
    assert main(["run", "overtaking", "--out", str(a_file)]) == 2
    _one_error_line(capsys.readouterr().err, f"rapq-verify: error: --out {a_file}: expected a directory")
    missing = tmp_path / "no" / "such" / "run.rrd"
    assert main(["run", "overtaking", "--rrd", str(missing)]) == 2
    _one_error_line(capsys.readouterr().err, f"rapq-verify: error: --rrd {missing}: expected a file path")
    assert main(["report", str(tmp_path / "empty")]) == 2
    _one_error_line(capsys.readouterr().err, f"rapq-verify: error: {tmp_path / 'empty' / 'report.json'} = 'missing'")
    assert sorted(p.name for p in tmp_path.iterdir()) == ["taken"]


def test_scenarios_lists_the_shipped_files_with_descriptions(capsys) -> None:
    assert main(["scenarios"]) == 0
    lines = capsys.readouterr().out.splitlines()
    assert [line.split()[0] for line in lines] == list(SHIPPED)
    for line, sf in zip(lines, shipped(), strict=True):
        assert line.endswith(sf.description) and sf.description.startswith(("Example 1", "Example 2"))


@pytest.mark.parametrize("command", [[], ["plan"], ["init"], ["scenarios"], ["run"], ["campaign"], ["replay"],
                                     ["report"]])
def test_every_command_has_help(capsys, command: list[str]) -> None:
    assert main(command + ["--help"]) == 0
    out = capsys.readouterr().out
    assert out.startswith(f"usage: {' '.join(['rapq-verify'] + command)}")
    if command == ["run"]:
        assert all(flag in out for flag in ("--runs", "--alpha", "--seed", "--out", "--rrd", "SCENARIO|FILE"))


def test_run_overtaking_is_verified_and_silent_on_a_non_terminal_stderr(capsys) -> None:
    assert main(["run", "overtaking"]) == 0
    captured = capsys.readouterr()
    assert captured.err == ""
    assert "planner: largest collision probability per interval" in captured.out
    assert captured.out.splitlines()[-1].startswith("verified: the planner's collision probability stays <= tau_p = 0.01")


class _Terminal(io.StringIO):
    def isatty(self) -> bool:
        return True


def test_progress_bar_draws_on_a_terminal_only() -> None:
    terminal, pipe = _Terminal(), io.StringIO()
    for stream in (terminal, pipe):
        bar = _Progress(2, stream, width=10)
        for label in ("prediction", "planner"):
            bar.start(label)
            bar.advance()
    text = terminal.getvalue()
    assert "[----------] 0/2" in text and "prediction" in text and "[#####-----] 1/2" in text
    assert text.endswith("\n") and "[##########] 2/2" in text
    assert pipe.getvalue() == ""


def test_run_scenario_reports_each_step() -> None:
    steps: list[str] = []
    done: list[int] = []
    results = run_scenario(load("overtaking"), steps.append, lambda: done.append(len(steps)))
    assert steps == ["prediction: Markov chains and conflict maps", "planner and baselines"] and done == [1, 2]
    assert isinstance(results, OvertakingResult) and verdict(load("overtaking"), results).code == 0


@pytest.fixture(scope="module")
def neutral_run():
    sf = load("highway").with_overrides(runs=1, alpha=0.0)
    return sf, run_scenario(sf)


def test_verdict_of_example_1(neutral_run) -> None:
    sf, results = neutral_run
    assert results.variants["averse"] is results.variants["neutral"]    # alpha = 0: one set of runs, judged once
    assert verdict(sf, results) == Verdict(0, "verified: no collision in 1 run, "
                                              f"{len(results.variants['averse'].runs[0].plans)} plans certified")
    run = results.variants["averse"].runs[0]
    crashed = dataclasses.replace(results.variants["averse"],
                                  runs=(dataclasses.replace(run, collided=True, first_collision_s=4.2),))
    judged = verdict(sf, HighwayResult.of(results.variants["averse"], crashed))
    assert judged.code == 1 and judged.summary.startswith("violated: collision at t = 4.20 s in the risk neutral run")
    report = build_report(sf, HighwayResult.of(results.variants["averse"], crashed))      # the report agrees
    assert report["verdict"]["status"] == "violated" and report["verdict"]["witness"]["time_s"] == 4.2
    departed = dataclasses.replace(results.variants["averse"],
                                   runs=(dataclasses.replace(run, first_off_road_s=3.1),))
    judged = verdict(sf, HighwayResult.of(departed, departed))
    assert judged.code == 1 and judged.summary.startswith("violated: the ego leaves the road at t = 3.10 s")
    report = build_report(sf, HighwayResult.of(departed, departed))
    assert report["verdict"]["witness"]["type"] == "road departure"
    plan = run.plans[0]
    broken = dataclasses.replace(plan.result, certificate=dataclasses.replace(plan.result.certificate, bound=np.inf))
    uncertified = dataclasses.replace(run, plans=(dataclasses.replace(plan, result=broken),) + run.plans[1:])
    runs = dataclasses.replace(results.variants["averse"], runs=(uncertified,))
    assert verdict(sf, HighwayResult.of(runs, runs)).code == 2
    failed = build_report(sf, HighwayResult.of(runs, runs))["verdict"]      # the report agrees
    assert failed["status"] == "failed" and failed["witness"]["type"] == "uncertified plan"


def test_verdict_of_example_2_names_the_interval() -> None:
    sf = load("overtaking")
    result = run_scenario(sf)
    strict = dataclasses.replace(result.config, thresholds=RiskThresholds(tau_p=1e-3, p_negligible=1e-4))
    stricter = dataclasses.replace(result, config=strict)
    judged = verdict(sf, stricter)
    k = int(np.argmax(result.p_collision_sum("planner") > 1e-3))
    assert judged.code == 1
    witness = build_report(sf, stricter)["verdict"]["witness"]          # the report agrees
    assert witness["interval"] == k
    assert judged.summary.endswith(f"> tau_p = 0.001 in [{result.interval_start_s[k]:g}, "
                                   f"{result.interval_end_s[k]:g}] s")


@pytest.mark.parametrize("argv", [["highway", "--runs", "2", "--seed", "3"], ["overtaking"]],
                         ids=["highway", "overtaking"])
def test_run_writes_the_report_whose_verdict_is_the_exit_code(tmp_path: Path, capsys, argv: list[str]) -> None:
    out = tmp_path / "out"
    assert main(["run", *argv, "--out", str(out)]) == 0
    captured = capsys.readouterr()
    assert captured.err == ""                                  # no progress bar: stderr is not a terminal
    report = json.loads((out / "report.json").read_text())
    assert report["verdict"]["status"] == "verified" and report["kind"] == argv[0]   # agrees with the exit code
    assert report["config"]["scenario_file"]["name"] == argv[0]
    assert f"report: {out / 'report.html'} and {out / 'report.json'}" in captured.out
    if argv[0] == "highway":
        assert "seed 3, runs 2, alpha 0.2" in captured.out
        assert "risk averse (alpha 0.2): 0/2 runs collide" in captured.out
        assert "risk neutral (alpha 0): 0/2 runs collide" in captured.out
        assert captured.out.splitlines()[-1].startswith("verified: no collision in 4 runs")
        assert report["seeds"] == {"averse": [3, 4], "neutral": [3, 4]}
        (out / "report.html").unlink()                      # re-rendered from report.json alone
        assert main(["report", str(out)]) == 0
        assert (out / "report.html").read_text().lstrip().lower().startswith("<!doctype html")
        assert capsys.readouterr().out == f"report: {out / 'report.html'}\n"


@pytest.mark.parametrize("start", SHIPPED)
@pytest.mark.parametrize("stem", ["my_case", 'a "quoted" name', "ünïcode"])
def test_init_writes_the_shipped_scenario_under_a_new_name(tmp_path: Path, capsys, start: str, stem: str) -> None:
    path = tmp_path / f"{stem}.toml"
    assert main(["init", str(path), "--from", start]) == 0
    assert f"rapq-verify run {path}" in capsys.readouterr().out
    text = path.read_text(encoding="utf-8")
    shipped_text = (Path(rapq_verify.__file__).parent / "scenarios" / f"{start}.toml").read_text(encoding="utf-8")
    assert text.startswith("# A scenario written by 'rapq-verify init'")
    assert text.endswith(shipped_text.split(f'name = "{start}"\n', 1)[1])          # its comments, as shipped
    written, shipped_file = load(str(path)), load(start)
    assert written.name == stem and written.source == str(path)
    assert {**written.to_mapping(), "name": start} == shipped_file.to_mapping()


def test_init_never_overwrites_and_names_what_is_wrong(tmp_path: Path, capsys) -> None:
    existing = tmp_path / "taken.toml"
    existing.write_text("keep me")
    for argv, message in ((["init", str(existing)], "already exists"),
                          (["init", str(tmp_path / "none" / "x.toml")], "does not exist"),
                          (["init", str(tmp_path / "x.txt")], "expected a file name ending in .toml"),
                          (["init", str(tmp_path / "y.toml"), "--from", "nope"], "invalid choice: 'nope'")):
        assert main(argv) == 2
        err = capsys.readouterr().err
        assert message in err and len(err.strip().splitlines()) == 1
    assert existing.read_text() == "keep me" and sorted(p.name for p in tmp_path.iterdir()) == ["taken.toml"]


def test_set_overrides_a_dotted_key_of_the_scenario(tmp_path: Path, capsys) -> None:
    out = tmp_path / "out"
    assert main(["run", "highway", "--runs", "1", "--set", "settings.horizon_s=1.0", "--set", "vehicles[1].x_m=60",
                 "--set", "settings.controller=constant", "--out", str(out)]) == 0
    resolved = json.loads((out / "report.json").read_text())["config"]["scenario_file"]["config"]
    assert resolved["settings"]["horizon_s"] == 1.0 and resolved["settings"]["controller"] == "constant"
    assert resolved["scenario"]["vehicles"][1]["x_m"] == 60.0
    assert "risk averse (alpha 0.2): 0/1 runs collide" in capsys.readouterr().out


@pytest.mark.parametrize("setting, message", [
    ("settings.horizn_s=1", "settings.horizn_s = 'settings.horizn_s': expected a key of the scenario file; "
                            "settings has"),
    ("alpha=-1", "(--set): alpha = -1.0: expected a risk factor >= 0"),
    ("alpha", "argument --set: 'alpha' is not KEY=VALUE"),
])
def test_a_bad_set_is_one_line_before_any_work(tmp_path: Path, capsys, setting: str, message: str) -> None:
    out = tmp_path / "out"
    assert main(["run", "highway", "--set", setting, "--out", str(out)]) == 2
    err = capsys.readouterr().err
    assert message in err and len(err.strip().splitlines()) == 1 and not out.exists()


def test_run_writes_the_recording(tmp_path: Path, capsys) -> None:
    rrd = tmp_path / "run.rrd"
    assert main(["run", "overtaking", "--rrd", str(rrd)]) == 0
    assert f"recording: {rrd}" in capsys.readouterr().out
    done = subprocess.run([str(Path(sys.executable).parent / "rerun"), "rrd", "verify", str(rrd)],
                          capture_output=True, text=True, timeout=60, check=False)
    assert done.returncode == 0 and "verified without error" in done.stderr, done.stderr
    assert sorted(p.name for p in tmp_path.iterdir()) == ["run.rrd"]


_GATED = """
import sys, time
import rapq_verify.cli as cli

real = cli.run_scenario


def gated(scenario, on_step, on_done):
    steps = []

    def step(label):
        on_step(label)
        steps.append(label)
        if len(steps) == 2:                    # the first run is done: inside the runs, deterministically
            print("READY", flush=True)
            deadline = time.monotonic() + 120
            while time.monotonic() < deadline:  # the signal arrives here, in Python code
                time.sleep(0.01)
            print("NO SIGNAL", flush=True)

    return real(scenario, step, on_done)


cli.run_scenario = gated
sys.exit(cli.main(sys.argv[1:]))
"""


@pytest.mark.parametrize("sig, code, name", [(signal.SIGINT, 130, "SIGINT"), (signal.SIGTERM, 143, "SIGTERM")])
def test_an_interrupted_real_run_leaves_no_partial_report(tmp_path: Path, sig, code, name) -> None:
    # The run is held at a known point inside its runs (after the first run, before the second) until the
    # signal comes, so the test cannot race the run's end, its start-up or a busy machine.
    out = tmp_path / "out"
    proc = subprocess.Popen([sys.executable, "-c", _GATED, "run", "highway", "--runs", "3", "--set",
                             "settings.horizon_s=0.4", "--set", "settings.controller=constant", "--out", str(out),
                             "--rrd", str(tmp_path / "run.rrd")],
                            stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True, cwd=ROOT)
    assert proc.stdout is not None                                    # stdout=PIPE
    try:
        assert proc.stdout.readline().strip() == "READY"
        proc.send_signal(sig)
        stdout, stderr = proc.communicate(timeout=120)
    finally:
        if proc.poll() is None:
            proc.kill()
            proc.communicate()
    assert "NO SIGNAL" not in stdout
    assert proc.returncode == code, stderr
    assert stderr.strip().splitlines()[-1] == f"rapq-verify: interrupted ({name}): no partial report or recording " \
                                               "was left"
    assert not out.exists() or not any(out.iterdir())
    assert sorted(p.name for p in tmp_path.iterdir()) == []


# ------------------------------------------------------------------------------- the exit-code contract

def _failing(exc: BaseException):
    def command(_args) -> int:
        raise exc
    return command


@pytest.mark.parametrize("exc", [ValueError("a value the solver did not expect"), MemoryError(),
                                 RecursionError("maximum recursion depth exceeded"), KeyError("x")])
def test_an_internal_error_exits_3_with_one_line_and_a_saved_traceback(monkeypatch, capsys, exc) -> None:
    import rapq_verify.cli as cli_module
    monkeypatch.setitem(cli_module._COMMANDS, "scenarios", _failing(exc))
    assert main(["scenarios"]) == 3                                   # never 0 or 1: an error is not a verdict
    err = capsys.readouterr().err.strip()
    assert len(err.splitlines()) == 1 and err.startswith("rapq-verify: internal error: " + type(exc).__name__)
    found = re.search(r"saved to (\S+?);", err)
    assert found is not None
    saved = Path(found.group(1))
    try:
        text = saved.read_text(encoding="utf-8")
        assert "Traceback" in text and type(exc).__name__ in text
    finally:
        saved.unlink()
    with pytest.raises(type(exc)):                                    # --debug shows it, before or after the command
        main(["--debug", "scenarios"])
    with pytest.raises(type(exc)):
        main(["scenarios", "--debug"])


@pytest.mark.parametrize("errno_name, reason", [("ENOSPC", "No space left on device"),
                                                ("EROFS", "Read-only file system")])
def test_an_environment_fault_exits_2_naming_the_path(monkeypatch, capsys, errno_name, reason) -> None:
    import errno

    import rapq_verify.cli as cli_module
    monkeypatch.setitem(cli_module._COMMANDS, "scenarios",
                        _failing(OSError(getattr(errno, errno_name), reason, "/out/report.json")))
    assert main(["scenarios"]) == 2
    assert capsys.readouterr().err.strip() == f"rapq-verify: error: /out/report.json: {reason}"


def test_unusable_outputs_exit_2_before_any_work(tmp_path: Path, capsys, monkeypatch) -> None:
    import rapq_verify.cli as cli_module
    monkeypatch.setattr(cli_module, "run_scenario", _failing(AssertionError("the run must not start")))
    blocker = tmp_path / "afile"
    blocker.write_text("not a directory")
    dangling = tmp_path / "gone"
    dangling.symlink_to(tmp_path / "nowhere")
    for argv, says in ((["--out", str(blocker / "sub")], "afile is a file"),
                       (["--out", str(blocker)], "it is a file"),
                       (["--out", str(dangling)], "dangling symbolic link"),
                       (["--rrd", str(blocker / "run.rrd")], "existing directory")):
        assert main(["run", "highway", "--runs", "1", *argv]) == 2
        err = capsys.readouterr().err.strip()
        assert len(err.splitlines()) == 1 and err.startswith("rapq-verify: error: ") and says in err, err
    assert not (blocker.parent / "sub").exists()


def test_a_deeply_nested_scenario_file_is_bad_input(tmp_path: Path, capsys) -> None:
    path = tmp_path / "deep.toml"
    path.write_text("x = " + "[" * 100_000 + "]" * 100_000 + "\n")
    assert main(["run", str(path)]) == 2
    err = capsys.readouterr().err.strip()
    assert len(err.splitlines()) == 1 and "nested too deeply" in err and "deep.toml" in err


def test_a_campaign_below_a_file_exits_2_before_any_work(tmp_path: Path, capsys) -> None:
    blocker = tmp_path / "afile"
    blocker.write_text("not a directory")
    assert main(["campaign", "highway-sweep", "--out", str(blocker / "sub")]) == 2
    err = capsys.readouterr().err.strip()
    assert len(err.splitlines()) == 1 and "afile is a file" in err


_HEAVY = ("numpy", "scipy", "cvxpy", "control", "matplotlib", "rerun", "fcl", "hybrid", "reach")


@pytest.mark.parametrize("argv", [["--help"], ["run", "--help"], ["scenarios"], ["--version"], ["run"]])
def test_the_cli_starts_without_loading_the_numerical_packages(argv: list[str]) -> None:
    """--help, usage errors and 'scenarios' load none of numpy, scipy, cvxpy, python-control, matplotlib,
    rerun, python-fcl or the layers (so they answer in a small fraction of a second)."""
    code = ("import sys, contextlib, io; from rapq_verify.cli import main\n"
            "with contextlib.redirect_stdout(io.StringIO()), contextlib.redirect_stderr(io.StringIO()):\n"
            f"    main({argv!r})\n"
            f"print(sorted(m for m in {_HEAVY!r} if m in sys.modules))")
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True).stdout.strip()
    assert out == "[]"


def test_a_missing_scenario_or_campaign_says_it_was_not_found(tmp_path: Path, capsys) -> None:
    for argv in (["run", str(tmp_path / "my_scenario.toml")],
                 ["campaign", str(tmp_path / "nosuch.toml"), "--out", str(tmp_path / "out")]):
        assert main(argv) == 2
        err = capsys.readouterr().err.strip()
        assert len(err.splitlines()) == 1 and "was found" in err and str(tmp_path) in err
    assert main(["run", str(tmp_path)]) == 2
    assert "is a directory" in capsys.readouterr().err
