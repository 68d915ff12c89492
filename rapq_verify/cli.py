"""Command-line interface: ``rapq-verify`` (also ``python -m rapq_verify``).

Commands
--------
``plan``
    Plan on the paper's 11 x 39 highway grid at t = 0 and print the certificate.
``scenarios``
    List the shipped scenario files (:mod:`rapq_verify.scenarios`).
``run SCENARIO|FILE [--runs N] [--alpha A] [--seed S] [--out DIR] [--rrd PATH]``
    Run a scenario file (:mod:`rapq_verify.scenario_files`): Example 1 at its ``alpha``
    and risk neutral (``alpha = 0``) for comparison, or Example 2's planner and both
    baselines; write the report (``--out``) and the Rerun recording (``--rrd``).
``campaign CAMPAIGN|FILE --out DIR [--workers N | --scheduler tcp://HOST:PORT]``
    Run or resume a campaign (:mod:`rapq_verify.campaign`): a sweep over scenario
    variants and seeds, aggregated into ``DIR/report.html`` and ``report.json``.
``report DIR``
    Re-render ``DIR/report.html`` from ``DIR/report.json`` (a run's or a campaign's).

Exit codes (:func:`main`, the one place they are made): 0 verified, 1 a safety property
violated, 2 bad input, solver failure or an environment fault (a full disk, a read-only or
missing directory: one line naming the path), 3 an internal error (one line, the traceback
saved to a file it names; ``--debug`` shows it instead), 130 / 143 interrupted. An error is
never a verdict. For ``plan`` "violated" means the plan ends in an unsafe cell; for ``run``
see :func:`verdict`. Bad input prints one line ``rapq-verify: error: ...`` on stderr and
writes nothing.
"""

from __future__ import annotations

import argparse
import math
import os
import signal
import sys
import tempfile
import threading
import time
import traceback
from dataclasses import dataclass
from pathlib import Path
from typing import TYPE_CHECKING, Any, Callable, Mapping, NoReturn, Sequence, TextIO

from . import __version__
from ._lite import SHIPPED_CAMPAIGNS, SHIPPED_SCENARIOS as SHIPPED, parse_value
from .errors import ConfigError, VerifyError
from .safety import SafetyState

if TYPE_CHECKING:
    from .scenario_files import ScenarioFile

# The numerical packages (numpy, scipy, cvxpy, python-control, the layers) load when a command
# runs, not when the parser is built: --help, --version and usage errors stay fast.

__all__ = ["main", "Verdict", "verdict", "run_scenario"]

_SYMBOL = {SafetyState.SA: ".", SafetyState.UN: "X", SafetyState.HR: "H", SafetyState.LR: "l",
           SafetyState.TG: "G", SafetyState.CP: "C"}


class _Parser(argparse.ArgumentParser):
    """argparse with a one-line error (``rapq-verify: error: ...``) and exit code 2."""

    def error(self, message: str) -> NoReturn:
        self.exit(2, f"rapq-verify: error: {message} (see '{self.prog} --help')\n")


def _subparser(debug: argparse.ArgumentParser) -> type[_Parser]:
    """The subcommands' parser class: :class:`_Parser` that also takes ``--debug``."""

    class _Sub(_Parser):
        def __init__(self, *args: Any, **kwargs: Any) -> None:
            kwargs["parents"] = [*kwargs.get("parents", ()), debug]
            super().__init__(*args, **kwargs)

    return _Sub


def _integer(minimum: int, what: str) -> Callable[[str], int]:
    """An argparse type: an integer ``>= minimum`` (``what`` names it in the error)."""
    def parse(text: str) -> int:
        try:
            value = int(text)
        except ValueError:
            raise argparse.ArgumentTypeError(f"{text!r} is not an integer") from None
        if value < minimum:
            raise argparse.ArgumentTypeError(f"{value} is not {what} >= {minimum}")
        return value
    return parse


def _positive(what: str) -> Callable[[str], float]:
    """An argparse type: a finite number > 0 (``what`` names it in the error)."""
    def parse(text: str) -> float:
        try:
            value = float(text)
        except ValueError:
            raise argparse.ArgumentTypeError(f"{text!r} is not a number") from None
        if not (math.isfinite(value) and value > 0):
            raise argparse.ArgumentTypeError(f"{text} is not {what} > 0")
        return value
    return parse


