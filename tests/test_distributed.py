"""The distributed engine (``mani_assembly/distributed.py``) and the sweeps on it: results in the order of the jobs on
both backends, a killed worker's job retried, a stopped sweep resumed from what it wrote, the evaluate document the
same on the local pool and on Ray, and the commands' ``--backend`` (rollout, plan --all, leaderboard --verify, the
PPO seed sweep)."""

from __future__ import annotations

import json
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest

from mani_assembly import distributed
from mani_assembly.distributed import WorkerDied, map_jobs, ray_session

REPO = Path(__file__).resolve().parents[1]
TIMING = {"created", "wall_time_s", "wall_s", "cpu_s", "median_wall_s"}


# ------------------------------------------------------------------- job functions (top level: workers import them)
def _square(job: int) -> dict:
    return {"job": job, "square": job * job, "pid": os.getpid()}


def _die_once(job: dict) -> dict:
    """Kills its own worker on its first attempt (the marker file remembers it), as an out-of-memory kill would."""
    marker = Path(job["marker"])
    if job.get("die") and not marker.exists():
        marker.write_text(str(os.getpid()))
        os._exit(3)
    return {"job": job["n"], "pid": os.getpid()}


def _always_die(job: int) -> dict:
    os._exit(3)


def _raise(job: int) -> dict:
    raise ValueError(f"job {job} is wrong")


def _logged(job: dict) -> dict:
    """Appends one line per call to ``job['log']``: the calls a sweep made, across its runs."""
    with open(job["log"], "a") as f:
        f.write(f"{job['n']}\n")
    time.sleep(job.get("sleep", 0))
    return {"job": job["n"]}


def _calls(log: Path) -> list[int]:
    return [int(x) for x in log.read_text().split()] if log.exists() else []


def _without_timing(doc):
    if isinstance(doc, dict):
        return {k: _without_timing(v) for k, v in doc.items() if k not in TIMING}
    if isinstance(doc, list):
        return [_without_timing(v) for v in doc]
    return doc


# ------------------------------------------------------------------------------------------------- the local pool
@pytest.mark.parametrize("workers, fresh", [(1, False), (2, False), (2, True)])
def test_local_results_come_in_the_order_of_the_jobs(workers, fresh):
    rows = map_jobs(_square, [3, 1, 2, 5], workers=workers, fresh_process=fresh, quiet=True)
    assert [r["square"] for r in rows] == [9, 1, 4, 25]
    pids = [r["pid"] for r in rows]
    if workers == 1:
        assert set(pids) == {os.getpid()}  # here, in this process
    else:
        assert os.getpid() not in pids
    if fresh:
        assert len(set(pids)) == 4  # one new process per job


@pytest.mark.parametrize("fresh", [False, True])
def test_a_job_whose_local_worker_dies_runs_again(tmp_path, fresh):
    jobs = [{"n": n, "marker": str(tmp_path / "died"), "die": n == 1} for n in range(4)]
    rows = map_jobs(_die_once, jobs, workers=2, fresh_process=fresh, quiet=True)
    assert [r["job"] for r in rows] == [0, 1, 2, 3]
    assert (tmp_path / "died").exists()  # it did die once


def test_a_worker_that_dies_on_every_attempt_ends_the_sweep():
    with pytest.raises(WorkerDied, match="job 0: its worker died on all 2 attempts"):
        map_jobs(_always_die, [0], workers=2, retries=1, quiet=True)


def test_an_error_in_a_job_is_raised_as_it_is_and_not_retried():
    with pytest.raises(ValueError, match="job 1 is wrong"):
        map_jobs(_raise, [1], workers=2, quiet=True)


def test_bad_arguments_name_what_is_wrong(tmp_path):
    with pytest.raises(ValueError, match="backend 'slurm' is not one of: local, ray"):
        map_jobs(_square, [1], backend="slurm")
    with pytest.raises(ValueError, match="2 result paths for 1 jobs"):
        map_jobs(_square, [1], result_paths=[tmp_path / "a", tmp_path / "b"])
    with pytest.raises(ValueError, match="give it with backend 'ray'"):
        map_jobs(_square, [1], address="auto")


