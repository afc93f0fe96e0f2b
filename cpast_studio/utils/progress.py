"""Progress bars with rate and ETA for long work."""

from __future__ import annotations

import sys
from typing import Iterable, Optional


def progress_bar(iterable: Iterable, description: str, total: Optional[int] = None, unit: str = "it", **kwargs):
    """A tqdm bar on stderr, with rate and ETA."""
    from tqdm import tqdm

    return tqdm(iterable, desc=description, total=total, unit=unit, dynamic_ncols=True, file=sys.stderr, **kwargs)
