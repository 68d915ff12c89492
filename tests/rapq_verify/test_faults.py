"""The fault contract: a corpus of bad inputs and faults, each answered by its exit code and one line.

Every case runs :func:`rapq_verify.cli.main` in this process (tiny scenarios, ``--set``
overrides) and checks the contract of the README's "Exit codes and errors":

* the exit code (0 verified, 1 violated, 2 bad input or environment, 3 internal error);
* exactly one line on stderr, ``rapq-verify: error: ...`` naming the file, key or path (or
  ``rapq-verify: internal error: ...`` with the saved traceback's path), never a traceback;
* nothing partial or lost on disk: no temporary file left, no output made by a refused
  command, previous outputs intact.

The kinds follow issue 15: scenario files, campaign files, corrupted records, crafted
report.json, scheduler addresses, file-system states and injected solver faults, then
the disk-full cases on a size-limited tmpfs (as root).
"""

from __future__ import annotations

import errno
import hashlib
import http.server
import json
import os
import re
import shutil
import socket
import subprocess
import threading
from dataclasses import dataclass
from pathlib import Path
from typing import Any, Callable

import pytest

from rapq_verify import cli
from rapq_verify.campaign import load_campaign
from rapq_verify.campaign.store import RunStore
from rapq_verify.errors import SolverError
from rapq_verify.limits import DEFAULT_LIMITS, Limits, LimitError, check as check_limits
from rapq_verify.scenario_files import RANGES, SHIPPED, load, range_of
from rapq_verify.schemas import record_problem

TINY = ["--set", "settings.horizon_s=0.4", "--set", "settings.controller=constant", "--runs", "1"]
CAMPAIGN = """name = "tiny"
scenario = "highway"
seeds = 2
[sweep]
"settings.horizon_s" = [0.4]
"settings.controller" = ["constant"]
"""
SHIPPED_HIGHWAY = load("highway")


@dataclass(frozen=True)
class Case:
    """One bad input or fault: ``argv(tmp)`` (after its set-up), the expected code and the line's content."""

    id: str
    argv: Callable[[Path], list[str]]
    code: int
    says: str
    after: Callable[[Path], None] | None = None


def _symlink(target: Path, link: Path) -> Path:
    """``link``, made a symbolic link to ``target`` (which need not exist)."""
    os.symlink(target, link)
    return link


def _tmp_files(root: Path) -> list[Path]:
    return [p for p in root.rglob("*") if p.name.endswith(".tmp")]


def _digest_tree(root: Path) -> dict[str, str]:
    return {str(p.relative_to(root)): hashlib.sha256(p.read_bytes()).hexdigest()
            for p in sorted(root.rglob("*")) if p.is_file() and not p.is_symlink()}


def _answer(capsys, argv: list[str], code: int, says: str) -> str:
    """Run ``argv``; check the code and the one line on stderr; return that line."""
    got = cli.main(argv)
    err = capsys.readouterr().err.strip()
    assert got == code, (argv, got, err)
    if code in (2, 3):
        lines = err.splitlines()
        assert len(lines) == 1, err
        start = "rapq-verify: internal error: " if code == 3 else "rapq-verify: error: "
        assert lines[0].startswith(start), lines[0]
        assert "Traceback" not in err
        assert re.search(says, lines[0]), (says, lines[0])
        return lines[0]
    return err


def _write(tmp: Path, name: str, text: str | bytes) -> Path:
    path = tmp / name
    path.parent.mkdir(parents=True, exist_ok=True)
    if isinstance(text, bytes):
        path.write_bytes(text)
    else:
        path.write_text(text, encoding="utf-8")
    return path


def _shipped_text(name: str = "highway") -> str:
    from importlib import resources

    return resources.files("rapq_verify.scenarios").joinpath(f"{name}.toml").read_text(encoding="utf-8")


def _file_case(id: str, text: str | bytes, says: str) -> Case:
    return Case(id, lambda tmp: ["run", str(_write(tmp, "case.toml", text)), "--out", str(tmp / "out")], 2, says)


def _set_case(id: str, settings: list[str], says: str, scenario: str = "highway", extra: tuple[str, ...] = ()) -> Case:
    def argv(tmp: Path) -> list[str]:
        out = ["run", scenario, "--out", str(tmp / "out"), "--rrd", str(tmp / "run.rrd"), *extra]
        for s in settings:
            out += ["--set", s]
        return out
    return Case(id, argv, 2, says)


def _vehicles(n: int) -> str:
    one = "\n[[vehicles]]\nx_m = 100.0\ny_m = 6.0\nspeed_mps = 1.0\nlength_m = 4.0\nwidth_m = 2.0\n"
    text = _shipped_text()
    head, _, _ = text.partition("[[vehicles]]")
    tail = text[text.index("[mdp]"):]
    return head + one * n + "\n" + tail


# ---------------------------------------------------------------------------------------- scenario files

