"""One lock for drawing: matplotlib (its mathtext parser, font cache) is not thread-safe, and trainings
run side by side in threads finish, and plot, at the same moment."""

from __future__ import annotations

import threading

DRAWING = threading.RLock()
