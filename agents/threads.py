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

Cores have one meaning here: the cores this process may run on (:func:`available_cores`, its affinity mask
where the platform has one), which a container or ``taskset`` may make fewer than ``os.cpu_count()``. Every
thread count of gridnav is lowered to it (:func:`available_threads`, :func:`torch_threads`), and the VI kernel
runs on that many threads by default.

:func:`set_threads` (also ``agents.set_threads``) is the one call that sets them all for a script::

    import agents
    agents.set_threads(1)  # torch, the VI kernel, and OpenMP / BLAS / numba when they start
"""

from __future__ import annotations

import contextlib
import importlib
import os
import sys
import warnings
from typing import Iterator

from gridnav_env.checks import check_int

_REGISTERED = False

#: The threads :func:`set_threads` set (None: never called; the VI kernel then uses :func:`available_cores`).
_THREADS: int | None = None

#: The environment variables :func:`set_threads` sets, read by OpenMP, OpenBLAS, MKL and numba when they start.
THREAD_ENV_VARS = ("OMP_NUM_THREADS", "OPENBLAS_NUM_THREADS", "MKL_NUM_THREADS", "NUMBA_NUM_THREADS")


def available_cores() -> int:
    """The CPU cores this process may run on: its affinity where the platform has one, else all the machine's."""
    try:
        return max(1, len(os.sched_getaffinity(0)))
    except (AttributeError, OSError):  # macOS, Windows
        return max(1, os.cpu_count() or 1)


def _torch():
    """torch, imported when first needed: importing this module (``import agents``) must not import it."""
    return importlib.import_module("torch")


def available_threads(threads: int) -> int:
    """``threads`` lowered to the cores this process may use (:func:`available_cores`), with a warning when it is
    lowered."""
    cores = available_cores()
    if threads > cores:
        warnings.warn(f"threads={threads} is more than the {cores} CPU cores present; using {cores}", stacklevel=2)
        return cores
    return threads


@contextlib.contextmanager
def torch_threads(n: int | None) -> Iterator[None]:
    """Run the block with ``n`` torch threads (``None``: unchanged), then restore the previous number.

    ``n`` above the cores this process may use is lowered to them with a warning (:func:`available_threads`).
    """
    if n is None:
        yield
        return
    check_int("threads", n, minimum=1, allow_none=True)
    torch = _torch()
    previous = torch.get_num_threads()
    torch.set_num_threads(available_threads(int(n)))
    try:
        yield
    finally:
        torch.set_num_threads(previous)


def kernel_threads() -> int:
    """The threads of the VI kernel when its caller names none: :func:`set_threads`'s count, else
    :func:`available_cores`."""
    return available_cores() if _THREADS is None else min(_THREADS, available_cores())


def set_threads(n: int | None = None) -> int:
    """Set the threads of every pool gridnav's work runs on, in one call; return the count set.

    ``n`` (default: :func:`available_cores`) above the cores this process may use is lowered to them with a
    warning. It sets

    * torch's intra-op threads (``torch.set_num_threads``; torch is imported);
    * the threads of the VIN's numba kernel when a call names none (:func:`agents.vi_kernel.greedy_action_maps`,
      so every ``VINPolicy`` planning call);
    * the environment variables of :data:`THREAD_ENV_VARS`, which OpenMP, OpenBLAS, MKL and numba read when they
      start: libraries loaded after the call and processes started after it (``NUMBA_NUM_THREADS`` only while
      numba is not imported yet: numba refuses a change once its threads run).

    Children forked later still start torch on one thread (:func:`one_thread_in_forked_children`). The results
    of gridnav's planning do not depend on the count; training with torch does (the order of its sums).
    """
    global _THREADS
    count = available_cores() if n is None else n
    check_int("threads", count, minimum=1)
    count = available_threads(count)
    _torch().set_num_threads(count)
    for name in THREAD_ENV_VARS:
        if name != "NUMBA_NUM_THREADS" or "numba" not in sys.modules:
            os.environ[name] = str(count)
    _THREADS = count
    return count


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

__all__ = [
    "THREAD_ENV_VARS", "available_cores", "available_threads", "kernel_threads", "one_thread_in_forked_children",
    "set_threads", "torch_threads",
]