SCENARIO_CASES = [
    _file_case("toml-syntax", "kind = \n", r"case\.toml: line 1"),
    _file_case("empty-file", "", r"case\.toml: kind"),
    _file_case("not-utf8", b"kind = \"highway\"\n\xff\xfe\n", r"case\.toml: file .*UTF-8"),
    _file_case("deep-array", "a = " + "[" * 5000 + "]" * 5000 + "\n", r"case\.toml: .*nested too deeply"),
    _file_case("deep-inline-table", "a = " + "{b = " * 3000 + "1" + "}" * 3000 + "\n", r"case\.toml: .*nested"),
    _file_case("unknown-top-key", "zeta = 1\n" + _shipped_text(), r"case\.toml: zeta"),
    _file_case("missing-kind", _shipped_text().replace('kind = "highway"', ""), r"case\.toml: kind"),
    _file_case("bad-kind", _shipped_text().replace('kind = "highway"', 'kind = "city"'), r"case\.toml: kind = 'city'"),
    _file_case("vehicles-5000", _vehicles(5000), r"case\.toml: vehicles = 5e\+03 vehicles.*raise the limit with --max-"),
    _file_case("overtaking-runs-0", _shipped_text("overtaking").replace("runs = 10 ", "runs = 0 "), r"runs = 0"),
    Case("scenario-is-a-directory", lambda tmp: ["run", str(tmp)], 2, r"is a directory"),
    Case("scenario-missing", lambda tmp: ["run", str(tmp / "nope.toml")], 2, r"no file .*nope\.toml was found"),
    Case("scenario-dangling-link",
         lambda tmp: ["run", str(_symlink(tmp / "gone.toml", tmp / "link.toml"))], 2,
         r"dangling symbolic link"),
    _set_case("seed-negative", ["seed=-1"], r"seed = -1"),
    _set_case("seed-text", ["seed=\"x\""], r"seed = 'x': expected an integer"),
    _set_case("runs-zero", ["runs=0"], r"runs = 0"),
    _set_case("runs-1e9", ["runs=1000000000"], r"runs = 1000000000: expected a value in \[1, 100000\]"),
    _set_case("alpha-nan", ["alpha=nan"], r"alpha = nan: expected a finite number"),
    _set_case("alpha-inf", ["alpha=inf"], r"alpha = inf"),
    _set_case("alpha-negative", ["alpha=-1.0"], r"alpha = -1.0"),
    _set_case("grid-1e5-by-1e5", ["grid.rows=100000", "grid.cols=100000"], r"grid\.rows = 100000: expected a value in"),
    _set_case("grid-memory", ["grid.rows=1000", "grid.cols=10000"],
              r"grid\.rows x grid\.cols = .*1e\+07 cells.*: expected a scenario needing at most 4 GiB "
              r"\(estimated [\d.]+ [GTP]iB .*--max-memory-gib"),
    _set_case("cell-length-1e300", ["grid.cell_length_m=1e300"], r"grid\.cell_length_m = 1e\+300: expected a value in "
              r"\[0\.1, 100\] m"),
    _set_case("tube-disturbance-1e300", ["settings.tube_disturbance=[1e300, 0.0, 0.0, 0.0]"],
              r"settings\.tube_disturbance\[0\] = 1e\+300"),
    _set_case("n-samples-1e6", ["settings.n_samples=1000000"], r"settings\.n_samples = 1e\+06 preview samples.*"
              r"estimated 19\.3 GiB"),
    _set_case("n-samples-1e9", ["settings.n_samples=1000000000"], r"settings\.n_samples = 1000000000"),
    _set_case("dt-1e-9", ["settings.dt_s=1e-9"], r"settings\.dt_s = 1e-09: expected a value in \[0\.0001, 1\] s"),
    _set_case("fcu-dt-1e-9", ["settings.fcu_dt_s=1e-9"], r"settings\.fcu_dt_s = 1e-09"),
    _set_case("fcu-steps-memory", ["settings.fcu_dt_s=0.001", "settings.fcu_horizon_s=600.0"],
              r"settings\.fcu_dt_s = .*3\.6e\+07 check steps.*--max-memory-gib"),
    _set_case("horizon-1e9", ["settings.horizon_s=1e9"], r"settings\.horizon_s = 1000000000\.0: expected a value in "
              r"\[0\.01, 3600\] s"),
    _set_case("horizon-time", ["settings.horizon_s=3600.0"], r"estimated [\d.]+ .*--max-(time-s|memory-gib)"),
    _set_case("vehicle-speed-text", ["vehicles[0].speed_mps=\"fast\""], r"vehicles\[0\]\.speed_mps = 'fast'"),
    _set_case("vehicle-width-negative", ["vehicles[1].width_m=-4.0"], r"vehicles\[1\]\.width_m = -4\.0"),
    _set_case("vehicle-index-missing", ["vehicles[9].x_m=1.0"], r"vehicles\[9\]\.x_m"),
    _set_case("vehicle-x-1e300", ["vehicles[0].x_m=1e300"], r"vehicles\[0\]\.x_m = 1e\+300"),
    _set_case("controller-unknown", ["settings.controller=magic"], r"settings\.controller = 'magic'"),
    _set_case("method-number", ["settings.method=3"], r"settings\.method = 3"),
    _set_case("gamma-2", ["mdp.gamma=2.0"], r"mdp\.gamma = 2\.0: expected a discount factor"),
    _set_case("tau-p-1.5", ["thresholds.tau_p=1.5"], r"thresholds\.tau_p = 1\.5: expected a probability"),
    _set_case("reward-1e300", ["rewards.hr.mean=1e300"], r"rewards\.hr(\.mean)? = "),
    _set_case("reward-std-1e300", ["rewards.sa.std=1e300"], r"rewards\.sa\.std = 1e\+300"),
    _set_case("ego-speed-zero", ["ego.speed_mps=0.0"], r"ego\.speed_mps = 0\.0"),
    _set_case("rows-bool", ["grid.rows=true"], r"grid\.rows = True: expected an integer"),
    _set_case("n-samples-zero", ["settings.n_samples=0"], r"settings\.n_samples = 0"),
    _set_case("key-malformed", ["settings..x=1"], r"settings\.\.x"),
    _set_case("key-unknown", ["settings.zeta=1"], r"settings\.zeta.*did you mean|settings\.zeta"),
    _set_case("overtaking-grid-ds", ["overtaking.grid_ds_m=0.001"], r"overtaking\.grid_ds_m = 0\.001",
              scenario="overtaking"),
    _set_case("overtaking-inputs", ["overtaking.n_inputs=100000"], r"overtaking\.n_inputs = 100000",
              scenario="overtaking"),
    _set_case("overtaking-control-dt", ["overtaking.control_dt_s=1e-9"], r"overtaking\.control_dt_s = 1e-09",
              scenario="overtaking"),
    _set_case("overtaking-width-1e300", ["overtaking.car_width_m=1e300"], r"overtaking\.car_width_m = 1e\+300",
              scenario="overtaking"),
    Case("runs-option-time", lambda tmp: ["run", "highway", "--runs", "100000", "--out", str(tmp / "out")], 2,
         r"\(--runs 100000\): runs = .* 1e\+05 runs: .*--max-(time-s|memory-gib)"),
    Case("max-memory-zero", lambda tmp: ["run", "highway", "--max-memory-gib", "0"], 2, r"--max-memory-gib"),
    Case("max-time-text", lambda tmp: ["run", "highway", "--max-time-s", "soon"], 2, r"--max-time-s"),
    Case("alpha-option-nan", lambda tmp: ["run", "highway", "--alpha", "nan"], 2, r"--alpha"),
]


# ---------------------------------------------------------------------------------------- campaign files

def _campaign_case(id: str, text: str | bytes, says: str) -> Case:
    return Case(id, lambda tmp: ["campaign", str(_write(tmp, "c.toml", text)), "--out", str(tmp / "camp"),
                                 "--workers", "1"], 2, says)


