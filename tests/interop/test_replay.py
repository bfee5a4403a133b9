"""Replayed and re-flown flights are flight logs like recorded ones: the Python mcap tools
decode every channel, and their cbl.replay record reads as plain MCAP metadata."""

from pathlib import Path

import pytest
from mcap.reader import make_reader

from conftest import run_cbl
from test_flightlog import TOPICS, python_messages

SIM = Path(__file__).resolve().parents[2] / "samples" / "flights" / "sim-v1.mcap"


def metadata(path: Path) -> dict:
    with open(path, "rb") as f:
        return {m.name: dict(m.metadata) for m in make_reader(f).iter_metadata()}


@pytest.mark.parametrize(
    "mode,args",
    [
        ("replay", ["replay"]),
        ("controller-only", ["replay", "--reuse-estimates", "--set", "delta_theta_deg=3"]),
        ("refly", ["refly"]),
    ],
)
def test_every_channel_of_a_replay_decodes(cbl_bin, tmp_path, mode, args):
    out = tmp_path / "out.mcap"
    run_cbl(cbl_bin, *args, SIM, "-o", out)
    messages = python_messages(out)
    topics = {t for t, *_ in messages}
    expected = set(TOPICS) if mode != "controller-only" else set(TOPICS) - {"/camera/image/compressed"}
    assert topics == expected
    for topic, schema, *_ in messages:
        assert schema == TOPICS[topic]
    meta = metadata(out)
    assert meta["cbl.replay"]["mode"] == mode
    assert len(meta["cbl.replay"]["source_sha256"]) == 64
    assert "cbl.flight" in meta and "cbl.pilot" in meta


def test_the_frame_table_is_a_csv_others_read(cbl_bin, tmp_path):
    import csv

    out = tmp_path / "frames.csv"
    run_cbl(cbl_bin, "table", SIM, "-o", out)
    rows = list(csv.DictReader(open(out)))
    processed = [r for r in rows if r["processed"] == "true"]
    assert processed and all(70 < float(r["theta_deg"]) < 110 for r in processed)
    assert all(r["end_to_end_ms"] for r in processed)
