#!/usr/bin/env bash
# mpiexec for a case inside a one-node Slurm job: the mpich wheel's mpiexec with Hydra's
# fork launcher, so the ranks are started directly in the job (with all of its CPUs)
# instead of through an srun job step, whose CPUs depend on the site's Slurm version and
# configuration. cluster.py exports SEGSIM_MPIEXEC=<this file> and SEGSIM_MPIEXEC_REAL=<the
# wheel's mpiexec> in one-node worker jobs; segsim's launcher then calls this file with
# mpiexec's usual arguments (-n N python -m ...).
set -euo pipefail
exec "${SEGSIM_MPIEXEC_REAL:?set SEGSIM_MPIEXEC_REAL to the mpiexec of the mpich wheel}" -launcher fork "$@"