def _limit_options(parser: argparse.ArgumentParser, what: str) -> None:
    """``--max-memory-gib`` and ``--max-time-s``: the limits of :mod:`rapq_verify.limits`, raised explicitly."""
    parser.add_argument("--max-memory-gib", type=_positive("a memory limit in GiB"), default=None,
                        help="accept a scenario whose estimated peak memory is up to this many GiB (default: 4)")
    parser.add_argument("--max-time-s", type=_positive("a time limit in seconds"), default=None,
                        help=f"accept an estimated run time of {what} up to this many seconds (default: 3600 "
                             "for a run, a week for a campaign)")


def _limits(args: argparse.Namespace, campaign: bool = False) -> Any:
    from .limits import DEFAULT_LIMITS, Limits

    memory = DEFAULT_LIMITS.max_memory_gib if args.max_memory_gib is None else args.max_memory_gib
    if args.max_time_s is None:
        return Limits(memory, DEFAULT_LIMITS.max_time_s, DEFAULT_LIMITS.max_campaign_time_s)
    if campaign:
        return Limits(memory, max(args.max_time_s, DEFAULT_LIMITS.max_time_s), args.max_time_s)
    return Limits(memory, args.max_time_s, DEFAULT_LIMITS.max_campaign_time_s)


def _alpha(text: str) -> float:
    try:
        value = float(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"{text!r} is not a number") from None
    if not (math.isfinite(value) and value >= 0):
        raise argparse.ArgumentTypeError(f"{value:g} is not a finite risk factor >= 0")
    return value


def _setting(text: str) -> tuple[str, Any]:
    """An argparse type: ``KEY=VALUE`` of ``--set`` (the value a TOML value, else the text)."""
    key, sep, value = text.partition("=")
    if not sep or not key.strip():
        raise argparse.ArgumentTypeError(f"{text!r} is not KEY=VALUE (e.g. settings.n_samples=100)")
    return key.strip(), parse_value(value.strip())


