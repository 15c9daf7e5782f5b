"""``python -m sb3_eil``: the ``sb3-eil`` command."""

from sb3_eil.cli import main

main()
