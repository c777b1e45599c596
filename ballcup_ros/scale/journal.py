"""The sweep's journal: one JSON line per finished job, appended and flushed as it finishes,
so that a killed sweep loses only the jobs that were running (no Ray, no rclpy)."""
from __future__ import annotations

import json
import os
from pathlib import Path
from typing import Any, Iterator

__all__ = ["job_key", "Journal"]


def job_key(job: Any) -> str:
    """The canonical text of a job: JSON with sorted keys (a job is JSON data: dicts, lists,
    strings, numbers, booleans, None). Two jobs are the same job when their keys are equal.

    Raises
    ------
    TypeError
        The job is not JSON data.
    """
    try:
        return json.dumps(job, sort_keys=True, separators=(",", ":"))
    except (TypeError, ValueError) as exc:
        raise TypeError(f"a sweep job must be JSON data (dicts, lists, str, numbers, None): {job!r} ({exc})") from None


class Journal:
    """Finished jobs of a sweep in a JSON-lines file: ``{"job": ..., "result": ...}`` per line.

    Parameters
    ----------
    path : str or Path
        The file; its folder is made.
    resume : bool
        Keep the jobs an earlier run finished (a last line cut by a kill is dropped);
        False starts a new journal, an earlier one with jobs in it kept beside it as
        ``<name>.<n>.jsonl`` (:attr:`kept`).
    """

    def __init__(self, path, resume: bool = False):
        self.path = Path(path)
        self.path.parent.mkdir(parents=True, exist_ok=True)
        self.done: dict[str, Any] = {}
        self.kept: Path | None = None
        if resume and self.path.exists():
            self.done = dict(self._read())
            self._rewrite()            # drops a torn last line so that appends start clean
            return
        if self.path.exists() and self.path.stat().st_size > 0:     # forgetting --resume loses nothing
            n = 1
            while (kept := self.path.with_name(f"{self.path.stem}.{n}{self.path.suffix}")).exists():
                n += 1
            os.replace(self.path, kept)
            self.kept = kept
        self.path.write_text("")

    def _read(self) -> Iterator[tuple[str, Any]]:
        with self.path.open(encoding="utf-8") as f:
            for line in f:
                try:
                    entry = json.loads(line)
                    yield job_key(entry["job"]), entry["result"]
                except (ValueError, KeyError, TypeError):
                    continue           # a line cut short by a kill

    def _rewrite(self) -> None:
        tmp = self.path.with_suffix(self.path.suffix + ".tmp")
        with tmp.open("w", encoding="utf-8") as f:
            for key, result in self.done.items():
                f.write(json.dumps({"job": json.loads(key), "result": result}, allow_nan=True) + "\n")
        os.replace(tmp, self.path)

    def __contains__(self, job) -> bool:
        return job_key(job) in self.done

    def __getitem__(self, job):
        return self.done[job_key(job)]

    def add(self, job, result) -> None:
        """Append one finished job and flush it to disk before returning."""
        self.done[job_key(job)] = result
        with self.path.open("a", encoding="utf-8") as f:
            f.write(json.dumps({"job": job, "result": result}, allow_nan=True) + "\n")
            f.flush()
            os.fsync(f.fileno())
