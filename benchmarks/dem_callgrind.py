"""Instruction counts of the DEM step under callgrind (independent of machine load).

    python benchmarks/dem_callgrind.py --bed small --warmup 200 --timed 3000

builds the bed of ``benchmarks/dem.py`` (1 rank), steps ``--warmup`` steps uninstrumented,
then counts the instructions (callgrind ``Ir``) of ``--timed`` steps, everything a step
needs included (list rebuilds too), and prints one JSON object: ``instructions_per_
particle_step`` (total / (timed x particles)), the wall-contact figures of the timed
state (particles with a wall entry, entries per such particle), and the ten costliest
functions' self counts per particle-step (numba's compiled functions have no symbols
here: they appear as ``???:0x...`` addresses, one per compiled function that is not
inlined). The instrumentation is switched on and off
around the timed steps by callgrind's client requests, from a small C helper compiled here
with the system's C compiler (valgrind's headers are needed: ``apt-get install valgrind``).
"""

from __future__ import annotations

import argparse
import ctypes
import json
import os
import re
import subprocess
import sys
import tempfile
from pathlib import Path

HELPER = r"""
#include <valgrind/callgrind.h>
void cg_start(void) {
    CALLGRIND_ZERO_STATS; CALLGRIND_START_INSTRUMENTATION; CALLGRIND_TOGGLE_COLLECT;
}
void cg_stop(void) {
    CALLGRIND_TOGGLE_COLLECT; CALLGRIND_DUMP_STATS_AT("timed"); CALLGRIND_STOP_INSTRUMENTATION;
}
"""


def _helper(work: Path) -> Path:
    src, lib = work / "cg_toggle.c", work / "libcg_toggle.so"
    src.write_text(HELPER)
    subprocess.run(["cc", "-shared", "-fPIC", "-O1", "-o", str(lib), str(src)], check=True)
    return lib


def _inner(a) -> None:
    sys.path.insert(0, str(Path(__file__).resolve().parent))
    import numpy as np
    from dem import BEDS, BENCH_DIR, build_system

    lib = ctypes.CDLL(a.helper)
    face = a.wall_face if a.wall_face is not None else 0.5 * BEDS[a.bed].get("lx", 0.0)
    system = build_system(a.bed, BENCH_DIR, None, face)
    system.run(a.warmup)
    lib.cg_start()
    system.run(a.timed)
    lib.cg_stop()
    counts = np.diff(system.wall_start)
    extra = {}
    if hasattr(system, "wall_plane_start"):
        extra["plane_entries"] = int(system.wall_plane_start[-1])
        counts = counts + np.diff(system.wall_plane_start)
    near = counts > 0
    print(json.dumps({"particles": system.n_particles, "rebuilds": system.rebuilds,
                      "wall_particles": int(near.sum()),
                      "general_entries": int(system.wall_start[-1]),
                      "entries_per_wall_particle": float(counts[near].mean()) if near.any()
                      else 0.0, **extra}))


def _parse(path: Path, top: int) -> tuple[int, list[tuple[str, int]]]:
    """Total Ir and the costliest functions' self Ir of a callgrind output file."""
    out = subprocess.run(["callgrind_annotate", "--threshold=100", str(path)],
                         capture_output=True, text=True, check=True).stdout
    total = None
    funcs = []
    for line in out.splitlines():
        m = re.match(r"\s*([\d,]+)\s+(?:\([^)]*\)\s+)?PROGRAM TOTALS", line)
        if m:
            total = int(m.group(1).replace(",", ""))
            continue
        m = re.match(r"\s*([\d,]+)\s+(?:\([^)]*\)\s+)?(\S.*)$", line)
        if m and total is not None and ":" in m.group(2):
            funcs.append((m.group(2).strip(), int(m.group(1).replace(",", ""))))
    return total or 0, funcs[:top]


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__)
    ap.add_argument("--bed", choices=["small", "large", "pipe"], default="small")
    ap.add_argument("--warmup", type=int, default=200)
    ap.add_argument("--timed", type=int, default=3000)
    ap.add_argument("--wall-face", type=float, default=None)
    ap.add_argument("--top", type=int, default=10)
    ap.add_argument("--_helper", dest="helper", help=argparse.SUPPRESS)
    a = ap.parse_args()
    if a.helper:
        _inner(a)
        return
    with tempfile.TemporaryDirectory() as tmp:
        work = Path(tmp)
        lib = _helper(work)
        out = work / "callgrind.out"
        cmd = ["valgrind", "--tool=callgrind", "--instr-atstart=no", "--collect-atstart=no",
               f"--callgrind-out-file={out}", sys.executable, __file__, "--bed", a.bed,
               "--warmup", str(a.warmup), "--timed", str(a.timed), "--_helper", str(lib)]
        if a.wall_face is not None:
            cmd += ["--wall-face", str(a.wall_face)]
        env = dict(os.environ, NUMBA_NUM_THREADS="1")
        run = subprocess.run(cmd, capture_output=True, text=True, env=env)
        if run.returncode != 0:
            sys.exit(run.stderr[-3000:])
        info = json.loads(run.stdout.strip().splitlines()[-1])
        # the dump the client request wrote (the one at exit holds what followed it)
        timed = [d for d in sorted(work.glob("callgrind.out.*"))
                 if "Client Request: timed" in d.read_text(errors="replace")[:2000]]
        total, funcs = _parse(timed[0], a.top)
    per = a.timed * info["particles"]
    print(json.dumps({"benchmark": "dem_callgrind", "bed": a.bed, "warmup": a.warmup,
                      "timed": a.timed, **info,
                      "instructions": total, "instructions_per_particle_step": total / per,
                      "top_functions_per_particle_step": {f: c / per for f, c in funcs}},
                     indent=1))


if __name__ == "__main__":
    main()
