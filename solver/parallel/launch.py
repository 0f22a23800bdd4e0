"""Start a Python module under the MPI of the installed ``mpich`` wheel.

Two platform facts shape this (see docs/internals.md):
- the ``mpiexec`` to use is the one beside ``sys.executable``; a system ``mpiexec`` of
  another MPI fails with these wheels. ``SEGSIM_MPIEXEC`` names another one explicitly
  (a wrapper, say); either way a missing one is :class:`MpiexecNotFound`;
- MPICH busy-polls, so with more ranks than cores every rank must yield
  (``MPIR_CVAR_ENABLE_HEAVY_YIELD=1``; ``SEGSIM_MPI_HEAVY_YIELD=1`` forces it, ``=0``
  forbids it), and numba threads per rank are capped so that ranks x threads <= cores.

Signals: ``mpiexec`` runs in a session of its own, so a Ctrl-C at the terminal reaches
only the calling process, which passes exactly one SIGINT on to ``mpiexec``; Hydra forwards
that to every rank (each rank is in a session of its own too). A second Ctrl-C sends a
second SIGINT, which Hydra takes as "abort now". SIGTERM and SIGHUP of the calling process
are passed on as SIGTERM the same way (in the main thread). See :func:`run_mpi`.
"""

from __future__ import annotations

import contextlib
import os
import signal
import subprocess
import sys
import threading
from collections.abc import Iterator
from pathlib import Path

_INHERITED_MPI_PREFIXES = ("PMI_", "PMIX_", "HYDRA_", "OMPI_", "MPIR_CVAR_")
MPIEXEC_ENV = "SEGSIM_MPIEXEC"
# After a timeout: SIGTERM (Hydra passes it on and cleans up), then this long (s) to go.
_TERM_GRACE = 10.0


class MpiexecNotFound(FileNotFoundError):
    """No usable ``mpiexec``: the message says where it was looked for and how to fix it."""


class MpiInterrupted(KeyboardInterrupt):
    """A signal (``signum``: SIGINT, SIGTERM or SIGHUP) arrived while :func:`run_mpi`
    waited; it was passed on to the ranks and they stopped.

    ``returncode`` is mpiexec's exit code then, ``stdout``/``stderr`` what was captured
    (``None`` without ``capture``).
    """

    def __init__(self, signum: int, returncode: int | None, stdout: str | None,
                 stderr: str | None):
        super().__init__(f"{signal.Signals(signum).name}; mpiexec exit {returncode}")
        self.signum, self.returncode, self.stdout, self.stderr = (signum, returncode,
                                                                  stdout, stderr)


class _Signalled(BaseException):
    def __init__(self, signum: int):
        super().__init__(signum)
        self.signum = signum


@contextlib.contextmanager
def _termination_raises() -> Iterator[None]:
    """While waiting: SIGTERM and SIGHUP raise :class:`_Signalled` (SIGINT raises
    KeyboardInterrupt anyway). Only in the main thread, where Python runs handlers."""
    if threading.current_thread() is not threading.main_thread():
        yield
        return

    def handler(signum: int, frame: object) -> None:
        raise _Signalled(signum)

    old = {sig: signal.signal(sig, handler) for sig in (signal.SIGTERM, signal.SIGHUP)}
    try:
        yield
    finally:
        for sig, h in old.items():
            signal.signal(sig, h)


def mpiexec_path() -> str:
    """The ``mpiexec`` to use: ``$SEGSIM_MPIEXEC`` if set, else the one beside
    ``sys.executable`` (the ``mpich`` wheel's).

    Raises
    ------
    MpiexecNotFound
        if that file does not exist or is not executable.
    """
    override = os.environ.get(MPIEXEC_ENV)
    if override:
        candidate, where = Path(override), f"{MPIEXEC_ENV}={override}"
        fix = f"point {MPIEXEC_ENV} at an existing mpiexec, or unset it"
    else:
        candidate, where = Path(sys.executable).parent / "mpiexec", f"beside {sys.executable}"
        fix = "install the 'mpich' wheel (pip install mpich) into this environment"
    if not candidate.is_file():
        raise MpiexecNotFound(f"no mpiexec {where}; {fix}")
    if not os.access(candidate, os.X_OK):
        raise MpiexecNotFound(f"mpiexec {where} is not executable; {fix}")
    return str(candidate)


#: Numba threads per rank for every launch from this process and its children (a sweep
#: task running beside others on one worker sets it to its own share of the cores).
THREADS_ENV = "SEGSIM_THREADS_PER_RANK"


