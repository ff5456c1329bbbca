"""A plain progress bar on stderr (no dependency), drawn between runs, never inside one."""

from __future__ import annotations

import sys
import time
from typing import TextIO


class Progress:
    """``[#####.....] 12/40  0:07  paper-limits daqp`` redrawn in place."""

    def __init__(
        self, total: int, enabled: bool = True, stream: TextIO | None = None, width: int = 28
    ) -> None:
        self.total = max(int(total), 1)
        self.stream = stream if stream is not None else sys.stderr
        self.enabled = enabled
        self.width = width
        self.done = 0
        self.start = time.monotonic()
        self._last_len = 0

    def update(self, label: str = "", advance: int = 0) -> None:
        """Count ``advance`` more runs done and redraw the bar with ``label`` after it.

        The count stops at the total; nothing is drawn when the bar is disabled.
        """
        self.done = min(self.done + advance, self.total)
        if not self.enabled:
            return
        filled = int(self.width * self.done / self.total)
        elapsed = int(time.monotonic() - self.start)
        text = (
            f"[{'#' * filled}{'.' * (self.width - filled)}] {self.done}/{self.total} "
            f"{elapsed // 60}:{elapsed % 60:02d}  {label}"
        )[:110]
        pad = " " * max(self._last_len - len(text), 0)
        self.stream.write("\r" + text + pad)
        self.stream.flush()
        self._last_len = len(text)

    def close(self) -> None:
        """Draw the bar a last time, labelled ``done``, and end its line."""
        if self.enabled:
            self.update("done")
            self.stream.write("\n")
            self.stream.flush()
