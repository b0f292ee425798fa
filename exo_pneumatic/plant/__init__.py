"""The simulated plant: ISO 6358 valves and the physics of chambers and arm (no ROS)."""