def _parser() -> argparse.ArgumentParser:
    parser = _Parser(prog="rapq-verify", description=__doc__.splitlines()[0])
    parser.add_argument("--version", action="version", version=f"rapq-verify {__version__}")
    parser.add_argument("--debug", action="store_true", default=False,
                        help="on an internal error, show its traceback instead of saving it to a file")
    debug = argparse.ArgumentParser(add_help=False)        # also accepted after the command
    debug.add_argument("--debug", action="store_true", default=argparse.SUPPRESS, help=argparse.SUPPRESS)
    sub = parser.add_subparsers(dest="command", required=True, parser_class=_subparser(debug))
    plan = sub.add_parser(
        "plan", help="plan on the paper's 11 x 39 highway grid (Example 1, t = 0) and print the certificate",
        description="Build the local MDP of the paper's Example 1 at t = 0, solve the risk-averse Q "
                    "problem, print the safety map, the planned waypoints and the solver's certificate.")
    plan.add_argument("--alpha", type=float, default=None, help="risk factor alpha >= 0 (default: the paper's 0.2)")
    plan.add_argument("--gamma", type=float, default=None, help="discount factor in (0, 1] (default: the paper's 0.3)")
    plan.add_argument("--solver", choices=("vi", "convex"), default="vi",
                      help="value iteration (default) or the convex program (cvxpy + Clarabel)")
    plan.add_argument("--variant", choices=("nested", "paper"), default="nested",
                      help="nested entropic risk (default) or the paper's decomposition, eq. (13)")
    plan.add_argument("--form", choices=("exact", "relaxed"), default="exact",
                      help="min over the next action inside the expectation (default) or the paper's relaxation")
    plan.add_argument("--cost-scale", type=float, default=1.0,
                      help="multiply every cost by this factor (the paper's costs are ~1e4)")
    plan.add_argument("--samples", type=int, default=None,
                      help="solve Algorithm 1's sampled model with this many samples per (s, a)")
    plan.add_argument("--seed", type=int, default=0, help="seed of the preview samples (with --samples)")
    init = sub.add_parser("init", help="write a commented scenario file to start from",
                          description="Write NAME.toml: a shipped scenario with every key documented, under the "
                                      "file's name, to edit and run with 'rapq-verify run NAME.toml'. An "
                                      "existing file is never overwritten.")
    init.add_argument("path", metavar="NAME.toml", help="the file to write (its directory must exist)")
    init.add_argument("--from", dest="start", choices=SHIPPED, default=SHIPPED[0],
                      help=f"the shipped scenario to start from (default: {SHIPPED[0]})")
    sub.add_parser("scenarios", help="list the shipped scenario files",
                   description="List the scenario files shipped with rapq-verify (names for 'rapq-verify run') "
                               "with their descriptions.")
    run = sub.add_parser(
        "run", help="run a scenario file and write its report and recording",
        description="Run a scenario by its kind (see 'rapq-verify scenarios'; e.g. Example 1 at the file's alpha "
                    "and risk neutral for comparison over N independent runs, Example 2 with the planner and "
                    "both baselines). Exit 0 verified, 1 a safety property violated (the kind's: e.g. a "
                    "collision in any run, or the planner's collision probability in an interval above the "
                    "high-risk threshold tau_p), 2 bad input, solver failure or an environment fault (a full "
                    "disk, an unwritable output), 3 an internal error (its traceback saved to a named file).")
    run.add_argument("scenario", metavar="SCENARIO|FILE",
                     help=f"a shipped scenario ({', '.join(SHIPPED)}; see 'rapq-verify scenarios') or a TOML file")
    run.add_argument("--runs", type=_integer(1, "a number of runs"), default=None,
                     help="independent runs (default: the file's runs)")
    run.add_argument("--alpha", type=_alpha, default=None, help="risk factor alpha >= 0 (default: the file's alpha)")
    run.add_argument("--seed", type=_integer(0, "a seed"), default=None,
                     help="first seed; run i uses seed + i (default: the file's seed)")
    run.add_argument("--set", metavar="KEY=VALUE", action="append", default=[], type=_setting, dest="settings",
                     help="set a value of the scenario file by its dotted key, e.g. settings.n_samples=100, "
                          "vehicles[1].x_m=30 or settings.controller=constant (a TOML value, else text); repeatable")
    run.add_argument("--out", metavar="DIR", default=None,
                     help="write DIR/report.html and DIR/report.json (default: no report)")
    run.add_argument("--rrd", metavar="PATH", default=None, help="write a Rerun recording to PATH (.rrd)")
    _limit_options(run, "the scenario's runs")
    campaign = sub.add_parser(
        "campaign", help="run a campaign file: a sweep over scenario variants and seeds, with aggregates",
        description="Run (or resume) a campaign: every variant of the sweep with every seed, on a local process "
                    "pool (default, all cores), serially, or on a Dask scheduler. Each finished run is stored at once "
                    "as DIR/runs/KEY.json; rerunning the same command resumes an interrupted campaign. At the end "
                    "DIR holds report.html, report.json (collision rates with Wilson intervals, quantiles, verdict "
                    "counts), runs.csv and timings.json. Exit 0 verified, 1 a run collided, 2 bad input, an "
                    "environment fault or a run failed, 3 an internal error.")
    campaign.add_argument("campaign", metavar="CAMPAIGN|FILE",
                          help=f"a shipped campaign ({', '.join(SHIPPED_CAMPAIGNS)}) or a campaign TOML file")
    campaign.add_argument("--out", metavar="DIR", required=True,
                          help="the campaign's directory (created; reused to resume)")
    where = campaign.add_mutually_exclusive_group()
    where.add_argument("--workers", type=_integer(1, "a number of processes"), default=None,
                       help="processes of the local pool (default: all cores; 1 runs serially in this process)")
    where.add_argument("--scheduler", metavar="tcp://HOST:PORT", default=None,
                       help="run on the workers of this Dask distributed scheduler instead")
    campaign.add_argument("--connect-timeout-s", type=_positive("a timeout in seconds"), default=None,
                          help="how long to wait for the Dask scheduler, connection and handshake together "
                               "(default: 30)")
    _limit_options(campaign, "all the campaign's runs together")
    again = sub.add_parser(
        "replay", help="run one run of a campaign again, with its report and recording",
        description="Run again one run of the campaign in CAMPAIGN_DIR (the --out of 'rapq-verify campaign'), "
                    "named by its key or index (runs.csv lists them): the same scenario variant and seed, rebuilt "
                    "from CAMPAIGN_DIR/campaign.json. Writes its report to DIR and, with --rrd, its recording; "
                    "says whether the verdict equals the stored record's. Exit codes as for 'run'.")
    again.add_argument("campaign_dir", metavar="CAMPAIGN_DIR", help="a campaign's --out directory")
    again.add_argument("run", metavar="RUN_KEY", help="the run's key (00042-1a2b3c4d5e6f) or index (42)")
    again.add_argument("--out", metavar="DIR", required=True, help="write DIR/report.html and DIR/report.json")
    again.add_argument("--rrd", metavar="PATH", default=None, help="write a Rerun recording to PATH (.rrd)")
    report = sub.add_parser("report", help="re-render a run's or a campaign's HTML report from its JSON",
                            description="Re-render DIR/report.html from DIR/report.json, written by "
                                        "'rapq-verify run ... --out DIR' or 'rapq-verify campaign ... --out DIR' "
                                        "(with DIR/timings.json).")
    report.add_argument("dir", metavar="DIR", help="the --out directory of a run or a campaign")
    return parser


