"""
A Foxglove WebSocket client for the live-view benchmark: subscribes to every channel, counts.

Run by ``bench/stack_bench.py --live-view`` as a separate process (its CPU is not the
stack's)::

    python bench/live_client.py --port 8765 --duration 10

It subscribes to every advertised channel (and to those advertised later), reads every frame
and prints one JSON line at the end: ``{"channels": N, "subscribed": N, "messages": N,
"bytes": N}``.  It also writes ``subscribed <N>`` lines to stderr as it subscribes, so the
parent knows when every channel is.
"""

import argparse
from collections.abc import Sequence
import json
import signal
import sys
import time
from types import FrameType

from websockets.sync.client import connect
from websockets.typing import Subprotocol

SUBPROTOCOLS = [Subprotocol('foxglove.websocket.v1'), Subprotocol('foxglove.sdk.v1')]


def main(argv: Sequence[str] | None = None) -> int:
    """Connect, subscribe to everything, count frames for ``--duration`` s, print the counts."""
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[1])
    parser.add_argument('--port', type=int, required=True)
    parser.add_argument('--host', default='127.0.0.1')
    parser.add_argument('--duration', type=float, default=10.0, help='wall s')
    args = parser.parse_args(argv)
    signal.signal(signal.SIGTERM, _stop)
    counts = {'channels': 0, 'subscribed': 0, 'messages': 0, 'bytes': 0}
    subscribed: set[int] = set()
    deadline = time.monotonic() + args.duration
    try:
        _receive(args, counts, subscribed, deadline)
    except KeyboardInterrupt:
        pass
    counts['subscribed'] = len(subscribed)
    print(json.dumps(counts), flush=True)
    return 0


def _stop(signum: int, frame: FrameType | None) -> None:
    raise KeyboardInterrupt


def _receive(args: argparse.Namespace, counts: dict[str, int], subscribed: set[int],
             deadline: float) -> None:
    with connect('ws://{}:{}'.format(args.host, args.port), subprotocols=SUBPROTOCOLS,
                 open_timeout=10.0, close_timeout=1.0, max_size=None) as ws:
        while time.monotonic() < deadline:
            try:
                frame = ws.recv(timeout=max(0.0, deadline - time.monotonic()))
            except TimeoutError:
                break
            if isinstance(frame, bytes):
                counts['messages'] += 1
                counts['bytes'] += len(frame)
                continue
            msg = json.loads(frame)
            if msg.get('op') != 'advertise':
                continue
            new = [c['id'] for c in msg['channels'] if c['id'] not in subscribed]
            counts['channels'] += len(msg['channels'])
            if new:
                ws.send(json.dumps({'op': 'subscribe', 'subscriptions': [
                    {'id': cid, 'channelId': cid} for cid in new]}))
                subscribed.update(new)
                print('subscribed {}'.format(len(subscribed)), file=sys.stderr, flush=True)


if __name__ == '__main__':
    sys.exit(main())
