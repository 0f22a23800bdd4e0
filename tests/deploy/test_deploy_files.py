"""deploy/: static checks, which run without Slurm or Kubernetes (docs/deploy.md; a real
one-node Slurm is test_slurm_one_node.py, -m slow): every shell script parses, every
Python file compiles, the manifests parse and agree with each other, and the Slurm worker
layout retires before the walltime."""

from __future__ import annotations

import importlib.util
import py_compile
import subprocess
import sys
from pathlib import Path

import pytest

DEPLOY = Path(__file__).resolve().parents[2] / "deploy"
SCRIPTS = sorted([*DEPLOY.rglob("*.sh"), *DEPLOY.rglob("*.sbatch")])
PYTHON = sorted(DEPLOY.rglob("*.py"))
MANIFESTS = sorted((DEPLOY / "kubernetes").glob("*.yaml"))


def _ids(paths):
    return [str(p.relative_to(DEPLOY)) for p in paths]


def test_the_files_are_there():
    names = set(_ids([*SCRIPTS, *PYTHON, *MANIFESTS]))
    assert {"local/start.sh", "local/stop.sh", "slurm/cluster.py", "slurm/sweep.sbatch",
            "slurm/mpiexec-fork.sh", "kubernetes/daskcluster.yaml",
            "kubernetes/pvc.yaml", "kubernetes/sweep-job.yaml"} <= names


@pytest.mark.parametrize("script", SCRIPTS, ids=_ids(SCRIPTS))
def test_shell_scripts_parse(script):
    proc = subprocess.run(["bash", "-n", str(script)], capture_output=True, text=True)
    assert proc.returncode == 0, proc.stderr
    assert script.read_text().startswith("#!"), "no shebang"
    if script.suffix == ".sh":
        assert script.stat().st_mode & 0o111, "not executable"


@pytest.mark.parametrize("path", PYTHON, ids=_ids(PYTHON))
def test_python_compiles(path, tmp_path):
    py_compile.compile(str(path), cfile=str(tmp_path / "x.pyc"), doraise=True)


def _load_yaml(path):
    yaml = pytest.importorskip("yaml", reason="PyYAML is not installed: manifests not parsed")
    return list(yaml.safe_load_all(path.read_text()))


@pytest.mark.parametrize("path", MANIFESTS, ids=_ids(MANIFESTS))
def test_manifests_parse(path):
    docs = _load_yaml(path)
    assert docs and all(isinstance(d, dict) and {"apiVersion", "kind"} <= d.keys()
                        for d in docs)


def _args_value(args, flag):
    return args[args.index(flag) + 1]


def test_daskcluster_sizes_and_volume_agree():
    k8s = DEPLOY / "kubernetes"
    (cluster,) = _load_yaml(k8s / "daskcluster.yaml")
    (pvc,) = _load_yaml(k8s / "pvc.yaml")
    (job,) = _load_yaml(k8s / "sweep-job.yaml")
    assert cluster["apiVersion"] == "kubernetes.dask.org/v1"
    assert cluster["kind"] == "DaskCluster"
    assert pvc["spec"]["accessModes"] == ["ReadWriteMany"]

    worker = cluster["spec"]["worker"]["spec"]
    (container,) = worker["containers"]
    args = container["args"]
    threads = int(_args_value(args, "--nthreads"))
    assert _args_value(args, "--resources") == f"MPI_SLOTS={threads}"
    assert _args_value(args, "--nworkers") == "1"
    res = container["resources"]
    assert int(res["requests"]["cpu"]) == int(res["limits"]["cpu"]) == threads
    assert res["requests"]["memory"] == res["limits"]["memory"]

    # the same claim, at /data, in the scheduler, the workers and the sweep job
    pods = {"worker": worker, "scheduler": cluster["spec"]["scheduler"]["spec"],
            "job": job["spec"]["template"]["spec"]}
    for name, pod in pods.items():
        claims = {v["name"]: v["persistentVolumeClaim"]["claimName"]
                  for v in pod["volumes"] if "persistentVolumeClaim" in v}
        mounts = {m["name"]: m["mountPath"] for c in pod["containers"]
                  for m in c["volumeMounts"]}
        assert {mounts[v]: c for v, c in claims.items()} == {"/data": pvc["metadata"]["name"]}, name
        assert pod["securityContext"]["runAsNonRoot"] is True, name
    # the job talks to the operator's Service for this cluster: <name>-scheduler:8786
    assert f"tcp://{cluster['metadata']['name']}-scheduler:8786" in \
        job["spec"]["template"]["spec"]["containers"][0]["args"]


def test_dockerfile():
    text = (DEPLOY / "kubernetes" / "Dockerfile").read_text()
    lines = [ln.strip() for ln in text.splitlines() if ln.strip() and not ln.startswith("#")]
    assert lines[0] == "FROM python:3.11-slim"
    assert "RUN pip install /src && rm -rf /src" in lines
    user = [ln for ln in lines if ln.startswith("USER ")]
    assert user and not user[-1].split()[1].startswith(("0", "root"))
    assert "NUMBA_CACHE_DIR=" in text and "SEGSIM_CACHE=" in text