CAMPAIGN_CASES = [
    _campaign_case("seeds-1e9", CAMPAIGN.replace("seeds = 2", "seeds = 1000000000"),
                   r"c\.toml: seeds = 1e\+09 runs .*estimated .*--max-time-s"),
    _campaign_case("seeds-zero", CAMPAIGN.replace("seeds = 2", "seeds = 0"), r"c\.toml: seeds = 0"),
    _campaign_case("seeds-text", CAMPAIGN.replace("seeds = 2", 'seeds = "many"'), r"c\.toml: seeds = 'many'"),
    _campaign_case("unknown-key", "zeta = 1\n" + CAMPAIGN, r"c\.toml: zeta = 1"),
    _campaign_case("no-scenario", CAMPAIGN.replace('scenario = "highway"\n', ""), r"c\.toml: scenario"),
    _campaign_case("scenario-missing", CAMPAIGN.replace('"highway"', '"nope.toml"'), r"c\.toml: scenario = 'nope\.toml'"),
    _campaign_case("sweep-seed", CAMPAIGN + "seed = [1, 2]\n", r"sweep\.seed"),
    _campaign_case("sweep-empty", CAMPAIGN + "alpha = []\n", r"sweep\.alpha = \[\]"),
    _campaign_case("sweep-repeated", CAMPAIGN + "alpha = [0.1, 0.1]\n", r"sweep\.alpha = 0\.1: expected distinct"),
    _campaign_case("sweep-30000-variants",
                   CAMPAIGN + "alpha = [" + ", ".join(f"0.{i:03d}1" for i in range(30)) + "]\n"
                   + '"ego.x_m" = [' + ", ".join(f"{i}.0" for i in range(30)) + "]\n"
                   + '"ego.y_m" = [' + ", ".join(f"0.{i:02d}" for i in range(34)) + "]\n",
                   r"c\.toml: sweep = 30600 variants: expected at most 10000 variants"),
    _campaign_case("variant-cell-1e300", CAMPAIGN + '"grid.cell_length_m" = [3.5, 1e300]\n',
                   r"variant .*grid\.cell_length_m = 1e\+300"),
    _campaign_case("variant-tube-1e300", CAMPAIGN + '"settings.tube_disturbance" = [[0.0, 0.0, 0.0, 1e300]]\n',
                   r"settings\.tube_disturbance\[3\] = 1e\+300"),
    _campaign_case("toml-syntax", "name = \n", r"c\.toml: toml"),
    _campaign_case("deep-nesting", "a = " + "[" * 5000 + "]" * 5000 + "\n", r"c\.toml: toml = 'nested too deeply"),
    _campaign_case("confidence-2", CAMPAIGN.replace("seeds = 2", "seeds = 2\nconfidence = 2.0"),
                   r"confidence = 2\.0"),
    _campaign_case("first-seed-negative", CAMPAIGN.replace("seeds = 2", "seeds = 2\nfirst_seed = -1"),
                   r"first_seed = -1"),
    _campaign_case("not-utf8", b"name = \"x\"\n\xff\n", r"c\.toml: file .*UTF-8"),
    _campaign_case("overtaking-seeds", 'name = "o"\nscenario = "overtaking"\nseeds = 2\n', r"seeds = 2: expected 1"),
    Case("workers-zero", lambda tmp: ["campaign", "highway-sweep", "--out", str(tmp / "c"), "--workers", "0"], 2,
         r"--workers"),
    Case("campaign-missing", lambda tmp: ["campaign", str(tmp / "nope.toml"), "--out", str(tmp / "c")], 2,
         r"nope\.toml"),
]


# ---------------------------------------------------------------------------------------- scheduler addresses

ADDRESSES = ["", "localhost", "tcp://", "tcp://host", "tcp://host:", "tcp://host:0", "tcp://host:65536",
             "tcp://host:abc", "http://host:8786", "udp://host:8786", "tcp://[::1:8786", "tcp://[zz]:8786",
             "tcp://ho st:8786", "tcp://host:8786/path", "tcp://-bad-:8786", "tcp://host:\uff18\uff17\uff18\uff16",
             "tcp://" + "a" * 300 + ":1", "inproc://x", "tcp://host:8786\n"]


def _scheduler_argv(address: str) -> Callable[[Path], list[str]]:
    """The argv of a campaign on the scheduler at ``address``."""
    return lambda tmp: ["campaign", "highway-sweep", "--out", str(tmp / "camp"), "--scheduler", address]


SCHEDULER_CASES = [
    Case(f"address-{i}", _scheduler_argv(address), 2, r"--scheduler = .*tcp://HOST:PORT")
    for i, address in enumerate(ADDRESSES)
]


# ---------------------------------------------------------------------------------------- file-system states

def _afile(tmp: Path) -> Path:
    return _write(tmp, "afile", "x")


FILESYSTEM_CASES = [
    Case("out-below-a-file", lambda tmp: ["run", "highway", *TINY, "--out", str(_afile(tmp) / "sub")], 2,
         r"--out .*afile/sub: cannot be made, .*afile is a file"),
    Case("out-is-a-file", lambda tmp: ["run", "highway", *TINY, "--out", str(_afile(tmp))], 2,
         r"--out .*afile: expected a directory \(it is a file\)"),
    Case("out-dangling-link", lambda tmp: ["run", "highway", *TINY, "--out", str(_symlink(tmp / "gone", tmp / "link"))],
         2,
         r"--out .*link: expected a directory \(it is a dangling symbolic link\)"),
    Case("out-below-dangling-link",
         lambda tmp: ["run", "highway", *TINY, "--out", str(_symlink(tmp / "gone", tmp / "link") / "a")], 2,
         r"dangling symbolic link"),
    Case("rrd-is-a-directory", lambda tmp: ["run", "highway", *TINY, "--rrd", str(tmp)], 2,
         r"--rrd .*: expected a file path in an existing directory"),
    Case("rrd-missing-directory", lambda tmp: ["run", "highway", *TINY, "--rrd", str(tmp / "no" / "r.rrd")], 2,
         r"--rrd .*: expected a file path in an existing directory"),
    Case("rrd-dangling-link",
         lambda tmp: ["run", "highway", *TINY, "--rrd", str(_symlink(tmp / "gone.rrd", tmp / "r.rrd"))], 2,
         r"--rrd .*r\.rrd: expected a file path \(it is a dangling symbolic link\)"),
    Case("rrd-below-a-file", lambda tmp: ["run", "highway", *TINY, "--rrd", str(_afile(tmp) / "r.rrd")], 2,
         r"--rrd .*afile/r\.rrd"),
    Case("out-is-a-campaign", lambda tmp: (_write(tmp, "c/campaign.json", "{}"),
                                           ["run", "highway", *TINY, "--out", str(tmp / "c")])[1], 2,
         r"a campaign's directory"),
    Case("campaign-out-not-empty", lambda tmp: (_write(tmp, "c/other.txt", "x"),
                                                ["campaign", str(_write(tmp, "c.toml", CAMPAIGN)), "--out",
                                                 str(tmp / "c"), "--workers", "1"])[1], 2,
         r"--out = .*: expected a new or empty directory"),
    Case("campaign-out-below-a-file", lambda tmp: ["campaign", str(_write(tmp, "c.toml", CAMPAIGN)), "--out",
                                                   str(_afile(tmp) / "sub"), "--workers", "1"], 2,
         r"--out .*afile/sub: cannot be made"),
    Case("campaign-json-corrupt", lambda tmp: (_write(tmp, "c/campaign.json", "{not json"),
                                               ["campaign", str(_write(tmp, "c.toml", CAMPAIGN)), "--out",
                                                str(tmp / "c"), "--workers", "1"])[1], 2,
         r"campaign\.json: \(document\)"),
    Case("campaign-json-deep", lambda tmp: (_write(tmp, "c/campaign.json", "[" * 100000 + "]" * 100000),
                                            ["campaign", str(_write(tmp, "c.toml", CAMPAIGN)), "--out",
                                             str(tmp / "c"), "--workers", "1"])[1], 2,
         r"campaign\.json: \(document\) = nested too deeply"),
    Case("campaign-json-shape", lambda tmp: (_write(tmp, "c/campaign.json", '{"manifest_version": "1"}'),
                                             ["campaign", str(_write(tmp, "c.toml", CAMPAIGN)), "--out",
                                              str(tmp / "c"), "--workers", "1"])[1], 2,
         r"campaign\.json: manifest_version = '1'"),
    Case("report-dir-missing", lambda tmp: ["report", str(tmp / "none")], 2, r"report\.json = 'missing'"),
    Case("replay-not-a-campaign", lambda tmp: ["replay", str(tmp), "0", "--out", str(tmp / "o")], 2,
         r"campaign\.json is missing"),
]


