"""deploy/slurm on a real Slurm: a one-node cluster of this machine (munged, slurmctld and
slurmd started here, under the test's tmp_path), the driver submitted with ``sbatch
deploy/slurm/sweep.sbatch`` as docs/deploy.md tells a user (its sizes edited for a 2-CPU
node, as the docs say to), dask-jobqueue's worker as a second Slurm job, a 2 x 2 sweep of
the tiny case, and the sweep's store read back.

Skipped unless ``munged``, ``slurmctld`` and ``slurmd`` are on PATH or in /usr/sbin (Debian:
``apt-get install slurm-wlm munge``), this process is root (the daemons run as root:
``SlurmUser=root``) and dask-jobqueue is installed; ``-m slow``, so CI's ``-m "not slow"``
never runs it. The skip logic itself is tested without Slurm (the first test). On the
project's 2 cores, shared with other jobs, it took 56-108 s with numba's cache warm and
226 s with it cold (docs/deploy.md).

Nothing here touches a system Slurm or munge: the daemons get their own config, ports,
state, spool and munge socket, and a munge key generated for the test. (Debian's
/etc/munge/munge.key is not used: it belongs to the munge user, and munged run as root
refuses a key that root does not own; a private munged only has to agree with itself.)
"""

from __future__ import annotations

import os
import re
import shutil
import signal
import socket
import subprocess
import sys
import time
from collections.abc import Iterator, Sequence
from pathlib import Path

import numpy as np
import psutil
import pytest

from tests.cases.tiny_case import TINY_FLOW

ROOT = Path(__file__).resolve().parents[2]
SBATCH = ROOT / "deploy" / "slurm" / "sweep.sbatch"
DAEMONS = ("munged", "slurmctld", "slurmd")
#: Where Debian puts the daemons; root's PATH has it, a user's often does not.
SBIN = ("/usr/sbin",)
#: Job states after which a job does not run again (squeue/scontrol spelling).
ENDED = {"COMPLETED", "FAILED", "CANCELLED", "TIMEOUT", "NODE_FAIL", "PREEMPTED",
         "OUT_OF_MEMORY", "BOOT_FAIL", "DEADLINE"}

#: The sweep: the tiny case (tests/cases/tiny_case.py) over two mixes and two periods, one
#: rank per case, so that the one worker of one core runs them one after the other.
SWEEP = """
[sweep]
name = "slurm-2x2"
base = "base.toml"
ranks = 1

[[axis]]
field = "mix.large_fraction"
values = [0.5, 0.7]

[[axis]]
field = "drive.period"
values = [0.18, 0.09]
"""

#: The sizes line of sweep.sbatch and what it becomes on this node: the driver takes one
#: of the 2 CPUs, one worker job of one core the other ("edit its sizes first").
SIZES = ("--cores 32 --memory 120GB --walltime 04:00:00",
         "--cores 1 --memory 2GB --walltime 00:30:00")
JOBS = ("--minimum 1 --maximum 8", "--minimum 1 --maximum 1")


def find_daemon(name: str, path: str | None = None,
                extra_dirs: Sequence[str] = SBIN) -> str | None:
    """The executable ``name`` on ``path`` (default $PATH), else in ``extra_dirs``."""
    found = shutil.which(name, path=os.environ.get("PATH", "") if path is None else path)
    return found or shutil.which(name, path=os.pathsep.join(extra_dirs))


def missing_daemons(path: str | None = None, extra_dirs: Sequence[str] = SBIN) -> list[str]:
    """The daemons of :data:`DAEMONS` that :func:`find_daemon` does not find."""
    return [d for d in DAEMONS if find_daemon(d, path, extra_dirs) is None]


def skip_reason(path: str | None = None, extra_dirs: Sequence[str] = SBIN,
                euid: int | None = None) -> str | None:
    """Why the one-node test cannot run here, or None if it can."""
    missing = missing_daemons(path, extra_dirs)
    if missing:
        return (f"no Slurm here: {', '.join(missing)} not on PATH nor in "
                f"{', '.join(extra_dirs)} (apt-get install slurm-wlm munge)")
    if (os.geteuid() if euid is None else euid) != 0:
        return "the test's slurmd and slurmctld run as root (SlurmUser=root): not root"
    try:
        import dask_jobqueue  # noqa: F401
    except ImportError:
        return "dask-jobqueue is not installed (pip install dask-jobqueue)"
    return None


