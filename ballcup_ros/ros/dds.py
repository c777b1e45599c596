"""DDS stays on this machine unless the user says otherwise.

Every entry point of the project calls :func:`apply_dds_defaults` before rclpy starts.
It sets, only where they are not already set:

* ``ROS_AUTOMATIC_DISCOVERY_RANGE=LOCALHOST`` - discovery only on this host;
* ``FASTRTPS_DEFAULT_PROFILES_FILE`` (and ``FASTDDS_DEFAULT_PROFILES_FILE``) - the
  shipped Fast DDS profile ``config/fastdds_loopback.xml``: UDP on 127.0.0.1 and shared
  memory only, builtin transports off, unicast discovery to 127.0.0.1;
* ``ROS_DOMAIN_ID`` - only for *self-contained* runs (``private_domain=True``: the learner
  with ``use_sim:=true``, tests, benchmarks): a domain unique to this run (1-100), announced
  on stderr, so that such a run never meets another one. It is claimed with a lock file per
  id in ``$TMPDIR/ballcup_ros-domain-locks/`` (held until the process ends), which test
  sessions and other entry points respect; child processes inherit it. Nodes started by hand
  (``sim``, ``torque``, ``dmp``, the learner with ``use_sim:=false``, ...) use the
  environment's ``ROS_DOMAIN_ID`` - ROS's default (0) when unset - so that nodes in separate
  terminals meet, as ROS users expect; discovery stays on localhost either way.

Set ``BALLCUP_ROS_NETWORK=robot`` to leave all of these to you (a real robot on a
network: then set ROS_DOMAIN_ID and friends as that robot's network needs).
"""
from __future__ import annotations

import fcntl
import os
import random
import sys
import tempfile
import time
from pathlib import Path
from typing import Any, Iterable, MutableMapping, Sequence

from ballcup_ros.common import resources

__all__ = ["NETWORK_SWITCH", "apply_dds_defaults", "pick_domain_id", "claim_domain_id",
           "release_domain_id", "argv_parameter"]

NETWORK_SWITCH = "BALLCUP_ROS_NETWORK"
_FREE_DOMAINS = range(1, 101)   # safe for Fast DDS's port mapping with many participants
_LOCK_DIR = Path(tempfile.gettempdir()) / "ballcup_ros-domain-locks"
_held: dict[int, int] = {}     # domain id -> fd holding its lock (released when we exit)
#: ids this process gave back: handed out again only when no other is free (a node this process
#: failed to destroy stays on its domain for as long as the process lives)
_released: set[int] = set()
#: s after a domain was last held before it is handed out again while others are free: the
#: participants of its last user stay in DDS discovery until their lease runs out (Fast DDS:
#: 20 s), and a new user would meet their services as if they were alive
_QUIET_AFTER_USE = 30.0


def claim_domain_id(exclude: Iterable[int] = ()) -> int:
    """A ROS domain id in 1..100 that no other process holding these locks uses.

    The lock is an exclusive, non-blocking ``flock`` on a file per id; the kernel releases it
    when this process ends (the fd is not inherited by children). Ids held within the last
    30 s come last (the lock file's time is set at claim and release): a finished run's
    participants linger in discovery for a while. Falls back to a random id when the lock
    directory cannot be used. 0, the ROS default, is left to others.
    """
    skip = set(exclude) | set(_held)
    candidates = [d for d in _FREE_DOMAINS if d not in skip]
    random.Random(os.getpid() ^ time.time_ns()).shuffle(candidates)
    try:
        _LOCK_DIR.mkdir(exist_ok=True)
        try:
            os.chmod(_LOCK_DIR, 0o1777)   # shared between users, like /tmp
        except OSError:
            pass
    except (ImportError, OSError):
        return candidates[0]
    now = time.time()
    candidates.sort(key=lambda d: (d in _released, _last_held(d) > now - _QUIET_AFTER_USE))   # stable: shuffled
    for domain in candidates:
        try:
            fd = os.open(_LOCK_DIR / f"{domain}.lock", os.O_RDWR | os.O_CREAT, 0o666)
        except OSError:
            continue
        try:
            fcntl.flock(fd, fcntl.LOCK_EX | fcntl.LOCK_NB)
        except OSError:
            os.close(fd)
            continue
        os.set_inheritable(fd, False)
        _mark_held(fd)
        _held[domain] = fd
        return domain
    raise RuntimeError("all ROS domain ids 1..100 are claimed by other runs on this machine")


