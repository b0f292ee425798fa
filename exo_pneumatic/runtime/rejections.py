"""
Rate-limited logging of rejected input: once per cause, then a count at most every period.

A node fed garbage at 200 Hz must say why it rejects it without flooding the log.  Causes are
short keys (``'joint_states: nan position'``); the first occurrence is logged at once, later
ones are counted and summarised at most once per ``period_s`` per cause.
"""

from collections.abc import Callable
import time


class RejectionLog:
    """
    Count rejections per cause and log them rate-limited.

    :param log: a callable taking one message string (e.g. ``node.get_logger().warning``).
    :param period_s: minimum interval between two log lines of the same cause, s.
    :param clock: a callable returning monotonic seconds (injectable for tests).
    """

    def __init__(self, log: Callable[[str], object], period_s: float = 5.0,
                 clock: Callable[[], float] = time.monotonic) -> None:
        self._log = log
        self._period_s = period_s
        self._clock = clock
        self._last_logged: dict[str, float] = {}
        self._suppressed: dict[str, int] = {}
        self.counts: dict[str, int] = {}

    def reject(self, cause: str, detail: object = '') -> bool:
        """
        Record one rejection of ``cause``; log it unless logged within the period.

        :param cause: short, stable key naming the kind of bad input.
        :param detail: what exactly was wrong this time (logged with the cause, as ``str``).
        :returns: True when a log line was written.
        """
        self.counts[cause] = self.counts.get(cause, 0) + 1
        now = self._clock()
        last = self._last_logged.get(cause)
        if last is not None and now - last < self._period_s:
            self._suppressed[cause] = self._suppressed.get(cause, 0) + 1
            return False
        suppressed = self._suppressed.pop(cause, 0)
        text = 'rejected: {}{}'.format(cause, ' ({})'.format(detail) if detail else '')
        if suppressed:
            text += ' [{} more since the last report]'.format(suppressed)
        self._log(text)
        self._last_logged[cause] = now
        return True
