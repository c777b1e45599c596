"""The benchmarks' sweep options, one declaration for all: where the jobs run (a local Ray on
loopback, a cluster, or this process), the journal, resuming after a kill."""
from __future__ import annotations

import os
import sys
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))
from ballcup_ros.scale.sweep import run_sweep  # noqa: E402

JOURNALS = ROOT / "runs" / "sweeps"


def add_arguments(ap, name: str) -> None:
    """``--address``, ``--num-cpus``, ``--serial``, ``--journal``, ``--resume`` on ``ap``."""
    g = ap.add_argument_group("where the jobs run (Ray)")
    g.add_argument("--address", default=None,
                   help="a Ray cluster to join: 'auto' or HOST:PORT of its head (default: a local Ray "
                        "on this machine's cores, bound to 127.0.0.1, no dashboard; docs/scale.md)")
    g.add_argument("--num-cpus", type=int, default=os.cpu_count() or 1,
                   help="CPUs of the local Ray, one job each (default: this machine's)")
    g.add_argument("--serial", action="store_true", help="run the jobs one by one in this process, no Ray")
    g.add_argument("--journal", default=None,
                   help=f"JSON lines, one per finished job (default runs/sweeps/{name}.jsonl)")
    g.add_argument("--resume", action="store_true",
                   help="take the jobs the journal already holds (a killed sweep) instead of running them again")


def sweep(fn, jobs, args, label: str, describe=None, journal_suffix: str = "") -> list:
    """Run ``fn`` over ``jobs`` as ``args`` (from :func:`add_arguments`) say; ``args=None``: serially,
    without a journal (tests). ``journal_suffix`` separates a benchmark's several sweeps."""
    if args is None:
        return run_sweep(fn, jobs, serial=True, label=label, describe=describe)
    journal = Path(args.journal) if args.journal else JOURNALS / f"{label}.jsonl"
    if journal_suffix:
        journal = journal.with_name(journal.stem + journal_suffix + journal.suffix)
    serial = args.serial or len(jobs) <= 1
    if jobs:
        places = getattr(args, "ran_on", set())
        places.add("one process" if serial else (f"a local Ray with {args.num_cpus} CPUs" if args.address is None
                                                 else f"the Ray cluster at {args.address}"))
        args.ran_on = places
    return run_sweep(fn, jobs, journal=journal, resume=args.resume, address=args.address,
                     num_cpus=args.num_cpus, serial=serial, label=label, describe=describe)


def where(args) -> str:
    """Where the sweeps of this run ran, for the generated docs."""
    places = sorted(getattr(args, "ran_on", set())) if args is not None else []
    return " and ".join(places) if places else "nowhere (every job reused)"
