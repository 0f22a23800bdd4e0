"""``segsim run CASE.toml [--ranks N] [--out DIR] [--resume]``: validate, then run under MPI.

The case is validated completely (schema, cross-field checks, output directory policy)
before anything is written; an invalid case prints one error naming the file and the field,
and returns 2 with nothing created. A valid case is run by ``python -m solver.cases.worker``
on N ranks (always through ``mpiexec``, also for N = 1, so that there is one code path); the
workers' stderr, where rank 0 draws the progress bar, is passed straight through.

Output directory policy
-----------------------
The directory may not exist yet (it is created), may be empty, or may hold a previous run
of *the same case* — its ``case.toml`` describes the same physics (every field but
``[output]``, ``run.ranks`` and ``case.description``). A previous run is replaced: its
``particles.h5``, ``particles.h5.partial`` and ``summary.json`` are removed when the new
run starts, and a note says so. Any other non-empty directory is refused (exit 2), so
results of another case or unrelated files are never overwritten. Other files in a previous
run's directory are left alone.

A previous run of the same case that did not finish (no ``particles.h5``) but left a
``checkpoint.h5`` is not replaced: the message suggests ``--resume``, which continues it from
that checkpoint (docs/cli.md, "Checkpoints and --resume"), or removing the checkpoint.

A directory holding nothing but the ``error.json`` of a start that failed before it wrote
anything else (and the lock file of a killed run) counts as empty. ``error.json``
(:mod:`solver.io.errors`) is removed when a run starts writing, so it always describes the
last start, never an earlier one.

One live run per directory: before anything else, a directory whose run is still going
(its lock, :mod:`solver.io.runlock`, held by the launcher, mpiexec or a rank) is refused
with exit 4, naming the process; then, once the case and the directory are accepted, this
process takes the lock and passes it on to mpiexec and the ranks, and removes it when they
are gone. The ranks die with this process, however it dies
(:func:`solver.parallel.launch.run_mpi`), so the lock never outlives a run for long.

Exit codes (docs/cli.md): 0 done; 1 the run failed (reason in ``DIR/error.json``); 2 invalid
case or options, nothing written; 3 MPI cannot be started (no ``mpiexec``), nothing
written; 4 the output directory's run is still going, nothing done; 130 / 143 interrupted
by SIGINT (Ctrl-C) / SIGTERM, output resumable from its last checkpoint.
"""

from __future__ import annotations

import json
import os
import re
import signal
import socket
import subprocess
import sys
import threading
import time
from collections.abc import Callable
from importlib import resources
from pathlib import Path
from typing import Any

from solver.cases.exits import (
    EXIT_BUSY,
    EXIT_FAILED,
    EXIT_INVALID,
    EXIT_NO_MPI,
    EXIT_OK,
    INTERRUPTED,
    signal_exit,
)
from solver.cases.schema import CaseError, CaseSpec, case_ranks, load_case
from solver.io import checkpoint as ckpt
from solver.io import errors, runlock
from solver.io import snapshots as snap
from solver.io.rundir import RUN_LOCK, RunDirectory

#: The pid of the process that started this ``segsim run`` and that may die without
#: stopping it (a Dask worker, killed): when it is gone, the run stops as on SIGTERM.
PARENT_ENV = "SEGSIM_PARENT_PID"


def resolve_case_path(path: str | os.PathLike[str]) -> Path:
    """The case file: ``path`` itself, or for a bare name a case shipped with segsim.

    ``segsim run settling_bed`` (or ``settling_bed.toml``) finds
    ``solver/cases/settling_bed.toml`` when no such file is in the working directory.
    """
    p = Path(path)
    if p.exists() or len(p.parts) != 1 or p.suffix not in ("", ".toml"):
        return p
    packaged = resources.files("solver.cases") / f"{p.stem}.toml"
    return Path(str(packaged)) if packaged.is_file() else p


def resolve_output_dir(spec: CaseSpec, out: str | os.PathLike[str] | None) -> Path:
    """``--out``, else ``[output] dir``, else ``runs/<case.name>``; relative to the cwd."""
    if out is not None:
        return Path(out).absolute()
    if spec.output.dir is not None:
        return Path(spec.output.dir).absolute()
    return (Path("runs") / spec.case.name).absolute()