def mpi_env(ranks: int, threads_per_rank: int | None = None) -> dict[str, str]:
    """Environment for ``ranks`` MPI processes on this machine.

    Numba threads per rank: ``threads_per_rank``, else ``$SEGSIM_THREADS_PER_RANK``, else
    the cores divided among the ranks.
    """
    env = {k: v for k, v in os.environ.items() if not k.startswith(_INHERITED_MPI_PREFIXES)}
    cores = os.cpu_count() or 1
    if threads_per_rank is None and os.environ.get(THREADS_ENV, "").isdigit():
        threads_per_rank = max(1, int(os.environ[THREADS_ENV]))
    if threads_per_rank is None:
        threads_per_rank = max(1, cores // ranks)
    env["NUMBA_NUM_THREADS"] = str(threads_per_rank)
    env["OMP_NUM_THREADS"] = str(threads_per_rank)
    # SEGSIM_MPI_HEAVY_YIELD=1 forces yielding, e.g. on a machine shared with other jobs.
    forced = os.environ.get("SEGSIM_MPI_HEAVY_YIELD")
    if forced == "1" or (forced is None and ranks * threads_per_rank > cores):
        env["MPIR_CVAR_ENABLE_HEAVY_YIELD"] = "1"
    return env


def _wait_after_signal(proc: subprocess.Popen, signum: int
                      ) -> tuple[str | None, str | None]:
    """Pass ``signum`` on to mpiexec (SIGHUP as SIGTERM) and wait for it to exit; a further
    signal passes another (Hydra aborts the ranks on a second SIGINT), a third kills
    mpiexec outright."""
    forward = signal.SIGINT if signum == signal.SIGINT else signal.SIGTERM
    sent = 0
    while True:
        if sent < 2:
            proc.send_signal(forward)
        else:
            proc.kill()
        sent += 1
        try:
            return proc.communicate()
        except (KeyboardInterrupt, _Signalled):
            continue


def _stop(proc: subprocess.Popen) -> None:
    """SIGTERM to mpiexec (Hydra passes it on to the ranks), SIGKILL if it outlives
    ``_TERM_GRACE``; so that giving up on a run never leaves its ranks behind."""
    proc.terminate()
    try:
        proc.communicate(timeout=_TERM_GRACE)
    except subprocess.TimeoutExpired:
        proc.kill()
        proc.communicate()


def run_mpi(module_args: list[str], ranks: int, *, timeout: float | None = None,
            threads_per_rank: int | None = None, check: bool = True,
            capture: bool = True, env: dict[str, str] | None = None
            ) -> subprocess.CompletedProcess:
    """Run ``python -m <module_args...>`` on ``ranks`` MPI ranks and wait for it.

    Parameters
    ----------
    timeout : s; on expiry mpiexec gets SIGTERM (it stops the ranks), then SIGKILL, and
        ``subprocess.TimeoutExpired`` is raised
    check : raise ``RuntimeError`` (with the output) on a non-zero exit
    capture : capture stdout and stderr (as text) instead of passing them through
    env : variables to set in the ranks' environment, over this process's

    Raises
    ------
    MpiexecNotFound
        before anything starts, if there is no mpiexec (:func:`mpiexec_path`).
    MpiInterrupted
        on SIGINT (Ctrl-C), SIGTERM or SIGHUP while waiting: the signal was passed on
        (module docstring) and the ranks stopped.
    """
    cmd = [mpiexec_path(), "-n", str(ranks), sys.executable, "-m", *module_args]
    pipe = subprocess.PIPE if capture else None
    # A session of its own: only we pass signals on, once (module docstring); no stdin,
    # which mpiexec would otherwise read from a terminal it no longer owns.
    proc = subprocess.Popen(cmd, env={**mpi_env(ranks, threads_per_rank), **(env or {})},
                            stdin=subprocess.DEVNULL,
                            stdout=pipe, stderr=pipe, text=True, start_new_session=True)
    with proc, _termination_raises():
        try:
            out, err = proc.communicate(timeout=timeout)
        except (KeyboardInterrupt, _Signalled) as exc:
            signum = exc.signum if isinstance(exc, _Signalled) else signal.SIGINT
            out, err = _wait_after_signal(proc, signum)
            raise MpiInterrupted(signum, proc.returncode, out, err) from None
        except BaseException:   # the timeout, or anything raised in us (pytest-timeout)
            _stop(proc)
            raise
    result = subprocess.CompletedProcess(cmd, proc.returncode, out, err)
    if check and result.returncode != 0:
        raise RuntimeError(
            f"MPI run failed ({result.returncode}): {' '.join(cmd)}\n"
            f"--- stdout ---\n{result.stdout}\n--- stderr ---\n{result.stderr}"
        )
    return result