def test_results_are_written_atomically_and_a_rerun_skips_them(tmp_path):
    log = tmp_path / "calls.log"
    jobs = [{"n": n, "log": str(log)} for n in range(3)]
    paths = [tmp_path / "out" / f"{n}.json" for n in range(3)]
    first = map_jobs(_logged, jobs, workers=1, result_paths=paths, quiet=True)
    assert first == [{"job": 0}, {"job": 1}, {"job": 2}]
    assert [json.loads(p.read_text()) for p in paths] == first
    assert sorted(os.listdir(tmp_path / "out")) == ["0.json", "1.json", "2.json"]  # no temporary file left behind
    paths[1].unlink()
    (tmp_path / "out" / ".2.json.x.tmp").write_text("{")  # a write cut short: never read as a result
    again = map_jobs(_logged, jobs, workers=1, result_paths=paths, quiet=True)
    assert again == first and _calls(log) == [0, 1, 2, 1]  # only the missing one ran again


def test_an_unreadable_result_file_is_run_again(tmp_path):
    log, path = tmp_path / "calls.log", tmp_path / "0.json"
    path.write_text('{"job": ')
    assert map_jobs(_logged, [{"n": 0, "log": str(log)}], result_paths=[path], workers=1, quiet=True) == [{"job": 0}]
    assert _calls(log) == [0] and json.loads(path.read_text()) == {"job": 0}


KILLED_SWEEP = """
import sys
from pathlib import Path
sys.path.insert(0, {tests!r})
from mani_assembly.distributed import map_jobs
from test_distributed import _logged

if __name__ == "__main__":
    out = Path(sys.argv[1])
    jobs = [{{"n": n, "log": str(out / "calls.log"), "sleep": 1.0}} for n in range(6)]
    rows = map_jobs(_logged, jobs, workers=2, result_paths=[out / f"{{n}}.json" for n in range(6)], quiet=True)
    print([r["job"] for r in rows])
"""


@pytest.mark.skipif(not sys.platform.startswith("linux"), reason="the workers' parent-death signal is Linux's")
def test_a_sweep_killed_mid_way_runs_only_the_rest_when_started_again(tmp_path):
    script = tmp_path / "sweep.py"
    script.write_text(KILLED_SWEEP.format(tests=str(REPO / "tests")))
    out = tmp_path / "out"
    out.mkdir()
    sweep = subprocess.Popen([sys.executable, str(script), str(out)], stdout=subprocess.PIPE, text=True)
    deadline = time.monotonic() + 120
    while not list(out.glob("[0-9].json")) and time.monotonic() < deadline:
        time.sleep(0.05)
    sweep.send_signal(signal.SIGKILL)  # the sweep itself, mid-way: its workers end with it
    sweep.wait(timeout=10)
    written = sorted(int(p.stem) for p in out.glob("[0-9].json"))
    assert written and len(written) < 6, f"the kill came too late to test anything: {written}"
    time.sleep(1.5)  # a worker still running would log another call now
    before = _calls(out / "calls.log")
    done = subprocess.run([sys.executable, str(script), str(out)], capture_output=True, text=True, timeout=300)
    assert done.returncode == 0, done.stderr[-2000:]
    assert done.stdout.strip() == "[0, 1, 2, 3, 4, 5]"
    rerun = _calls(out / "calls.log")[len(before) :]
    assert not set(rerun) & set(written), "a job already written ran again"
    assert sorted(set(rerun) | set(written)) == list(range(6))


# ------------------------------------------------------------------------------------------------------------ Ray
@pytest.fixture(scope="module")
def ray_cluster():
    """One local Ray for the module's tests (starting one costs 10-30 s here); map_jobs joins it. Ray is imported
    here, not at the top: the local pool's spawned workers import this module too, and need it not."""
    import ray

    with ray_session(cpus=2, quiet=True):
        yield ray


@pytest.mark.parametrize("fresh", [False, True])
def test_ray_results_come_in_the_order_of_the_jobs(ray_cluster, fresh):
    rows = map_jobs(_square, [3, 1, 2, 5], backend="ray", fresh_process=fresh, quiet=True)
    assert [r["square"] for r in rows] == [9, 1, 4, 25]
    if fresh:
        assert len({r["pid"] for r in rows}) == 4
    assert ray_cluster.is_initialized()  # the session it joined is left running


def test_a_ray_task_whose_worker_dies_runs_again(ray_cluster, tmp_path):
    jobs = [{"n": n, "marker": str(tmp_path / "died"), "die": n == 2} for n in range(4)]
    rows = map_jobs(_die_once, jobs, backend="ray", quiet=True)
    assert [r["job"] for r in rows] == [0, 1, 2, 3] and (tmp_path / "died").exists()


