"""Start a Ray on this machine that talks to nothing but loopback, or join an existing cluster.

A local Ray (``address=None``) binds every server to 127.0.0.1, runs no dashboard and sends no
usage report; a cluster (``address="auto"`` or ``"HOST:PORT"``) is used as it was started
(``ray start --head ...``, docs/scale.md). Ray is imported here, on first use, never at import
time of the package (no rclpy either)."""
from __future__ import annotations

import contextlib
import os
from typing import Iterator, Optional

__all__ = ["LOOPBACK_ENV", "ray_session"]

#: The environment a local Ray's processes are started with. Ray takes the node address
#: from an outward route unless Ray clusters are "disabled", in which case every server binds
#: 127.0.0.1. The dashboard process (started even without the dashboard) asks cloud metadata
#: servers which cloud it runs on, usage reports on or off; the proxy variables send those HTTP
#: requests to a closed loopback port instead (no DNS query, nothing leaves the machine), while
#: loopback addresses go direct.
LOOPBACK_ENV = {
    "RAY_USAGE_STATS_ENABLED": "0",
    "RAY_ENABLE_WINDOWS_OR_OSX_CLUSTER": "0",
    "http_proxy": "http://127.0.0.1:9", "HTTP_PROXY": "http://127.0.0.1:9",
    "https_proxy": "http://127.0.0.1:9", "HTTPS_PROXY": "http://127.0.0.1:9",
    "no_proxy": "localhost,127.0.0.1,::1", "NO_PROXY": "localhost,127.0.0.1,::1",
}


@contextlib.contextmanager
def _environment(values: dict) -> Iterator[None]:
    saved = {k: os.environ.get(k) for k in values}
    os.environ.update(values)
    try:
        yield
    finally:
        for k, v in saved.items():
            if v is None:
                os.environ.pop(k, None)
            else:
                os.environ[k] = v


@contextlib.contextmanager
def _attribute(obj, name: str, value) -> Iterator[None]:
    saved = getattr(obj, name)
    setattr(obj, name, value)
    try:
        yield
    finally:
        setattr(obj, name, saved)


def _on_loopback(address: str) -> bool:
    """True for ``127.x.y.z:PORT``, ``localhost:PORT`` and ``[::1]:PORT``."""
    host = address.rsplit(":", 1)[0].strip("[]") if ":" in address else address
    return host == "localhost" or host == "::1" or host.startswith("127.")


@contextlib.contextmanager
def ray_session(address: Optional[str] = None, num_cpus: Optional[int] = None) -> Iterator[None]:
    """Ray for the duration of the block: an already initialised Ray is used as it is (and left
    running); otherwise a local one is started (``address=None``) or the cluster at ``address``
    joined, and shut down at the end.

    Parameters
    ----------
    address : str, optional
        None: a new local Ray on loopback (never a running cluster, whatever ``RAY_ADDRESS`` or an
        earlier ``ray start`` on this machine say); ``"auto"``: the cluster this machine's ``ray start`` made;
        ``"HOST:PORT"``: the head node's GCS address.
    num_cpus : int, optional
        CPUs of a local Ray (default all of this machine's); ignored when joining a cluster.

    Raises
    ------
    ValueError
        ``num_cpus`` below 1.
    """
    import ray
    if num_cpus is not None and num_cpus < 1:
        raise ValueError(f"num_cpus must be >= 1, got {num_cpus!r}")
    if ray.is_initialized():
        yield
        return
    if address is not None and not _on_loopback(address):
        ray.init(address=address, log_to_driver=False, configure_logging=False)
    else:
        # a local Ray, or a cluster on this machine's loopback (ray start --node-ip-address=127.0.0.1):
        # Ray would turn 127.0.0.1 into the machine's outward address. It reads its "clusters
        # disabled" switch when imported; this process imported it already, so the switch is also
        # set where the node address is decided, for this start
        from ray._private import ray_constants
        local = {"address": "local", "num_cpus": num_cpus, "include_dashboard": False} if address is None \
            else {"address": address}
        saved_address = os.environ.pop("RAY_ADDRESS", None)    # never a cluster found by chance
        try:
            with _environment(LOOPBACK_ENV), _attribute(ray_constants, "ENABLE_RAY_CLUSTER", False):
                ray.init(**local, log_to_driver=False, configure_logging=False)
        finally:
            if saved_address is not None:
                os.environ["RAY_ADDRESS"] = saved_address
    try:
        yield
    finally:
        ray.shutdown()
