#!/usr/bin/env bash
# Stop what deploy/local/start.sh started from RUN_DIR: the HTTP service, the worker (and
# any case it was running), the scheduler.
#
#   deploy/local/stop.sh [RUN_DIR]           (default: $SEGSIM_RUN_DIR or ./segsim-local)
#
# Each part gets SIGTERM and SEGSIM_STOP_GRACE seconds (default 20) to exit, then SIGKILL.
# Processes the worker had started (`segsim run`, mpiexec and its ranks) that outlive it
# get SIGTERM the same way (only the top one of each: `segsim run` passes it on to mpiexec,
# which passes it on to the ranks; they stop at their next check, resumable), then SIGKILL.
set -euo pipefail

run_dir=${1:-${SEGSIM_RUN_DIR:-$PWD/segsim-local}}
grace=${SEGSIM_STOP_GRACE:-20}
[ -d "$run_dir" ] || { echo "stop.sh: no run directory $run_dir" >&2; exit 1; }
run_dir=$(cd "$run_dir" && pwd)
python=$(cat "$run_dir/python" 2>/dev/null || true)

if [ -z "$python" ] || ! "$python" -c 'import psutil' 2>/dev/null; then
    # Without the environment start.sh used: the recorded pids only, no process tree.
    for name in api worker scheduler; do
        pidfile=$run_dir/$name.pid
        [ -f "$pidfile" ] || continue
        pid=$(cat "$pidfile")
        if kill -TERM "$pid" 2>/dev/null; then
            for _ in $(seq $((grace * 5))); do kill -0 "$pid" 2>/dev/null || break; sleep 0.2; done
            kill -KILL "$pid" 2>/dev/null || true
            echo "stopped $name (pid $pid)" >&2
        fi
        rm -f "$pidfile"
    done
    exit 0
fi

exec "$python" - "$run_dir" "$grace" <<'PY'
import os
import sys

import psutil

run_dir, grace = sys.argv[1], float(sys.argv[2])


def recorded(name):
    """The process of NAME.pid, if it is still the one start.sh started."""
    path = os.path.join(run_dir, f"{name}.pid")
    try:
        with open(path) as f:
            pid = int(f.read().strip())
        written = os.stat(path).st_mtime
        proc = psutil.Process(pid)
        if proc.create_time() > written + 1.0:   # the pid was reused by a later process
            return None
        return proc
    except (OSError, ValueError, psutil.NoSuchProcess):
        return None


def gone(proc):
    try:
        return proc.status() == psutil.STATUS_ZOMBIE
    except psutil.NoSuchProcess:
        return True


def stop(procs):
    """SIGTERM, `grace` s, SIGKILL; returns the ones that needed SIGKILL."""
    for p in procs:
        try:
            p.terminate()
        except psutil.NoSuchProcess:
            pass
    _, alive = psutil.wait_procs(procs, timeout=grace)
    alive = [p for p in alive if not gone(p)]
    for p in alive:
        try:
            p.kill()
        except psutil.NoSuchProcess:
            pass
    psutil.wait_procs(alive, timeout=5)
    return alive


stopped, children, parent_of = 0, [], {}
for name in ("api", "worker", "scheduler"):
    proc = recorded(name)
    if proc is not None and not gone(proc):
        try:
            kids = proc.children(recursive=True)
            for k in kids:
                parent_of[k.pid] = k.ppid()
            children += kids
        except psutil.NoSuchProcess:
            pass
        killed = stop([proc])
        how = "SIGKILL" if killed else "SIGTERM"
        print(f"stopped {name} (pid {proc.pid}, {how})", file=sys.stderr)
        stopped += 1
    try:
        os.remove(os.path.join(run_dir, f"{name}.pid"))
    except FileNotFoundError:
        pass

left = [c for c in children if not gone(c)]
if left:
    pids = {c.pid for c in left}
    tops = [c for c in left if parent_of.get(c.pid) not in pids]
    for c in tops:
        try:
            print(f"stopping pid {c.pid} ({' '.join(c.cmdline()[:4])} ...), left by the worker",
                  file=sys.stderr)
            c.terminate()
        except psutil.NoSuchProcess:
            pass
    _, alive = psutil.wait_procs(left, timeout=grace)
    for c in alive:
        if not gone(c):
            try:
                c.kill()
            except psutil.NoSuchProcess:
                pass
if not stopped:
    print(f"nothing was running from {run_dir}", file=sys.stderr)
for f in ("scheduler.address",):
    try:
        os.remove(os.path.join(run_dir, f))
    except FileNotFoundError:
        pass
PY
