"""A cbl batch run on a real Slurm (a one-node cluster started here, inside a network namespace
of its own so its daemons are reachable from this machine only): submitted as a job array with
deploy/slurm/submit.sh, one task killed while it runs, the shards `cbl batch status` names
resubmitted, and the merged table equal to a one-process run row for row, the replays byte for
byte. Needs root, iproute2 and Slurm (slurmctld, slurmd, slurm-client, munge: scripts/test.sh
installs them); without them the test says why it skipped."""

import csv
import json
import filecmp
import os
import shutil
import subprocess
import time
import uuid
from pathlib import Path

import pytest

from conftest import ROOT, run_cbl

SLURM = ["slurmctld", "slurmd", "sbatch", "squeue", "scancel", "munged", "munge", "nsenter"]


def missing() -> str:
    if os.geteuid() != 0:
        return "a Slurm cluster and a network namespace need root"
    absent = [t for t in SLURM + ["ip"] if shutil.which(t) is None]
    return f"not installed: {', '.join(absent)} (scripts/test.sh installs them)" if absent else ""


@pytest.fixture
def slurm(tmp_path):
    """A one-node Slurm cluster in a network namespace; yields a function running a command
    inside the namespace with SLURM_CONF set."""
    why = missing()
    if why:
        pytest.skip(why)
    ns = f"cbl-slurm-{uuid.uuid4().hex[:8]}"
    subprocess.run(["ip", "netns", "add", ns], check=True)
    subprocess.run(["ip", "-n", ns, "link", "set", "lo", "up"], check=True)
    # Slurm's daemons resolve their listening address with AI_ADDRCONFIG, which ignores
    # loopback addresses: a private address on the namespace's own loopback gives them one.
    # The namespace has no other interface: nothing can leave the machine from here.
    subprocess.run(["ip", "-n", ns, "addr", "add", "10.255.255.1/32", "dev", "lo"], check=True)
    state = tmp_path / "slurm"
    for d in ("state", "spool", "log"):
        (state / d).mkdir(parents=True)
    memory = int(int(Path("/proc/meminfo").read_text().split()[1]) / 1024 * 0.5)
    conf = state / "slurm.conf"
    conf.write_text(f"""ClusterName=cbltest
SlurmctldHost=localhost(127.0.0.1)
SlurmctldPort=16817
SlurmdPort=16818
SlurmUser=root
AuthType=auth/munge
StateSaveLocation={state}/state
SlurmdSpoolDir={state}/spool
SlurmctldPidFile={state}/slurmctld.pid
SlurmdPidFile={state}/slurmd.pid
SlurmctldLogFile={state}/log/slurmctld.log
SlurmdLogFile={state}/log/slurmd.log
ProctrackType=proctrack/linuxproc
TaskPlugin=task/none
SchedulerType=sched/backfill
SelectType=select/cons_tres
SelectTypeParameters=CR_CPU
ReturnToService=2
MaxArraySize=10001
NodeName=localhost NodeAddr=127.0.0.1 CPUs={os.cpu_count()} RealMemory={memory} State=UNKNOWN
PartitionName=debug Nodes=localhost Default=YES MaxTime=INFINITE State=UP
""")
    env = dict(os.environ, SLURM_CONF=str(conf))
    started_munge = False
    # munged is usable when a credential can be made (`munge -n`); else start one (--force:
    # past a stale socket of a munged that died).
    if subprocess.run(["munge", "-n"], capture_output=True).returncode != 0:
        Path("/run/munge").mkdir(parents=True, exist_ok=True)
        shutil.chown("/run/munge", "munge", "munge")
        subprocess.run(["su", "-s", "/bin/sh", "munge", "-c", "/usr/sbin/munged --force"],
                       check=True)
        deadline = time.monotonic() + 10
        while subprocess.run(["munge", "-n"], capture_output=True).returncode != 0:
            assert time.monotonic() < deadline, "munged did not start"
            time.sleep(0.2)
        started_munge = True

    def inside(*args, **kw):
        # nsenter, not `ip netns exec`: the network namespace only, so slurmd still sees the
        # host's /sys/fs/cgroup (`ip netns exec` mounts a fresh /sys without it).
        return subprocess.run(["nsenter", f"--net=/run/netns/{ns}", *map(str, args)], env=env,
                              capture_output=True, text=True, **kw)

    try:
        inside("slurmctld", "-f", conf, check=True)
        inside("slurmd", "-N", "localhost", "-f", conf, check=True)
        deadline = time.monotonic() + 30
        while "idle" not in inside("sinfo", "-h", "-o", "%T").stdout:
            assert time.monotonic() < deadline, (state / "log" / "slurmctld.log").read_text()
            time.sleep(0.3)
        yield inside
    finally:
        for pid in ("slurmd.pid", "slurmctld.pid"):
            try:
                os.kill(int((state / pid).read_text()), 15)
            except (OSError, ValueError):
                pass
        time.sleep(0.5)
        if started_munge:
            subprocess.run(["pkill", "-x", "munged"], check=False)
        subprocess.run(["ip", "netns", "del", ns], check=False)


