"""
The wire format of the package's topics, without rclpy: what travels, not who sends it.

``topics`` names the topics of the contract, ``contract`` states each topic (type, QoS, rate,
roles, stamp, units) and the hardware driver's obligations as data, ``cdr`` packs and parses
the control loop's messages as plain CDR with ``struct``, ``msgdefs`` reads the installed
message definitions and type hashes (through the ament index, as rosbag2 stores them).  The
nodes, the recorder and the bag tools all use them; nothing here imports rclpy, a message
package or a layer above ``model``, so the bag tools read a bag on a machine without a ROS
graph.

Nothing is imported here, so that importing one module costs no other.
"""
