"""The model-based catch after the DMP's swing-up (no ROS): settings, flight fit, hand-off, the
DMP's rim path, the offset plan, and the reference source that joins them
(:class:`~ballcup_ros.task.catch.source.CatchingDMPSource`)."""
from ballcup_ros.task.catch.policy import CatchingPolicy, load_policy, with_catch
from ballcup_ros.task.catch.settings import CATCH_SCHEMA, CatchSettings, catch_settings
from ballcup_ros.task.catch.source import CatchingDMPSource, IKCannotHoldTheCup

__all__ = ["CATCH_SCHEMA", "CatchSettings", "catch_settings", "CatchingPolicy", "load_policy", "with_catch",
           "CatchingDMPSource", "IKCannotHoldTheCup"]
