"""The README's examples work as written: every command of its ``bash`` blocks (the set-up block
aside, which CI runs) and every ``python`` block, in order, in a fresh directory laid out as the
README assumes (``.venv/bin/rapq-verify`` and the repository's ``rapq_verify/`` files)."""

from __future__ import annotations

import os
import re
import stat
import subprocess
import sys
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[2]

#: Commands that cannot run here, each with the reason; the test checks that these are the only ones.
NOT_HERE = {".venv/bin/rerun run.rrd": "the Rerun viewer needs a screen",
            "--scheduler tcp://HOST:8786": "HOST is the reader's Dask scheduler"}


def _blocks(language: str) -> list[str]:
    text = (ROOT / "README.md").read_text(encoding="utf-8")
    text = re.sub(r"<!-- setup:begin -->.*?<!-- setup:end -->", "", text, flags=re.S)
    return re.findall(rf"^```{language}\n(.*?)^```", text, flags=re.S | re.M)


def _commands() -> list[str]:
    return [line for block in _blocks("bash") for line in block.splitlines()
            if line.strip() and not line.lstrip().startswith("#")]


def test_the_readme_has_examples_and_names_what_cannot_run_here() -> None:
    commands = _commands()
    assert len(commands) >= 15 and len(_blocks("python")) >= 2
    skipped = [c for c in commands if any(key in c for key in NOT_HERE)]
    assert len(skipped) == len(NOT_HERE), skipped
    assert all(c.startswith((".venv/bin/", "cp ")) for c in commands), commands


@pytest.fixture(scope="module")
def workdir(tmp_path_factory) -> tuple[Path, dict]:
    """A directory laid out as the README's root: ``.venv/bin/rapq-verify`` runs this checkout's CLI."""
    root = tmp_path_factory.mktemp("readme")
    bin_dir = root / ".venv" / "bin"
    bin_dir.mkdir(parents=True)
    for name, module in (("rapq-verify", "-m rapq_verify"), ("python", "")):
        script = bin_dir / name
        script.write_text(f"#!/bin/sh\nexec {sys.executable} {module} \"$@\"\n", encoding="utf-8")
        script.chmod(script.stat().st_mode | stat.S_IXUSR)
    (root / "rapq_verify").symlink_to(ROOT / "rapq_verify", target_is_directory=True)
    env = {**os.environ, "PYTHONPATH": str(ROOT), "MPLBACKEND": "Agg"}
    return root, env


def test_every_readme_command_works_as_written(workdir) -> None:
    root, env = workdir
    for command in _commands():
        if any(key in command for key in NOT_HERE):
            continue
        done = subprocess.run(["bash", "-euo", "pipefail", "-c", command], cwd=root, env=env, capture_output=True,
                              text=True, timeout=900)
        assert done.returncode == 0, f"{command}\nexit {done.returncode}\n{done.stdout[-2000:]}\n{done.stderr[-2000:]}"
    for name in ("out/report.html", "out2/report.json", "out3/report.html", "camp/report.html", "run42/report.json",
                 "run.rrd", "run42.rrd", "my_case.toml", "out1/report.html", "my_campaign.toml"):
        assert (root / name).is_file(), name


@pytest.mark.parametrize("index", range(len(_blocks("python"))))
def test_every_readme_python_block_runs(workdir, index) -> None:
    root, env = workdir
    code = _blocks("python")[index]
    done = subprocess.run([sys.executable, "-c", code], cwd=root, env=env, capture_output=True, text=True,
                          timeout=900)
    assert done.returncode == 0, f"{code}\n{done.stderr[-3000:]}"
    assert done.stdout.strip()                 # each block prints what it computed
