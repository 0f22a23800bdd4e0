#!/usr/bin/env bash
# Start a one-machine Dask cluster for segsim sweeps: a scheduler, one worker sized to
# this machine (threads = MPI_SLOTS = cores) and, if `segsim serve` exists, the HTTP
# service. Pids, logs and the address go to a run directory; the scheduler's address is
# printed on stdout (everything else goes to stderr). Stop it all with stop.sh.
#
#   deploy/local/start.sh [RUN_DIR]          (default: $SEGSIM_RUN_DIR or ./segsim-local)
#
# Settings (environment; README.md in this directory explains them):
#   SEGSIM_SCHEDULER_HOST   127.0.0.1    address the scheduler (and worker) listen on
#   SEGSIM_SCHEDULER_PORT   8786         scheduler port
#   SEGSIM_DASHBOARD_PORT   (unset)      set to a port to start the dashboard (needs bokeh)
#   SEGSIM_WORKER_SLOTS     $(nproc)     worker threads and its MPI_SLOTS resource
#   SEGSIM_DATA_DIR         RUN_DIR/data the directory for sweep outputs (--out)
#   SEGSIM_API              auto         auto: start `segsim serve` if it exists; 1: must; 0: never
#   SEGSIM_API_HOST         127.0.0.1    any other address needs SEGSIM_API_TOKEN
#   SEGSIM_API_PORT         8000
#   SEGSIM_START_TIMEOUT    60           seconds to wait for each part to come up
#   SEGSIM_PYTHON           the repository's .venv/bin/python if present, else python3
#   SEGSIM_CLI              the segsim beside SEGSIM_PYTHON
set -euo pipefail

here=$(cd "$(dirname "${BASH_SOURCE[0]}")" && pwd)
repo=$(cd "$here/../.." && pwd)

die() { echo "start.sh: $*" >&2; exit 1; }
note() { echo "$*" >&2; }

run_dir=${1:-${SEGSIM_RUN_DIR:-$PWD/segsim-local}}
host=${SEGSIM_SCHEDULER_HOST:-127.0.0.1}
port=${SEGSIM_SCHEDULER_PORT:-8786}
dashboard=${SEGSIM_DASHBOARD_PORT:-}
slots=${SEGSIM_WORKER_SLOTS:-$(nproc)}
api=${SEGSIM_API:-auto}
api_host=${SEGSIM_API_HOST:-127.0.0.1}
api_port=${SEGSIM_API_PORT:-8000}
timeout=${SEGSIM_START_TIMEOUT:-60}

if [ -n "${SEGSIM_PYTHON:-}" ]; then
    python=$SEGSIM_PYTHON
elif [ -x "$repo/.venv/bin/python" ]; then
    python=$repo/.venv/bin/python
else
    python=$(command -v python3) || die "no python3 on PATH; set SEGSIM_PYTHON"
fi
segsim_cli=${SEGSIM_CLI:-$(dirname "$python")/segsim}

is_count() { [[ $1 =~ ^[1-9][0-9]*$ ]]; }
is_count "$slots" || die "SEGSIM_WORKER_SLOTS must be a whole number >= 1, not '$slots'"
is_count "$port" || die "SEGSIM_SCHEDULER_PORT must be a port number, not '$port'"
is_count "$timeout" || die "SEGSIM_START_TIMEOUT must be a whole number of seconds"
[ -z "$dashboard" ] || is_count "$dashboard" || die "SEGSIM_DASHBOARD_PORT must be a port number"
case $api in auto|0|1) ;; *) die "SEGSIM_API must be auto, 1 or 0, not '$api'" ;; esac
if [ "$api" != 0 ] && [ "$api_host" != 127.0.0.1 ] && [ -z "${SEGSIM_API_TOKEN:-}" ]; then
    die "the API would listen on $api_host: set SEGSIM_API_TOKEN (or SEGSIM_API_HOST=127.0.0.1)"
fi
"$python" -c 'import distributed, psutil' 2>/dev/null \
    || die "$python cannot import distributed; set SEGSIM_PYTHON to the environment segsim is installed in"

mkdir -p "$run_dir"
run_dir=$(cd "$run_dir" && pwd)
data_dir=${SEGSIM_DATA_DIR:-$run_dir/data}
mkdir -p "$data_dir" "$run_dir/worker-space"
data_dir=$(cd "$data_dir" && pwd)

# A cluster already running from this directory is not started twice.
for name in scheduler worker api; do
    pidfile=$run_dir/$name.pid
    if [ -f "$pidfile" ]; then
        pid=$(cat "$pidfile")
        if kill -0 "$pid" 2>/dev/null; then
            die "$name is already running from $run_dir (pid $pid); stop it first: $here/stop.sh $run_dir"
        fi
        rm -f "$pidfile"
    fi
done
rm -f "$run_dir/scheduler.json" "$run_dir/scheduler.address"
echo "$python" > "$run_dir/python"

# If anything below fails, stop whatever was started.
ready=0
cleanup() { if [ "$ready" = 0 ]; then "$here/stop.sh" "$run_dir" >&2 || true; fi; }
trap cleanup EXIT

