"""The determinism contract (docs/DETERMINISM.md) on CPUs this machine is not: the cbl binary
run again under Debian's qemu-user, as an SSE-only CPU (`-cpu Nehalem`: no AVX, no FMA) and as
an AVX2 + FMA CPU without AVX-512 (`-cpu Haswell`).

- the exact engine gives the committed golden bits and this machine's bits on each;
- a flight flown under each emulated CPU is the same bytes as one flown here, and a flight
  flown here replays under each with every topic the same bytes ("reproduces bit for bit");
- ONNX Runtime's kernel path follows the CPU (recorded in `inference.kernels`), and a flight
  of another kernel path replays here within the tolerance, never as a spurious "differs";
- a two-shard batch run with one shard under the emulated Haswell gives the rows an all-native
  run gives (exact engine), and with ONNX Runtime on an SSE-only shard `batch status` and
  `cbl ab` say the variant ran on two platforms.

Emulation costs ~250x: flights here are half a second long (the smooth.toml one starts off the
CBL, so it rolls on mirror-averaged angles; the paper.toml one centred, so its decisions run the
distance model too), and the batch runs the tiny models.
`scripts/test.sh` installs qemu-user (root); without it these tests fail rather than skip,
unless CBL_NO_QEMU=1 says to skip them."""

import hashlib
import json
import os
import shutil
import subprocess
from pathlib import Path

import pytest

from conftest import ROOT, run_cbl

QEMU = shutil.which("qemu-x86_64")
CPUS = ["Nehalem", "Haswell"]
MODELS = ROOT / "samples" / "models"
V2 = ["--angle-model", MODELS / "angle_v2.onnx", "--distance-model", MODELS / "distance_v2.onnx"]
TINY = ROOT / "pilot" / "tests" / "fixtures"
GOLDEN = ROOT / "tests" / "interop" / "golden" / "predict-exact.json"

if os.environ.get("CBL_NO_QEMU") == "1":
    pytestmark = pytest.mark.skip(reason="CBL_NO_QEMU=1")


def emulated(cbl_bin, cpu, *args, check_codes=(0,)):
    """cbl under qemu-x86_64 -cpu CPU."""
    if QEMU is None:
        pytest.fail("qemu-x86_64 not found: scripts/test.sh installs Debian's qemu-user "
                    "(or set CBL_NO_QEMU=1 to skip the emulated-CPU tests)")
    proc = subprocess.run([QEMU, "-cpu", cpu, str(cbl_bin), *map(str, args)],
                          capture_output=True, text=True)
    assert proc.returncode in check_codes, f"[{cpu}] cbl {' '.join(map(str, args))}: {proc.stderr}"
    return proc


def sha256(path):
    return hashlib.sha256(Path(path).read_bytes()).hexdigest()


def estimates(result):
    """(image name, θ, d, action) of `cbl predict --json`, the numbers as exact decimals."""
    return [(Path(r["image"]).name, r["angle_rad"], r["distance"], r["action"])
            for r in json.loads(result.stdout)]


@pytest.fixture(scope="module")
def frames(cbl_bin, tmp_path_factory):
    out = tmp_path_factory.mktemp("frames")
    paths = []
    for i, (y, yaw) in enumerate([(0.0, "0deg"), (0.3, "4deg"), (-0.4, "-6deg"), (0.1, "-2deg")]):
        path = out / f"frame-{i}.png"
        run_cbl(cbl_bin, "sim", "frame", "--corridor", "15", "--x", str(3 + 2 * i), "--y", str(y),
                "--yaw", yaw, "-o", path)
        paths.append(path)
    return paths


def test_the_exact_engine_gives_the_golden_bits_here(cbl_bin, frames):
    got = estimates(run_cbl(cbl_bin, "predict", *V2, "--always-distance", *frames, "--json"))
    if os.environ.get("CBL_BLESS"):
        GOLDEN.parent.mkdir(exist_ok=True)
        GOLDEN.write_text(json.dumps(got, indent=1) + "\n")
    assert got == [tuple(e) for e in json.loads(GOLDEN.read_text())]


@pytest.mark.parametrize("cpu", CPUS)
def test_the_exact_engine_gives_the_golden_bits_on_every_cpu_path(cbl_bin, frames, cpu):
    here = estimates(run_cbl(cbl_bin, "predict", *V2, "--always-distance", *frames, "--json"))
    there = estimates(emulated(cbl_bin, cpu, "predict", *V2, "--always-distance", *frames,
                               "--json"))
    assert there == here
    assert there == [tuple(e) for e in json.loads(GOLDEN.read_text())]


@pytest.mark.parametrize("config", ["paper", "smooth"])
@pytest.mark.parametrize("cpu", CPUS)
def test_a_flight_is_the_same_bytes_flown_and_replayed_on_every_cpu_path(cbl_bin, tmp_path, cpu,
                                                                        config):
    # smooth.toml: the observer's libm calls and the mirror-averaged estimates, rolling back to
    # the CBL; paper.toml: centred, FORWARD with the distance model.
    start = ["--start-y", "0.4", "--start-yaw-deg", "-8"] if config == "smooth" else []
    fly = ["fly", "--corridor", "15", "--seed", "4", "--duration", "0.5", *start, *V2,
           "--config", ROOT / "samples" / "configs" / f"{config}.toml"]
    here, there = tmp_path / "here.mcap", tmp_path / "there.mcap"
    run_cbl(cbl_bin, *fly, "-o", here)
    emulated(cbl_bin, cpu, *fly, "-o", there)
    assert sha256(here) == sha256(there), f"a flight flown on {cpu} differs from one flown here"
    replayed = tmp_path / "replayed.mcap"
    proc = emulated(cbl_bin, cpu, "replay", here, "-o", replayed, "--json")
    reproduction = json.loads(proc.stdout)[0]["reproduction"]
    assert reproduction["verdict"] == "identical", reproduction
    assert reproduction["same_platform"] is True
    assert reproduction["estimates_compared"] >= 3
    for topic in ["/cbl/estimate", "/cbl/command", "/camera/image/compressed", "/sim/truth"]:
        a = run_cbl(cbl_bin, "cat", here, "--topic", topic, "--json").stdout
        b = run_cbl(cbl_bin, "cat", replayed, "--topic", topic, "--json").stdout
        assert a == b, topic


