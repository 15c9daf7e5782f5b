"""Torch threads while ``learn()`` runs: one for small policies, which then run several times faster.

torch runs a thread per core by default. For the small policies here, the threads cost more than
they give (docs/algorithms.md, "Threads and progress"). ``torch.set_num_threads`` applies to the
whole process. So ``learn()`` sets it for its own duration, and restores the caller's count
when it returns or raises (:func:`use_threads`).

``num_threads`` (the algorithms' constructor argument):

- ``"auto"`` (default): one thread for a policy of at most :data:`SMALL_POLICY` parameters on
  the CPU, else torch's setting;
- an ``int >= 1``: that many threads while learning;
- ``None``: torch's setting, for a process that sets its threads itself (the ``sb3-eil``
  commands, from ``--num-threads``).
"""

from __future__ import annotations

from typing import Any, Literal

import torch as th

#: The most parameters (trainable or not) of a policy that ``"auto"`` trains on one thread.
SMALL_POLICY = 100_000

NumThreads = int | Literal["auto"] | None


def check_num_threads(num_threads: Any) -> None:
    """Raise unless ``num_threads`` is ``"auto"``, ``None`` or an integer ``>= 1``.

    :param num_threads: the algorithm's setting
    """
    whole = isinstance(num_threads, int) and not isinstance(num_threads, bool)
    if not (num_threads in ("auto", None) or (whole and num_threads >= 1)):
        raise ValueError(
            f"num_threads={num_threads!r}: use 'auto' (one torch thread for policies of at most "
            f"{SMALL_POLICY:,} parameters), an integer >= 1, or None (leave torch's setting)"
        )


def threads_for(num_threads: NumThreads, policy: th.nn.Module, device: th.device) -> int | None:
    """The torch threads ``learn()`` runs on, or ``None`` to leave torch's setting.

    :param num_threads: the algorithm's setting
    :param policy: the policy being trained
    :param device: its device
    """
    if num_threads != "auto":
        return num_threads
    small = sum(p.numel() for p in policy.parameters()) <= SMALL_POLICY
    return 1 if small and device.type == "cpu" else None


def use_threads(threads: int | None) -> int:
    """Run torch on ``threads`` threads (``None``: unchanged); return the count before, to restore.

    :param threads: from :func:`threads_for`
    """
    before = th.get_num_threads()
    if threads is not None and threads != before:
        th.set_num_threads(threads)
    return before
