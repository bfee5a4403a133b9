"""The exact engine held to ONNX's own backend test suite (exact-onnx/CONFORMANCE.md).

The pinned onnx wheel's node cases and light model-zoo networks (tests/onnx-backend/
generate.py) run through `exact-onnx`'s `onnx_backend` example:

- no case fails but the six named as beyond float32 (their expanded graph rounds a sum before
  Log), and every light network passes;
- the committed report (exact-onnx/CONFORMANCE.md, conformance.json: each case's status and the
  sha256 of its output bits) is what a fresh run gives: an operator that regresses, a case that
  stops running, or a change of bits fails here until the report is made again
  (`scripts/onnx-conformance.sh`);
- under qemu-user as an SSE-only CPU (`-cpu Nehalem`) and as AVX2 + FMA without AVX-512
  (`-cpu Haswell`), every node case and six of the nine networks (VGG-19, ZFNet-512 and
  AlexNet take minutes emulated) give the same bits as natively.
"""

import json
import os
import shutil
import subprocess
from pathlib import Path

import pytest

from conftest import ROOT

QEMU = shutil.which("qemu-x86_64")
TARGET = Path(os.environ.get("CARGO_TARGET_DIR", ROOT / "target"))
RUNNER = TARGET / "release" / "examples" / "onnx_backend"
EMULATED_NETWORKS = ["test_densenet121", "test_inception_v1", "test_inception_v2",
                     "test_resnet50", "test_shufflenet", "test_squeezenet"]


@pytest.fixture(scope="module")
def cases(tmp_path_factory):
    if not RUNNER.exists():
        pytest.fail(f"{RUNNER} not found: cargo build --release --workspace --all-targets")
    out = tmp_path_factory.mktemp("onnx-backend")
    subprocess.run([str(ROOT / ".venv" / "bin" / "python"),
                    str(ROOT / "tests" / "onnx-backend" / "generate.py"), str(out)],
                   check=True, capture_output=True)
    return out


def run(cases, out, *args, cpu=None):
    cmd = [str(RUNNER), str(cases), "--json", str(out), *args]
    if cpu:
        if QEMU is None:
            pytest.fail("qemu-x86_64 not found: scripts/test.sh installs Debian's qemu-user "
                        "(or set CBL_NO_QEMU=1 to skip the emulated-CPU tests)")
        cmd = [QEMU, "-cpu", cpu, *cmd]
    proc = subprocess.run(cmd, capture_output=True, text=True)
    assert proc.returncode == 0, proc.stderr[-4000:]
    return {c["name"]: c for c in json.loads(Path(out).read_text())}, proc


@pytest.fixture(scope="module")
def native(cases, tmp_path_factory):
    out = tmp_path_factory.mktemp("native")
    result, _ = run(cases, out / "cases.json", "--markdown", str(out / "CONFORMANCE.md"))
    return result, out


def test_no_case_fails_and_every_light_network_passes(native):
    result, _ = native
    failed = {n: c["reason"] for n, c in result.items() if c["status"] == "failed"}
    assert all(r.startswith("known: ") for r in failed.values()), failed
    assert sorted(failed) == sorted(
        f"test_logsoftmax_small_log_probability_float32_axis_{a}_expanded{v}"
        for a in ("-1", "0", "1") for v in ("", "_ver18")), failed
    light = {n: c for n, c in result.items() if c["kind"] == "light"}
    assert len(light) == 9 and all(c["status"] == "passed" for c in light.values()), light
    # The suite really ran: hundreds of cases compared, across the operators.
    passed = [c for c in result.values() if c["status"] == "passed"]
    assert len(passed) >= 400
    ops = {op for c in passed for op in c["operators"]}
    for op in ["Conv", "MaxPool", "AveragePool", "BatchNormalization", "Gemm", "MatMul",
               "Softmax", "Transpose", "Pad", "ReduceMean", "Sum", "HardSwish", "HardSigmoid",
               "Erf", "LayerNormalization", "LRN", "Concat", "Gather", "Slice", "Shape",
               "Cast", "ConstantOfShape", "Range"]:
        assert op in ops, f"no passing case holds {op}"


def test_the_committed_report_is_what_a_fresh_run_gives(native):
    result, out = native
    committed = (ROOT / "exact-onnx" / "CONFORMANCE.md").read_text()
    fresh = (out / "CONFORMANCE.md").read_text()
    assert fresh == committed, "exact-onnx/CONFORMANCE.md is stale: scripts/onnx-conformance.sh"
    summary = json.loads((ROOT / "exact-onnx" / "conformance.json").read_text())
    now = {n: {"status": c["status"], "digest": c.get("digest", "")} for n, c in result.items()}
    changed = {n: (summary.get(n), now.get(n)) for n in set(summary) | set(now)
               if summary.get(n) != now.get(n)}
    assert not changed, f"{len(changed)} cases changed, e.g. {list(changed.items())[:5]}"


@pytest.mark.skipif(os.environ.get("CBL_NO_QEMU") == "1", reason="CBL_NO_QEMU=1")
@pytest.mark.parametrize("cpu", ["Nehalem", "Haswell"])
def test_emulated_cpus_give_the_same_bits(cases, native, cpu, tmp_path):
    result, _ = native
    args = ["--only", "node"]
    emulated, proc = run(cases, tmp_path / "node.json", *args, cpu=cpu)
    networks, _ = run(cases, tmp_path / "light.json", "--only", "light",
                      *[a for n in EMULATED_NETWORKS for a in ("--case", n)], cpu=cpu)
    emulated.update(networks)
    expected_path = "sse2" if cpu == "Nehalem" else "avx2"  # qemu emulates no AVX-512
    assert f"on {expected_path}:" in proc.stderr, proc.stderr[-500:]
    compared = 0
    for name, case in emulated.items():
        want = result[name]
        assert case["status"] == want["status"], (cpu, name, case, want)
        assert case.get("digest", "") == want.get("digest", ""), (cpu, name)
        compared += bool(case.get("digest"))
    assert compared >= 400 + len(EMULATED_NETWORKS)
