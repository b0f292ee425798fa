"""The drive logic and its fault detection (no ROS)."""
