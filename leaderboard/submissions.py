"""The submissions folder read: every valid results file as an :class:`Entry`, with its verification record, and
one error line per rejected file."""

from __future__ import annotations

from dataclasses import dataclass
from functools import cached_property
from pathlib import Path

from leaderboard.checks import (
    FLAGGED,
    LEGACY,
    ROOT,
    UNVERIFIED,
    VERIFIED,
    Trust,
    check_submission,
    read_json,
)
from leaderboard.trust import check_record, compare
from mani_assembly.hashing import file_sha256
from mani_assembly.protocol import (
    FLOOR_POLICIES,
)


# ------------------------------------------------------------------------------------------------- entries
@dataclass
class Entry:
    """One valid submission file: its document, trust and (when re-run) its verification."""

    file: str
    doc: dict
    trust: Trust
    sha256: str  # of the submission file's bytes: a verification is of exactly this file
    verification: dict | None = None
    stale: bool = False  # a verification exists but of an earlier version of the file

    @property
    def name(self) -> str:
        return str(self.doc.get("name") or Path(self.file).stem)

    @property
    def legacy(self) -> bool:
        return self.trust.level == LEGACY

    @property
    def floor(self) -> bool:
        """A sanity floor (blind push, random): shown beside the entries, never ranked among them."""
        return not self.legacy and self.doc.get("policy") in FLOOR_POLICIES

    @property
    def key(self) -> tuple[str, ...]:
        """The protocol it is measured under: (suite, robot, preset, noise_mode); (suite,) for legacy files."""
        if self.legacy:
            return (self.doc["suite"],)
        p = self.doc["protocol"]
        return (self.doc["suite"], p["robot"], p["preset"], p["noise_mode"])

    @cached_property  # a bootstrap: computed once (load_submissions sets verification and stale before any use)
    def comparison(self) -> dict | None:
        return None if self.verification is None or self.stale else compare(self.doc, self.verification["result"])

    @property
    def status(self) -> str:
        if self.trust.level != UNVERIFIED:
            return self.trust.level
        comparison = self.comparison
        if comparison is None:
            return UNVERIFIED
        return VERIFIED if comparison["consistent"] else FLAGGED


def load_submissions(
    folder: Path, verified: Path | None = None, root: Path = ROOT, load_checkpoints: bool = True
) -> tuple[list[Entry], list[str]]:
    """Every valid file in ``folder`` as an :class:`Entry` (with its ``verified/`` record when there is one), and
    one error line per problem, naming the file."""
    verified = verified if verified is not None else folder.parent / "verified"
    entries, errors = [], []
    for path in sorted(folder.glob("*.json")):
        doc, problem = read_json(path)
        if problem:
            errors.append(problem)
            continue
        problems, trust = check_submission(doc, root, load_checkpoints)
        if problems:
            errors += [f"{path.name}: {p}" for p in problems]
            continue
        entry = Entry(path.name, doc, trust, file_sha256(path))
        record_path = verified / path.name
        if record_path.is_file():
            record, problem = read_json(record_path)
            if problem:
                errors.append(f"verified/{problem}")
                continue
            if trust.level != UNVERIFIED:
                errors.append(f"verified/{path.name}: {path.name} is {trust.level}, it cannot have a verification")
                continue
            bad = check_record(record, path.name, doc, trust)
            if bad:
                errors += [f"verified/{path.name}: {p}" for p in bad]
                continue
            entry.verification, entry.stale = record, record.get("submission_sha256") != entry.sha256
        entries.append(entry)
    if verified.is_dir():
        names = {p.name for p in folder.glob("*.json")}
        errors += [
            f"verified/{p.name}: no submission {p.name}" for p in sorted(verified.glob("*.json")) if p.name not in names
        ]
    return entries, errors