def check_output_dir(out_dir: Path, spec: CaseSpec, source: str) -> str:
    """Apply the output directory policy (module docstring) without writing anything.

    Returns
    -------
    "new" (does not exist), "empty", or "rerun" (a previous run of the same case).

    Raises
    ------
    CaseError
        if ``out_dir`` is a file, or a non-empty directory that is not a run of this case.
    """
    if not out_dir.exists():
        # The nearest existing ancestor must be a directory, or mkdir fails mid-run.
        parent = out_dir.parent
        while not parent.exists() and parent != parent.parent:
            parent = parent.parent
        if not parent.is_dir():
            raise CaseError(f"{source}: output: cannot create {out_dir}: {parent} is not a "
                            "directory")
        return "new"
    if not out_dir.is_dir():
        raise CaseError(f"{source}: output: {out_dir} exists and is not a directory; give "
                        "another --out or [output] dir")
    if all(errors.is_error_file(p.name) or p.name == RUN_LOCK for p in out_dir.iterdir()):
        # nothing, or only the report of a start that failed early, or the lock of a
        # killed run (or of this start: the worker checks again while the launcher holds it)
        return "empty"
    run_dir = RunDirectory(out_dir)
    previous = run_dir.case_copy
    if previous.is_file():
        try:
            same = load_case(previous).physics() == spec.physics()
        except CaseError:
            same = False
        if same:
            checkpoint = run_dir.checkpoint
            if checkpoint.is_file() and not run_dir.particles.exists():
                # An unfinished run that can be continued: never thrown away by accident.
                try:
                    at = f" at t = {ckpt.read_checkpoint_meta(checkpoint)['time']:.6g} s"
                except ValueError:
                    at = ""
                raise CaseError(f"{source}: output: {out_dir} holds an unfinished run of "
                                f"case {spec.case.name!r}, checkpointed{at}: add --resume "
                                f"to continue it, or remove {checkpoint} to start again")
            return "rerun"
        why = f"holds a run of a different case ({previous} differs from {source})"
    else:
        why = f"has no {previous.name}, so it is not a segsim run"
    raise CaseError(f"{source}: output: {out_dir} is not empty and {why}; give another --out "
                    "or remove it (only a previous run of the same case is replaced)")


def _differing(a: Any, b: Any, path: str = "") -> list[str]:
    """Dotted paths at which two nested dicts/lists (case physics) differ."""
    if isinstance(a, dict) and isinstance(b, dict):
        return [d for k in sorted(set(a) | set(b))
                for d in _differing(a.get(k), b.get(k), f"{path}.{k}" if path else k)]
    if isinstance(a, list) and isinstance(b, list) and len(a) == len(b):
        return [d for i, (x, y) in enumerate(zip(a, b, strict=True))
                for d in _differing(x, y, f"{path}[{i}]")]
    return [] if a == b else [path or "(top level)"]


#: The fields that say when a run ends: the only ones ``--resume`` may change (a finished
#: run is extended, an unfinished one given another end).
END_FIELDS = ("run.periods", "run.end_time")


def _set_keys(overrides: dict[str, Any], fields: list[str]) -> list[str]:
    """The ``--set`` items whose key names one of ``fields`` (``species[*].x`` names
    ``species[1].x``), as ``KEY=VALUE``."""
    hits = []
    for key, value in overrides.items():
        pattern = re.escape(key).replace(r"\[\*\]", r"\[\d+\]")
        if any(re.fullmatch(pattern, f) for f in fields):
            hits.append(f"{key}={value!r}")
    return hits


