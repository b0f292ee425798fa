"""
The twelve drives (and the mode manager) composed in one process, without the plant.

``bringup`` without ``sim_plant``: the drives' half of the two-process layout of part c.
Runs until SIGINT / SIGTERM::

    python bench/drives_proc.py --rate 200
"""

import argparse
import sys

import common


def main(argv=None):
    """Compose the drives on one EventsExecutor and spin until stopped."""
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[1])
    parser.add_argument('--rate', type=float, default=200.0, help='control_rate_hz, Hz')
    parser.add_argument('--no-manager', action='store_true', help='without the mode manager')
    parser.add_argument('--domain', type=int, default=None, help='ROS_DOMAIN_ID')
    args = parser.parse_args(argv)
    common.setup_environment(args.domain)

    from exo_pneumatic import spinning
    from exo_pneumatic.drive_node import JointDrive
    from exo_pneumatic.joints import JOINT_NAMES
    from exo_pneumatic.mode_manager_node import ModeManager
    import rclpy
    from rclpy.executors import ExternalShutdownException
    from rclpy.parameter import Parameter

    spinning.init(args=[])
    nodes = []
    try:
        overrides = [Parameter('control_rate_hz', value=float(args.rate))]

        for joint in JOINT_NAMES:
            nodes.append(JointDrive(node_name='{}_drive'.format(joint), joint=joint,
                                    parameter_overrides=overrides))
        if not args.no_manager:
            nodes.append(ModeManager())
        spinning.spin(spinning.make_executor(nodes))
    except (KeyboardInterrupt, ExternalShutdownException):
        pass
    finally:
        for node in nodes:
            if rclpy.ok() and isinstance(node, JointDrive):
                node.safe_stop()
            node.destroy_node()
        rclpy.try_shutdown()
    return 0


if __name__ == '__main__':
    sys.exit(main())
