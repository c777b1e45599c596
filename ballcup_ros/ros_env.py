"""DDS stays on this machine unless the user says otherwise.

Every entry point of the project calls :func:`apply_dds_defaults` before rclpy starts.
It sets, only where they are not already set:

* ``ROS_AUTOMATIC_DISCOVERY_RANGE=LOCALHOST`` - discovery only on this host;
* ``FASTRTPS_DEFAULT_PROFILES_FILE`` (and ``FASTDDS_DEFAULT_PROFILES_FILE``) - the
  shipped Fast DDS profile ``config/fastdds_loopback.xml``: UDP on 127.0.0.1 and shared
  memory only, builtin transports off, unicast discovery to 127.0.0.1;
* ``ROS_DOMAIN_ID`` - a domain unique to this run (1-100), announced on stderr, so that
  a run never meets another one. Child processes inherit it, so one graph agrees; to
  join processes started in other terminals, export the announced value there.

Set ``BALLCUP_ROS_NETWORK=robot`` to leave all of these to you (a real robot on a
network: then set ROS_DOMAIN_ID and friends as that robot's network needs).
"""
from __future__ import annotations

import os
import secrets
import sys
from typing import MutableMapping

from . import resources

__all__ = ["NETWORK_SWITCH", "apply_dds_defaults", "pick_domain_id"]

NETWORK_SWITCH = "BALLCUP_ROS_NETWORK"
_FREE_DOMAINS = range(1, 101)   # safe for Fast DDS's port mapping with many participants


def pick_domain_id() -> int:
    """A random ROS domain id in 1..100 (0, the ROS default, is left to others)."""
    return _FREE_DOMAINS[secrets.randbelow(len(_FREE_DOMAINS))]


def apply_dds_defaults(environ: MutableMapping[str, str] | None = None, *,
                       announce: bool = True) -> dict[str, str]:
    """Set the loopback-only DDS defaults in ``environ`` where unset.

    Parameters
    ----------
    environ : mutable mapping, optional
        Default ``os.environ``.
    announce : bool
        Print the chosen domain id on stderr when one was picked.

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
    if not env.get("ROS_DOMAIN_ID"):
        changed["ROS_DOMAIN_ID"] = str(pick_domain_id())
        if announce:
            print(f"[ballcup_ros] ROS_DOMAIN_ID was unset: this run uses ROS_DOMAIN_ID="
                  f"{changed['ROS_DOMAIN_ID']} on loopback only (export it to join other "
                  f"processes; {NETWORK_SWITCH}=robot disables these defaults)", file=sys.stderr)
    env.update(changed)
    return changed
