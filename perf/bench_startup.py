"""How long ``sb3-eil --help`` takes, against the 0.5 s target; and what it costs to import torch.

Each command runs ``--repeats`` times in a fresh interpreter. The median wall time is printed,
with its ratio to :data:`TARGET`. ``python -c "import torch"`` is measured in the same run: the
floor that the parsers keep out of the start-up. ``tests/test_imports.py`` checks that
``--help`` and a usage error import no torch, SB3 or pygame.

Run: ``python perf/bench_startup.py [--repeats 5]``
"""

from __future__ import annotations

import argparse
import os
import statistics
import subprocess
import sys
import time
from pathlib import Path

#: The start-up target of ``sb3-eil --help``, in seconds.
TARGET = 0.5


def wall_time(command: list[str], repeats: int) -> float:
    """The median wall time of ``command`` over ``repeats`` runs, in seconds.

    :param command: the command's words
    :param repeats: runs
    """
    times = []
    for _ in range(repeats):
        start = time.perf_counter()
        subprocess.run(command, check=True, capture_output=True)
        times.append(time.perf_counter() - start)
    return statistics.median(times)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--repeats", type=int, default=5)
    args = parser.parse_args()
    script = Path(sys.executable).with_name("sb3-eil")
    cli = [str(script)] if script.is_file() and os.access(script, os.X_OK) else [sys.executable, "-m", "sb3_eil"]
    cases = {
        "sb3-eil --help": [*cli, "--help"],
        "sb3-eil train --help": [*cli, "train", "--help"],
        "python -c 'import torch'": [sys.executable, "-c", "import torch"],
    }
    for name, command in cases.items():
        seconds = wall_time(command, args.repeats)
        print(f"{name}: {seconds:.2f} s, {seconds / TARGET:.2f} x the {TARGET} s target (median of {args.repeats})")


if __name__ == "__main__":
    main()