# ---------------------------------------------------------------------------------------- injected solver faults

SOLVER_FAULTS = [
    ("value-error", ValueError("a value the solver did not expect"), 3, r"internal error: ValueError"),
    ("memory-error", MemoryError("cannot allocate"), 3, r"internal error: MemoryError"),
    ("recursion-error", RecursionError("maximum recursion depth exceeded"), 3, r"internal error: RecursionError"),
    ("zero-division", ZeroDivisionError("division by zero"), 3, r"internal error: ZeroDivisionError"),
    ("floating-point", FloatingPointError("overflow"), 3, r"internal error: FloatingPointError"),
    ("key-error", KeyError("q"), 3, r"internal error: KeyError"),
    ("assertion", AssertionError("invariant"), 3, r"internal error: AssertionError"),
    ("type-error", TypeError("unsupported operand"), 3, r"internal error: TypeError"),
    ("solver-error", SolverError("diverged", solver="value-iteration", status="diverged"), 2,
     r"value-iteration \(diverged\): diverged"),
    ("enospc", OSError(errno.ENOSPC, "No space left on device", "/scratch/q.npy"), 2,
     r"/scratch/q\.npy: No space left on device"),
    ("erofs", OSError(errno.EROFS, "Read-only file system", "/ro/q.npy"), 2, r"/ro/q\.npy: Read-only file system"),
]


# ---------------------------------------------------------------------------------------- the corpus

CORPUS = [*SCENARIO_CASES, *CAMPAIGN_CASES, *SCHEDULER_CASES, *FILESYSTEM_CASES]


@pytest.mark.parametrize("case", CORPUS, ids=[f"{i:03d}-{c.id}" for i, c in enumerate(CORPUS)])
def test_a_bad_input_gets_its_code_one_line_and_writes_nothing(case: Case, tmp_path: Path, capsys) -> None:
    argv = case.argv(tmp_path)
    before = _digest_tree(tmp_path)
    _answer(capsys, argv, case.code, case.says)
    assert _digest_tree(tmp_path) == before            # nothing written, nothing lost
    assert not _tmp_files(tmp_path)
    for made in ("out", "run.rrd"):
        assert not (tmp_path / made).exists()


@pytest.mark.parametrize("name, exc, code, says", SOLVER_FAULTS, ids=[f[0] for f in SOLVER_FAULTS])
def test_an_injected_solver_fault_gets_its_code(name: str, exc: BaseException, code: int, says: str,
                                                tmp_path: Path, capsys, monkeypatch) -> None:
    from rapq_verify import pipeline

    def failing(*_args: Any, **_kwargs: Any) -> Any:
        raise exc

    monkeypatch.setattr(pipeline, "solve", failing)
    line = _answer(capsys, ["run", "highway", *TINY, "--out", str(tmp_path / "out"), "--rrd",
                            str(tmp_path / "run.rrd")], code, says)
    assert not (tmp_path / "out").exists() and not (tmp_path / "run.rrd").exists()
    if code == 3:
        found = re.search(r"saved to (\S+?);", line)
        assert found is not None
        saved = Path(found.group(1))
        try:
            assert type(exc).__name__ in saved.read_text(encoding="utf-8")
        finally:
            saved.unlink()


def test_an_injected_solver_fault_in_a_campaign_is_a_failed_run_not_a_verdict(tmp_path: Path, capsys,
                                                                               monkeypatch) -> None:
    from rapq_verify import pipeline

    def failing(*_args: Any, **_kwargs: Any) -> Any:
        raise ValueError("injected")

    monkeypatch.setattr(pipeline, "solve", failing)
    code = cli.main(["campaign", str(_write(tmp_path, "c.toml", CAMPAIGN)), "--out", str(tmp_path / "c"),
                     "--workers", "1"])
    out = capsys.readouterr().out
    assert code == 2 and out.strip().splitlines()[-1].startswith("failed")
    records = [json.loads(p.read_text()) for p in (tmp_path / "c" / "runs").glob("*.json")]
    assert len(records) == 2 and all(r["status"] == "failed" and "injected" in r["summary"] for r in records)


def test_the_corpus_covers_every_kind_with_at_least_130_cases() -> None:
    counts = {"scenario files": len(SCENARIO_CASES), "campaign files": len(CAMPAIGN_CASES),
              "scheduler addresses": len(SCHEDULER_CASES) + len(LIVE_SCHEDULERS),
              "file-system states": len(FILESYSTEM_CASES) + 6, "injected solver faults": len(SOLVER_FAULTS) + 1,
              "corrupted records": len(RECORD_FAULTS) + 1, "crafted report.json": len(REPORT_FAULTS)}
    assert all(n >= 9 for n in counts.values()), counts
    assert sum(counts.values()) >= 130, counts


# ---------------------------------------------------------------------------------------- ranges and limits

def test_every_number_of_every_shipped_scenario_has_a_physical_range() -> None:
    def leaves(node: Any, key: str = "") -> list[tuple[str, Any]]:
        if isinstance(node, dict):
            return [x for k, v in node.items() for x in leaves(v, f"{key}.{k}" if key else k)]
        if isinstance(node, list):
            return [x for i, v in enumerate(node) for x in leaves(v, f"{key}[{i}]")]
        return [(key, node)]

    assert {"highway", "overtaking"} <= set(SHIPPED)
    for name in SHIPPED:                        # every shipped kind, the plug-ins' too
        for key, value in leaves(load(name).to_mapping()):
            if isinstance(value, (int, float)) and not isinstance(value, bool):
                bounds = range_of(key)
                assert bounds is not None, key
                assert bounds[0] <= value <= bounds[1], (key, value, bounds)
    assert range_of("settings.n_samples") is not None
    assert all(lo < hi for lo, hi in RANGES.values())


