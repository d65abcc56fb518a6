"""One engine for every sweep (evaluation suites, rollouts, leaderboard verification, plans, datasets, PPO seeds):
``map_jobs(fn, jobs)`` runs ``fn`` on each job in a local process pool or as Ray tasks, and returns the results in
the order of the jobs whichever finished first, so a sweep's output does not depend on the backend or the timing.

Failures are survived. A worker that dies (killed, out of memory, a segfault in the simulator) takes its job with
it; the job runs again, up to ``retries`` more times: Ray's ``max_retries`` on the ``ray`` backend, and on the local
pool a resubmission after ``BrokenProcessPool``, in a process of its own, so that a job that kills its worker does
not take the other jobs' retries with it. An exception raised by ``fn`` is not a failure of the machine: it is not
retried, and it stops the sweep. With ``result_paths`` every job's result is written to its own file as it arrives,
atomically (a temporary file in the same folder, then ``os.replace``), so a sweep that is stopped and started again
reads back what is written and runs only the rest.

The ``local`` backend needs nothing beyond the standard library; ``ray`` needs the ``ray`` extra
(``pip install 'mani-assembly[ray]'``). Without ``address`` it starts a Ray instance on this machine for the sweep
(``workers`` CPUs, no dashboard) and stops it at the end; with ``address`` (``auto``, or ``ray://host:10001``) it
joins that cluster, whose nodes must have this package installed (docs/scaling.md).
"""

from __future__ import annotations

import argparse
import contextlib
import json
import multiprocessing
import os
import signal
import sys
import tempfile
from collections import deque
from collections.abc import Callable, Iterator, Sequence
from concurrent.futures import FIRST_COMPLETED, Future, ProcessPoolExecutor, wait
from concurrent.futures.process import BrokenProcessPool
from pathlib import Path
from typing import Any

__all__ = [
    "BACKENDS",
    "WorkerDied",
    "add_backend_arguments",
    "exit_with_parent",
    "map_jobs",
    "ray_session",
    "read_result",
    "write_json_atomic",
]

BACKENDS = ("local", "ray")
RAY_EXTRA_HINT = "pip install 'mani-assembly[ray]'"


class WorkerDied(RuntimeError):
    """A job's worker process died on every one of its attempts."""


def add_backend_arguments(parser: argparse.ArgumentParser) -> None:
    """``--backend`` and ``--address``, the same on every command that runs a sweep."""
    parser.add_argument(
        "--backend",
        choices=BACKENDS,
        default="local",
        help="where the jobs run: local worker processes (default) or Ray tasks (starts a Ray on this machine "
        f"unless --address is given; needs {RAY_EXTRA_HINT})",
    )
    parser.add_argument(
        "--address",
        default=None,
        help="--backend ray: the Ray cluster to join (auto, or ray://HOST:10001); default: a new one on this machine",
    )


def exit_with_parent(parent_pid: int) -> None:
    """Pool initializer: end this worker when the sweeping process dies (Linux), even mid-job.

    A pool worker otherwise notices its parent's death only when it next talks to it, which in the middle of a job
    of many episodes is minutes later, and goes on running to the end of its job.
    """
    if sys.platform.startswith("linux"):
        import ctypes

        pr_set_pdeathsig = 1
        ctypes.CDLL(None, use_errno=True).prctl(pr_set_pdeathsig, signal.SIGTERM)
    if os.getppid() != parent_pid:  # the parent died before the prctl
        os._exit(1)


def write_json_atomic(path: Path, doc: Any) -> None:
    """Write ``doc`` as JSON to ``path`` so that a reader sees the old file or the whole new one, never a part: a
    temporary file in the same folder (so the rename stays on one file system), then ``os.replace``."""
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    fd, tmp = tempfile.mkstemp(prefix=f".{path.name}.", suffix=".tmp", dir=path.parent)
    try:
        with os.fdopen(fd, "w") as f:
            f.write(json.dumps(doc, indent=1) + "\n")
            f.flush()
            os.fsync(f.fileno())
        os.replace(tmp, path)
    except BaseException:
        Path(tmp).unlink(missing_ok=True)
        raise