def _plan(args: argparse.Namespace) -> int:
    import numpy as np

    from .highway import paper_highway
    from .pipeline import HighwaySettings
    from .planner import ConvexSettings, draw_preview_samples, plan_path, solve

    scenario = paper_highway()
    rewards = scenario.rewards if args.cost_scale == 1.0 else scenario.rewards.scaled(args.cost_scale)
    mdp = scenario.mdp().with_rewards(rewards)
    if args.gamma is not None:
        mdp = mdp.with_gamma(args.gamma)
    alpha = HighwaySettings().alpha if args.alpha is None else args.alpha      # the paper's 0.2
    model = mdp if args.samples is None else draw_preview_samples(mdp, args.samples, args.seed)
    result = solve(model, alpha, method=args.solver, variant=args.variant, form=args.form,
                   convex=ConvexSettings())
    start = scenario.start_cell()
    plan = plan_path(mdp, result, start)
    grid = mdp.grid
    assert grid is not None                     # the highway scenario's MDP is built on its grid
    zmap = mdp.safety_map()
    on_path = set(plan.cells)
    print(f"rapq-verify {__version__}: Example 1 highway, {grid.rows} x {grid.cols} grid, "
          f"{mdp.n_actions} actions, alpha = {alpha:g}, gamma = {mdp.gamma:g}")
    print("safety map (row 10 on top; X un, H hr, l lr, G tg, C cp, . sa; * planned path):")
    for r in range(grid.rows - 1, -1, -1):
        line = "".join("*" if (r, c) in on_path and c > 0 else _SYMBOL[SafetyState.from_code(zmap[r, c])]
                       for c in range(grid.cols))
        print(f"  {r:2d} {line}")
    print(f"plan from cell {start}: {len(plan.cells)} cells, ends: {plan.end}; cost-to-go V(s0) = {plan.expected_cost:.6g}")
    print("  actions: " + " ".join(a.value[0].upper() for a in plan.actions))
    print("  waypoints (x_m, y_m): " + ", ".join(f"({x:.2f}, {y:.2f})" for x, y in plan.waypoints_m))
    cert = result.certificate
    print(f"solver: {result.solver} [{result.status}], {result.iterations} iterations, "
          f"variant {result.variant}, form {result.form}, model {result.model}"
          + (f" (seed {result.seed})" if result.seed is not None else ""))
    print(f"certificate: ||TQ - Q||_inf = {cert.residual:.3e}, ||Q - Q*||_inf <= {cert.bound:.3e} "
          f"({cert.relative:.3e} relative; operator rounding {cert.rounding:.1e} included), "
          f"Bellman lower bound Q <= TQ: {cert.lower_bound}")
    print(f"per entry: |Q(s, a) - Q*(s, a)| <= {cert.entry_relative:.3e} |Q(s, a)| where |Q| exceeds the bound; "
          f"{cert.n_unresolved} entries are zero to within it")
    print("timings: " + ", ".join(f"{k} {v * 1e3:.2f} ms" for k, v in result.timings_s.items()))
    if not np.isfinite(cert.bound):
        return 2
    return 1 if plan.end == "unsafe" else 0


@dataclass(frozen=True, slots=True)
class Verdict:
    """The outcome of a scenario run.

    Attributes
    ----------
    code : int
        The exit code: 0 verified, 1 a safety property violated, 2 a plan not certified.
    summary : str
        One line: what was checked and, for a violation, its witness.
    """

    code: int
    summary: str


def verdict(scenario: "ScenarioFile", results: object) -> Verdict:
    """Judge a run's results against its scenario (the property :mod:`rapq_verify.report` states).

    The judgement is the result's kind's (:attr:`rapq_verify.kinds.ScenarioKind.judge`):
    verified (0), violated (1, with its witness) or failed (2, e.g. a plan without a
    finite certificate).
    """
    from .verdict import judge

    judged = judge(results)
    return Verdict(judged.code, judged.summary)


class _Progress:
    """A progress bar on ``stream``, drawn only when it is a terminal."""

    def __init__(self, total: int, stream: TextIO, width: int = 24) -> None:
        self.total, self.stream, self.width, self.done = total, stream, width, 0
        self.enabled = stream.isatty()
        self.t0 = time.perf_counter()
        self.label = ""

    def start(self, label: str) -> None:
        """Show that the next step(s), ``label``, are running."""
        self.label = label
        self._draw()

    def _draw(self) -> None:
        if self.enabled:
            filled = self.width * self.done // self.total
            bar = "#" * filled + "-" * (self.width - filled)
            self.stream.write(f"\r[{bar}] {self.done}/{self.total} {time.perf_counter() - self.t0:5.1f} s  "
                              f"{self.label}\033[K")
            self.stream.flush()

    def advance(self) -> None:
        """One step done."""
        self.done += 1
        if self.done < self.total:
            self._draw()
        elif self.enabled:
            self.stream.write(f"\r[{'#' * self.width}] {self.total}/{self.total} "
                              f"{time.perf_counter() - self.t0:5.1f} s  done\033[K\n")
            self.stream.flush()