# Each part runs in a session of its own (setsid), detached from this terminal; its pid
# is the pid of the python process itself.
launch() {   # launch NAME CMD...
    local name=$1; shift
    setsid "$@" </dev/null >"$run_dir/$name.log" 2>&1 &
    echo $! > "$run_dir/$name.pid"
}

alive() { kill -0 "$1" 2>/dev/null && [ "$(ps -o stat= -p "$1" | cut -c1)" != Z ]; }

fail_with_log() {   # fail_with_log NAME MESSAGE
    note "start.sh: $2; the end of $run_dir/$1.log:"
    tail -n 20 "$run_dir/$1.log" >&2 || true
    exit 1
}

# --- scheduler
dash_args=(--no-dashboard)
[ -z "$dashboard" ] || dash_args=(--dashboard --dashboard-address "$host:$dashboard")
launch scheduler "$python" -m distributed.cli.dask_scheduler --host "$host" --port "$port" \
    "${dash_args[@]}" --scheduler-file "$run_dir/scheduler.json"
scheduler_pid=$(cat "$run_dir/scheduler.pid")
deadline=$((SECONDS + timeout))
until [ -s "$run_dir/scheduler.json" ]; do
    alive "$scheduler_pid" || fail_with_log scheduler "the scheduler exited"
    [ "$SECONDS" -lt "$deadline" ] || fail_with_log scheduler "no scheduler after ${timeout} s"
    sleep 0.2
done
addr=$("$python" -c 'import json, sys; print(json.load(open(sys.argv[1]))["address"])' \
    "$run_dir/scheduler.json")

# --- worker: one per machine, threads = MPI_SLOTS = cores (a case of N ranks holds N)
worker_host=()
[ "$host" != 127.0.0.1 ] || worker_host=(--host 127.0.0.1)
launch worker "$python" -m distributed.cli.dask_worker "$addr" --name local-worker \
    --nworkers 1 --nthreads "$slots" --resources "MPI_SLOTS=$slots" --no-dashboard \
    --local-directory "$run_dir/worker-space" --death-timeout 60 "${worker_host[@]}"
worker_pid=$(cat "$run_dir/worker.pid")

# Wait until the worker has registered with its MPI_SLOTS.
"$python" - "$addr" "$slots" "$timeout" "$scheduler_pid" "$worker_pid" <<'PY' \
    || fail_with_log worker "the worker did not register"
import sys
import time

import psutil
from distributed import Client

addr, slots, timeout = sys.argv[1], float(sys.argv[2]), float(sys.argv[3])
pids = [int(p) for p in sys.argv[4:]]
deadline = time.monotonic() + timeout


def running(pid):
    try:
        return psutil.Process(pid).status() != psutil.STATUS_ZOMBIE
    except psutil.NoSuchProcess:
        return False


with Client(addr, timeout=timeout) as client:
    while True:
        workers = client.scheduler_info(n_workers=-1)["workers"].values()
        if any(w.get("resources", {}).get("MPI_SLOTS") == slots for w in workers):
            sys.exit(0)
        dead = [p for p in pids if not running(p)]
        if dead or time.monotonic() > deadline:
            sys.exit(1)
        time.sleep(0.2)
PY

# --- the HTTP service, if this segsim has it
api_line="not started (SEGSIM_API=0)"
if [ "$api" != 0 ]; then
    if "$segsim_cli" serve --help >/dev/null 2>&1; then
        launch api "$segsim_cli" serve --host "$api_host" --port "$api_port" \
            --scheduler "$addr" --data "$data_dir"
        api_pid=$(cat "$run_dir/api.pid")
        probe=$api_host
        [ "$probe" != 0.0.0.0 ] || probe=127.0.0.1
        deadline=$((SECONDS + timeout))
        until "$python" -c 'import socket, sys; socket.create_connection((sys.argv[1], int(sys.argv[2])), 1).close()' \
                "$probe" "$api_port" 2>/dev/null; do
            alive "$api_pid" || fail_with_log api "segsim serve exited"
            [ "$SECONDS" -lt "$deadline" ] || fail_with_log api "segsim serve not listening after ${timeout} s"
            sleep 0.2
        done
        api_line="http://$api_host:$api_port (pid $api_pid, log $run_dir/api.log)"
    elif [ "$api" = 1 ]; then
        die "SEGSIM_API=1 but '$segsim_cli serve --help' fails: this segsim has no service"
    else
        api_line="not started: '$segsim_cli serve' is not available"
    fi
fi

echo "$addr" > "$run_dir/scheduler.address"
ready=1
note "scheduler  $addr (pid $scheduler_pid, log $run_dir/scheduler.log)"
[ -z "$dashboard" ] || note "dashboard  http://$host:$dashboard/status"
note "worker     $slots threads, MPI_SLOTS=$slots (pid $worker_pid, log $run_dir/worker.log)"
note "api        $api_line"
note "data       $data_dir"
note "run a sweep: segsim sweep SWEEP.toml --scheduler $addr --out $data_dir/NAME"
note "stop:        $here/stop.sh $run_dir"
echo "$addr"
