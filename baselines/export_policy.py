"""Ship a trained PPO policy: keep the model weights and the run's config, drop the optimizer state.

    python baselines/export_policy.py runs/ppo_equiv_guided/checkpoints/last.pt baselines/checkpoints/equiv_guided.pt

Writes ``<out>.pt`` (tensors and plain values only, loadable with ``weights_only=True`` by
``mani_assembly.policies.load_policy``) and ``<out>.json`` (the config, for people and for the leaderboard).
"""

from __future__ import annotations

import json
import sys
from pathlib import Path

import torch


def export_policy(checkpoint: Path, out: Path) -> None:
    state = torch.load(checkpoint, map_location="cpu", weights_only=True)
    config = {**state["config"], "global_step": int(state["global_step"]), "update": int(state["update"])}
    config["resumed_at"] = [int(s) for s in state.get("resumed_at", [])]  # where the curve has its resume marks
    runs_dir = Path(config.get("runs_dir", "runs"))
    if runs_dir.is_absolute():  # a shipped config names no folder of the machine it was trained on
        runs_dir = runs_dir.relative_to(Path.cwd()) if runs_dir.is_relative_to(Path.cwd()) else Path(runs_dir.name)
    config["runs_dir"] = str(runs_dir)
    out.parent.mkdir(parents=True, exist_ok=True)
    torch.save({"model": state["model"], "config": config}, out)
    out.with_suffix(".json").write_text(json.dumps(config, indent=2, sort_keys=True) + "\n")
    print(f"wrote {out} ({out.stat().st_size / 1024:.0f} KiB, {config['global_step']} env steps)")


if __name__ == "__main__":
    if len(sys.argv) != 3:
        raise SystemExit(__doc__)
    export_policy(Path(sys.argv[1]), Path(sys.argv[2]))
