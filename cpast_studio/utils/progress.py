"""Progress bars with rate and ETA for long work."""

from __future__ import annotations

import os
import sys
from typing import Iterable, Optional


def progress_bar(iterable: Iterable, description: str, total: Optional[int] = None, unit: str = "it", **kwargs):
    """A tqdm bar on stderr, with rate and ETA; silent in the extra processes of a multi-device run."""
    from tqdm import tqdm

    kwargs["disable"] = kwargs.get("disable", False) or os.environ.get("RANK", "0") != "0"
    return tqdm(iterable, desc=description, total=total, unit=unit, dynamic_ncols=True, file=sys.stderr, **kwargs)