def test_a_limit_is_raised_by_its_option_and_refused_below_it() -> None:
    mapping = SHIPPED_HIGHWAY.to_mapping()
    mapping["grid"] = {**mapping["grid"], "rows": 1000, "cols": 10000}
    with pytest.raises(LimitError, match="raise the limit with --max-memory-gib"):
        check_limits(mapping, "big.toml")
    found = check_limits(mapping, "big.toml", Limits(max_memory_gib=1e6, max_time_s=1e12))
    assert found.memory_bytes > DEFAULT_LIMITS.max_memory_gib * 1024 ** 3
    # the shipped scenarios are well inside the defaults
    for name in SHIPPED:
        small = check_limits(load(name).to_mapping(), name)
        assert small.memory_bytes < 0.1 * DEFAULT_LIMITS.max_memory_gib * 1024 ** 3
        assert small.time_s < 0.1 * DEFAULT_LIMITS.max_time_s


def test_a_billion_seeds_are_refused_without_materialising_a_task(tmp_path: Path) -> None:
    import tracemalloc

    from rapq_verify.campaign import CampaignError, parse_campaign

    tracemalloc.start()
    with pytest.raises(CampaignError, match="seeds"):
        parse_campaign(CAMPAIGN.replace("seeds = 2", "seeds = 1000000000"), "c.toml")
    peak = tracemalloc.get_traced_memory()[1]
    tracemalloc.stop()
    assert peak < 50 * 1024 ** 2
    spec = parse_campaign(CAMPAIGN.replace("seeds = 2", "seeds = 100000"), "c.toml",
                          limits=Limits(max_time_s=1e9, max_campaign_time_s=1e12))
    lazy = spec.iter_tasks(99_998)                    # made one at a time, from anywhere
    assert [t.index for t in lazy] == [99_998, 99_999]
    task = spec.task(12345)
    assert task is not None
    found = spec.task_of_key(task.key)
    assert found is not None and found.seed == 12345
    assert spec.task_of_key("12345-000000000000") is None


# ---------------------------------------------------------------------------------------- corrupted records

@pytest.fixture(scope="module")
def finished_campaign(tmp_path_factory) -> Path:
    out = tmp_path_factory.mktemp("campaign") / "c"
    source = _write(out.parent, "c.toml", CAMPAIGN)
    assert cli.main(["campaign", str(source), "--out", str(out), "--workers", "1"]) == 0
    return out


def _drop(field: str) -> Callable[[dict], Any]:
    return lambda r: {k: v for k, v in r.items() if k != field}


def _set(field: str, value: Any) -> Callable[[dict], Any]:
    return lambda r: {**r, field: value}


RECORD_FAULTS: list[tuple[str, Callable[[dict], Any] | bytes]] = [
    ("drop-status", _drop("status")), ("drop-n-plans", _drop("n_plans")), ("drop-y", _drop("y_m")),
    ("drop-collided", _drop("collided")), ("drop-min-clearance", _drop("min_clearance_m")),
    ("shorten-y", lambda r: {**r, "y_m": r["y_m"][:-1]}), ("shorten-plan-s", lambda r: {**r, "plan_s": []}),
    ("string-clearance", _set("min_clearance_m", "abc")), ("string-n-plans", _set("n_plans", "1")),
    ("bool-collided-text", _set("collided", "no")), ("negative-count", _set("n_fcu_checks", -1)),
    ("status-unknown", _set("status", "fine")), ("key-mismatch", _set("key", "00000-000000000000")),
    ("seed-mismatch", _set("seed", 7)), ("version-old", _set("record_version", 1)),
    ("timings-negative", _set("timings_s", {"wall": -1.0})), ("solvers-text", _set("solvers", {"vi": "x"})),
    ("versions-list", _set("versions", ["numpy"])), ("y-strings", lambda r: {**r, "y_m": ["x"] * len(r["y_m"])}),
    ("not-an-object", lambda r: [r]), ("infeasible-above-checks", _set("n_infeasible", 99)),
    ("empty-file", b""), ("truncated", b'{"record_version": 3, "index": 0'), ("not-utf8", b'{"a": "\xff"}'),
    ("nan-literal", b'{"min_clearance_m": NaN}'), ("deep", b"[" * 100000 + b"]" * 100000),
]


def _corrupt(path: Path, fault: Callable[[dict], Any] | bytes) -> None:
    if isinstance(fault, bytes):
        path.write_bytes(fault)
    else:
        path.write_text(json.dumps(fault(json.loads(path.read_text()))), encoding="utf-8")


@pytest.mark.parametrize("name, fault", RECORD_FAULTS, ids=[f[0] for f in RECORD_FAULTS])
def test_a_corrupted_record_is_rerun(finished_campaign: Path, tmp_path: Path, name: str, fault: Any) -> None:
    out = tmp_path / "c"
    shutil.copytree(finished_campaign, out)
    first = sorted((out / "runs").glob("*.json"))[0]
    _corrupt(first, fault)
    spec = load_campaign(finished_campaign.parent / "c.toml")
    with RunStore(out, spec) as store:
        done = store.open()
        assert first.stem not in done and first.name in store.unreadable      # it will be rerun
        assert len(done) == spec.n_runs - 1


def test_corrupted_records_are_rerun_and_the_report_is_unchanged(finished_campaign: Path, tmp_path: Path,
                                                                 capsys) -> None:
    out = tmp_path / "c"
    shutil.copytree(finished_campaign, out)
    records = sorted((out / "runs").glob("*.json"))
    _corrupt(records[0], _drop("y_m"))
    _corrupt(records[1], _set("min_clearance_m", "0"))
    assert cli.main(["campaign", str(finished_campaign.parent / "c.toml"), "--out", str(out), "--workers", "1"]) == 0
    assert "executed 2 runs, 0 already finished" in capsys.readouterr().out
    assert (out / "report.json").read_bytes() == (finished_campaign / "report.json").read_bytes()
    assert json.loads((out / "timings.json").read_text())["unreadable_records_rerun"] == [r.name for r in records]


def test_the_record_schema_accepts_the_records_a_campaign_writes(finished_campaign: Path) -> None:
    for path in (finished_campaign / "runs").glob("*.json"):
        record = json.loads(path.read_text())
        ident = {k: record[k] for k in ("record_version", "key", "index", "variant", "seed")}
        assert record_problem(record, "highway", ident) is None
        assert record_problem({**record, "seed": record["seed"] + 1}, "highway", ident) is not None


# ---------------------------------------------------------------------------------------- crafted report.json

