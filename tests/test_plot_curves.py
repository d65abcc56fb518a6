"""baselines/plot_curves.py: TensorBoard run folders -> a learning-curve PNG and the curves it drew as JSON, and the
same figure redrawn from that JSON once the run folders are gone."""

from __future__ import annotations

import json
import shutil
import sys
from pathlib import Path

import pytest
from torch.utils.tensorboard import SummaryWriter

sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "baselines"))
import plot_curves  # noqa: E402


def _run(folder: Path, success: list[float], resumed_at_step: int | None = None) -> Path:
    """A run folder with the scalars ``baselines/ppo.py`` writes, one point per 512 steps."""
    writer = SummaryWriter(str(folder))
    for update, rate in enumerate(success, start=1):
        step = 512 * update
        writer.add_scalar("charts/success_once", rate, step)
        writer.add_scalar("charts/curriculum_lower_bound", min(1.0, 0.1 * update), step)
        if step == resumed_at_step:
            writer.add_scalar("charts/resumed_at", 1, step)
    writer.close()
    return folder


def test_curves_round_trip_through_their_json(tmp_path):
    runs = [
        _run(tmp_path / "runs" / "equiv_guided_seed1", [0.0, 0.2, 0.5, 0.8]),
        _run(tmp_path / "runs" / "equiv_guided_seed2", [0.0, 0.1, 0.4, 0.9, 0.9], resumed_at_step=1536),
        _run(tmp_path / "runs" / "global_seed1", [0.0, 0.0, 0.0]),
    ]
    first = tmp_path / "first.png"
    assert plot_curves.main([*map(str, runs), "--out", str(first)]) == 0
    data = json.loads(first.with_suffix(".json").read_text())
    by_name = {run["name"]: run for run in data["runs"]}
    assert list(by_name) == ["equiv_guided_seed1", "equiv_guided_seed2", "global_seed1"]
    assert by_name["equiv_guided_seed2"]["success"] == [
        [512, 1024, 1536, 2048, 2560],
        pytest.approx([0, 0.1, 0.4, 0.9, 0.9]),
    ]
    assert by_name["equiv_guided_seed2"]["resumed_at"] == [1536] and by_name["equiv_guided_seed1"]["resumed_at"] == []
    assert plot_curves.group_runs(data["runs"]).keys() == {"equiv_guided", "global"}

    shutil.rmtree(tmp_path / "runs")  # the run folders are gone: the JSON alone redraws the figure
    again = tmp_path / "again.png"
    assert plot_curves.main([str(first.with_suffix(".json")), "--out", str(again)]) == 0
    assert json.loads(again.with_suffix(".json").read_text())["runs"] == data["runs"]
    assert again.stat().st_size > 10_000 and again.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"


def test_band_is_min_max_over_seeds_up_to_the_shortest_run():
    grid, mean, low, high = plot_curves.seed_band([([1, 2, 3], [0.0, 0.5, 1.0]), ([1, 2], [0.2, 0.3])])
    assert grid.tolist() == [1, 2]
    assert mean.tolist() == pytest.approx([0.1, 0.4]) and low.tolist() == [0.0, 0.3] and high.tolist() == [0.2, 0.5]


def test_a_folder_without_ppo_scalars_is_refused(tmp_path):
    (tmp_path / "empty").mkdir()
    with pytest.raises(SystemExit, match="no charts/success_once scalars"):
        plot_curves.main([str(tmp_path / "empty"), "--out", str(tmp_path / "x.png")])
