"""What a sweep prints while it runs with its output redirected (not a terminal): a
line on stderr at least every `every` seconds, from a background thread, so that a
log shows the run is alive even while one long compiled call runs."""

from __future__ import annotations

import sys
import threading
import time


class Heartbeat:
    """`with Heartbeat(what, enabled=...)`: while the block runs, "still WHAT, N s in"
    every `every` seconds. Subclasses change the line (`line`) and what is printed at
    the end (`last_line`)."""

    def __init__(self, what: str = "", *, enabled: bool, every: float = 20.0):
        self.what, self.enabled, self.every = what, enabled, every
        self._stop = threading.Event()
        self._thread = None

    def elapsed(self) -> float:
        return time.perf_counter() - self._t0

    def line(self) -> str:
        return f"contforce sweep: still {self.what}, {self.elapsed():.0f} s in"

    def last_line(self) -> str | None:
        return None

    def _run(self) -> None:
        while not self._stop.wait(self.every):
            print(self.line(), file=sys.stderr, flush=True)

    def __enter__(self):
        self._t0 = time.perf_counter()
        if self.enabled:
            self._thread = threading.Thread(target=self._run, daemon=True)
            self._thread.start()
        return self

    def __exit__(self, *exc):
        self._stop.set()
        if self._thread is not None:
            self._thread.join()
            last = self.last_line()
            if last is not None:
                print(last, file=sys.stderr, flush=True)


class ProgressLines(Heartbeat):
    """Progress of `total` trials (`done` of them already): the trials done, their rate
    and the time left, every `every` seconds and once at the end."""

    def __init__(self, total: int, done: int, *, enabled: bool, every: float = 20.0):
        super().__init__(enabled=enabled, every=every)
        self.total, self.done = total, done
        self.name = ""
        self._start_done = done

    def describe(self, name: str) -> None:
        self.name = name

    def update(self, n: int) -> None:
        self.done += n

    def line(self) -> str:
        elapsed = self.elapsed()
        new = self.done - self._start_done
        rate = new / elapsed if elapsed > 0 else 0.0
        left = f", about {(self.total - self.done) / rate:.0f} s left" if rate > 0 else ""
        return (f"contforce sweep: {self.done}/{self.total} trials ({100 * self.done / max(self.total, 1):.0f} %), "
                f"{rate:.1f} trials/s{left}; at {self.name!r}, {elapsed:.0f} s in")

    def last_line(self) -> str:
        return self.line()
