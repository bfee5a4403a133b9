#!/usr/bin/env python3
"""Gives every file of a fresh clone that is byte for byte what an earlier run of this script saw
the modification time it had then, so that cargo (which decides what to rebuild by comparing
modification times) rebuilds only the crates whose sources changed since.

    scripts/restore-mtimes.py MANIFEST

A clone gives every file the time of the clone: without this, a CI run in a fresh clone with
its target directory kept rebuilds every crate of the workspace and everything that depends on
a path dependency (third_party/rustdds: ros2-client, ros2link, cbl). MANIFEST (kept beside the
target directory) lists each tracked file's git blob hash and the time this script left it
with. A file whose blob is the one listed gets that time back; any other file keeps its new
time, later than every build that used what was there before, so cargo rebuilds what reads it.
The manifest is then written anew for the next run (through a temporary file, renamed).

Safe as long as one target directory is built from one clone at a time (cargo's lock on the
target directory sees to the builds): a time is given back only with the very bytes it
belonged to."""

import os
import subprocess
import sys
import tempfile
from pathlib import Path


def tracked(root: Path) -> dict:
    """path -> git blob hash of every tracked file (as `git ls-files -s` has them)."""
    out = subprocess.run(["git", "ls-files", "-s", "-z"], cwd=root, check=True,
                         capture_output=True).stdout
    files = {}
    for entry in out.split(b"\0"):
        if not entry:
            continue
        meta, path = entry.split(b"\t", 1)
        mode, blob, _stage = meta.split(b" ")
        if mode.startswith(b"100"):  # regular files (not links or submodules)
            files[path.decode()] = blob.decode()
    # A file edited in the work tree is not its blob: never given an old time.
    modified = subprocess.run(["git", "ls-files", "-m", "-z"], cwd=root, check=True,
                              capture_output=True).stdout
    for path in modified.split(b"\0"):
        if path:
            files[path.decode()] = "modified"
    return files


def read_manifest(path: Path) -> dict:
    entries = {}
    try:
        lines = path.read_text().splitlines()
    except (OSError, UnicodeDecodeError):
        return entries
    for line in lines:
        parts = line.split("\t", 2)
        if len(parts) == 3 and parts[1].isdigit():
            entries[parts[2]] = (parts[0], int(parts[1]))
    return entries


def main() -> int:
    if len(sys.argv) != 2:
        print(__doc__.split("\n\n")[1], file=sys.stderr)
        return 2
    manifest = Path(sys.argv[1])
    root = Path(subprocess.run(["git", "rev-parse", "--show-toplevel"], check=True,
                               capture_output=True, text=True).stdout.strip())
    before = read_manifest(manifest)
    restored = kept = 0
    lines = []
    for path, blob in sorted(tracked(root).items()):
        file = root / path
        try:
            stat = file.stat()
        except OSError:
            continue  # deleted in the work tree
        old = before.get(path)
        if old and old[0] == blob:
            os.utime(file, ns=(stat.st_atime_ns, old[1]))
            mtime = old[1]
            restored += 1
        else:
            mtime = stat.st_mtime_ns
            kept += 1
        lines.append(f"{blob}\t{mtime}\t{path}\n")
    manifest.parent.mkdir(parents=True, exist_ok=True)
    with tempfile.NamedTemporaryFile("w", dir=manifest.parent, delete=False) as tmp:
        tmp.writelines(lines)
    os.replace(tmp.name, manifest)
    print(f"restore-mtimes: {restored} files as the last run saw them, {kept} new or changed",
          file=sys.stderr)
    return 0


if __name__ == "__main__":
    sys.exit(main())
