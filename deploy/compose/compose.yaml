# The HTTP service, a Dask scheduler and N workers on one Docker host, sharing a data
# volume. From the repository's root:
#
#   SEGSIM_API_TOKEN=$(openssl rand -hex 16) docker compose -f deploy/compose/compose.yaml \
#       up --build --scale worker=2
#
# The API listens on port 8000 of the host; every mutating call needs
# "Authorization: Bearer $SEGSIM_API_TOKEN" (the service binds to 0.0.0.0 inside its
# container, which it refuses to do without a token). Scheduler and workers are reachable
# only on the compose network (Dask's TCP carries no authentication).
name: segsim

x-image: &image
  build:
    context: ../..
    dockerfile: deploy/kubernetes/Dockerfile
  image: segsim:0.1.0
  volumes:
    - data:/data

services:
  scheduler:
    <<: *image
    command: ["dask", "scheduler", "--host", "0.0.0.0", "--port", "8786",
              "--no-dashboard"]

  worker:
    <<: *image
    # one worker per container: threads = MPI slots = the CPUs it is given
    command: ["sh", "-c", "exec dask worker tcp://scheduler:8786 --nworkers 1
              --nthreads ${SEGSIM_WORKER_SLOTS:-2} --resources MPI_SLOTS=${SEGSIM_WORKER_SLOTS:-2}
              --no-dashboard"]
    environment:
      SEGSIM_MPI_HEAVY_YIELD: "1"   # other containers share the host's cores
    cpus: ${SEGSIM_WORKER_SLOTS:-2}
    shm_size: 1gb                   # MPICH's shared-memory transport between ranks
    depends_on: [scheduler]

  api:
    <<: *image
    command: ["segsim", "serve", "--host", "0.0.0.0", "--port", "8000",
              "--scheduler", "tcp://scheduler:8786", "--data", "/data"]
    environment:
      SEGSIM_API_TOKEN: ${SEGSIM_API_TOKEN:?set SEGSIM_API_TOKEN}
      SEGSIM_MAX_QUEUED: ${SEGSIM_MAX_QUEUED:-32}
    ports:
      - "8000:8000"
    depends_on: [scheduler, worker]

volumes:
  data:
