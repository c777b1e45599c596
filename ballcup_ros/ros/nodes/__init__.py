"""Executables: thin shells around the core (ROS 2 nodes and command-line tools)."""
