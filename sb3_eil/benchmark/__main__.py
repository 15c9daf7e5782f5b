"""``python -m sb3_eil.benchmark [ARGS]``: the same as ``sb3-eil benchmark [ARGS]``."""

import sys

from sb3_eil.cli import main

main(["benchmark", *sys.argv[1:]])
