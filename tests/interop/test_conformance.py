"""The MCAP conformance inputs (tests/conformance/data, upstream foxglove/mcap): `cbl info`
reports each valid file as complete with the right counts, and `cbl recover` writes a file that
the Python `mcap` reader reads with every message, metadata record and attachment of the input,
byte for byte."""

import hashlib
import json
from pathlib import Path

import pytest
from mcap.reader import make_reader

from conftest import ROOT, run_cbl

DATA = ROOT / "tests" / "conformance" / "data"
INPUTS = sorted(DATA.rglob("*.mcap"))


def expected(path: Path) -> dict:
    """What the upstream record list says the data section holds."""
    records = json.loads(path.with_suffix(".json").read_text())["records"]
    data_end = next(i for i, r in enumerate(records) if r["type"] == "DataEnd")
    data = records[:data_end]

    def fields(r):
        return dict(r["fields"])

    return {
        "messages": [
            (int(f["channel_id"]), int(f["sequence"]), int(f["log_time"]),
             int(f["publish_time"]), bytes(int(b) for b in f["data"]))
            for f in map(fields, (r for r in data if r["type"] == "Message"))
        ],
        "metadata": [
            (f["name"], f["metadata"])
            for f in map(fields, (r for r in data if r["type"] == "Metadata"))
        ],
        "attachments": [
            (f["name"], f["media_type"], int(f["log_time"]), int(f["create_time"]),
             bytes(int(b) for b in f["data"]))
            for f in map(fields, (r for r in data if r["type"] == "Attachment"))
        ],
    }


def test_all_416_inputs_are_here_byte_for_byte():
    assert len(INPUTS) == 416
    sums = {}
    for line in (DATA.parent / "SHA256SUMS").read_text().splitlines():
        digest, name = line.split(maxsplit=1)
        sums[name.removeprefix("./")] = digest
    assert {str(p.relative_to(DATA)): hashlib.sha256(p.read_bytes()).hexdigest() for p in INPUTS} == sums


@pytest.mark.parametrize("path", INPUTS, ids=lambda p: p.stem)
def test_info_and_recover(cbl_bin, path, tmp_path):
    want = expected(path)
    info = json.loads(run_cbl(cbl_bin, "info", path, "--json").stdout)[0]
    assert info["integrity"] == "complete", info["integrity_detail"]
    assert info["message_count"] == len(want["messages"])
    assert info["metadata_count"] == len(want["metadata"])
    assert [a["name"] for a in info["attachments"]] == [a[0] for a in want["attachments"]]

    out = tmp_path / "recovered.mcap"
    report = json.loads(run_cbl(cbl_bin, "recover", path, "-o", out, "--json").stdout)
    assert report["input_ending"] == "complete"
    assert report["problems"] == []
    with open(out, "rb") as f:
        reader = make_reader(f)
        got = [
            (m.channel_id, m.sequence, m.log_time, m.publish_time, m.data)
            for _, _, m in reader.iter_messages(log_time_order=False)
        ]
        metadata = [(m.name, m.metadata) for m in reader.iter_metadata()]
        attachments = [
            (a.name, a.media_type, a.log_time, a.create_time, a.data)
            for a in reader.iter_attachments()
        ]
    assert sorted(got) == sorted(want["messages"])
    assert metadata == want["metadata"]
    assert attachments == want["attachments"]


def test_a_python_written_file_without_chunks_is_complete(cbl_bin, tmp_path):
    from mcap.writer import Writer

    path = tmp_path / "unchunked.mcap"
    with open(path, "wb") as f:
        w = Writer(f, use_chunking=False)
        w.start()
        schema = w.register_schema(name="x", encoding="jsonschema", data=b"{}")
        channel = w.register_channel(topic="/t", message_encoding="json", schema_id=schema)
        for i in range(5):
            w.add_message(channel_id=channel, log_time=i, data=b"{}", publish_time=i)
        w.add_attachment(create_time=1, log_time=2, name="a.txt", media_type="text/plain", data=b"hi")
        w.finish()
    info = json.loads(run_cbl(cbl_bin, "info", path, "--json").stdout)[0]
    assert info["integrity"] == "complete"
    assert info["message_count"] == 5
    assert [a["name"] for a in info["attachments"]] == ["a.txt"]
    assert len(run_cbl(cbl_bin, "cat", path).stdout.splitlines()) == 5
