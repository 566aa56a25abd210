"""The progress line every long job (expert data, training, benchmarks) draws on stderr."""
from __future__ import annotations

import sys
import time


def progress(done: int, total: int, started: float, note: str = '', width: int = 30) -> None:
    """Redraw one line: a bar, done/total, the times elapsed and left, then `note`.

    The time elapsed is since `started` (time.monotonic()), the time left at the pace so far.
    """
    fraction = done / max(total, 1)
    elapsed = time.monotonic() - started
    eta = elapsed / fraction - elapsed if fraction > 0 else float('nan')
    bar = '#' * int(width * fraction) + '.' * (width - int(width * fraction))
    sys.stderr.write(f'\r[{bar}] {done}/{total}  {elapsed:6.0f} s elapsed  eta {eta:6.0f} s  {note}')
    sys.stderr.flush()