def test_the_skip_names_what_is_missing(tmp_path):
    """Runs everywhere: with none of the daemons to be found the slow test is skipped,
    naming all three; with all three (empty executables) it is not skipped for them."""
    empty = tmp_path / "empty"
    empty.mkdir()
    reason = skip_reason(path=str(empty), extra_dirs=[str(empty)])
    assert reason is not None
    assert all(d in reason for d in DAEMONS)
    fake = tmp_path / "bin"
    fake.mkdir()
    for name in DAEMONS[:2]:
        (fake / name).write_text("#!/bin/sh\n")
        (fake / name).chmod(0o755)
    assert missing_daemons(path=str(fake), extra_dirs=[str(empty)]) == ["slurmd"]
    (fake / "slurmd").write_text("#!/bin/sh\n")
    (fake / "slurmd").chmod(0o755)
    assert missing_daemons(path=str(fake), extra_dirs=[str(empty)]) == []
    assert "root" in skip_reason(path=str(fake), extra_dirs=[str(empty)], euid=1000)


def _free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def _memory_mib() -> int:
    """The machine's memory as slurmd counts it (physical pages), in MiB."""
    return os.sysconf("SC_PHYS_PAGES") * os.sysconf("SC_PAGE_SIZE") // 2**20


class OneNodeSlurm:
    """munged, slurmctld and slurmd of one node (this host, 2 CPUs) under ``root``.

    Each daemon runs in the foreground as a child of this process, in a session of its
    own, its output in ``root/<name>.log``; :meth:`close` cancels every job, waits for the
    jobs to end, stops the daemons and then kills whatever process still carries this
    cluster's ``SLURM_CONF`` (a job's process that escaped its job), returning their
    command lines.
    """

    def __init__(self, root: Path) -> None:
        self.root = root
        self.node = socket.gethostname().split(".")[0]
        self.conf = root / "slurm.conf"
        self.socket = root / "munge" / "munge.socket"
        # sockaddr_un holds 108 bytes
        assert len(str(self.socket)) < 100, f"munge socket path too long: {self.socket}"
        self.env = {**os.environ, "SLURM_CONF": str(self.conf)}
        self.procs: dict[str, subprocess.Popen] = {}

    def write_config(self) -> None:
        r = self.root
        for d in ("state", "spool", "munge"):
            (r / d).mkdir(mode=0o700)
        key = r / "munge" / "munge.key"
        key.write_bytes(os.urandom(1024))
        key.chmod(0o600)
        self.conf.write_text(f"""\
ClusterName=segsimtest
SlurmctldHost={self.node}
SlurmUser=root
SlurmdUser=root
SlurmctldPort={_free_port()}
SlurmdPort={_free_port()}
AuthType=auth/munge
CredType=cred/munge
AuthInfo=socket={self.socket}
StateSaveLocation={r / "state"}
SlurmdSpoolDir={r / "spool"}
SlurmctldPidFile={r / "slurmctld.pid"}
SlurmdPidFile={r / "slurmd.pid"}
SlurmctldLogFile={r / "slurmctld.log"}
SlurmdLogFile={r / "slurmd.log"}
SelectType=select/cons_tres
SelectTypeParameters=CR_Core
ProctrackType=proctrack/linuxproc
TaskPlugin=task/none
JobAcctGatherType=jobacct_gather/none
AccountingStorageType=accounting_storage/none
MpiDefault=none
MailProg=/bin/true
ReturnToService=2
NodeName={self.node} CPUs=2 RealMemory={_memory_mib()} State=UNKNOWN
PartitionName=test Nodes={self.node} Default=YES MaxTime=INFINITE State=UP
""")

    def _start(self, name: str, *args: str) -> None:
        exe = find_daemon(name)
        assert exe is not None
        out = open(self.root / f"{name}.out", "wb")   # noqa: SIM115 (closed with the process)
        self.procs[name] = subprocess.Popen([exe, *args], env=self.env, stdout=out,
                                            stderr=subprocess.STDOUT, stdin=subprocess.DEVNULL,
                                            start_new_session=True)
        out.close()

    def start(self, timeout: float = 60) -> None:
        self.write_config()
        m = self.root / "munge"
        # --force: munged wants every directory above its socket open to all users, and
        # pytest's are not (0700); only root's jobs talk to this munged.
        self._start("munged", "--foreground", "--force", f"--socket={self.socket}",
                    f"--key-file={m / 'munge.key'}", f"--pid-file={m / 'munged.pid'}",
                    f"--log-file={m / 'munged.log'}", f"--seed-file={m / 'munged.seed'}")
        self._wait(lambda: self.socket.exists(), 20, "munged's socket")
        self._start("slurmctld", "-D")
        self._start("slurmd", "-D")
        self._wait(self.idle, timeout, f"sinfo to show {self.node} idle")

    def run(self, *cmd: str, check: bool = True, timeout: float = 30
            ) -> subprocess.CompletedProcess:
        """A Slurm command against this cluster."""
        proc = subprocess.run(cmd, env=self.env, capture_output=True, text=True,
                              timeout=timeout)
        if check and proc.returncode != 0:
            raise AssertionError(f"{' '.join(cmd)}: exit {proc.returncode}\n{proc.stderr}"
                                 f"\n{self.logs()}")
        return proc

    def idle(self) -> bool:
        proc = self.run("sinfo", "-h", "-N", "-n", self.node, "-o", "%T", check=False)
        return proc.returncode == 0 and proc.stdout.strip() == "idle"

    def job(self, job_id: str) -> dict[str, str]:
        """``scontrol show job -o`` as a dict (empty once Slurm has forgotten the job)."""
        proc = self.run("scontrol", "show", "job", "-o", job_id, check=False)
        return dict(re.findall(r"(\w+)=(\S*)", proc.stdout)) if proc.returncode == 0 else {}

    def jobs(self) -> list[dict[str, str]]:
        """Every job the controller still knows, ended ones too."""
        proc = self.run("scontrol", "show", "job", "-o")
        return [dict(re.findall(r"(\w+)=(\S*)", line))
                for line in proc.stdout.splitlines() if line.startswith("JobId=")]

    def _wait(self, predicate, timeout: float, what: str) -> None:
        deadline = time.monotonic() + timeout
        while not predicate():
            for name, p in self.procs.items():
                if p.poll() is not None:
                    raise AssertionError(f"{name} exited ({p.returncode}) while waiting "
                                         f"for {what}\n{self.logs()}")
            if time.monotonic() > deadline:
                raise AssertionError(f"timed out after {timeout} s waiting for {what}\n"
                                     f"{self.logs()}")
            time.sleep(0.5)

    def logs(self, tail: int = 3000) -> str:
        parts = []
        for name in DAEMONS:
            for f in (self.root / f"{name}.out",):
                if f.exists():
                    parts.append(f"--- {f.name}\n{f.read_text(errors='replace')[-tail:]}")
        return "\n".join(parts)

    def close(self) -> list[str]:
        if "slurmctld" in self.procs and self.procs["slurmctld"].poll() is None:
            running = [j["JobId"] for j in self.jobs() if j.get("JobState") not in ENDED]
            if running:
                self.run("scancel", *running, check=False)
                try:
                    self._wait(lambda: all(j.get("JobState") in ENDED for j in self.jobs()),
                               60, "the cancelled jobs to end")
                except AssertionError:
                    pass   # the daemons go below anyway, and what is left after them
        for name in reversed(list(self.procs)):   # slurmd, slurmctld, munged
            p = self.procs[name]
            if p.poll() is None:
                p.send_signal(signal.SIGTERM)
                try:
                    p.wait(20)
                except subprocess.TimeoutExpired:
                    p.kill()
                    p.wait(10)
        return self._kill_leftovers()

    def _kill_leftovers(self) -> list[str]:
        """Kill the processes that carry this cluster's SLURM_CONF (only jobs and the
        daemons do: this process passes it in ``env`` and has not got it itself)."""
        left = []
        for p in psutil.process_iter(["pid", "cmdline"]):
            try:
                if p.environ().get("SLURM_CONF") == str(self.conf):
                    left.append(p)
            except (psutil.NoSuchProcess, psutil.AccessDenied, psutil.ZombieProcess):
                continue
        for p in left:
            try:
                p.kill()
            except psutil.NoSuchProcess:
                pass
        return [" ".join(p.info["cmdline"] or []) for p in left]