def check_resume(out_dir: Path, spec: CaseSpec, source: str,
                 overrides: dict[str, Any] | None = None,
                 file_spec: CaseSpec | None = None) -> dict[str, Any]:
    """Check that ``out_dir`` holds a run of this case to resume (read-only): an unfinished
    one from its last checkpoint, or a finished one (run to a set end, which keeps a
    checkpoint there) to extend to the case's later end.

    ``overrides`` and ``file_spec``: the ``--set`` items and the case file alone, so that a
    case that differs from the checkpoint's only by a ``--set`` is refused naming it.

    Returns
    -------
    The checkpoint's attributes (time, step, n_snapshots, ...).

    Raises
    ------
    CaseError
        no checkpoint, an unreadable one, one of another case (a case may differ from the
        checkpoint's in its end alone, :data:`END_FIELDS`), an end not after the
        checkpoint, another time step, or no snapshot file holding the snapshots written
        before the checkpoint.
    """
    from solver.cases.setup import time_steps

    run_dir = RunDirectory(out_dir)
    checkpoint = run_dir.checkpoint
    finished = run_dir.summary.is_file()
    if not checkpoint.is_file():
        why = ("the run finished without keeping one at its end (a settle, or a run of an "
               "earlier segsim), so it cannot be extended; run it again with the later end"
               if finished else "the run never started, or stopped before its first "
               "checkpoint; run without --resume to start it")
        raise CaseError(f"{source}: --resume: no checkpoint to resume from ({checkpoint} "
                        f"does not exist: {why})")
    try:
        meta = ckpt.read_checkpoint_meta(checkpoint)
    except ValueError as exc:
        raise CaseError(f"{source}: --resume: {exc}") from None
    try:
        stored = json.loads(meta["case_physics"])
        diff = [d for d in _differing(stored, spec.physics()) if d not in END_FIELDS]
    except (KeyError, ValueError):   # no readable identity: the digest alone decides
        stored = None
        diff = [] if meta.get("case_hash") == ckpt.case_identity(spec.physics())[1] \
            else ["(the case's digest)"]
    if diff:
        where = f"differs in {', '.join(diff)}"
        mine = None if file_spec is None or stored is None else \
            [d for d in _differing(stored, file_spec.physics()) if d not in END_FIELDS]
        if overrides and mine == []:   # the file is the checkpoint's case: --set is not
            given = _set_keys(overrides, diff) or [f"{k}={v!r}" for k, v in overrides.items()]
            raise CaseError(f"{source}: --resume: {' '.join(f'--set {g}' for g in given)} "
                            f"makes the case another than the one checkpointed in "
                            f"{checkpoint} ({where}); --resume may change only the end "
                            f"({' or '.join(END_FIELDS)}): drop that --set, or give "
                            "another --out")
        raise CaseError(f"{source}: --resume: {checkpoint} belongs to another case, "
                        f"{meta.get('case_name', '?')!r} ({where}); resume with the case file "
                        "it was run with, or give another --out")
    at = float(meta["time"])
    step = time_steps(spec)
    dt = step[1] if step[1] is not None else step[0]
    if not spec.target_time > at + 0.5 * dt:
        when = f"t/T = {at / spec.period:.6g}" if spec.period else f"t = {at:.6g} s"
        what = (f"the run finished at {when}: give a later end to extend it (--set "
                f"{END_FIELDS[0] if spec.period else END_FIELDS[1]}=...)" if finished else
                f"its checkpoint is at {when}, at or after the case's end")
        raise CaseError(f"{source}: --resume: {what}")
    if meta["dt"] != dt:
        if stored is not None and _differing(stored, spec.physics()):   # the end moved
            why = (" (the new end moves the liquid step, which is fitted to land on every "
                   "output time and on the end); give an end that the checkpoint's step "
                   "divides")
        else:
            why = (" (a default dt of another segsim version?); resume with the version "
                   "that started it, or run without --resume to start again")
        raise CaseError(f"{source}: run.dt: --resume: the checkpoint was run with dt = "
                        f"{meta['dt']!r} s, this case now gives {dt!r} s{why}")
    particles = run_dir.particles if finished else run_dir.partial(run_dir.particles)
    if not particles.is_file():
        raise CaseError(f"{source}: --resume: {particles} is missing, so the snapshots before "
                        f"the checkpoint are lost; run without --resume to start again")
    try:
        n_written = len(snap.snapshot_times(particles))
    except Exception as exc:   # h5py raises OSError, KeyError, RuntimeError, ... on damage
        if "unable to lock file" in str(exc):
            # HDF5's own lock: a process still has it open (a run of an older segsim, which
            # took no run.lock; or one started by hand). Not damage: do not suggest a restart.
            raise CaseError(f"{source}: --resume: {particles} is open in another process "
                            f"({exc}); is a run still writing into {out_dir}? Stop it first"
                            ) from None
        raise CaseError(f"{source}: --resume: {particles} is unreadable ({exc}); run without "
                        "--resume to start again") from None
    if n_written < int(meta["n_snapshots"]):
        raise CaseError(f"{source}: --resume: {particles} holds {n_written} snapshots, fewer "
                        f"than the {meta['n_snapshots']} written before the checkpoint")
    return meta


