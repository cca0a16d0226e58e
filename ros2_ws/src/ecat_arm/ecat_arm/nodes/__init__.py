"""The graph's ROS 2 nodes, one per module, and the per-cycle objects they compose."""