@pytest.fixture(scope="module")
def finished_run(tmp_path_factory) -> Path:
    out = tmp_path_factory.mktemp("run") / "out"
    assert cli.main(["run", "highway", *TINY, "--out", str(out)]) == 0
    return out


def _edit(path: str, value: Any) -> Callable[[dict], dict]:
    def apply(report: dict) -> dict:
        node = report
        steps = path.split(".")
        for step in steps[:-1]:
            node = node[step]
        if value is _DELETE:
            del node[steps[-1]]
        else:
            node[steps[-1]] = value
        return report
    return apply


_DELETE = object()
REPORT_FAULTS: list[tuple[str, str, Callable[[dict], Any] | bytes | None, str]] = [  # None: the file removed
    ("run-not-json", "run", b"{", r"report\.json: \(document\)"),
    ("run-empty", "run", b"", r"report\.json: \(document\)"),
    ("run-not-utf8", "run", b'{"kind": "\xff"}', r"report\.json: file = not UTF-8"),
    ("run-deep", "run", b"[" * 100000 + b"]" * 100000, r"report\.json: \(document\) = nested too deeply"),
    ("run-nan-literal", "run", b'{"kind": NaN}', r"report\.json: \(document\)"),
    ("run-a-list", "run", lambda r: [r], r"report\.json: \(document\) = list"),
    ("run-kind-missing", "run", _edit("kind", _DELETE), r"report\.json: kind"),
    ("run-kind-unknown", "run", _edit("kind", "city"), r"report\.json: kind = 'city'"),
    ("run-verdict-missing", "run", _edit("verdict", _DELETE), r"report\.json: verdict"),
    ("run-status-unknown", "run", _edit("verdict.status", "<b>fine</b>"), r"report\.json: verdict\.status"),
    ("run-packages-list", "run", _edit("packages", ["numpy"]), r"report\.json: packages"),
    ("run-cols-1e9", "run", _edit("figures.road.grid.cols", 10 ** 9), r"figures\.road\.grid\.cols = 1000000000"),
    ("run-rows-zero", "run", _edit("figures.road.grid.rows", 0), r"figures\.road\.grid\.rows = 0"),
    ("run-grid-too-big", "run", lambda r: _edit("figures.road.grid.rows", 1000)(_edit("figures.road.grid.cols",
                                                                                     10000)(r)),
     r"figures\.road\.grid = 1000 x 10000"),
    ("run-safety-shape", "run", lambda r: _edit("figures.road.safety", r["figures"]["road"]["safety"][:-1])(r),
     r"figures\.road\.safety"),
    ("run-cell-text", "run", _edit("figures.road.grid.cell_length_m", "x"), r"figures\.road\.grid\.cell_length_m"),
    ("run-seeds-negative", "run", _edit("seeds", {"averse": [-1]}), r"report\.json: seeds"),
    ("run-certificates-dict", "run", _edit("certificates", {}), r"report\.json: certificates"),
    ("run-name-number", "run", _edit("name", 5), r"report\.json: name = 5"),
    ("run-schema-99", "run", _edit("schema_version", 99), r"schema_version = 99"),
    ("run-figures-missing", "run", _edit("figures", _DELETE), r"report\.json: figures"),
    ("run-summary-shape", "run", _edit("summary", {"averse": 5}), r"report\.json: not a report this version can draw"),
    ("run-paths-shape", "run", _edit("figures.paths", {"averse": [1, 2]}),
     r"report\.json: not a report this version can draw"),
    ("campaign-n-runs", "campaign", _edit("n_runs", 3), r"report\.json: n_runs = 3"),
    ("campaign-counts", "campaign", _edit("overall.counts", {"verified": 5, "violated": 0, "failed": 0}),
     r"overall\.counts"),
    ("campaign-variants-empty", "campaign", _edit("variants", []), r"report\.json: variants = \[\]"),
    ("campaign-seeds-text", "campaign", _edit("campaign.seeds", "<script>"), r"campaign\.seeds = '<script>'"),
    ("campaign-first-seed-text", "campaign", _edit("campaign.first_seed", "<b>"), r"campaign\.first_seed = '<b>'"),
    ("campaign-verdict-code", "campaign", _edit("verdict.code", 7), r"verdict\.code = 7"),
    ("campaign-deep", "campaign", b"[" * 100000 + b"]" * 100000, r"report\.json: \(document\) = nested too deeply"),
    ("timings-missing", "timings", None, r"timings\.json = 'missing'"),
    ("timings-wall-negative", "timings", _edit("wall_s", -1.0), r"timings\.json: wall_s = -1\.0"),
    ("timings-run-s-text", "timings", _edit("run_s", "<i>"), r"timings\.json: run_s = '<i>'"),
]


@pytest.mark.parametrize("name, which, fault, says", REPORT_FAULTS, ids=[f[0] for f in REPORT_FAULTS])
def test_a_crafted_report_json_is_refused_before_rendering(finished_run: Path, finished_campaign: Path,
                                                           tmp_path: Path, capsys, name: str, which: str, fault: Any,
                                                           says: str) -> None:
    out = tmp_path / "d"
    shutil.copytree(finished_run if which == "run" else finished_campaign, out)
    target = out / ("timings.json" if which == "timings" else "report.json")
    if fault is None:
        target.unlink()
    else:
        _corrupt(target, fault)
    before = _digest_tree(out)
    _answer(capsys, ["report", str(out)], 2, says)
    assert _digest_tree(out) == before            # report.html as it was: nothing drawn from the crafted file
    assert not _tmp_files(out)


def test_report_redraws_a_valid_run_report(finished_run: Path, tmp_path: Path, capsys) -> None:
    out = tmp_path / "d"
    shutil.copytree(finished_run, out)
    (out / "report.html").unlink()
    assert cli.main(["report", str(out)]) == 0
    assert (out / "report.html").read_bytes() == (finished_run / "report.html").read_bytes()


# ---------------------------------------------------------------------------------------- live scheduler faults

def _closed_port() -> int:
    sock = socket.socket()
    sock.bind(("127.0.0.1", 0))
    port = sock.getsockname()[1]
    sock.close()
    return port


class _Silent:
    """A TCP server that accepts and never says anything."""

    def __enter__(self) -> int:
        self.sock = socket.socket()
        self.sock.bind(("127.0.0.1", 0))
        self.sock.listen(8)
        self.accepted: list = []
        threading.Thread(target=self._accept, daemon=True).start()
        return self.sock.getsockname()[1]

    def _accept(self) -> None:
        try:
            while True:
                self.accepted.append(self.sock.accept()[0])
        except OSError:
            pass

    def __exit__(self, *exc: object) -> None:
        for conn in self.accepted:
            conn.close()
        self.sock.close()