def reopen_output_dir(out_dir: Path, case_path: str | os.PathLike[str]) -> None:
    """A finished run's outputs back under their unfinished names, so that a run resumed
    from its end checkpoint extends them as it would an unfinished run's: the snapshot
    files renamed to ``.partial`` (the resumed writers cut them back to the checkpoint),
    ``summary.json`` removed (written again at the end), the case copy replaced by the
    case as run now (its later end). Call only after :func:`check_resume` accepted it."""
    run_dir = RunDirectory(out_dir)
    for path in (run_dir.particles, run_dir.field_snapshots):
        if path.is_file():
            os.replace(path, run_dir.partial(path))
    run_dir.summary.unlink(missing_ok=True)
    snap.write_text_atomic(run_dir.case_copy, Path(case_path).read_text(encoding="utf-8"))


def prepare_output_dir(out_dir: Path, case_path: str | os.PathLike[str]) -> None:
    """Create ``out_dir``, remove a previous run's outputs, copy the case file in.

    Call only after :func:`check_output_dir` accepted the directory.
    """
    out_dir.mkdir(parents=True, exist_ok=True)
    run_dir = RunDirectory(out_dir)
    for path in run_dir.outputs():
        path.unlink(missing_ok=True)
    errors.remove_error(out_dir)
    target = run_dir.case_copy
    src = Path(case_path)
    if not (target.exists() and os.path.samefile(src, target)):
        snap.write_text_atomic(target, src.read_text(encoding="utf-8"))