def run_scenario(scenario: "ScenarioFile", on_step: Callable[[str], None] = lambda label: None,
                 on_done: Callable[[], None] = lambda: None) -> Any:
    """:func:`rapq_verify.kinds.run_scenario`: run ``scenario`` by its kind, the typed result."""
    from .kinds import run_scenario as run

    return run(scenario, on_step, on_done)


class _BadInput(Exception):
    """Bad input found by the CLI itself (paths); one line."""


def _init(args: argparse.Namespace) -> int:
    from ._atomic import write_texts
    from .scenario_files import template

    path = Path(args.path)
    if path.suffix != ".toml":
        raise _BadInput(f"{path}: expected a file name ending in .toml")
    if path.exists() or path.is_symlink():
        raise _BadInput(f"{path}: already exists (init never overwrites a file; choose another name)")
    if not path.parent.is_dir():
        raise _BadInput(f"{path}: its directory {path.parent} does not exist")
    write_texts(path.parent, {path.name: template(args.start, path.stem)})
    print(f"wrote {path} from the shipped {args.start!r} scenario; edit it, then: rapq-verify run {path}")
    return 0


def _scenarios(_args: argparse.Namespace) -> int:
    import tomllib
    from importlib import resources

    width = max(len(name) for name in SHIPPED)
    for name in SHIPPED:              # the files' own descriptions, read without loading the models
        text = resources.files("rapq_verify.scenarios").joinpath(f"{name}.toml").read_text(encoding="utf-8")
        print(f"{name:<{width}}  {tomllib.loads(text)['description']}")
    return 0


def _run(args: argparse.Namespace) -> int:
    from .kinds import kind_named
    from .limits import check as check_limits
    from .scenario_files import load

    limits = _limits(args)
    scenario = load(args.scenario, limits)
    if args.settings:
        scenario = scenario.with_settings(args.settings, limits=limits)
    try:
        scenario = scenario.with_overrides(runs=args.runs, alpha=args.alpha, seed=args.seed)
    except ConfigError as err:
        raise _BadInput(f"--{err.field} = {err.value!r}: expected {err.expected} ({scenario.source})") from None
    if args.runs is not None:
        check_limits(scenario.to_mapping(), f"{scenario.source} (--runs {args.runs})", limits)
    out, rrd = _outputs(args.out, args.rrd, scenario)
    kind = kind_named(scenario.kind)
    progress = _Progress(kind.steps(scenario), sys.stderr)
    try:
        results = run_scenario(scenario, progress.start, progress.advance)
    except ConfigError as err:
        raise scenario.attribute(err) from None
    judged = verdict(scenario, results)
    print(f"rapq-verify {__version__}: scenario {scenario.name} ({scenario.kind}) from {scenario.source}")
    print(f"  seed {scenario.seed}, runs {scenario.runs}, alpha {scenario.alpha:g}")
    for line in kind.summary(scenario, results):
        print("  " + line)
    _write_outputs(out, rrd, scenario, results)
    print(judged.summary)
    return judged.code


def _replay(args: argparse.Namespace) -> int:
    from .campaign import replay
    from .kinds import kind_of

    out, rrd = _outputs(args.out, args.rrd)
    again = replay(args.campaign_dir, args.run)
    judged = verdict(again.scenario, again.result)
    print(f"rapq-verify {__version__}: run {again.task.key} of the campaign in {args.campaign_dir}")
    print(f"  variant {again.task.variant} ({again.label}), seed {again.task.seed}")
    for line in kind_of(again.result).summary(again.scenario, again.result):
        print("  " + line)
    _write_outputs(out, rrd, again.scenario, again.result)
    if again.stored is None:
        print("the campaign has no record of this run yet")
    elif again.stored.get("summary") == judged.summary:
        print("the same verdict as the campaign's record")
    else:
        print(f"differs from the campaign's record: {again.stored.get('summary')}")
    print(judged.summary)
    return judged.code


