"""The SHA-256 of a file, the one way the project hashes files: checkpoints in a results file, submissions on the
leaderboard, plan files compared by content. Standard library only, so that every layer may import it."""

from __future__ import annotations

import hashlib
from pathlib import Path

BLOCK_BYTES = 1 << 20
"""Read in blocks of 1 MiB, so a large checkpoint is never held in memory whole."""


def file_sha256(path: str | Path) -> str:
    """The SHA-256 hex digest (64 lowercase hex digits) of the file's bytes."""
    digest = hashlib.sha256()
    with open(path, "rb") as handle:
        for block in iter(lambda: handle.read(BLOCK_BYTES), b""):
            digest.update(block)
    return digest.hexdigest()