def run_case_file(path: str | os.PathLike[str], ranks: int | None = None,
                  out: str | os.PathLike[str] | None = None, resume: bool = False,
                  overrides: dict[str, Any] | None = None,
                  finished: Callable[[Path], None] | None = None) -> int:
    """Validate a case file, then run it on ``ranks`` MPI ranks.

    Parameters
    ----------
    path : the ``CASE.toml``, or the bare name of a case shipped with segsim
    ranks : MPI ranks; default ``run.ranks`` of the case, else 2 capped at the core count
        (:func:`~solver.cases.schema.case_ranks`, the rule sweeps and the service follow)
    out : output directory; default ``[output] dir``, else ``runs/<case.name>``
    resume : continue the unfinished run in the output directory from its checkpoint
        (any rank count), instead of starting afresh
    overrides : fields set by dotted name (``--set drive.u0=0.2``), validated with the
        file; the case the run uses (and copies into the output directory) is the file
        with these set
    finished : called with the output directory once the run finished (exit 0): what the
        caller does with the results (``segsim run`` draws the figures)

    Returns
    -------
    Exit code: 0 done, 2 invalid case or options (nothing written), 1 the run failed (the
    reason in ``error.json``; a ``particles.h5.partial`` may remain, readable up to its last
    snapshot), 3 no ``mpiexec`` (nothing written), 4 a run of the output directory is still
    going (nothing done; the message names its pid and host), 130 / 143 interrupted by
    SIGINT / SIGTERM (resumable from the last checkpoint, if one was written).
    """
    path = resolve_case_path(path)
    file_spec = None
    try:
        if overrides:
            from solver.cases.schema import apply_overrides, parse_case, read_case_data

            data = apply_overrides(read_case_data(path), overrides, str(path))
            spec = parse_case(data, f"{path} with --set", ranks=ranks)
            file_spec = _file_alone(path)
        else:
            spec = load_case(path, ranks=ranks)
        n = case_ranks(spec, ranks)
        out_dir = resolve_output_dir(spec, out)
    except CaseError as exc:
        print(exc, file=sys.stderr)
        return EXIT_INVALID
    # First: a run still going there would make every check below misread its open files
    # (HDF5 refuses to open them: "unable to lock file").
    busy = runlock.holder(out_dir) if out_dir.is_dir() else None
    if busy is not None:
        return _busy(path, out_dir, busy, resume)
    try:
        if resume:
            meta = check_resume(out_dir, spec, f"{path} with --set" if overrides else str(path),
                                overrides, file_spec)
            status = "resume"
        else:
            status = check_output_dir(out_dir, spec, str(path))
    except CaseError as exc:
        print(exc, file=sys.stderr)
        return EXIT_INVALID
    if status == "resume" and RunDirectory(out_dir).summary.is_file():
        print(f"segsim: extending the finished run of case {spec.case.name!r} from its end "
              f"at t = {meta['time']:.6g} s (step {meta['step']}) to t = "
              f"{spec.target_time:.6g} s", file=sys.stderr)
    elif status == "resume":
        print(f"segsim: resuming case {spec.case.name!r} from its checkpoint at t = "
              f"{meta['time']:.6g} s (step {meta['step']})", file=sys.stderr)
    elif status == "rerun":
        print(f"segsim: {out_dir} holds a previous run of case {spec.case.name!r}: "
              "replacing its results", file=sys.stderr)
    from solver.parallel.launch import MpiexecNotFound, MpiInterrupted, mpiexec_path, run_mpi

    try:
        mpiexec_path()
    except MpiexecNotFound as exc:
        print(f"segsim: cannot start MPI: {exc}", file=sys.stderr)
        return EXIT_NO_MPI
    try:
        # Held by us, mpiexec and every rank (inherited): for as long as any of them lives.
        lock = runlock.RunLock.acquire(out_dir)
    except runlock.RunBusy as exc:   # another start got there after our first look
        return _busy(path, out_dir, exc.holder, resume)
    print(f"segsim: case {spec.case.name!r} from {path} ({spec.n_particles} particles) on "
          f"{n} rank(s) -> {out_dir}", file=sys.stderr, flush=True)
    from solver.cases.setup import moved_steps, steps_note

    moved = moved_steps(file_spec, spec) if file_spec is not None else None
    if moved:
        print(f"segsim: with --set, {moved}", file=sys.stderr, flush=True)
    note = steps_note(spec)
    if note is not None:
        print(f"segsim: {note}", file=sys.stderr, flush=True)
    launched = time.time()
    _stop_with_parent()
    effective = None
    if overrides:
        import tempfile

        from solver.cases.schema import dump_toml

        # the worker reads (and copies into the output directory) the case as run
        effective = Path(tempfile.mkdtemp(prefix="segsim-case-")) / Path(path).name
        effective.write_text(dump_toml(data), encoding="utf-8")
        os.environ["SEGSIM_CASE_LABEL"] = f"{path} with --set"   # for the ranks' messages
        path = effective
    outcome: subprocess.CompletedProcess | BaseException
    try:
        with lock:   # released (the file removed) before anything below looks at out_dir
            try:
                outcome = run_mpi(["solver.cases.worker", str(Path(path).absolute()),
                                   "--out", str(out_dir), *(["--resume"] if resume else [])],
                                  n, check=False, capture=False, pass_fds=(lock.fd,))
            except (OSError, MpiInterrupted) as exc:   # MpiexecNotFound is an OSError
                outcome = exc
    finally:
        if effective is not None:   # the output directory holds its copy
            import shutil

            shutil.rmtree(effective.parent, ignore_errors=True)
            os.environ.pop("SEGSIM_CASE_LABEL", None)
    if isinstance(outcome, MpiInterrupted):   # passed on to the ranks, which stopped
        if outcome.returncode == EXIT_OK:
            print(f"segsim: {signal.Signals(outcome.signum).name} arrived as the run "
                  "finished; its results are complete", file=sys.stderr)
            return EXIT_OK
        if outcome.forced:
            from solver.parallel.launch import STOP_GRACE

            print(f"\nsegsim: the ranks did not stop within {STOP_GRACE:g} s of "
                  f"{signal.Signals(outcome.signum).name}: killed", file=sys.stderr)
        return _report_stop(out_dir, launched, signal_exit(outcome.signum))
    if isinstance(outcome, OSError):
        # removed since the check above, or there but not runnable (not an executable, say)
        print(f"segsim: cannot start MPI: {outcome}", file=sys.stderr)
        return EXIT_NO_MPI
    proc = outcome
    if proc.returncode == EXIT_OK and finished is not None:
        finished(out_dir)
    if proc.returncode in (EXIT_OK, EXIT_INVALID):
        return proc.returncode
    if proc.returncode in INTERRUPTED:   # the ranks were signalled
        return _report_stop(out_dir, launched, proc.returncode)
    report = _fresh_error(out_dir, launched)
    if report is not None:
        where = (f" at t = {report['time_s']:.6g} s (step {report['step']})"
                 if report.get("time_s") is not None else "")
        print(f"segsim: the run failed on rank {report.get('rank')}{where}: "
              f"{report.get('error_type')}: {report.get('message')} (details in "
              f"{out_dir / errors.ERROR})", file=sys.stderr)
    run_dir = RunDirectory(out_dir)
    partial = run_dir.partial(run_dir.particles)
    kept = f"; unfinished output kept as {partial}" if partial.exists() else ""
    print(f"segsim: the run failed (mpiexec exit {proc.returncode}){kept}", file=sys.stderr)
    return EXIT_FAILED