def read_result(path: Path) -> dict | None:
    """A job's written result, or None when there is none (a file that does not parse is treated as missing: the
    job runs again and replaces it)."""
    try:
        return json.loads(Path(path).read_text())
    except (FileNotFoundError, json.JSONDecodeError):
        return None


def map_jobs(
    fn: Callable[[Any], dict],
    jobs: Sequence[Any],
    *,
    backend: str = "local",
    address: str | None = None,
    workers: int = 2,
    result_paths: Sequence[Path] | None = None,
    retries: int = 2,
    desc: str | None = None,
    quiet: bool = False,
    fresh_process: bool = False,
    cpus_per_job: float = 1,
) -> list[dict]:
    """``fn(job)`` for each job, the results in the order of ``jobs``.

    ``fn`` must be a picklable top-level function returning a JSON-able dict. With ``result_paths``, job ``i``'s
    result is written atomically to ``result_paths[i]`` as JSON, and a job whose file exists is skipped, its result
    read back (so the results are the JSON round trip of ``fn``'s either way). ``fresh_process``: one new process per
    job (OMPL's global RNG is seeded once per process, so plans need it). ``workers <= 1`` on the local backend,
    without ``fresh_process``, runs the jobs here in this process, one after the other. A job whose worker dies runs
    again up to ``retries`` times; then :class:`WorkerDied`. ``cpus_per_job``: the CPUs a Ray task asks for (a job
    that runs its own worker processes, a PPO run with its envs, asks for more); the local pool ignores it.
    """
    if backend not in BACKENDS:
        raise ValueError(f"backend {backend!r} is not one of: {', '.join(BACKENDS)}")
    if address is not None and backend != "ray":
        raise ValueError(f"address {address!r} is a Ray cluster's: give it with backend 'ray'")
    if result_paths is not None and len(result_paths) != len(jobs):
        raise ValueError(f"{len(result_paths)} result paths for {len(jobs)} jobs: give one per job")
    if retries < 0:
        raise ValueError(f"retries must be >= 0, got {retries}")
    from tqdm import tqdm

    results: list[dict | None] = [None] * len(jobs)
    if result_paths is not None:
        results = [read_result(p) for p in result_paths]
    pending = [i for i, r in enumerate(results) if r is None]
    bar = tqdm(total=len(jobs), initial=len(jobs) - len(pending), desc=desc, unit="job", disable=quiet)

    def record(i: int, result: dict) -> None:
        if result_paths is not None:
            result = json.loads(json.dumps(result))
            write_json_atomic(result_paths[i], result)
        results[i] = result
        bar.update(1)

    try:
        if backend == "ray" and pending:
            _run_ray(fn, jobs, pending, record, address, workers, retries, fresh_process, quiet, cpus_per_job)
        elif backend == "local" and workers <= 1 and not fresh_process:
            for i in pending:
                record(i, fn(jobs[i]))
        elif backend == "local" and pending:
            _run_local(fn, jobs, pending, record, max(1, workers), retries, fresh_process)
    finally:
        bar.close()
    return results  # type: ignore[return-value]  (every slot is filled once the runners return)


def _new_pool(workers: int) -> ProcessPoolExecutor:
    """Spawned workers (a fork of a process that already runs SAPIEN and torch threads can deadlock) that end with
    this process."""
    return ProcessPoolExecutor(
        max_workers=workers,
        mp_context=multiprocessing.get_context("spawn"),
        initializer=exit_with_parent,
        initargs=(os.getpid(),),
    )


