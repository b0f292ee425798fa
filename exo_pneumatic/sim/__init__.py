"""The closed loop of drives and plant without ROS."""