def test_a_ray_job_dying_every_time_or_raising_ends_the_sweep(ray_cluster):
    with pytest.raises(WorkerDied):
        map_jobs(_always_die, [0], backend="ray", retries=1, quiet=True)
    with pytest.raises(ValueError, match="job 4 is wrong"):
        map_jobs(_raise, [4], backend="ray", quiet=True)


def test_ray_resumes_from_the_same_result_files(ray_cluster, tmp_path):
    log = tmp_path / "calls.log"
    jobs = [{"n": n, "log": str(log)} for n in range(3)]
    paths = [tmp_path / f"{n}.json" for n in range(3)]
    local = map_jobs(_logged, jobs[:2], workers=1, result_paths=paths[:2], quiet=True)
    rows = map_jobs(_logged, jobs, backend="ray", result_paths=paths, quiet=True)
    assert rows[:2] == local and rows[2] == {"job": 2} and _calls(log) == [0, 1, 2]


@pytest.mark.slow
def test_evaluate_gives_the_same_document_on_both_backends(ray_cluster, tmp_path):
    from mani_assembly.evaluation.evaluate import evaluate

    small = dict(episodes=2, robot="floating_panda_gripper", max_steps=20, tasks=["hexagon", "round"], seed_start=3)
    local = evaluate(workers=2, **small)
    on_ray = evaluate(workers=2, backend="ray", resume=tmp_path / "parts", **small)
    assert _without_timing(on_ray) == _without_timing(local)
    assert [t for t in local["tasks"]] == ["hexagon", "round"]
    assert len(list((tmp_path / "parts").glob("*.json"))) == 2  # one written row per task


@pytest.mark.slow
def test_a_whole_assembly_rollout_gives_the_same_document_on_ray(ray_cluster):
    """Two zero-error beams rollouts: one job per seed on Ray (each Ray worker builds its own Assembly-v1) against
    both seeds in one env here."""
    from mani_assembly.evaluation.rollout import run_rollouts

    small = dict(assembly="beams", episodes=2, seed=4, noise=0.0, progress=False)
    here = run_rollouts(**small)
    on_ray = run_rollouts(episodes_per_job=1, backend="ray", **small)
    assert _without_timing(on_ray) == _without_timing(here)
    assert here["protocol"]["seeds"] == [4, 5] and here["summary"]["whole_success"] == 2


# ------------------------------------------------------------------------------------------------- the commands
def test_evaluate_resumes_from_its_written_rows(tmp_path, monkeypatch):
    from mani_assembly.evaluation import evaluate as evaluate_module
    from mani_assembly.evaluation import runner

    small = dict(episodes=1, robot="floating_panda_gripper", max_steps=5, tasks=["oval"], workers=1)
    first = evaluate_module.evaluate(resume=tmp_path, **small)
    (row,) = tmp_path.glob("oval-*.json")
    monkeypatch.setattr(runner, "evaluate_task", lambda *a, **k: pytest.fail("a written task ran again"))
    again = evaluate_module.evaluate(resume=tmp_path, **small)
    assert _without_timing(again) == _without_timing(first)
    assert row.exists()
    # another protocol is another job: it does not read the first one's row
    assert runner.job_file("oval", {"task": "oval", "episodes": 1}, "x") != runner.job_file(
        "oval", {"task": "oval", "episodes": 2}, "x"
    )


def test_rollout_splits_seeds_into_jobs_and_merges_them_in_seed_order(monkeypatch):
    from mani_assembly.evaluation import rollout

    seen = []

    def fake(job: dict) -> dict:
        seen.append((job["seed"], job["episodes"]))
        steps = [{"success": True, "reason": None}]
        records = [
            {"seed": s, "whole_success": True, "steps": steps, "wall_s": 1.0, "sim_time_s": 2.0}
            for s in range(job["seed"], job["seed"] + job["episodes"])
        ]
        return {"assembly": "beams", "moving": ["post"], "records": records}

    monkeypatch.setattr(rollout, "_rollout_job", fake)
    doc = rollout.run_rollouts("beams", episodes=5, seed=10, episodes_per_job=2, workers=1, progress=False)
    assert seen == [(10, 2), (12, 2), (14, 1)]
    assert doc["protocol"]["seeds"] == [10, 11, 12, 13, 14] and doc["summary"]["whole_success"] == 5
    with pytest.raises(ValueError, match="a video records the episodes of one env"):
        rollout.run_rollouts("beams", episodes=2, episodes_per_job=1, video_dir="v", progress=False)
    with pytest.raises(SystemExit) as exit_code:
        rollout.main(["--assembly", "beams", "--episodes-per-job", "0", "--backend", "ray"])
    assert exit_code.value.code == 2


