"""The nodes' logic as plain classes (no rclpy): the node shells in ``ros/nodes`` only turn
messages into calls on these and their results into messages, so tests drive the logic
directly with numbers."""
