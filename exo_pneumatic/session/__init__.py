"""The simulated exoskeleton session (the main job) and its report."""
