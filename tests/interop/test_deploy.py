"""The deploy files hold the contract `cbl batch run` relies on: the Kubernetes Indexed Job
fails an index at once on the bad-input exit code (3), retries the rest per index, ignores
disruptions and runs `cbl batch run` with no shard argument (JOB_COMPLETION_INDEX gives it);
the Slurm scripts parse and pass the run to `cbl batch run` as an array task; the container
image puts ONNX Runtime where the binary finds it."""

import subprocess
import sys

import pytest
import yaml

from conftest import ROOT

DEPLOY = ROOT / "deploy"

# The Kubernetes releases the Job is written for: backoffLimitPerIndex and the FailIndex action
# are on by default from 1.29 (beta; GA in 1.33). Each is validated with kubernetes-validate
# --strict (PyPI: the OpenAPI schemas of every release), which rejects unknown fields and missing
# required ones (1.31 and 1.33 require `status` in onPodConditions).
KUBERNETES_RELEASES = ["1.29", "1.30", "1.31", "1.32", "1.33", "1.34", "1.35", "1.36", "1.37"]


@pytest.mark.parametrize("release", KUBERNETES_RELEASES)
def test_the_indexed_job_validates_strictly_for_every_supported_release(release):
    job = DEPLOY / "k8s" / "indexed-job.yaml"
    done = subprocess.run(
        [sys.executable, "-m", "kubernetes_validate", "--strict", "-k", f"{release}.0", str(job)],
        capture_output=True, text=True)
    assert done.returncode == 0, done.stdout + done.stderr
    assert f"passed for resource job/cbl-batch-v1-v2 against version {release}" in done.stdout


def test_the_indexed_job_carries_the_exit_code_contract():
    job = yaml.safe_load((DEPLOY / "k8s" / "indexed-job.yaml").read_text())
    assert job["apiVersion"] == "batch/v1" and job["kind"] == "Job"
    spec = job["spec"]
    assert spec["completionMode"] == "Indexed"
    assert spec["completions"] >= 1 and spec["parallelism"] >= 1
    assert spec["backoffLimitPerIndex"] >= 1
    pod = spec["template"]["spec"]
    # podFailurePolicy needs restartPolicy Never.
    assert pod["restartPolicy"] == "Never"
    (container,) = pod["containers"]
    assert container["name"] == "cbl"
    command = container["command"] + container["args"]
    assert command[:3] == ["cbl", "batch", "run"] and len(command) == 4, command
    assert "--shard" not in command  # the index comes from JOB_COMPLETION_INDEX
    rules = spec["podFailurePolicy"]["rules"]
    fail = [r for r in rules if r["action"] == "FailIndex"]
    assert fail and fail[0]["onExitCodes"] == {
        "containerName": "cbl", "operator": "In", "values": [3]}
    ignore = [r for r in rules if r["action"] == "Ignore"]
    assert ignore and ignore[0]["onPodConditions"] == [
        {"type": "DisruptionTarget", "status": "True"}]
    mounts = {m["name"]: m["mountPath"] for m in container["volumeMounts"]}
    assert command[3].startswith(mounts["data"] + "/"), "the run lives on the shared volume"


def test_the_slurm_scripts_parse_and_run_a_shard_per_array_task():
    for script in ("cbl-batch.sbatch", "submit.sh"):
        subprocess.run(["bash", "-n", str(DEPLOY / "slurm" / script)], check=True)
    sbatch = (DEPLOY / "slurm" / "cbl-batch.sbatch").read_text()
    directives = [line for line in sbatch.splitlines() if line.startswith("#SBATCH")]
    assert any("--cpus-per-task=1" in d for d in directives), directives
    assert 'batch run "$CBL_RUN"' in sbatch and "--shard" not in sbatch
    submit = (DEPLOY / "slurm" / "submit.sh").read_text()
    assert "--array=" in submit and "slurm_array" in submit and "%${limit}" in submit


def test_the_container_puts_onnx_runtime_beside_the_binary():
    text = (DEPLOY / "Containerfile").read_text()
    assert "scripts/setup.sh" in text
    assert "/opt/cbl/bin/cbl" in text and "/opt/cbl/bin/.ort/lib" in text
