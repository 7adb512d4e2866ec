"""Running a study's tasks: where (in this process, local processes, a Dask cluster), and so that
nothing finished is lost.

Each finished task's rows are written at once, atomically, to ``<out>/runs/<key>.json``
(:func:`deltaservo.common.write_text_atomic`; the key names everything that decides the rows,
:func:`~deltaservo.sim.study.tasks.task_key`). A second run of the same spec finds them and runs
only what is missing; a Ctrl-C loses at most the tasks in flight. The results are assembled from
those files afterwards (:mod:`deltaservo.sim.study.output`).

Executors: ``workers`` = 1 runs in this process; ``workers`` > 1 a
:class:`concurrent.futures.ProcessPoolExecutor`; ``scheduler`` = "tcp://HOST:PORT" a Dask
distributed cluster through its :class:`concurrent.futures`-style executor (``dask[distributed]``,
the ``study`` extra). The rows do not depend on which: :func:`run_task` is a pure function of its
task, computed the same way everywhere.
"""

from __future__ import annotations

import concurrent.futures as cf
import contextlib
import json
import math
import sys
import time
from collections.abc import Callable, Iterator, Sequence
from pathlib import Path
from typing import Any

from deltaservo.common import write_text_atomic
from deltaservo.sim.study.tasks import Task, batch_group, run_task, run_tasks_batch, task_key

__all__ = ["RUNS", "pending", "load_rows", "execute", "connect", "units", "run_unit", "SchedulerError"]

#: the folder of finished tasks inside the output folder
RUNS = "runs"
#: how long to wait for the Dask scheduler before giving up [s]
CONNECT_TIMEOUT_S = 10.0


class SchedulerError(ValueError):
    """The Dask scheduler cannot be reached or used (one line naming the address)."""


def _path(out: Path, task: Task) -> Path:
    return out / RUNS / f"{task_key(task)}.json"


def _read(path: Path) -> list[dict[str, Any]] | None:
    try:
        data = json.loads(path.read_text(encoding="utf-8"))
    except (OSError, ValueError):
        return None  # missing, or cut short by an earlier crash of the file system: run again
    return data.get("rows") if isinstance(data, dict) else None


def pending(out: Path, tasks: Sequence[Task]) -> list[Task]:
    """The tasks without a readable finished file in ``out``."""
    return [t for t in tasks if _read(_path(out, t)) is None]


def load_rows(out: Path, tasks: Sequence[Task]) -> list[dict[str, Any]]:
    """Every finished task's rows, in the tasks' order (tasks not finished are skipped)."""
    rows: list[dict[str, Any]] = []
    for t in tasks:
        r = _read(_path(out, t))
        if r is not None:
            rows.extend(r)
    return rows


def _clean(o: Any) -> Any:
    if isinstance(o, float) and not math.isfinite(o):
        return None
    return o


def _save(out: Path, task: Task, rows: list[dict[str, Any]]) -> None:
    rows = [{k: _clean(v) for k, v in r.items()} for r in rows]
    write_text_atomic(_path(out, task), json.dumps({"key": task_key(task), "rows": rows}, indent=1) + "\n")


def connect(address: str):
    """A Dask :class:`distributed.Client` for ``address`` ("tcp://HOST:PORT"), or a one-line
    :class:`SchedulerError` naming it when it cannot be reached within :data:`CONNECT_TIMEOUT_S`."""
    if not isinstance(address, str) or not address.startswith(("tcp://", "tls://", "inproc://")):
        raise SchedulerError(f"--scheduler must be an address like tcp://HOST:PORT, not {address!r}")
    try:
        from distributed import Client
    except ImportError:
        raise SchedulerError(
            "--scheduler needs dask[distributed] (pip install 'deltaservo[study]')"
        ) from None
    try:
        return Client(address, timeout=f"{CONNECT_TIMEOUT_S}s")
    except (OSError, TimeoutError) as exc:
        raise SchedulerError(
            f"--scheduler {address}: cannot reach the scheduler ({type(exc).__name__})"
        ) from None


def units(tasks: Sequence[Task], batch: int) -> list[list[Task]]:
    """The tasks in units of work: alone, or (``batch`` > 1) up to ``batch`` tasks of one
    :func:`~deltaservo.sim.study.tasks.batch_group` together, in the tasks' order."""
    if batch <= 1:
        return [[t] for t in tasks]
    groups: dict[tuple, list[Task]] = {}
    alone: list[list[Task]] = []
    for t in tasks:
        g = batch_group(t)
        if g is None:
            alone.append([t])
        else:
            groups.setdefault(g, []).append(t)
    out = [ts[i : i + batch] for ts in groups.values() for i in range(0, len(ts), batch)]
    return out + alone


def run_unit(unit: list[Task]) -> list[list[dict[str, Any]]]:
    """Each task's rows: one task by :func:`run_task`, several by the batch backend (one task
    at a time again if the batch itself fails)."""
    if len(unit) == 1:
        return [run_task(unit[0])]
    try:
        return run_tasks_batch(unit)
    except Exception:  # noqa: BLE001 (the single runs then say what is wrong, task by task)
        return [run_task(t) for t in unit]


@contextlib.contextmanager
def _executor(workers: int, client) -> Iterator[cf.Executor | None]:
    if client is not None:
        yield client.get_executor(pure=False)
    elif workers > 1:
        with cf.ProcessPoolExecutor(max_workers=workers) as ex:
            try:
                yield ex
            except BaseException:
                ex.shutdown(wait=False, cancel_futures=True)
                raise
    else:
        yield None


def execute(
    out: Path,
    tasks: Sequence[Task],
    *,
    workers: int = 1,
    client=None,
    batch: int = 1,
    progress: bool = True,
    on_done: Callable[[Task, list[dict[str, Any]]], None] | None = None,
) -> int:
    """Run ``tasks`` (those still pending: the caller filters) and save each as it finishes;
    returns how many ran. ``batch`` > 1: float-backend variants in batches of that size
    (:func:`units`). A progress bar with an ETA on a terminal (stderr)."""
    from tqdm import tqdm

    (out / RUNS).mkdir(parents=True, exist_ok=True)
    bar = tqdm(total=len(tasks), desc="study", unit="run", disable=not (progress and sys.stderr.isatty()))
    done = 0
    t0 = time.perf_counter()
    work = units(tasks, batch)

    def finish(unit: list[Task], results: list[list[dict[str, Any]]]) -> None:
        nonlocal done
        for t, rows in zip(unit, results):
            _save(out, t, rows)
            done += 1
            bar.update(1)
            if on_done is not None:
                on_done(t, rows)

    with bar, _executor(workers, client) as ex:
        if ex is None:
            for unit in work:
                finish(unit, run_unit(unit))
        else:
            futures = {ex.submit(run_unit, unit): unit for unit in work}
            for f in cf.as_completed(futures):
                finish(futures[f], f.result())
    if not bar.disable:
        print(f"study: {done} runs in {time.perf_counter() - t0:.1f} s", file=sys.stderr)
    return done
