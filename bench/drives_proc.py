"""
The twelve drives (and the mode manager) composed in one process, without the plant.

``bringup --no-plant`` with a control rate option: the drives' half of the two-process
layout of part c.
Runs until SIGINT / SIGTERM::

    python bench/drives_proc.py --rate 200
"""

from collections.abc import Sequence
import sys

import common


def main(argv: Sequence[str] | None = None) -> int:
    """Compose the drives on one EventsExecutor and spin until stopped."""
    parser = common.child_parser(__doc__)
    parser.add_argument('--rate', type=float, default=200.0, help='control_rate_hz, Hz')
    parser.add_argument('--no-manager', action='store_true', help='without the mode manager')
    args = parser.parse_args(argv)
    common.setup_environment(args.domain)

    from exo_pneumatic.ros.bringup import Stack
    from exo_pneumatic.runtime import spinning
    import rclpy
    from rclpy.executors import ExternalShutdownException

    spinning.init(args=[])
    stack = None
    try:
        # What ``bringup --no-plant`` runs: one fanout for the drives, one executor.
        stack = Stack(realtime=True, with_plant=False,
                      drive_params={'control_rate_hz': float(args.rate)},
                      manager_params=None if args.no_manager else {})
        spinning.spin(stack.executor)
    except (KeyboardInterrupt, ExternalShutdownException):
        pass
    finally:
        if stack is not None:
            stack.shutdown()
        rclpy.try_shutdown()
    return 0


if __name__ == '__main__':
    sys.exit(main())
