"""A progress line on stderr and a Ctrl-C that stops between chunks."""

from __future__ import annotations

import contextlib
import signal
import sys
import threading
import time

__all__ = ["Progress", "graceful_interrupt"]


def _clock(seconds: float) -> str:
    if seconds != seconds or seconds == float("inf"):
        return "--:--"
    s = int(round(seconds))
    h, rem = divmod(s, 3600)
    m, s = divmod(rem, 60)
    return f"{h}:{m:02d}:{s:02d}" if h else f"{m:02d}:{s:02d}"


class Progress:
    """``done/total runs, runs/s, time left`` on one stderr line (rewritten in place on a
    terminal; one line every ``every`` seconds otherwise)."""

    def __init__(self, total: int, done: int = 0, stream=None, every: float = 10.0,
                 label: str = "sweep"):
        self.total = total
        self.start_done = done
        self.done = done
        self.stream = stream or sys.stderr
        self.every = every
        self.label = label
        self.t0 = time.perf_counter()
        self._last = -1e9
        self._tty = bool(getattr(self.stream, "isatty", lambda: False)())

    def __call__(self, done: int, total: int) -> None:
        self.done = done
        now = time.perf_counter()
        final = done >= total
        if not (self._tty or final or now - self._last >= self.every):
            return
        self._last = now
        self.stream.write(("\r" if self._tty else "") + self.line(now)
                          + ("\n" if final or not self._tty else ""))
        self.stream.flush()

    def rate(self, now: float | None = None) -> float:
        dt = (now or time.perf_counter()) - self.t0
        n = self.done - self.start_done
        return n / dt if dt > 0 and n > 0 else float("nan")

    def line(self, now: float | None = None) -> str:
        r = self.rate(now)
        left = (self.total - self.done) / r if r == r and r > 0 else float("nan")
        pct = 100.0 * self.done / self.total if self.total else 100.0
        rate = f"{r:,.0f} runs/s" if r == r else "- runs/s"
        return (f"{self.label}: {self.done}/{self.total} runs ({pct:5.1f}%)  {rate}  "
                f"left {_clock(left)}  ")


@contextlib.contextmanager
def graceful_interrupt(what: str = "chunk"):
    """Within: the first Ctrl-C sets ``flag["stop"]`` (the caller stops after the ``what``
    in hand: a sweep's chunk, a study's trial); a second one raises KeyboardInterrupt at
    once.  Outside the main thread a no-op."""
    flag = {"stop": False}
    if threading.current_thread() is not threading.main_thread():
        yield flag
        return

    def handler(signum, frame):
        if flag["stop"]:
            raise KeyboardInterrupt
        flag["stop"] = True
        sys.stderr.write(f"\ninterrupt: stopping after the {what} in hand (Ctrl-C again to "
                         "stop at once)\n")

    old = signal.signal(signal.SIGINT, handler)
    try:
        yield flag
    finally:
        signal.signal(signal.SIGINT, old)
