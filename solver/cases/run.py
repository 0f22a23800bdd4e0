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
"""

from __future__ import annotations

import json
import os
import sys
from importlib import resources
from pathlib import Path
from typing import Any

from solver.cases.schema import CaseError, CaseSpec, default_ranks, load_case
from solver.io import checkpoint as ckpt
from solver.io import snapshots as snap

EXIT_OK, EXIT_FAILED, EXIT_INVALID, EXIT_INTERRUPTED = 0, 1, 2, 130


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
        return "new"
    if not out_dir.is_dir():
        raise CaseError(f"{source}: output: {out_dir} exists and is not a directory")
    if not any(out_dir.iterdir()):
        return "empty"
    previous = out_dir / snap.CASE_COPY
    if previous.is_file():
        try:
            same = load_case(previous).physics() == spec.physics()
        except CaseError:
            same = False
        if same:
            checkpoint = out_dir / ckpt.CHECKPOINT
            if checkpoint.is_file() and not (out_dir / snap.PARTICLES).exists():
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
        why = f"has no {snap.CASE_COPY}, so it is not a segsim run"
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


def check_resume(out_dir: Path, spec: CaseSpec, source: str) -> dict[str, Any]:
    """Check that ``out_dir`` holds an unfinished run of this case to resume (read-only).

    Returns
    -------
    The checkpoint's attributes (time, step, n_snapshots, ...).

    Raises
    ------
    CaseError
        no checkpoint, an unreadable one, one of another case, or no unfinished
        ``particles.h5.partial`` holding the snapshots written before it.
    """
    checkpoint = out_dir / ckpt.CHECKPOINT
    if not checkpoint.is_file():
        raise CaseError(f"{source}: --resume: no checkpoint to resume from ({checkpoint} "
                        "does not exist: the run finished, never started, or stopped before "
                        "its first checkpoint; run without --resume to start it)")
    try:
        meta = ckpt.read_checkpoint_meta(checkpoint)
    except ValueError as exc:
        raise CaseError(f"{source}: --resume: {exc}") from None
    mine, digest = ckpt.case_identity(spec.physics())
    if meta.get("case_hash") != digest:
        try:
            diff = _differing(json.loads(meta.get("case_physics", "{}")), spec.physics())
        except ValueError:
            diff = []
        where = f" (differs in {', '.join(diff)})" if diff else ""
        raise CaseError(f"{source}: --resume: {checkpoint} belongs to another case, "
                        f"{meta.get('case_name', '?')!r}{where}; resume with the case file "
                        "it was run with, or give another --out")
    partial = out_dir / (snap.PARTICLES + snap.PARTIAL_SUFFIX)
    if not partial.is_file():
        raise CaseError(f"{source}: --resume: {partial} is missing, so the snapshots before "
                        f"the checkpoint are lost; run without --resume to start again")
    try:
        n_written = len(snap.snapshot_times(partial))
    except (OSError, KeyError) as exc:
        raise CaseError(f"{source}: --resume: {partial} is unreadable ({exc})") from None
    if n_written < int(meta["n_snapshots"]):
        raise CaseError(f"{source}: --resume: {partial} holds {n_written} snapshots, fewer "
                        f"than the {meta['n_snapshots']} written before the checkpoint")
    return meta


def prepare_output_dir(out_dir: Path, case_path: str | os.PathLike[str]) -> None:
    """Create ``out_dir``, remove a previous run's outputs, copy the case file in.

    Call only after :func:`check_output_dir` accepted the directory.
    """
    out_dir.mkdir(parents=True, exist_ok=True)
    for name in (snap.PARTICLES, snap.PARTICLES + snap.PARTIAL_SUFFIX, snap.SUMMARY,
                 ckpt.CHECKPOINT, ckpt.CHECKPOINT + ckpt.TMP_SUFFIX):
        (out_dir / name).unlink(missing_ok=True)
    target = out_dir / snap.CASE_COPY
    src = Path(case_path)
    if not (target.exists() and os.path.samefile(src, target)):
        snap.write_text_atomic(target, src.read_text(encoding="utf-8"))


def run_case_file(path: str | os.PathLike[str], ranks: int | None = None,
                  out: str | os.PathLike[str] | None = None, resume: bool = False) -> int:
    """Validate a case file, then run it on ``ranks`` MPI ranks.

    Parameters
    ----------
    path : the ``CASE.toml``, or the bare name of a case shipped with segsim
    ranks : MPI ranks; default ``run.ranks`` of the case, else 2 capped at the core count
    out : output directory; default ``[output] dir``, else ``runs/<case.name>``
    resume : continue the unfinished run in the output directory from its checkpoint
        (any rank count), instead of starting afresh

    Returns
    -------
    Exit code: 0 done, 2 invalid case or options (nothing written), 1 the run failed (a
    ``particles.h5.partial`` may remain, readable up to its last snapshot), 130 interrupted.
    """
    path = resolve_case_path(path)
    try:
        spec = load_case(path, ranks=ranks)
        n = ranks if ranks is not None else (spec.run.ranks or default_ranks())
        out_dir = resolve_output_dir(spec, out)
        if resume:
            meta = check_resume(out_dir, spec, str(path))
            status = "resume"
        else:
            status = check_output_dir(out_dir, spec, str(path))
    except CaseError as exc:
        print(exc, file=sys.stderr)
        return EXIT_INVALID
    if status == "resume":
        print(f"segsim: resuming case {spec.case.name!r} from its checkpoint at t = "
              f"{meta['time']:.6g} s (step {meta['step']})", file=sys.stderr)
    elif status == "rerun":
        print(f"segsim: {out_dir} holds a previous run of case {spec.case.name!r}: "
              "replacing its results", file=sys.stderr)
    print(f"segsim: case {spec.case.name!r} from {path} ({spec.n_particles} particles) on "
          f"{n} rank(s) -> {out_dir}", file=sys.stderr, flush=True)

    from solver.parallel.launch import run_mpi

    try:
        proc = run_mpi(["solver.cases.worker", str(Path(path).absolute()), "--out",
                        str(out_dir), *(["--resume"] if resume else [])], n, check=False,
                       capture=False)
    except FileNotFoundError as exc:   # no mpiexec beside the interpreter
        print(f"segsim: {exc}", file=sys.stderr)
        return EXIT_FAILED
    except KeyboardInterrupt:   # mpiexec got the Ctrl-C too and stops the ranks
        print(f"\nsegsim: interrupted; unfinished output (if any) is in {out_dir}",
              file=sys.stderr)
        return EXIT_INTERRUPTED
    if proc.returncode in (EXIT_OK, EXIT_INVALID):
        return proc.returncode
    partial = out_dir / (snap.PARTICLES + snap.PARTIAL_SUFFIX)
    kept = f"; unfinished output kept as {partial}" if partial.exists() else ""
    print(f"segsim: the run failed (mpiexec exit {proc.returncode}){kept}", file=sys.stderr)
    return EXIT_FAILED
