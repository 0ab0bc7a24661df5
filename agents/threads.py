"""Threads and processes: what gridnav does so that ordinary RL scripts can fork, and the advice for torch.

gridnav's own parallel work is the VI kernel's (:func:`agents.vi_kernel.greedy_action_maps`): plain
Python threads that release the GIL while the compiled kernel runs and sleep between calls (they never
spin), so they take nothing from a user's torch code between two planning calls, they may be called
from several threads at once, and a forked child starts threads of its own.

torch's intra-op pool is GNU OpenMP on Linux, which cannot be used in a child forked after the parent
used it with more than one thread: the child's first parallel torch operation waits forever for pool
threads that do not exist there. That is the order of an ordinary RL script (train or load a model, then
evaluate in ``AsyncVectorEnv`` or ``SubprocVecEnv`` workers, which fork by default on Linux), and the
workers of a victim or a learned detector run torch. So importing :mod:`agents` registers a fork handler
that sets torch to one thread in every forked child (:func:`one_thread_in_forked_children`), as torch's
own ``DataLoader`` does for its workers; a worker that wants more may call ``torch.set_num_threads``
itself. ``forkserver`` and ``spawn`` children start a fresh interpreter and keep torch's default.

Advice for what is torch's, in one process (measured in the README's performance notes): small
networks such as SB3's ``MlpPolicy`` and the VIN run fastest with ``torch.set_num_threads(1)``; torch's
default of one thread per core makes each small operation wait on the pool, and on a loaded machine it
can be many times slower. The ``gridnav`` command line sets one thread unless ``--threads`` says more.
"""

from __future__ import annotations

import os
import sys

_REGISTERED = False


def available_cores() -> int:
    """The CPU cores this process may run on: its affinity where the platform has one, else all the machine's."""
    try:
        return max(1, len(os.sched_getaffinity(0)))
    except (AttributeError, OSError):  # macOS, Windows
        return max(1, os.cpu_count() or 1)


def _child_after_fork() -> None:
    # Only a parent that imported torch can have used its pool; one that did not forks a child with no torch in it,
    # which starts a fresh pool if it imports torch. Reading sys.modules keeps ``import agents`` free of torch.
    torch = sys.modules.get("torch")
    if torch is not None and torch.get_num_threads() > 1:
        torch.set_num_threads(1)


def one_thread_in_forked_children() -> None:
    """Make every child forked from now on run torch on one thread (idempotent; done on ``import agents``).

    Imports nothing: the handler looks for torch among the modules the forking process has loaded.
    """
    global _REGISTERED
    if not _REGISTERED and hasattr(os, "register_at_fork"):
        os.register_at_fork(after_in_child=_child_after_fork)
        _REGISTERED = True


one_thread_in_forked_children()

__all__ = ["available_cores", "one_thread_in_forked_children"]