#: Size estimates of the outputs, checked against the free space before any work [bytes].
REPORT_BYTES = 2 * 1024 ** 2
REPORT_BYTES_PER_RUN_S = 8 * 1024
RRD_BYTES_PER_RUN_S = 256 * 1024
RRD_BYTES = 1024 ** 2
CAMPAIGN_BYTES = 4 * 1024 ** 2
CAMPAIGN_BYTES_PER_RUN = 64 * 1024


def _run_seconds(scenario: "ScenarioFile | None") -> float:
    """Simulated seconds of all of a scenario's runs (both modes of Example 1; the three policies of Example 2)."""
    if scenario is None:
        return 0.0
    from .kinds import kind_named

    return kind_named(scenario.kind).run_time_s(scenario)


def _outputs(out_arg: str | None, rrd_arg: str | None,
             scenario: "ScenarioFile | None" = None) -> tuple[Path | None, Path | None]:
    """The ``--out`` directory of a run's report (not a campaign's) and the ``--rrd`` file, checked before any
    work: writable, on a directory that exists or can be made, with free space for their estimated size. The
    temporaries a killed earlier write left there (``.report.json.*.tmp``, ``.run.rrd.*.tmp``) are removed."""
    out = None if out_arg is None else Path(out_arg)
    rrd = None if rrd_arg is None else Path(rrd_arg)
    seconds = _run_seconds(scenario)
    if out is not None:
        _check_output_dir("--out", out)
        if (out / "campaign.json").exists():
            raise _BadInput(f"--out {out}: a campaign's directory (it holds campaign.json); write a run's report "
                            "elsewhere")
        _check_free_space("--out", out, REPORT_BYTES + REPORT_BYTES_PER_RUN_S * seconds)
    if rrd is not None:
        if rrd.is_symlink() and not rrd.exists():
            raise _BadInput(f"--rrd {rrd}: expected a file path (it is a dangling symbolic link)")
        if rrd.is_dir() or not rrd.parent.is_dir():
            raise _BadInput(f"--rrd {rrd}: expected a file path in an existing directory")
        if rrd.exists() and not rrd.is_file():
            raise _BadInput(f"--rrd {rrd}: expected a regular file path (it is a special file)")
        if not os.access(rrd.parent, os.W_OK | os.X_OK) or _read_only(rrd.parent):
            raise _BadInput(f"--rrd {rrd}: its directory {rrd.parent} is not writable")
        _check_free_space("--rrd", rrd.parent, RRD_BYTES + RRD_BYTES_PER_RUN_S * seconds)
    _remove_stale(out, rrd)
    return out, rrd


def _remove_stale(out: Path | None, rrd: Path | None) -> None:
    """Remove the temporaries of this command's outputs that a killed earlier write left behind."""
    patterns = []
    if out is not None and out.is_dir():
        patterns += [(out, ".report.json.*.tmp"), (out, ".report.html.*.tmp")]
    if rrd is not None:
        patterns.append((rrd.parent, f".{rrd.name}.*.tmp"))
    for directory, pattern in patterns:
        for stale in directory.glob(pattern):
            if stale.is_file() and not stale.is_symlink():
                stale.unlink(missing_ok=True)


def _read_only(directory: Path) -> bool:
    """Whether ``directory`` (or its nearest existing parent) is on a read-only file system (root ignores modes)."""
    while not directory.exists() and directory != directory.parent:
        directory = directory.parent
    try:
        return bool(os.statvfs(directory).f_flag & os.ST_RDONLY)
    except OSError:
        return False


def _check_free_space(option: str, where: Path, needed_bytes: float) -> None:
    from ._atomic import free_bytes

    free = free_bytes(where)
    if free is not None and free < needed_bytes:
        raise _BadInput(f"{option} {where}: not enough free space ({free / 1024 ** 2:.3g} MiB free, about "
                        f"{needed_bytes / 1024 ** 2:.3g} MiB needed for the outputs)")


def _write_outputs(out: Path | None, rrd: Path | None, scenario: "ScenarioFile", results: object) -> None:
    if out is not None:
        from .report import build_report, write_report   # matplotlib loads only when a report is written

        write_report(out, build_report(scenario, results))
        _WRITTEN.append(f"{out / 'report.html'} and {out / 'report.json'}")
        print(f"report: {out / 'report.html'} and {out / 'report.json'}")
    if rrd is not None:
        from .recording import write_recording           # rerun loads only when a recording is written

        write_recording(rrd, scenario, results)
        _WRITTEN.append(str(rrd))
        print(f"recording: {rrd}")