class _Http:
    """An HTTP server on a port (it waits for a request, as a Dask client waits for a handshake)."""

    def __enter__(self) -> int:
        self.server = http.server.HTTPServer(("127.0.0.1", 0), http.server.BaseHTTPRequestHandler)
        threading.Thread(target=self.server.serve_forever, daemon=True).start()
        return self.server.server_address[1]

    def __exit__(self, *exc: object) -> None:
        self.server.shutdown()
        self.server.server_close()


class _Garbage:
    """A server that speaks first, but not Dask."""

    def __enter__(self) -> int:
        self.sock = socket.socket()
        self.sock.bind(("127.0.0.1", 0))
        self.sock.listen(8)
        threading.Thread(target=self._serve, daemon=True).start()
        return self.sock.getsockname()[1]

    def _serve(self) -> None:
        try:
            while True:
                conn = self.sock.accept()[0]
                conn.sendall(b"SSH-2.0-OpenSSH_9.6\r\n" * 4)
                conn.close()
        except OSError:
            pass

    def __exit__(self, *exc: object) -> None:
        self.sock.close()


class _Nothing:
    def __enter__(self) -> int:
        return _closed_port()

    def __exit__(self, *exc: object) -> None:
        pass


LIVE_SCHEDULERS = [("closed-port", _Nothing, r"Connection refused"),
                   ("silent-server", _Silent, r"answering within 1 s"),
                   ("http-server", _Http, r"answering within 1 s"),
                   ("not-dask", _Garbage, r"something else answered|Dask handshake")]


@pytest.mark.parametrize("name, server, says", LIVE_SCHEDULERS, ids=[s[0] for s in LIVE_SCHEDULERS])
def test_a_scheduler_that_is_not_one_is_refused_within_the_timeout(name: str, server: Any, says: str,
                                                                   tmp_path: Path, capsys) -> None:
    with server() as port:
        _answer(capsys, ["campaign", str(_write(tmp_path, "c.toml", CAMPAIGN)), "--out", str(tmp_path / "c"),
                         "--scheduler", f"tcp://127.0.0.1:{port}", "--connect-timeout-s", "1"], 2, says)
    assert not (tmp_path / "c").exists()


# ---------------------------------------------------------------------------------------- stale files, the lock

def test_stale_temporaries_of_the_outputs_are_removed_on_start(tmp_path: Path, capsys, monkeypatch) -> None:
    from rapq_verify import pipeline

    out = tmp_path / "out"
    stale = [_write(out, ".report.json.abc123.tmp", "{"), _write(out, ".report.html.abc123.tmp", "<"),
             _write(tmp_path, ".run.rrd.0123abcd.tmp", "RRF2")]
    kept = _write(tmp_path, ".other.tmp", "not ours")

    def failing(*_args: Any, **_kwargs: Any) -> Any:
        raise SolverError("stop", solver="vi", status="stop")

    monkeypatch.setattr(pipeline, "solve", failing)
    _answer(capsys, ["run", "highway", *TINY, "--out", str(out), "--rrd", str(tmp_path / "run.rrd")], 2, "stop")
    assert not any(p.exists() for p in stale) and kept.exists()


def test_the_lock_survives_unlink_and_never_follows_a_symlink(finished_campaign: Path, tmp_path: Path) -> None:
    from rapq_verify.errors import ConfigError

    out = tmp_path / "c"
    shutil.copytree(finished_campaign, out)
    spec = load_campaign(finished_campaign.parent / "c.toml")
    with RunStore(out, spec) as first:
        first.open()
        (out / ".lock").unlink()                        # deleting the marker does not release the lock
        with pytest.raises(ConfigError, match="another rapq-verify campaign holds its lock"):
            RunStore(out, spec).open()
    target = tmp_path / "target"
    (out / ".lock").unlink(missing_ok=True)
    os.symlink(target, out / ".lock")
    with RunStore(out, spec) as store:
        store.open()
    assert not target.exists() and not (out / ".lock").is_symlink()


def test_a_campaign_held_by_another_coordinator_is_refused(finished_campaign: Path, tmp_path: Path, capsys) -> None:
    import fcntl

    out = tmp_path / "c"
    shutil.copytree(finished_campaign, out)
    fd = os.open(out, os.O_RDONLY | os.O_DIRECTORY)
    try:
        fcntl.flock(fd, fcntl.LOCK_EX | fcntl.LOCK_NB)
        before = _digest_tree(out)
        _answer(capsys, ["campaign", str(finished_campaign.parent / "c.toml"), "--out", str(out), "--workers", "1"],
                2, r"another rapq-verify campaign holds its lock")
        assert _digest_tree(out) == before
    finally:
        os.close(fd)


def test_a_truncated_recording_is_an_error_not_a_file(tmp_path: Path) -> None:
    from rapq_verify.recording import verify_rrd

    path = _write(tmp_path, "cut.rrd", b"RRF2" + b"\0" * 200)
    with pytest.raises(OSError, match="not written completely"):
        verify_rrd(path)


def test_a_failed_group_write_keeps_the_previous_files(tmp_path: Path, monkeypatch) -> None:
    from rapq_verify import _atomic

    _atomic.write_texts(tmp_path, {"a.txt": "old a", "b.txt": "old b"})
    real = os.replace
    calls = []

    def second_fails(src: Any, dst: Any) -> None:
        calls.append(dst)
        if len(calls) == 2:
            raise OSError(errno.ENOSPC, "No space left on device")
        real(src, dst)

    monkeypatch.setattr(_atomic.os, "replace", second_fails)
    with pytest.raises(OSError) as raised:
        _atomic.write_texts(tmp_path, {"a.txt": "new a", "b.txt": "new b"})
    monkeypatch.undo()
    assert raised.value.filename == str(tmp_path / "b.txt")
    assert (tmp_path / "a.txt").read_text() == "old a" and (tmp_path / "b.txt").read_text() == "old b"
    assert sorted(p.name for p in tmp_path.iterdir()) == ["a.txt", "b.txt"]


# ---------------------------------------------------------------------------------------- a full disk (root)

root_only = pytest.mark.skipif(os.geteuid() != 0, reason="mounting a size-limited tmpfs needs root")


@pytest.fixture
def small_disk(tmp_path: Path):
    """A tmpfs of 640 KiB at ``tmp_path/disk`` (unmounted afterwards)."""
    mount = tmp_path / "disk"
    mount.mkdir()
    done = subprocess.run(["mount", "-t", "tmpfs", "-o", "size=640k", "tmpfs", str(mount)], capture_output=True,
                          text=True)
    if done.returncode != 0:
        pytest.skip(f"cannot mount a tmpfs here: {done.stderr.strip()}")
    try:
        yield mount
    finally:
        subprocess.run(["umount", "-l", str(mount)], check=False)