@pytest.mark.parametrize("cpu,kernels", [("Nehalem", "x86_64-sse2"), ("Haswell", "x86_64-fma3")])
def test_onnx_runtime_kernels_follow_the_cpu_and_replays_elsewhere_compare_within_tolerance(
        cbl_bin, tmp_path, cpu, kernels):
    flight = tmp_path / "ort.mcap"
    emulated(cbl_bin, cpu, "fly", "--engine", "onnxruntime", "--corridor", "15", "--seed", "5",
             "--duration", "0.5", *V2, "-o", flight)
    info = json.loads(run_cbl(cbl_bin, "info", flight, "--json").stdout)[0]["inference"]
    assert info["engine"] == "onnxruntime" and info["kernels"] == kernels, info
    here = json.loads(run_cbl(cbl_bin, "info", flight, "--json").stdout)[0]["inference"]["here"]
    proc = run_cbl(cbl_bin, "replay", flight, "-o", tmp_path / "replayed.mcap", "--json")
    reproduction = json.loads(proc.stdout)[0]["reproduction"]
    if here == info["bits"]:
        # The same kernel path here (an AVX2 + FMA machine replaying Haswell's flight): bits.
        assert reproduction["same_platform"] is True
        assert reproduction["verdict"] == "identical", reproduction
    else:
        assert reproduction["same_platform"] is False
        assert kernels in reproduction["platform_note"]
        assert reproduction["verdict"] in ("identical", "within-tolerance"), reproduction
        assert reproduction["max_theta_diff_rad"] <= reproduction["theta_tolerance_rad"]


def tiny_flights(cbl_bin, directory, count=2):
    paths = []
    for seed in range(count):
        path = directory / f"tiny-{seed}.mcap"
        run_cbl(cbl_bin, "fly", "--angle-model", TINY / "angle_tiny.onnx", "--distance-model",
                TINY / "distance_tiny.onnx", "--duration", "2", "--seed", str(seed + 1), "-o", path)
        paths.append(path)
    return paths


def plan(cbl_bin, flights, run, *extra):
    variants = run.parent / "variants.toml"
    variants.write_text(
        '[[variant]]\nname = "a"\n\n[[variant]]\nname = "b"\nset = ["delta_theta_deg=3"]\n')
    # Balanced by size: each flight, with both its variants, on one shard, so each variant has
    # a row from each shard.
    run_cbl(cbl_bin, "batch", "plan", *flights, "--variants", variants, "--models", TINY,
            "--shards", "2", "--balance", "size", "-o", run, *extra)


def rows(run):
    return {p.relative_to(run).as_posix(): sha256(p) for p in sorted((run / "rows").rglob("*.parquet"))}


def test_a_batch_shard_on_another_cpu_gives_the_same_rows_with_the_exact_engine(cbl_bin, tmp_path):
    flights = tiny_flights(cbl_bin, tmp_path)
    native, mixed = tmp_path / "native", tmp_path / "mixed"
    for run in (native, mixed):
        plan(cbl_bin, flights, run)
    run_cbl(cbl_bin, "batch", "run", native, "--all")
    emulated(cbl_bin, "Haswell", "batch", "run", mixed, "--shard", "0")
    run_cbl(cbl_bin, "batch", "run", mixed, "--shard", "1")
    assert rows(native) == rows(mixed) and len(rows(native)) == 4
    status = json.loads(run_cbl(cbl_bin, "batch", "status", mixed, "--json").stdout)
    assert status["platforms"] == {"a": {"cbl-exact/1": 2}, "b": {"cbl-exact/1": 2}}, status


def test_a_batch_shard_on_another_onnx_runtime_kernel_path_is_pointed_out(cbl_bin, tmp_path):
    flights = tiny_flights(cbl_bin, tmp_path)
    run = tmp_path / "ort"
    plan(cbl_bin, flights, run, "--engine", "onnxruntime")
    emulated(cbl_bin, "Nehalem", "batch", "run", run, "--shard", "0")
    run_cbl(cbl_bin, "batch", "run", run, "--shard", "1")
    proc = run_cbl(cbl_bin, "batch", "status", run)
    assert "inference platforms" in proc.stderr and "x86_64-sse2" in proc.stderr, proc.stderr
    ab = run_cbl(cbl_bin, "ab", run, "--a", "a", "--b", "b", "--json")
    notes = json.loads(ab.stdout)["platform_notes"]
    assert any("2 inference platforms" in n for n in notes), notes
    # A run that requires one platform refuses a shard on another, naming both.
    strict = tmp_path / "strict"
    plan(cbl_bin, flights, strict, "--engine", "onnxruntime", "--require-platform", "here")
    proc = emulated(cbl_bin, "Nehalem", "batch", "run", strict, "--shard", "0", check_codes=(1,))
    assert "x86_64-sse2" in proc.stderr and "requires" in proc.stderr, proc.stderr