def _check_output_dir(option: str, out: Path) -> None:
    """Before any work: ``out`` is a writable directory, or can be made below a writable one."""
    if out.is_symlink() and not out.exists():
        raise _BadInput(f"{option} {out}: expected a directory (it is a dangling symbolic link)")
    if out.exists():
        if not out.is_dir():
            raise _BadInput(f"{option} {out}: expected a directory (it is a file)")
        if not os.access(out, os.W_OK | os.X_OK) or _read_only(out):
            raise _BadInput(f"{option} {out}: the directory is not writable")
        return
    parent = out.parent
    while not parent.exists() and parent != parent.parent:
        if parent.is_symlink():
            raise _BadInput(f"{option} {out}: {parent} is a dangling symbolic link")
        parent = parent.parent
    if not parent.is_dir():
        raise _BadInput(f"{option} {out}: cannot be made, {parent} is a file")
    if not os.access(parent, os.W_OK | os.X_OK) or _read_only(parent):
        raise _BadInput(f"{option} {out}: cannot be made, {parent} is not writable")


def _campaign(args: argparse.Namespace) -> int:
    from .campaign import load_campaign, run_campaign
    from .campaign.backends import Backend, default_workers
    from .kinds import kind_named

    from .campaign.backends import parse_address

    if args.scheduler is not None:
        parse_address(args.scheduler)                   # before anything is read or made
    spec = load_campaign(args.campaign, _limits(args, campaign=True))
    out = Path(args.out)
    _check_output_dir("--out", out)
    _check_free_space("--out", out, CAMPAIGN_BYTES + CAMPAIGN_BYTES_PER_RUN * spec.n_runs)
    backend: Backend
    if args.scheduler is not None:
        backend, where = "dask", f"Dask scheduler {args.scheduler}"
    elif (args.workers or default_workers(spec.n_runs)) == 1:
        backend, where = "serial", "this process"
    else:
        backend = "pool"
        where = f"a pool of {args.workers or default_workers(spec.n_runs)} processes"
    print(f"rapq-verify {__version__}: campaign {spec.name} from {spec.source}: {spec.n_runs} runs "
          f"({len(spec.variants)} variants x {spec.seeds} seeds) on {where}")
    state = {"done": 0, "total": spec.n_runs}
    progress: list[_Progress] = []

    def on_start(pending: int, skipped: int) -> None:
        state["done"] = skipped
        if skipped:
            print(f"  resuming in {out}: {skipped} finished runs kept, {pending} to run")
        if pending:
            progress.append(_Progress(pending, sys.stderr))
            progress[0].start("runs")

    def on_record(record: Mapping[str, Any]) -> None:
        state["done"] += 1
        if progress:
            progress[0].advance()

    try:
        outcome = run_campaign(spec, out, backend=backend, workers=args.workers, scheduler=args.scheduler,
                               on_start=on_start, on_record=on_record, connect_timeout_s=args.connect_timeout_s)
    except KeyboardInterrupt:
        _WRITTEN.append(f"{state['done']} of {state['total']} runs in {out / 'runs'} (rerun the same command to "
                        "resume)")
        raise
    timings = outcome.timings
    rate = f", {timings['runs_per_s']:.2f} runs/s" if timings.get("runs_per_s") else ""
    print(f"  executed {outcome.executed} runs, {outcome.skipped} already finished, in {timings['wall_s']:.1f} s{rate}")
    key, did = kind_named(outcome.report["scenario_kind"]).campaign.rate
    for row in outcome.report["variants"]:
        col = row[key]
        print(f"  {row['label']}: {col['k']}/{col['n']} {did}, Wilson [{col['wilson_low']:.3g}, "
              f"{col['wilson_high']:.3g}], {row['counts']['failed']} failed")
    print(f"report: {out / 'report.html'}, {out / 'report.json'}, {out / 'runs.csv'}, {out / 'timings.json'}")
    print(outcome.report["verdict"]["summary"])
    return outcome.code


def _report(args: argparse.Namespace) -> int:
    from .schemas import check_run_report, read_json

    out = Path(args.dir)
    if (out / "campaign.json").is_file():
        from .campaign import rerender

        print(f"report: {_rendering(out, lambda: rerender(out))}")
        return 0
    from .report import load_report, write_report

    if (out / "report.json").exists():        # the schema first: nothing crafted reaches the renderer
        check_run_report(str(out / "report.json"), read_json(out / "report.json", "a run's report.json"))
    report = load_report(out)
    _rendering(out, lambda: write_report(out, report))
    print(f"report: {out / 'report.html'}")
    return 0


