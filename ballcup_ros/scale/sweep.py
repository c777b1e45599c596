"""A sweep: many independent jobs through one function, on Ray (local or a cluster) or in this
process, each result journaled as it arrives, a progress line with an ETA, a killed sweep
resumed without recomputing what finished. The benchmarks' (algorithm, seed, perturbation)
studies run on it (no rclpy; Ray imported only when used)."""
from __future__ import annotations

import json
import sys
from typing import Any, Callable, Optional, Sequence

from ballcup_ros.scale.journal import Journal, job_key
from ballcup_ros.scale.progress import Progress

__all__ = ["SweepFailed", "run_sweep", "run_job"]


class SweepFailed(RuntimeError):
    """Some jobs raised; every other job finished and is in the journal.

    Attributes
    ----------
    failures : list of (job, str)
        Each failed job and its error (with the worker's traceback where Ray gives one).
    """

    def __init__(self, failures):
        self.failures = list(failures)
        lines = "\n".join(f"  {job_key(job)}: {err.strip().splitlines()[-1] if err.strip() else err}"
                          for job, err in self.failures)
        super().__init__(f"{len(self.failures)} job(s) failed (the others are done and journaled):\n{lines}")


def _as_json(job, result):
    """The result as the journal will give it back (tuples become lists, and so on)."""
    try:
        return json.loads(json.dumps(result, allow_nan=True))
    except (TypeError, ValueError) as exc:
        raise TypeError(f"job {job_key(job)}: its result is not JSON data ({exc})") from None


class _MemoryJournal(dict):
    def __contains__(self, job):
        return dict.__contains__(self, job_key(job))

    def __getitem__(self, job):
        return dict.__getitem__(self, job_key(job))

    def add(self, job, result):
        self[job_key(job)] = result


def run_job(fn: Callable[[Any], Any], job: Any) -> Any:
    """``fn(job)`` with the BLAS and OpenMP pools at one thread, where the job runs: a Ray worker
    (Ray sets ``OMP_NUM_THREADS=1`` for one-CPU tasks, a cluster may not) and this process alike.
    The thread count changes floating-point sums in the linear algebra of eNAC, finite
    differences and CMA-ES, and their runs with them: one thread everywhere makes a job's result
    the same wherever it runs (``test/test_scale.py``)."""
    from threadpoolctl import threadpool_limits
    with threadpool_limits(limits=1):
        return fn(job)


def _pickle_module_by_value(fn) -> None:
    """Functions of a benchmark script imported as a module (not installed on the workers) are
    sent with their code; those of ``__main__`` are already, those of the package are imported."""
    module = sys.modules.get(getattr(fn, "__module__", ""), None)
    if module is None or module.__name__ == "__main__" or module.__name__.startswith("ballcup_ros"):
        return
    from ray import cloudpickle
    cloudpickle.register_pickle_by_value(module)


def run_sweep(fn: Callable[[Any], Any], jobs: Sequence[Any], *, journal=None, resume: bool = False,
              address: Optional[str] = None, num_cpus: Optional[int] = None, serial: bool = False,
              label: str = "sweep", describe: Optional[Callable[[Any, Any], str]] = None,
              stream=None) -> list:
    """Run ``fn(job)`` for every job and return the results in the order of ``jobs``.

    Parameters
    ----------
    fn : callable
        ``fn(job) -> result``: a module-level function, deterministic in its job (a seed is
        part of the job), returning JSON data; run with single-threaded BLAS (:func:`run_job`).
    jobs : sequence
        JSON data each (dicts of algorithm, seed, options, ...); no job twice.
    journal : str or Path, optional
        A JSON-lines file that gets each result as it finishes (flushed); None keeps them in memory.
    resume : bool
        Take the jobs already in ``journal`` from it instead of running them again.
    address : str, optional
        None: a local Ray on loopback (:func:`ballcup_ros.common.local_ray.ray_session`);
        ``"auto"`` or ``"HOST:PORT"``: an existing cluster.
    num_cpus : int, optional
        CPUs of a local Ray (default this machine's). One job takes one CPU.
    serial : bool
        Run the jobs one after the other in this process, without Ray.
    label : str
        The progress line's name.
    describe : callable, optional
        ``describe(job, result) -> str`` shown beside the progress line when a job ends.
    stream : file, optional
        Where the progress goes (default stderr).

    Returns
    -------
    list
        One result per job, as JSON gives it back (the same whether run now or resumed).

    Raises
    ------
    SweepFailed
        After every other job finished, when some raised.
    ValueError
        A job given twice, or ``resume`` without a ``journal``.
    """
    jobs = list(jobs)
    keys = [job_key(j) for j in jobs]
    if len(set(keys)) != len(keys):
        twice = sorted({k for k in keys if keys.count(k) > 1})
        raise ValueError(f"jobs given twice: {twice[:3]}")
    if resume and journal is None:
        raise ValueError("resume needs a journal file")
    book = Journal(journal, resume=resume) if journal is not None else _MemoryJournal()
    todo = [j for j in jobs if j not in book]
    out = stream if stream is not None else sys.stderr
    if getattr(book, "kept", None) is not None:
        out.write(f"{label}: the earlier journal is kept as {book.kept} (--resume continues a journal)\n")
    where = "this process" if serial else ("a local Ray" if address is None else f"Ray at {address}")
    out.write(f"{label}: {len(jobs)} jobs, {len(jobs) - len(todo)} from the journal, {len(todo)} to run "
              f"on {where}" + (f" (journal {journal})" if journal is not None else "") + "\n")
    failures = []

    def finished(job, result):
        try:
            book.add(job, _as_json(job, result))
        except TypeError as exc:            # this job's failure, not the sweep's
            failures.append((job, str(exc)))
            return
        try:
            note = describe(job, result) if describe else ""
        except Exception as exc:  # noqa: BLE001 - a label must not end the sweep
            note = f"(describe failed: {exc!r})"
        progress.finished(note)

    if serial:
        progress = Progress(len(todo), label, stream=out)
        for job in todo:
            try:
                result = run_job(fn, job)
            except Exception as exc:                # the other jobs still run
                import traceback
                failures.append((job, "".join(traceback.format_exception(exc))))
                continue
            finished(job, result)
    elif todo:
        import ray
        from ballcup_ros.common.local_ray import ray_session
        with ray_session(address, num_cpus):
            _pickle_module_by_value(fn)
            task = ray.remote(num_cpus=1)(run_job)
            progress = Progress(len(todo), label, stream=out)     # from here: Ray's start-up is not in the ETA
            fn_ref = ray.put(fn)
            pending = {task.remote(fn_ref, job): job for job in todo}
            while pending:
                ready, _ = ray.wait(list(pending), num_returns=1)
                job = pending.pop(ready[0])
                try:
                    result = ray.get(ready[0])
                except ray.exceptions.RayError as exc:
                    failures.append((job, str(exc)))
                    continue
                finished(job, result)
    if failures:
        raise SweepFailed(failures)
    return [book[j] for j in jobs]
