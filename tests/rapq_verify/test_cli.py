"""The command line and the README's promise of two set-up commands."""

from __future__ import annotations

import re
import subprocess
import sys
from pathlib import Path

from rapq_verify.cli import main

ROOT = Path(__file__).resolve().parents[2]


def test_plan_prints_the_plan_and_its_certificate(capsys) -> None:
    assert main(["plan"]) == 0
    out = capsys.readouterr().out
    assert "11 x 39 grid" in out and "ends: goal" in out
    bound = float(re.search(r"\(([0-9.e+-]+) relative\)", out).group(1))
    assert bound <= 1e-8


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
    assert "rapq-verify plan" in commands[0] and "pytest" in commands[1]
    assert "README.md" in (ROOT / ".ci" / "run").read_text()
