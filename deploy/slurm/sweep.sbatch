#!/bin/bash
# The sweep's driver as a Slurm job: Dask's scheduler and `run_sweep`, for as long as the
# sweep runs, on one core. It submits the workers as further jobs (cluster.py); their
# sizes are the arguments of cluster.py below: edit them for your site.
#
#   cd /path/to/segsim            # the repository, on a filesystem the nodes see
#   sbatch deploy/slurm/sweep.sbatch SWEEP.toml /shared/runs/NAME
#
# The driver's time limit bounds the whole sweep. If the driver ends first, the workers
# stop too (their cases stop, resumable from their last checkpoint); submitting it again
# with the same arguments skips the finished cases and resumes the others.
#SBATCH --job-name=segsim-sweep
#SBATCH --ntasks=1
#SBATCH --cpus-per-task=1
#SBATCH --mem=4G
#SBATCH --time=2-00:00:00
#SBATCH --output=segsim-sweep-%j.log
# 5 minutes before the time limit, SIGINT to the driver (a Ctrl-C): the sweep stops its
# running cases (resumable from their last checkpoint), the worker jobs are cancelled.
#SBATCH --signal=B:INT@300
set -euo pipefail

sweep=${1:?usage: sbatch deploy/slurm/sweep.sbatch SWEEP.toml OUT_DIR}
out=${2:?usage: sbatch deploy/slurm/sweep.sbatch SWEEP.toml OUT_DIR}
repo=${SEGSIM_REPO:-${SLURM_SUBMIT_DIR:-$PWD}}
python=${SEGSIM_PYTHON:-$repo/.venv/bin/python}

exec "$python" "$repo/deploy/slurm/cluster.py" "$sweep" --out "$out" \
    --cores 32 --memory 120GB --walltime 04:00:00 \
    --minimum 1 --maximum 8 \
    --log-dir "slurm-logs/${SLURM_JOB_ID:-driver}"
