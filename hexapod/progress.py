"""One progress style for every long command (``run``, ``compare``, ``sweep``, ``optimize``,
``study``, ``bench``): a tqdm bar on stderr with done / total, rate, elapsed and ETA, and
the failures where runs can fail. Quiet when stderr is not a terminal (a log file or a pipe
gets no bar) or when the command is given ``--quiet``.

Input: the total, its unit, a label. Output: nothing but the bar (stderr).
"""

from __future__ import annotations

import sys
from typing import Any


class Bar:
    """``Bar(total, unit, desc)``; ``update(n, **postfix)`` advances by ``n`` and shows the
    postfix fields (e.g. ``failed=2``); ``close()`` (or ``with``) ends the line. Disabled:
    every call does nothing. ``simulated=True``: the total is simulated seconds, the rate
    is the real-time factor (simulated s per wall s)."""

    def __init__(self, total: float, unit: str, desc: str, enabled: bool = True,
                 simulated: bool = False, stream=None):  # fmt: skip
        stream = sys.stderr if stream is None else stream
        self._bar = None
        if not (enabled and total and _is_tty(stream)):
            return
        from tqdm import tqdm

        fmt = None
        if simulated:
            fmt = ("{desc}: {percentage:3.0f}%|{bar}| {n:.2f}/{total:g} s simulated "
                   "[{elapsed}<{remaining}, {rate_fmt}{postfix}]")  # fmt: skip
        self._bar = tqdm(total=total, unit=unit, desc=desc, file=stream, dynamic_ncols=True,
                         bar_format=fmt, leave=True)  # fmt: skip

    def update(self, n: float = 1, **postfix: Any) -> None:
        if self._bar is None:
            return
        if postfix:
            self._bar.set_postfix(postfix, refresh=False)
        self._bar.update(n)

    def to(self, value: float, **postfix: Any) -> None:
        """Advance to ``value`` (of the total)."""
        if self._bar is not None:
            self.update(max(0.0, value - self._bar.n), **postfix)

    def write(self, line: str) -> None:
        """A line above the bar (or on stderr when there is no bar)."""
        if self._bar is not None:
            self._bar.write(line, file=self._bar.fp)
        else:
            print(line, file=sys.stderr, flush=True)

    def close(self) -> None:
        if self._bar is not None:
            self._bar.close()
            self._bar = None

    def __enter__(self):
        return self

    def __exit__(self, *exc):
        self.close()


def _is_tty(stream) -> bool:
    try:
        return stream.isatty()
    except (AttributeError, ValueError):
        return False


def process_age_s() -> float | None:
    """Wall time since this process started [s] (Linux: /proc, 10 ms resolution; the
    interpreter's own start-up included), None where it cannot be read."""
    import os

    try:
        with open("/proc/self/stat") as fh:
            start_ticks = int(fh.read().rsplit(")", 1)[1].split()[19])
        with open("/proc/uptime") as fh:
            uptime = float(fh.read().split()[0])
        return max(0.0, uptime - start_ticks / os.sysconf("SC_CLK_TCK"))
    except (OSError, ValueError, IndexError):
        return None