def _rendering(out: Path, render: Callable[[], Any]) -> Any:
    """``render()``; a report.json that passed its schema and still cannot be drawn is bad input, named."""
    try:
        return render()
    except (KeyError, TypeError, ValueError, IndexError, AttributeError, OverflowError) as err:
        if isinstance(err, VerifyError):
            raise
        raise _BadInput(f"{out / 'report.json'}: not a report this version can draw ({type(err).__name__}: "
                        f"{' '.join(str(err).split())[:160]})") from err


_COMMANDS = {"plan": _plan, "init": _init, "scenarios": _scenarios, "run": _run, "campaign": _campaign,
             "replay": _replay, "report": _report}


#: Outputs completed by the current command (to say what an interruption left behind).
_WRITTEN: list[str] = []


class _Terminated(KeyboardInterrupt):
    """SIGTERM, delivered like Ctrl-C so that the writers' clean-up runs."""


def _on_sigterm(_signum: int, _frame: object) -> None:
    raise _Terminated()


def _bad_input(err: BaseException) -> int:
    print("rapq-verify: error: " + " ".join(str(err).split()), file=sys.stderr)
    return 2


def _layer_config_errors() -> tuple[type[BaseException], ...]:
    """The configuration errors of the layers (``hybrid``, ``reach``) that are loaded: an error of a
    layer that was never imported cannot have been raised, so --help never imports them."""
    found = []
    for module, name in (("hybrid.errors", "HybridConfigError"), ("reach.errors", "ReachConfigError")):
        loaded = sys.modules.get(module)
        if loaded is not None:
            found.append(getattr(loaded, name))
    return tuple(found)


def _internal_error(err: BaseException) -> int:
    """Exit 3: one line naming the error and where its traceback was saved."""
    text = "".join(traceback.format_exception(type(err), err, err.__traceback__))
    where = "not saved"
    try:
        fd, path = tempfile.mkstemp(prefix="rapq-verify-traceback-", suffix=".txt")
        with os.fdopen(fd, "w", encoding="utf-8") as out:
            out.write(f"rapq-verify {__version__}: {' '.join(sys.argv)}\n{text}")
        where = f"saved to {path}"
    except OSError as save:
        where = f"not saved ({save.strerror or save})"
    message = " ".join(str(err).split())[:300]
    print(f"rapq-verify: internal error: {type(err).__name__}{': ' + message if message else ''} "
          f"(traceback {where}; rerun with --debug to show it)", file=sys.stderr)
    return 3


def _environment_error(err: OSError) -> int:
    """Exit 2: an operating-system fault (disk full, read-only, not a directory...) with its path."""
    path = err.filename if err.filename is not None else ""
    reason = err.strerror or type(err).__name__
    print(f"rapq-verify: error: {path}{': ' if path else ''}{reason}", file=sys.stderr)
    return 2


def main(argv: Sequence[str] | None = None) -> int:
    """Run the CLI; returns the exit code.

    Exit codes: 0 verified, 1 a safety property violated, 2 bad input, solver failure or an
    environment fault (:class:`OSError`: a full disk, a read-only file system, a path that
    is not a directory; one line naming the path), 3 an internal error (one line; the
    traceback is saved to a temporary file the line names, or shown with ``--debug``),
    130 interrupted (SIGINT), 143 terminated (SIGTERM). No error is ever reported as a
    verdict. An interrupted command leaves no partial output (reports and recordings are
    written under temporary names and renamed) and says on stderr which outputs, if any,
    were completed.
    """
    try:
        args = _parser().parse_args(argv)
    except SystemExit as done:               # --help, --version, or a usage error (one line, code 2)
        return done.code if isinstance(done.code, int) else 2
    _WRITTEN.clear()
    previous = signal.signal(signal.SIGTERM, _on_sigterm) if threading.current_thread() is threading.main_thread() \
        else None
    try:
        return _COMMANDS[args.command](args)
    except (VerifyError, _BadInput) as err:
        return _bad_input(err)
    except KeyboardInterrupt as stop:
        name, code = ("SIGTERM", 143) if isinstance(stop, _Terminated) else ("SIGINT", 130)
        completed = "; completed before it: " + ", ".join(_WRITTEN) if _WRITTEN else ""
        print(f"rapq-verify: interrupted ({name}): no partial report or recording was left{completed}", file=sys.stderr)
        return code
    except OSError as err:
        if getattr(args, "debug", False):
            raise
        return _environment_error(err)
    except Exception as err:              # the contract: never a traceback, never a verdict
        if isinstance(err, _layer_config_errors()):          # the layers' bad input too
            return _bad_input(err)
        if getattr(args, "debug", False):
            raise
        return _internal_error(err)
    finally:
        if previous is not None:
            signal.signal(signal.SIGTERM, previous)


if __name__ == "__main__":  # pragma: no cover
    sys.exit(main())