def _run_local(
    fn: Callable[[Any], dict],
    jobs: Sequence[Any],
    pending: list[int],
    record: Callable[[int, dict], None],
    workers: int,
    retries: int,
    fresh_process: bool,
) -> None:
    """The local pool: at most ``workers`` jobs in flight, so a broken pool fails only the jobs that were running.

    A first attempt runs in the shared pool (or, with ``fresh_process``, in a pool of one worker of its own); a retry
    always runs alone, where a death can only be its own job's.
    """
    first = deque(pending)
    retry: deque[int] = deque()
    died = dict.fromkeys(pending, 0)
    shared = None if fresh_process else _new_pool(workers)
    flight: dict[Future, tuple[int, ProcessPoolExecutor]] = {}
    try:
        while first or retry or flight:
            while len(flight) < workers and (first or retry):
                i = retry.popleft() if retry else first.popleft()
                pool = shared if shared is not None and died[i] == 0 else _new_pool(1)
                flight[pool.submit(fn, jobs[i])] = (i, pool)
            done, _ = wait(flight, return_when=FIRST_COMPLETED)
            for future in done:
                i, pool = flight.pop(future)
                if pool is not shared:
                    pool.shutdown(wait=False)
                try:
                    result = future.result()
                except BrokenProcessPool:
                    died[i] += 1
                    if died[i] > retries:
                        raise WorkerDied(f"job {i}: its worker died on all {died[i]} attempts") from None
                    retry.append(i)
                    if pool is shared and shared is not None:  # the other jobs it ran come back broken too
                        shared.shutdown(wait=False, cancel_futures=True)
                        shared = _new_pool(workers)
                    continue
                record(i, result)
    finally:
        for _, pool in flight.values():
            pool.shutdown(wait=False, cancel_futures=True)
        if shared is not None:
            shared.shutdown(wait=False, cancel_futures=True)


def _call(fn: Callable[[Any], dict], job: Any) -> dict:
    """The Ray task: ``fn(job)`` (a module-level function, so Ray pickles it once by reference)."""
    return fn(job)


@contextlib.contextmanager
def ray_session(address: str | None = None, cpus: float = 2, quiet: bool = False) -> Iterator[Any]:
    """Ray, ready for tasks: the running instance if this process already has one, else the cluster at ``address``,
    else a new instance on this machine with ``cpus`` CPUs and no dashboard, whose workers import what this
    process imports (as spawned workers do). What this call started, it stops."""
    try:
        import ray
    except ImportError as error:
        raise RuntimeError(f"backend 'ray' needs Ray: {RAY_EXTRA_HINT}") from error
    started = not ray.is_initialized()
    if started:
        options: dict[str, Any] = {"include_dashboard": False, "log_to_driver": not quiet}
        if address is None:
            options["num_cpus"] = cpus
            options["runtime_env"] = {"env_vars": {"PYTHONPATH": os.pathsep.join(p for p in sys.path if p)}}
        ray.init(address=address, **options)
    try:
        yield ray
    finally:
        if started:
            ray.shutdown()


def _call(fn: Callable[[Any], dict], job: Any) -> dict:
    """The Ray task: ``fn(job)``."""
    return fn(job)


def _run_ray(
    fn: Callable[[Any], dict],
    jobs: Sequence[Any],
    pending: list[int],
    record: Callable[[int, dict], None],
    address: str | None,
    workers: int,
    retries: int,
    fresh_process: bool,
    quiet: bool,
    cpus_per_job: float,
) -> None:
    """One Ray task per job (``max_retries`` re-runs a task whose worker died; ``max_calls=1`` gives each job a
    fresh worker process), recorded as they finish."""
    with ray_session(address, max(1, workers) * cpus_per_job, quiet) as ray:
        task = ray.remote(num_cpus=cpus_per_job, max_retries=retries, max_calls=1 if fresh_process else 0)(_call)
        fn_ref = ray.put(fn)
        refs = {task.remote(fn_ref, jobs[i]): i for i in pending}
        try:
            while refs:
                done, _ = ray.wait(list(refs), num_returns=1)
                i = refs.pop(done[0])
                try:
                    result = ray.get(done[0])
                except ray.exceptions.WorkerCrashedError as error:
                    raise WorkerDied(f"job {i}: its worker died on all {retries + 1} attempts") from error
                except ray.exceptions.RayTaskError as error:  # fn raised: raise its own exception here
                    raise error.as_instanceof_cause() from None
                record(i, result)
        finally:
            for ref in refs:  # a failed sweep leaves no task running on a cluster that outlives it
                ray.cancel(ref, force=True)
