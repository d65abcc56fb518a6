"""The dataset index format (``<dataset>/index.json``): a release of planned assemblies, one plan folder each.

``mani-assembly dataset build`` (:mod:`planners.dataset`) writes it; the evaluation's ``generated`` suite and the
tests read it here. Each plan folder in a release is an ordinary plan (:func:`mani_assembly.plans.load_plan`).

The document: ``schema_version``, ``release`` (the folder's name), ``seed``, ``version`` (of mani-assembly),
``commands`` (every build run into the folder, in order), and ``assemblies``: one row per variant tried, in id
order, with ``id`` (``<family>_<index>``, the plan folder's name), ``family``, ``index``, ``split`` (``train`` or
``test`` for a planned one, null otherwise), ``parameters`` (the family's ``Params``), ``parts``, ``outcome``
(``planned``, or ``<gate>: <reason>``), ``gate`` (the gate it failed, or null) and ``cpu_seconds`` per gate; a
planned row also has ``steps``, ``sequence``, ``placements``, ``planning_cpu_seconds`` and ``tracked_steps``.
"""

from __future__ import annotations

import json
from pathlib import Path
from typing import Any

from mani_assembly.paths import tasks_dir
from mani_assembly.plans.model import PlanFormatError

DATASET_SCHEMA_VERSION = 1
INDEX_FILE = "index.json"
GENERATED_RELEASE = "generated-v1"
"""The dataset release shipped in ``tasks/`` beside the six: its ``test`` split is the ``generated`` suite."""


def dataset_path(name_or_path: str | Path) -> Path:
    """A release name in ``tasks/`` or a dataset folder -> the folder."""
    path = Path(name_or_path)
    for folder in (path, tasks_dir() / str(name_or_path)):
        if (folder / INDEX_FILE).is_file():
            return folder
    raise FileNotFoundError(f"no dataset {name_or_path!r}: no {INDEX_FILE} in {path} or in {tasks_dir()}")


def load_index(name_or_path: str | Path) -> dict[str, Any]:
    """A dataset's index document, checked for its schema version and its rows' keys."""
    path = dataset_path(name_or_path) / INDEX_FILE
    try:
        doc = json.loads(path.read_text())
    except json.JSONDecodeError as exc:
        raise PlanFormatError(f"{path}: not valid JSON ({exc})") from exc
    if doc.get("schema_version") != DATASET_SCHEMA_VERSION:
        raise PlanFormatError(
            f"{path}: schema_version {doc.get('schema_version')!r}, expected {DATASET_SCHEMA_VERSION}"
        )
    for k, row in enumerate(doc.get("assemblies", [])):
        missing = {"id", "family", "split", "outcome"} - set(row)
        if missing:
            raise PlanFormatError(f"{path}: assemblies[{k}] lacks {sorted(missing)}")
    return doc


def planned_rows(doc: dict[str, Any], split: str | None = None) -> list[dict[str, Any]]:
    """The index's planned variants (of one ``split``, ``train`` or ``test``, if given)."""
    return [r for r in doc["assemblies"] if r["outcome"] == "planned" and split in (None, r["split"])]