def _fill(disk: Path, leave_bytes: int) -> None:
    stat = os.statvfs(disk)
    free = stat.f_bavail * stat.f_frsize
    (disk / "filler").write_bytes(b"\0" * max(free - leave_bytes, 0))


@root_only
def test_run_on_a_full_disk_is_refused_before_any_work(small_disk: Path, capsys) -> None:
    _answer(capsys, ["run", "highway", *TINY, "--out", str(small_disk / "out")], 2,
            r"--out .*out: not enough free space")
    _answer(capsys, ["run", "highway", *TINY, "--rrd", str(small_disk / "run.rrd")], 2,
            r"--rrd .*disk: not enough free space")
    assert sorted(p.name for p in small_disk.iterdir()) == []


@root_only
def test_run_whose_report_write_fills_the_disk_keeps_the_previous_report(small_disk: Path, capsys,
                                                                         monkeypatch) -> None:
    out = small_disk / "out"
    _write(out, "report.json", '{"previous": true}')
    _write(out, "report.html", "<p>previous</p>")
    _fill(small_disk, 200 * 1024)
    monkeypatch.setattr(cli, "_check_free_space", lambda *args: None)      # let the write itself meet the full disk
    _answer(capsys, ["run", "highway", *TINY, "--out", str(out)], 2, r"out/report\.(json|html): No space left")
    assert (out / "report.json").read_text() == '{"previous": true}'
    assert (out / "report.html").read_text() == "<p>previous</p>"
    assert sorted(p.name for p in out.iterdir()) == ["report.html", "report.json"]


@root_only
def test_rrd_on_a_full_disk_is_an_error_and_keeps_the_previous_recording(small_disk: Path, capsys,
                                                                         monkeypatch) -> None:
    rrd = small_disk / "run.rrd"
    rrd.write_bytes(b"previous recording")
    _fill(small_disk, 100 * 1024)
    monkeypatch.setattr(cli, "_check_free_space", lambda *args: None)
    _answer(capsys, ["run", "highway", *TINY, "--rrd", str(rrd)], 2,
            r"run\.rrd: (the recording was not written completely|No space left)")
    assert rrd.read_bytes() == b"previous recording"
    assert sorted(p.name for p in small_disk.iterdir()) == ["filler", "run.rrd"]


@root_only
def test_campaign_whose_final_write_fills_the_disk_keeps_its_previous_outputs(finished_campaign: Path,
                                                                              small_disk: Path, capsys,
                                                                              monkeypatch) -> None:
    out = small_disk / "c"
    shutil.copytree(finished_campaign, out, ignore=shutil.ignore_patterns("report.html"))
    (out / "report.html").write_text("<p>previous</p>")
    before = _digest_tree(out)
    _fill(small_disk, 48 * 1024)
    monkeypatch.setattr(cli, "_check_free_space", lambda *args: None)
    _answer(capsys, ["campaign", str(finished_campaign.parent / "c.toml"), "--out", str(out), "--workers", "1"], 2,
            r"c/(report\.json|report\.html|runs\.csv|timings\.json|\.lock): No space left on device")
    after = _digest_tree(out)
    assert {k: v for k, v in after.items() if k != ".lock"} == {k: v for k, v in before.items() if k != ".lock"}
    assert not _tmp_files(out)


@root_only
def test_campaign_on_a_full_disk_is_refused_before_any_work(small_disk: Path, capsys) -> None:
    _fill(small_disk, 16 * 1024)
    _answer(capsys, ["campaign", "highway-sweep", "--out", str(small_disk / "c")], 2,
            r"--out .*c: not enough free space")
    assert not (small_disk / "c").exists()


@root_only
def test_a_read_only_file_system_is_refused_before_any_work(tmp_path: Path, capsys) -> None:
    mount = tmp_path / "ro"
    mount.mkdir()
    done = subprocess.run(["mount", "-t", "tmpfs", "-o", "size=64k,ro", "tmpfs", str(mount)], capture_output=True,
                          text=True)
    if done.returncode != 0:
        pytest.skip(f"cannot mount a tmpfs here: {done.stderr.strip()}")
    try:
        _answer(capsys, ["run", "highway", *TINY, "--out", str(mount / "out")], 2,
                r"--out .*ro/out: cannot be made, .*ro is not writable")
        _answer(capsys, ["run", "highway", *TINY, "--rrd", str(mount / "r.rrd")], 2, r"--rrd .*is not writable")
        _answer(capsys, ["campaign", "highway-sweep", "--out", str(mount)], 2, r"--out .*ro: the directory is not "
                                                                                r"writable")
    finally:
        subprocess.run(["umount", "-l", str(mount)], check=False)


# ---------------------------------------------------------------------------------------- the pool's processes

def _descendants(pid: int) -> set[int]:
    children: dict[int, list[int]] = {}
    for entry in Path("/proc").iterdir():
        if entry.name.isdigit():
            try:
                fields = (entry / "stat").read_text().rsplit(")", 1)[1].split()
            except OSError:
                continue
            children.setdefault(int(fields[1]), []).append(int(entry.name))
    found, todo = set(), [pid]
    while todo:
        for child in children.get(todo.pop(), []):
            if child not in found:
                found.add(child)
                todo.append(child)
    return found


def _alive(pid: int) -> bool:
    try:
        state = Path(f"/proc/{pid}/stat").read_text().rsplit(")", 1)[1].split()[0]
    except OSError:
        return False
    return state not in ("Z", "X")


@pytest.mark.skipif(not Path("/proc/self/stat").exists(), reason="needs /proc (Linux)")
def test_the_pool_dies_with_a_killed_coordinator(tmp_path: Path) -> None:
    import signal
    import sys
    import time

    source = _write(tmp_path, "c.toml", CAMPAIGN.replace("seeds = 2", "seeds = 40").replace("[0.4]", "[2.0]"))
    out = tmp_path / "c"
    proc = subprocess.Popen([sys.executable, "-m", "rapq_verify", "campaign", str(source), "--out", str(out),
                             "--workers", "2"], stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL,
                            cwd=Path(__file__).resolve().parents[2])
    try:
        deadline = time.monotonic() + 240
        while time.monotonic() < deadline and not list((out / "runs").glob("*.json")):
            time.sleep(0.1)                           # the pool is running: a run has finished
        assert list((out / "runs").glob("*.json")) and proc.poll() is None
        pool = _descendants(proc.pid)
        assert len(pool) >= 3                         # the forkserver and two workers (and the resource tracker)
        proc.send_signal(signal.SIGKILL)
        proc.wait(timeout=30)
        deadline = time.monotonic() + 30
        while time.monotonic() < deadline and any(_alive(p) for p in pool):
            time.sleep(0.1)
        assert not [p for p in pool if _alive(p)]
    finally:
        if proc.poll() is None:
            proc.kill()
            proc.wait()
