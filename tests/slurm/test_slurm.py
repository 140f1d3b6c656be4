"""The Slurm path against a real single-node Slurm (Debian's slurm-wlm and munge).

The fixture starts munged, slurmctld and slurmd as root on private ports with a private
state directory, submits ci-tiny through `silo-slurm` and stops every daemon at the end.
Run with `make test-slurm` (installs slurm-wlm and munge when missing; about 3 minutes);
it is not part of `make test`.
"""
from __future__ import annotations

import os
import re
import shutil
import socket
import subprocess
import sys
import time
from pathlib import Path

import pytest

pytestmark = [pytest.mark.slurm, pytest.mark.dem]

ROOT = Path(__file__).resolve().parents[2]
DAEMONS = ("munged", "mungekey", "slurmctld", "slurmd", "sbatch", "squeue", "scancel", "scontrol")


def _free_ports(n):
    socks, ports = [], []
    for _ in range(n):
        s = socket.socket()
        s.bind(("127.0.0.1", 0))
        socks.append(s)
        ports.append(s.getsockname()[1])
    for s in socks:
        s.close()
    return ports


def _wait(predicate, timeout, what):
    t0 = time.monotonic()
    while time.monotonic() - t0 < timeout:
        if predicate():
            return
        time.sleep(2)
    raise AssertionError(f"timed out after {timeout} s waiting for {what}")


@pytest.fixture(scope="module")
def cluster(tmp_path_factory):
    missing = [d for d in DAEMONS if shutil.which(d) is None and not Path("/usr/sbin", d).exists()]
    if missing:
        pytest.skip(f"Slurm or munge missing ({', '.join(missing)}): run `make test-slurm`")
    if os.geteuid() != 0:
        pytest.skip("slurmd must run as root for a single-node test cluster")
    d = tmp_path_factory.mktemp("slurm")
    (d / "state").mkdir()
    (d / "spool").mkdir()
    mdir = d / "munge"
    mdir.mkdir(mode=0o700)
    key, sock = mdir / "munge.key", mdir / "munge.socket"
    subprocess.run(["mungekey", "-c", "-k", str(key), "-b", "1024"], check=True)
    key.chmod(0o400)
    subprocess.run(["munged", "-f", "-S", str(sock), f"--key-file={key}",
                    f"--log-file={mdir / 'munged.log'}", f"--pid-file={mdir / 'munged.pid'}",
                    f"--seed-file={mdir / 'munged.seed'}"], check=True)
    host = socket.gethostname()
    p_ctld, p_d = _free_ports(2)
    ncpu = os.cpu_count() or 1
    conf = d / "slurm.conf"
    conf.write_text(f"""ClusterName=silotest
SlurmctldHost={host}
SlurmUser=root
SlurmdUser=root
SlurmctldPort={p_ctld}
SlurmdPort={p_d}
AuthType=auth/munge
AuthInfo=socket={sock}
CredType=cred/munge
StateSaveLocation={d / 'state'}
SlurmdSpoolDir={d / 'spool'}
SlurmctldPidFile={d / 'slurmctld.pid'}
SlurmdPidFile={d / 'slurmd.pid'}
SlurmctldLogFile={d / 'slurmctld.log'}
SlurmdLogFile={d / 'slurmd.log'}
ProctrackType=proctrack/linuxproc
TaskPlugin=task/none
SchedulerType=sched/builtin
SelectType=select/cons_tres
SelectTypeParameters=CR_Core
ReturnToService=2
MpiDefault=none
JobAcctGatherType=jobacct_gather/none
AccountingStorageType=accounting_storage/none
KillWait=10
NodeName={host} CPUs={ncpu} RealMemory=1000 State=UNKNOWN
PartitionName=test Nodes=ALL Default=YES MaxTime=INFINITE State=UP
""")
    env = dict(os.environ, SLURM_CONF=str(conf))
    subprocess.run(["slurmctld", "-c", "-f", str(conf)], check=True, env=env)
    subprocess.run(["slurmd", "-f", str(conf)], check=True, env=env)

    def idle():
        out = subprocess.run(["sinfo", "-h", "-o", "%t"], capture_output=True, text=True, env=env)
        return out.stdout.strip() == "idle"
    try:
        _wait(idle, 60, "the node to come up idle")
        yield {"env": env, "dir": d}
    finally:
        for pid_file in ("slurmd.pid", "slurmctld.pid", "munge/munged.pid"):
            p = d / pid_file
            if p.exists():
                try:
                    os.kill(int(p.read_text().split()[0]), 15)
                except (ProcessLookupError, ValueError):
                    pass


