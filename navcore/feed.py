"""Emulate a vehicle: play a recorded log into a live run's ingest WebSocket."""

from __future__ import annotations

import json
import time
from pathlib import Path

from navcore import logio
from navcore.errors import InvalidInput
from navcore.link import encode_depth_frame


def feed(log_path: str | Path, url: str, speed: float = 1.0) -> int:
    """Send every depth frame of the log at its recorded pace / speed; returns frames sent."""
    if not speed > 0:
        raise InvalidInput("speed", speed, "must be positive")
    if not url.startswith(("ws://", "wss://")):
        raise InvalidInput("url", url, "must be a ws:// or wss:// URL")
    from websockets.sync.client import connect  # the vehicle link is a WebSocket

    sent = 0
    with connect(url, max_size=None) as ws:
        wall0 = t0 = None
        for frame in logio.iter_frames(log_path):
            if t0 is None:
                wall0, t0 = time.monotonic(), frame.t_ns
            delay = wall0 + (frame.t_ns - t0) / 1e9 / speed - time.monotonic()
            if delay > 0:
                time.sleep(delay)
            ws.send(encode_depth_frame(frame))
            sent += 1
        ws.send(json.dumps({"type": "end"}))
    return sent
