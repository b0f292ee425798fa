"""The ROS 2 nodes and what touches rclpy, message types, QoS, topics or the wire format."""
