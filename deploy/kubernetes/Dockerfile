# The segsim image for deploy/kubernetes/daskcluster.yaml (scheduler, workers, sweep job).
# Build it from the repository's root (the context is the whole repository):
#
#   docker build -f deploy/kubernetes/Dockerfile -t segsim:0.1.0 .
#
# Everything segsim needs, MPI included (the mpich wheel), installs from PyPI as binary
# wheels: no compiler, no system packages.
FROM python:3.11-slim

ENV PIP_NO_CACHE_DIR=1 \
    PIP_DISABLE_PIP_VERSION_CHECK=1 \
    PYTHONUNBUFFERED=1

COPY . /src
RUN pip install /src && rm -rf /src

# A user of its own; /data is where the shared volume is mounted.
RUN useradd --create-home --uid 1000 --user-group segsim \
    && mkdir -p /data \
    && chown segsim:segsim /data

# numba's compiled kernels go to a writable place of the user's (the installed package
# is not writable for it); the settled-bed cache of a plain `segsim run` to the shared
# volume (a sweep sets its own: OUT/cache).
ENV NUMBA_CACHE_DIR=/home/segsim/.cache/numba \
    MPLCONFIGDIR=/home/segsim/.cache/matplotlib \
    SEGSIM_CACHE=/data/cache

USER 1000:1000
WORKDIR /home/segsim
CMD ["segsim", "--help"]