def _cluster_module():
    spec = importlib.util.spec_from_file_location("deploy_slurm_cluster",
                                                  DEPLOY / "slurm" / "cluster.py")
    mod = importlib.util.module_from_spec(spec)
    sys.modules[spec.name] = mod
    try:
        spec.loader.exec_module(mod)
    except BaseException:
        del sys.modules[spec.name]
        raise
    return mod


def test_slurm_help_without_jobqueue():
    proc = subprocess.run([sys.executable, str(DEPLOY / "slurm" / "cluster.py"), "--help"],
                          capture_output=True, text=True, timeout=30)
    assert proc.returncode == 0, proc.stderr
    assert "--walltime" in proc.stdout


def test_slurm_times():
    c = _cluster_module()
    assert c.slurm_seconds("30") == 1800
    assert c.slurm_seconds("30:15") == 1815
    assert c.slurm_seconds("04:00:00") == 4 * 3600
    assert c.slurm_seconds("1-02:30") == 86400 + 2 * 3600 + 30 * 60
    assert c.slurm_seconds("2-00:00:10") == 2 * 86400 + 10
    assert c.duration_seconds("5m") == 300 and c.duration_seconds("90") == 90
    for bad in ("4h", "1:2:3:4", ""):
        with pytest.raises(ValueError):
            c.slurm_seconds(bad)


def test_slurm_worker_layout():
    c = _cluster_module()
    one = c.worker_layout(cores=32, nodes=1, walltime_s=4 * 3600, margin_s=300, stagger_s=120)
    args = one.worker_extra_args
    assert _args_value(args, "--resources") == "MPI_SLOTS=32" and one.threads == 32
    lifetime = int(_args_value(args, "--lifetime").rstrip("s"))
    stagger = int(_args_value(args, "--lifetime-stagger").rstrip("s"))
    # the latest retirement (lifetime + stagger) still comes the margin before the walltime
    assert lifetime + stagger + 300 == 4 * 3600
    # the worker's exit must end the job: no restart inside it
    assert "--lifetime-restart" not in args
    assert one.job_extra_directives == [] and one.job_directives_skip == []

    multi = c.worker_layout(cores=32, nodes=4, walltime_s=4 * 3600, margin_s=300, stagger_s=120)
    assert _args_value(multi.worker_extra_args, "--resources") == "MPI_SLOTS=128"
    assert multi.threads == 1
    assert {"--nodes=4", "--ntasks-per-node=32"} <= set(multi.job_extra_directives)
    assert "#SBATCH -n 1" in multi.job_directives_skip

    with pytest.raises(ValueError, match="walltime"):
        c.worker_layout(cores=4, nodes=1, walltime_s=600, margin_s=300, stagger_s=300)


def test_slurm_driver_env_is_not_passed_on():
    c = _cluster_module()
    env = {"SLURM_JOB_ID": "1", "SLURM_CPUS_PER_TASK": "1", "SRUN_CPUS_PER_TASK": "1",
           "SLURM_CONF": "/etc/slurm.conf", "SBATCH_ACCOUNT": "a", "PATH": "/bin"}
    assert sorted(c.clean_slurm_env(env)) == ["SLURM_CPUS_PER_TASK", "SLURM_JOB_ID",
                                              "SRUN_CPUS_PER_TASK"]
    assert env == {"SLURM_CONF": "/etc/slurm.conf", "SBATCH_ACCOUNT": "a", "PATH": "/bin"}
    outside = {"PATH": "/bin", "SLURM_CONF": "x"}
    assert c.clean_slurm_env(outside) == [] and outside == {"PATH": "/bin", "SLURM_CONF": "x"}


def test_compose_services_share_the_data_volume_and_need_a_token():
    (compose,) = _load_yaml(DEPLOY / "compose" / "compose.yaml")
    services = compose["services"]
    assert set(services) == {"scheduler", "worker", "api"}
    assert "data" in compose["volumes"]
    for name, svc in services.items():
        assert "data:/data" in svc["volumes"], name
        assert svc["build"]["dockerfile"] == "deploy/kubernetes/Dockerfile", name
    api = services["api"]
    assert api["command"][:2] == ["segsim", "serve"]
    assert _args_value(api["command"], "--data") == "/data"
    assert _args_value(api["command"], "--scheduler") == "tcp://scheduler:8786"
    assert _args_value(api["command"], "--host") == "0.0.0.0"
    assert "SEGSIM_API_TOKEN" in api["environment"]     # off loopback: a token is required
    worker = " ".join(services["worker"]["command"])
    assert "--resources MPI_SLOTS=${SEGSIM_WORKER_SLOTS:-2}" in worker
    assert "--nthreads ${SEGSIM_WORKER_SLOTS:-2}" in worker
    assert (DEPLOY / "kubernetes" / "Dockerfile").is_file()