@pytest.fixture
def slurm(tmp_path) -> Iterator[OneNodeSlurm]:
    """A one-node Slurm under tmp_path/slurm, torn down whatever the test's outcome; a job
    process that outlived the teardown is an error of the test."""
    cluster = OneNodeSlurm(tmp_path / "slurm")
    (tmp_path / "slurm").mkdir()
    try:
        cluster.start()
        yield cluster
    finally:
        leftovers = cluster.close()
    assert not leftovers, f"processes outlived their Slurm jobs: {leftovers}"


def driver_script(directory: Path) -> Path:
    """sweep.sbatch with its sizes edited for this node, as docs/deploy.md asks a user."""
    text = SBATCH.read_text()
    for old, new in (SIZES, JOBS):
        assert text.count(old) == 1, f"sweep.sbatch no longer says {old!r}: update this test"
        text = text.replace(old, new)
    path = directory / "sweep.sbatch"
    path.write_text(text)
    return path


@pytest.mark.slow
@pytest.mark.mpi
@pytest.mark.timeout(600)
@pytest.mark.skipif(skip_reason() is not None, reason=skip_reason() or "")
def test_a_two_by_two_sweep_through_sweep_sbatch(slurm, tmp_path):
    from solver.io.metrics import VARIABLES
    from solver.sweep import load_sweep, open_sweep

    work = tmp_path / "work"      # the submit directory: the driver's log and slurm-logs/
    work.mkdir()
    (work / "base.toml").write_text(TINY_FLOW)
    (work / "sweep.toml").write_text(SWEEP)
    out = tmp_path / "out"
    env = {**slurm.env, "SEGSIM_REPO": str(ROOT), "SEGSIM_PYTHON": sys.executable,
           "SEGSIM_CACHE": str(tmp_path / "cache")}
    t0 = time.monotonic()
    proc = subprocess.run(["sbatch", "--parsable", str(driver_script(work)), "sweep.toml",
                           str(out)], env=env, cwd=work, capture_output=True, text=True,
                          timeout=30)
    assert proc.returncode == 0, proc.stderr
    driver = proc.stdout.strip().split(";")[0]

    def ended() -> bool:
        return slurm.job(driver).get("JobState") in ENDED

    log = work / f"segsim-sweep-{driver}.log"
    try:
        slurm._wait(ended, 400, f"the driver job {driver} to end")
    except AssertionError as exc:
        raise AssertionError(f"{exc}\n--- driver log\n"
                             f"{log.read_text()[-3000:] if log.exists() else ''}") from None
    wall = time.monotonic() - t0
    info = slurm.job(driver)
    text = log.read_text() if log.exists() else "(no driver log)"
    assert (info["JobState"], info["ExitCode"]) == ("COMPLETED", "0:0"), text[-4000:]
    print(f"\nthe driver job, submit to end: {wall:.1f} s")

    # The cases ran in a worker that was a Slurm job of its own, on this node's other CPU.
    workers = [j for j in slurm.jobs() if j.get("JobName") == "segsim-worker"]
    assert len(workers) >= 1, slurm.jobs()
    assert all(j["NumCPUs"] == "1" and j["NodeList"] == slurm.node for j in workers)
    worker_logs = list((work / "slurm-logs" / driver).glob("segsim-worker-*.err"))
    assert any("Registered to:" in f.read_text() for f in worker_logs), worker_logs
    # and it was a one-node job, whose cases start their ranks with Hydra's fork launcher
    script = tmp_path / "worker.sbatch"
    slurm.run("scontrol", "write", "batch_script", workers[0]["JobId"], str(script))
    fork = ROOT / "deploy" / "slurm" / "mpiexec-fork.sh"
    assert f"export SEGSIM_MPIEXEC={fork}\n" in script.read_text(), script.read_text()

    sweep = load_sweep(work / "sweep.toml")
    ds = open_sweep(out).load()
    assert dict(ds["state"].sizes) == {"large_fraction": 2, "period": 2}
    assert (ds["state"].values == "finished").all(), ds["state"].values
    assert sorted(str(c) for c in ds["case_id"].values.ravel()) == sorted(
        c.case_id for c in sweep.cases)
    for name in VARIABLES:
        values = ds[name].values
        assert values.size and np.isfinite(values).all(), name
    # four different cases, not one case four times
    assert len(set(ds["segregation_index"].values.ravel())) == 4
