"""How fast the command line answers: ``--help``, ``run --help`` and ``scenarios`` against a bare
``python -c pass`` (the interpreter's own start), measured in the same run.

Prints medians and their ratio to the baseline. Usage: ``python bench/cli.py [--repeats N]``.
"""

from __future__ import annotations

import argparse
import subprocess
import sys

from _bench import median_s  # first: keeps bench/ off sys.path


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--repeats", type=int, default=15)
    args = parser.parse_args()

    def call(argv: list[str]) -> float:
        return median_s(lambda: subprocess.run(argv, check=True, capture_output=True), args.repeats)

    base = call([sys.executable, "-c", "pass"])
    print("| command | median [ms] | ratio to python -c pass |")
    print("|---|---|---|")
    print(f"| python -c pass (baseline) | {1e3 * base:.1f} | 1.00 |")
    for label, argv in (("rapq-verify --help", ["--help"]), ("rapq-verify run --help", ["run", "--help"]),
                        ("rapq-verify scenarios", ["scenarios"]),
                        ("python -c 'rapq_verify.kinds.kinds()' (the plug-ins and models load)", None)):
        command = [sys.executable, "-m", "rapq_verify", *argv] if argv is not None else \
            [sys.executable, "-c", "import rapq_verify.kinds as k; k.kinds()"]
        t = call(command)
        print(f"| {label} | {1e3 * t:.1f} | {t / base:.2f} |")


if __name__ == "__main__":
    main()
