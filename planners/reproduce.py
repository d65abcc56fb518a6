"""Is a re-planned assembly the same plan? Compare two plan folders byte for byte, up to what is measured in time.

A plan folder is ``plan.json``, ``fixtures/*.stl``, ``fixtures/collision.json`` and, when the pieces were made by the
planner, ``collision.json`` (and ``parts/*.stl`` for part-local CAD). Everything in them is decided by counted
budgets and seeded generators, except the timings the summary records (wall and CPU seconds, the reference workload
and the ratio to it), which are left out of the comparison; the references to files are compared as the contents of
the files they resolve to, so two folders at different places compare equal when they name the same meshes.

``python -m planners.reproduce A B`` prints the differences and exits 1 if there are any.
"""

from __future__ import annotations

import json
import sys
from pathlib import Path

from mani_assembly.hashing import file_sha256

TIMING_KEYS = ("seconds", "cpu_seconds", "reference_cpu_seconds", "reference_ratio")
"""Summary fields measured in time (the only ones allowed to differ between two runs of the same planning)."""
GATE_TIMING_KEYS = ("cpu_seconds", "cached")
"""Per-part fields of ``summary.collision_gate`` that depend on time or on the CoACD cache, not on the input."""
PATH_KEYS = ("workcell", "parts_folder", "collision", "poses_file")


def _resolve(ref, folder: Path):
    """A file reference as what it names: a file by its content's hash, a folder by its files' names and hashes."""
    if not isinstance(ref, str):
        return ref
    p = Path(ref)
    p = (p if p.is_absolute() else folder / p).resolve()
    if p.is_file():
        return "sha256:" + file_sha256(p)
    if p.is_dir():
        return {c.name: _resolve(str(c), p) for c in sorted(p.iterdir()) if c.is_file()}
    return f"missing:{p}"


def comparable(plan_json: Path) -> dict:
    """The plan document with its timing fields dropped and its file references resolved to absolute paths."""
    folder = plan_json.parent
    doc = json.loads(plan_json.read_text())
    summary = doc.get("summary", {})
    for key in TIMING_KEYS:
        summary.pop(key, None)
    for gate in summary.get("collision_gate", []):
        for key in GATE_TIMING_KEYS:
            gate.pop(key, None)
    for key in PATH_KEYS:
        if key in doc:
            doc[key] = _resolve(doc[key], folder)
    for part in doc.get("parts", []):
        part["mesh"] = _resolve(part["mesh"], folder)
    return doc


def _diff(a, b, where: str, out: list[str], limit: int = 40) -> None:
    """Append where ``a`` and ``b`` differ: per key of a dict, per entry of a list of dicts, once for any other
    list (a joint path, a pose)."""
    if len(out) >= limit or (a == b and type(a) is type(b)):
        return
    if isinstance(a, dict) and isinstance(b, dict):
        for k in sorted(set(a) | set(b)):
            if k not in a or k not in b:
                out.append(f"{where}.{k}: only in {'the second' if k not in a else 'the first'}")
            else:
                _diff(a[k], b[k], f"{where}.{k}", out, limit)
    elif isinstance(a, list) and isinstance(b, list) and any(isinstance(x, dict) for x in a + b):
        if len(a) != len(b):
            out.append(f"{where}: {len(a)} against {len(b)} entries")
        for k, (x, y) in enumerate(zip(a, b, strict=False)):
            _diff(x, y, f"{where}[{k}]", out, limit)
    else:
        size = f" ({len(a)} against {len(b)} entries)" if isinstance(a, list) and isinstance(b, list) else ""
        out.append(f"{where}: differs{size}: {str(a)[:50]} against {str(b)[:50]}")


def _files(folder: Path) -> dict[str, bytes]:
    names = ["collision.json", *(f"fixtures/{p.name}" for p in sorted((folder / "fixtures").glob("*")))]
    names += [f"parts/{p.name}" for p in sorted((folder / "parts").glob("*"))] if (folder / "parts").is_dir() else []
    return {n: (folder / n).read_bytes() for n in names if (folder / n).is_file()}


def plan_differences(a: str | Path, b: str | Path) -> list[str]:
    """What differs between the plan folders ``a`` and ``b`` (empty: the same plan, byte for byte in every file
    and in ``plan.json`` up to the timings and the spelling of file references)."""
    a, b = Path(a), Path(b)
    out: list[str] = []
    _diff(comparable(a / "plan.json"), comparable(b / "plan.json"), "plan.json", out)
    fa, fb = _files(a), _files(b)
    for name in sorted(set(fa) | set(fb)):
        if name not in fa or name not in fb:
            out.append(f"{name}: only in {a if name in fa else b}")
        elif fa[name] != fb[name]:
            out.append(f"{name}: the bytes differ")
    return out


def main(argv: list[str] | None = None) -> int:
    argv = sys.argv[1:] if argv is None else argv
    if len(argv) != 2:
        print("usage: python -m planners.reproduce PLAN_DIR_A PLAN_DIR_B")
        return 2
    diffs = plan_differences(*argv)
    for d in diffs:
        print(d)
    print("same plan" if not diffs else f"{len(diffs)} difference(s)")
    return 1 if diffs else 0


if __name__ == "__main__":
    sys.exit(main())
