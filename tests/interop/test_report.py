"""`cbl report` as a person sees it: headless Chromium (Debian's package) loads the page from
disk with the network off, and what it renders is checked — the DOM after load, and a
screenshot that must show the plots (not a blank page)."""

import shutil
import subprocess
from pathlib import Path

import pytest
from PIL import Image

from conftest import ROOT, run_cbl

CHROMIUM = shutil.which("chromium")
FLAGS = [
    "--headless", "--no-sandbox", "--disable-gpu", "--disable-quic", "--no-first-run",
    "--disable-background-networking", "--disable-component-update", "--disable-sync",
    "--hide-scrollbars",
]


def chromium(tmp_path: Path, *args) -> subprocess.CompletedProcess:
    profile = tmp_path / "profile"
    return subprocess.run(
        [CHROMIUM, *FLAGS, f"--user-data-dir={profile}", *map(str, args)],
        capture_output=True, text=True, timeout=120,
    )


@pytest.mark.skipif(CHROMIUM is None, reason="chromium not installed (scripts/test.sh installs it)")
def test_chromium_renders_the_report(cbl_bin, tmp_path):
    flight = ROOT / "samples" / "flights" / "sim-v1.mcap"
    html = tmp_path / "report.html"
    run_cbl(cbl_bin, "report", flight, "-o", html)
    dom = chromium(tmp_path, "--dump-dom", html.as_uri())
    assert dom.returncode == 0, dom.stderr
    for text in ["Flight report", "Failure windows", "Latency per stage", "sha256", "cbl rerun"]:
        assert text in dom.stdout, text
    assert dom.stdout.count("data:image/png;base64,") >= 3
    shot = tmp_path / "shot.png"
    out = chromium(tmp_path, f"--screenshot={shot}", "--window-size=1280,2400", html.as_uri())
    assert out.returncode == 0 and shot.exists(), out.stderr
    image = Image.open(shot).convert("RGB")
    colours = image.getcolors(maxcolors=1 << 20)
    # A page of text alone has a few hundred greys (anti-aliasing); the plots bring the command
    # bands, the curves and the shaded failure windows.
    assert colours is not None and len(colours) > 1000, len(colours or [])