def _busy(path: Path, out_dir: Path, holder: dict[str, Any], resume: bool) -> int:
    """Refuse a start on a directory whose run is still going (exit 4), naming it."""
    what = "--resume" if resume else "output"
    pid = holder.get("pid")
    if pid and holder.get("host") == socket.gethostname():
        from solver.parallel.launch import process_start

        alive = process_start(int(pid)) is not None
        how = (f"wait for it to finish, or stop it (kill {pid}: it stops at its next check, "
               "resumable with --resume)" if alive else
               f"pid {pid} itself is gone, but a process it started (mpiexec or a rank) "
               f"still holds {out_dir / RUN_LOCK}; it stops within seconds")
    else:
        how = "wait for it to finish, or stop it where it runs"
    print(f"{path}: {what}: {out_dir} is in use by a run that is still going "
          f"(segsim run, {runlock.describe(holder)}); {how}", file=sys.stderr)
    return EXIT_BUSY


def _file_alone(path: Path) -> CaseSpec | None:
    """The case file at ``path`` without its ``--set`` items (None: it does not validate
    alone), to tell what the items changed."""
    try:
        return load_case(path)
    except CaseError:
        return None


def _stop_with_parent() -> None:
    """With ``$SEGSIM_PARENT_PID`` set: a daemon thread that sends this process SIGTERM once
    its parent is no longer that pid (orphans are re-parented), checked every second."""
    parent = os.environ.get(PARENT_ENV, "")
    if not parent.isdigit():
        return

    def watch() -> None:
        while os.getppid() == int(parent):
            time.sleep(1.0)
        os.kill(os.getpid(), signal.SIGTERM)

    threading.Thread(target=watch, daemon=True, name="segsim-parent-watch").start()


def _fresh_error(out_dir: Path, since: float) -> dict[str, Any] | None:
    """``error.json`` if this start wrote it (at or after ``since``, s since the epoch)."""
    report = errors.read_error(out_dir)
    if report is None or float(report.get("created_unix", 0.0)) < since - 1.0:
        return None
    return report


def _report_stop(out_dir: Path, launched: float, code: int) -> int:
    """Say what an interrupted run left behind; returns ``code`` (128 + signal number)."""
    checkpoint = RunDirectory(out_dir).checkpoint
    try:
        at = ckpt.read_checkpoint_meta(checkpoint)["time"] if checkpoint.is_file() else None
    except ValueError:
        at = None
    report = _fresh_error(out_dir, launched)
    stopped = (f" at t = {report['time_s']:.6g} s" if report and report.get("time_s")
               is not None else "")
    if not out_dir.is_dir():
        print("\nsegsim: interrupted before the run started; nothing was written",
              file=sys.stderr)
        return code
    then = (f"; continue it with --resume (from its checkpoint at t = {at:.6g} s)"
            if at is not None else "; no checkpoint was written, so run it again to start over")
    print(f"\nsegsim: interrupted{stopped}; unfinished output is in {out_dir}{then}",
          file=sys.stderr)
    return code