def release_domain_id(domain: int) -> None:
    """Give back a domain id claimed by :func:`claim_domain_id`."""
    fd = _held.pop(domain, None)
    if fd is not None:
        _released.add(domain)
        _mark_held(fd)
        os.close(fd)


def _mark_held(fd: int) -> None:
    try:
        os.utime(fd)
    except OSError:
        pass


def _last_held(domain: int) -> float:
    """When ``domain``'s lock was last claimed or released (epoch s; 0 if never)."""
    try:
        return (_LOCK_DIR / f"{domain}.lock").stat().st_mtime
    except OSError:
        return 0.0


def pick_domain_id() -> int:
    """A ROS domain id for this run, claimed for the life of this process."""
    return claim_domain_id()


def apply_dds_defaults(environ: MutableMapping[str, str] | None = None, *,
                       private_domain: bool = False, announce: bool = True) -> dict[str, str]:
    """Set the loopback-only DDS defaults in ``environ`` where unset.

    Parameters
    ----------
    environ : mutable mapping, optional
        Default ``os.environ``.
    private_domain : bool
        A self-contained run: claim a ROS domain of its own when ``ROS_DOMAIN_ID`` is unset.
        Otherwise ``ROS_DOMAIN_ID`` is left as it is (unset = ROS's default domain 0).
    announce : bool
        Print the claimed domain id on stderr.

    Returns
    -------
    dict
        The variables that were set by this call (empty when the switch is ``robot``).
    """
    env = os.environ if environ is None else environ
    if env.get(NETWORK_SWITCH, "").strip().lower() == "robot":
        return {}
    profile = str(resources.config_path("fastdds_loopback.xml"))
    wanted = {
        "ROS_AUTOMATIC_DISCOVERY_RANGE": "LOCALHOST",
        "FASTRTPS_DEFAULT_PROFILES_FILE": profile,
        "FASTDDS_DEFAULT_PROFILES_FILE": profile,
        "RMW_IMPLEMENTATION": "rmw_fastrtps_cpp",
    }
    changed = {k: v for k, v in wanted.items() if not env.get(k)}
    if private_domain and not env.get("ROS_DOMAIN_ID"):
        changed["ROS_DOMAIN_ID"] = str(pick_domain_id())
        if announce:
            print(f"[ballcup_ros] self-contained run: it claimed the private ROS_DOMAIN_ID="
                  f"{changed['ROS_DOMAIN_ID']} on loopback only (export it to watch from another "
                  f"terminal; {NETWORK_SWITCH}=robot disables these defaults)", file=sys.stderr)
    env.update(changed)
    return changed


def argv_parameter(argv: Sequence[str], name: str, default: Any = None, node_name: str | None = None) -> Any:
    """The value a ROS command line gives parameter ``name`` (``-p name:=v``, ``--param``, a
    node-qualified ``node:name:=v``, or ``ros__parameters`` of a ``--params-file``; the last one
    wins, as in rcl), parsed as YAML; ``default`` when none does. With ``node_name`` only that
    node's (and ``/**``) values count. Read before rclpy starts (a
    run's domain depends on it); unreadable files are left to rcl to report."""
    import yaml

    args = list(argv)
    if "--ros-args" not in args:
        return default
    args = args[args.index("--ros-args") + 1:]
    if "--" in args:                            # the end of the ROS arguments
        args = args[:args.index("--")]
    value = default
    for flag, arg in zip(args, args[1:]):
        if flag in ("-p", "--param") and ":=" in arg:
            key, raw = arg.split(":=", 1)
            parts = key.split(":")
            if parts[-1] == name and (len(parts) == 1 or node_name is None or parts[0] == node_name):
                try:
                    value = yaml.safe_load(raw)
                except yaml.YAMLError:
                    pass
        elif flag == "--params-file":
            try:
                data = yaml.safe_load(Path(arg).read_text()) or {}
            except (OSError, yaml.YAMLError):
                continue
            for key, node in data.items() if isinstance(data, dict) else ():
                if node_name is not None and key.lstrip("/") not in (node_name, "**"):
                    continue
                params = node.get("ros__parameters", {}) if isinstance(node, dict) else {}
                if isinstance(params, dict) and name in params:
                    value = params[name]
    if isinstance(value, str) and value.strip().lower() in ("true", "false"):
        value = value.strip().lower() == "true"
    return value