def _submit(cluster, runs, time_limit, grace=30):
    out = subprocess.run([sys.executable, "-m", "dem_cases.slurm", "ci-tiny", "--ntasks", "1",
                          "--time", time_limit, "--grace", str(grace), "--runs", str(runs)],
                         capture_output=True, text=True, env=cluster["env"], cwd=ROOT)
    assert out.returncode == 0, out.stderr
    m = re.search(r"submitted array job (\d+)", out.stdout)
    assert m, out.stdout
    return m.group(1)


def _queue(cluster):
    out = subprocess.run(["squeue", "-h", "-o", "%i %T"], capture_output=True, text=True,
                         env=cluster["env"])
    return out.stdout.split()


def _log(runs):
    p = runs / "slurm" / "silo_0.out"
    return p.read_text() if p.exists() else ""


def _no_liggghts_in(run_dir):
    """No LIGGGHTS process left running in this run directory."""
    for proc in Path("/proc").iterdir():
        if proc.name.isdigit():
            try:
                if (proc / "cwd").resolve() == run_dir.resolve():
                    cmd = (proc / "cmdline").read_bytes().replace(b"\0", b" ").decode()
                    if "liggghts" in cmd or "silo-run" in cmd or "dem_cases.run" in cmd:
                        return False
            except (FileNotFoundError, PermissionError, ProcessLookupError):
                pass
    return True


def test_array_task_cancels_requeues_and_resumes(cluster, tmp_path):
    runs = tmp_path / "runs"
    run_dir = runs / "ci-tiny"
    # 1. a one-minute limit: Slurm sends USR1 within the last minute, the task stops the run
    # cleanly and requeues itself (Slurm holds a requeued job for a while before it starts
    # again, so the test cancels it once the requeue is seen)
    job = _submit(cluster, runs, "1")
    _wait(lambda: "requeueing" in _log(runs), 150, "the time-limit requeue")
    _wait(lambda: job in " ".join(_queue(cluster)) and "PENDING" in _queue(cluster), 30,
          "the requeued task to be pending")
    subprocess.run(["scancel", job], check=True, env=cluster["env"])
    _wait(lambda: not _queue(cluster), 60, "the queue to empty after scancel")
    assert not (run_dir / "dumps.done").exists()
    assert "stopped by signal SIGTERM" in _log(runs)
    # 2. submit again with room: it runs, is cancelled mid-drain once a drain restart exists,
    # stops cleanly (no LIGGGHTS left), and is not requeued
    job = _submit(cluster, runs, "10")

    def drain_restarts():
        return sorted((run_dir / "restart").glob("drain.*.restart")) if (run_dir / "restart").exists() else []
    n_before = len(drain_restarts())
    _wait(lambda: len(drain_restarts()) > n_before or (run_dir / "dumps.done").exists(), 150,
          "a new drain restart")
    if not (run_dir / "dumps.done").exists():
        subprocess.run(["scancel", job], check=True, env=cluster["env"])
        _wait(lambda: not _queue(cluster), 60, "the queue to empty after scancel")
        _wait(lambda: _no_liggghts_in(run_dir), 30, "LIGGGHTS to exit after scancel")
        assert not (run_dir / "dumps.done").exists()
    # 3. a third submission resumes from the restarts and finishes the whole pipeline
    _submit(cluster, runs, "10")
    _wait(lambda: not _queue(cluster), 240, "the last submission to finish")
    log = _log(runs)
    assert "make exited with 0" in log, log[-3000:]
    assert re.search(r"resuming ci-tiny from step \d+", log), log[-3000:]
    assert (run_dir / "dumps.done").exists()
    for out in ("fields.h5", "fit.json", "report/index.html"):
        assert (run_dir / out).exists(), out
    # nothing was lost over the interruptions: the frames are spaced by one dump interval
    # from the first drain frame to the last (a gap would mean a lost frame)
    import json
    derived = json.loads((run_dir / "case.json").read_text())["derived"]
    steps = sorted(int(p.name.split(".")[1]) for p in (run_dir / "dumps").glob("dump.*.bin"))
    assert len(steps) >= 3
    assert set(b - a for a, b in zip(steps, steps[1:])) == {derived["dump_every"]}