def test_plan_all_runs_one_fresh_process_per_plan_on_the_backend(monkeypatch, capsys):
    import planners.cli as cli

    calls = {}

    def fake(fn, jobs, **options):
        calls.update(options, fn=fn, names=[j["name"] for j in jobs])
        return [{"assembly": j["name"], "error": "not planned in this test"} for j in jobs]

    monkeypatch.setattr(cli, "map_jobs", fake)
    assert cli.main(["--all", "--backend", "ray", "--address", "auto", "--jobs", "3", "--quiet"]) == 1
    assert calls["fn"] is cli._plan_one and calls["fresh_process"] is True
    assert (calls["backend"], calls["address"], calls["workers"]) == ("ray", "auto", 3)
    assert len(calls["names"]) == 6 and "FAILED: not planned in this test" in capsys.readouterr().out


def test_leaderboard_verify_evaluates_on_the_backend(monkeypatch, tmp_path):
    from leaderboard import build

    asked = {}

    def fake_verify(path, verified, root, episodes, workers, evaluate_fn=None):
        asked.update(evaluate_fn.keywords, workers=workers)
        raise build.VerificationRefused("not verified in this test")

    monkeypatch.setattr(build, "verify", fake_verify)
    monkeypatch.setattr(build, "build", lambda *a, **k: 0)
    argv = ["--verify", str(tmp_path / "x.json"), "--backend", "ray", "--address", "auto", "--workers", "4"]
    assert build.main(argv) == 1  # refused
    assert asked == {"backend": "ray", "address": "auto", "workers": 4}


@pytest.mark.slow
def test_the_ppo_seed_sweep_trains_what_is_left_and_skips_finished_runs(tmp_path):
    import torch

    finished = tmp_path / "equiv_guided_seed2" / "checkpoints" / "last.pt"  # a run that holds its budget already
    finished.parent.mkdir(parents=True)
    torch.save({"global_step": 32}, finished)
    cmd = [sys.executable, str(REPO / "baselines" / "sweep.py"), "--variants", "equiv_guided", "--seeds", "1", "2"]
    cmd += ["--runs-dir", str(tmp_path), "--workers", "1", "--quiet", "--"]
    cmd += ["--total-timesteps", "32", "--num-envs", "1", "--num-steps", "32", "--num-minibatches", "2"]
    done = subprocess.run(cmd, cwd=REPO, capture_output=True, text=True, timeout=600)
    assert done.returncode == 0, done.stderr[-3000:]
    summary = json.loads((tmp_path / "sweep.json").read_text())
    assert [(r["variant"], r["seed"], r["global_step"]) for r in summary["runs"]] == [
        ("equiv_guided", 1, 32),
        ("equiv_guided", 2, 32),
    ]
    assert not (tmp_path / "equiv_guided_seed2" / "sweep.log").exists()  # finished: ppo.py never ran for it
    trained = tmp_path / "equiv_guided_seed1" / "checkpoints" / "last.pt"
    stamp = trained.stat().st_mtime_ns
    again = subprocess.run(cmd, cwd=REPO, capture_output=True, text=True, timeout=300)
    assert again.returncode == 0, again.stderr[-3000:]
    assert trained.stat().st_mtime_ns == stamp  # written: not trained again
    assert json.loads((tmp_path / "sweep.json").read_text())["runs"] == summary["runs"]
    taken = subprocess.run(cmd + ["--seed", "4"], cwd=REPO, capture_output=True, text=True, timeout=300)
    assert taken.returncode == 2 and "the sweep sets --variant, --seed" in taken.stderr


def test_the_engine_imports_nothing_heavy():
    """The default backend and the sweeps' command lines need neither Ray nor torch to start, and the engine imports
    nothing of the project, so every layer may use it (docs/architecture.md)."""
    from test_import_graph import read_graph

    assert read_graph()["mani_assembly.distributed"] == set()
    code = "import sys, mani_assembly.distributed; print('ray' in sys.modules, 'torch' in sys.modules)"
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True).stdout
    assert out.split() == ["False", "False"]
    assert distributed.BACKENDS == ("local", "ray")
