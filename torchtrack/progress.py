"""A dependency-free progress bar on stderr, with items per second."""
from __future__ import annotations

import sys
import time


class Progress:
    """``with Progress(total, "render") as bar: ... bar.update()``.

    Redraws at most ten times a second; ``enabled=False`` (or a non-terminal stderr, unless
    ``force``) prints only the final line.
    """

    def __init__(self, total: int | None, desc: str = "", unit: str = "frame", enabled: bool = True,
                 force: bool = False, stream=None):
        self.total, self.desc, self.unit = total, desc, unit
        self.stream = stream or sys.stderr
        self.live = enabled and (force or getattr(self.stream, "isatty", lambda: False)())
        self.enabled = enabled
        self.n, self.t0, self._last = 0, time.perf_counter(), 0.0

    def __enter__(self):
        return self

    def __exit__(self, *exc):
        if self.enabled:
            self._draw(final=True)
        return False

    def update(self, k: int = 1, **info) -> None:
        self.n += k
        self.info = info
        now = time.perf_counter()
        if self.live and now - self._last > 0.1:
            self._last = now
            self._draw()

    def _draw(self, final: bool = False) -> None:
        dt = max(time.perf_counter() - self.t0, 1e-9)
        rate = self.n / dt
        if self.total:
            frac = min(self.n / self.total, 1.0)
            bar = "#" * int(24 * frac) + "-" * (24 - int(24 * frac))
            s = f"{self.desc} [{bar}] {self.n}/{self.total} {rate:.2f} {self.unit}/s"
        else:
            s = f"{self.desc} {self.n} {self.unit}s {rate:.2f} {self.unit}/s"
        extra = " ".join(f"{k}={v}" for k, v in getattr(self, "info", {}).items())
        s = f"{s} {extra}".rstrip()
        if self.live:
            self.stream.write("\r" + s + ("\n" if final else ""))
        elif final:
            self.stream.write(s + "\n")
        self.stream.flush()
