"""
Recording to rosbag2 (Jazzy) MCAP bags, and tools to read them.

- :mod:`exo_pneumatic.bag.writer`: :class:`~exo_pneumatic.bag.writer.BagWriter` (bag directory
  writer, no rclpy) and :func:`~exo_pneumatic.bag.recovery.recover` (after a hard kill).
- :mod:`exo_pneumatic.bag.record_node`: :class:`~exo_pneumatic.bag.record_node.Recorder`, the
  recording node (executable ``record``), usable in-process on any executor.
- :mod:`exo_pneumatic.bag.reader`: iterate over any rosbag2 MCAP bag (ours or rosbag2's).
- :mod:`exo_pneumatic.bag.cli`: ``bag info|export|plot|recover`` (executable ``bag``).
- :mod:`exo_pneumatic.wire.msgdefs`, :mod:`exo_pneumatic.bag.metadata`: schema texts, type
  hashes, ``metadata.yaml`` and QoS YAML as rosbag2 writes them.

Nothing is imported here, so that ``import exo_pneumatic.bag.writer`` needs no rclpy.
"""
