"""Child processes the live tests start: waiting for what a child says instead of for a fixed time."""

from __future__ import annotations

import os
import select
import subprocess
import time


def read_until(p: subprocess.Popen, text: str, timeout_s: float) -> str:
    """What ``p`` wrote to its stdout (a pipe) up to and including ``text``, matched with any
    line wrapping undone.  Read from the pipe's descriptor, so ``p.communicate()`` then
    returns the rest.  Fails if ``p`` closes its stdout or ``timeout_s`` passes first."""
    fd, buf = p.stdout.fileno(), b""
    deadline = time.monotonic() + timeout_s
    while text not in " ".join(buf.decode(errors="replace").split()):
        ready, _, _ = select.select([fd], [], [], max(0.0, deadline - time.monotonic()))
        chunk = os.read(fd, 65536) if ready else b""
        assert chunk, f"{p.args[:4]} did not say {text!r} within {timeout_s} s: {buf!r}"
        buf += chunk
    return buf.decode(errors="replace")