def wait_until_done(inside, job: str, timeout: float = 300):
    deadline = time.monotonic() + timeout
    while inside("squeue", "-h", "-j", job).stdout.strip():
        assert time.monotonic() < deadline, f"job {job} still queued"
        time.sleep(0.3)


def merged(cbl_bin, run: Path) -> dict:
    run_cbl(cbl_bin, "batch", "merge", run, "--csv")
    with open(run / "merged.csv", newline="") as f:
        return {(r["variant"], r["flight"]): r for r in csv.DictReader(f)}


def test_a_run_as_a_slurm_array_survives_a_killed_task(cbl_bin, slurm, tmp_path):
    flights = tmp_path / "flights"
    flights.mkdir()
    for corridor in range(1, 9):
        run_cbl(cbl_bin, "fly", "--corridor", corridor, "--duration", "5",
                "-o", flights / f"c{corridor}.mcap")
    variants = ROOT / "samples" / "variants.toml"
    whole, run = tmp_path / "whole", tmp_path / "run"
    # Paths in variants.toml are relative to the repository root.
    for out, shards in ((whole, 1), (run, 3)):
        subprocess.run([str(cbl_bin), "batch", "plan", flights, "--variants", variants,
                        "--shards", str(shards), "-o", out], check=True, cwd=ROOT,
                       capture_output=True)
    run_cbl(cbl_bin, "batch", "run", whole, "--all")

    submit = ROOT / "deploy" / "slurm" / "submit.sh"
    env = {"CBL": str(cbl_bin), "SBATCH_OPTIONS": f"--chdir={tmp_path}"}
    sub = slurm("env", *[f"{k}={v}" for k, v in env.items()], submit, run, "1", check=True)
    job = sub.stdout.strip().split(";")[0]
    # One task at a time (%1): kill task 1 as soon as it runs.
    deadline = time.monotonic() + 120
    killed = False
    while time.monotonic() < deadline:
        states = slurm("squeue", "-h", "-r", "-j", job, "-o", "%i %T").stdout.split("\n")
        if any(line.strip() == f"{job}_1 RUNNING" for line in states):
            slurm("scancel", "--signal=KILL", f"{job}_1")
            killed = True
            break
        if not any(line.strip() for line in states):
            break
        time.sleep(0.05)
    wait_until_done(slurm, job)
    resubmit = json.loads(run_cbl(cbl_bin, "batch", "status", run, "--json").stdout)["resubmit"]
    print(f"killed: {killed}, left to resubmit: {resubmit}")
    text = run_cbl(cbl_bin, "batch", "status", run).stdout
    # Only the killed task can have left work (if it was killed before it finished).
    assert resubmit in ([], [1]), text
    if resubmit:
        assert killed and "sbatch --array=1" in text, text
    # Resubmit what status names (nothing when the kill came too late), until complete.
    sub = slurm("env", *[f"{k}={v}" for k, v in env.items()], submit, run, "1", "--resubmit",
                check=True)
    if sub.stdout.strip():
        wait_until_done(slurm, sub.stdout.strip().split(";")[0])
    final = run_cbl(cbl_bin, "batch", "status", run).stdout
    assert "complete   merge with" in final, final

    assert merged(cbl_bin, run) == merged(cbl_bin, whole)
    outs = sorted(p.relative_to(run / "out") for p in (run / "out").rglob("*.mcap"))
    assert outs == sorted(p.relative_to(whole / "out") for p in (whole / "out").rglob("*.mcap"))
    assert len(outs) == 16
    _, mismatch, errors = filecmp.cmpfiles(run / "out", whole / "out", [str(p) for p in outs],
                                           shallow=False)
    assert not mismatch and not errors, (mismatch, errors)
    assert not list(run.rglob("*.part"))
    # The array's logs say each task ran cbl batch run.
    logs = list(tmp_path.glob("cbl-batch-*.out"))
    assert len(logs) >= 3, logs
