"""pycolmap, imported the one safe way: `from cpast_studio.utils.pycolmap_import import pycolmap`.

cv2 comes first: with pycolmap 4.2.1, importing pycolmap before cv2 or PIL makes later PNG
writes crash or hang. Then Python's stop-signal handlers go back in place: pycolmap installs
glog's failure-signal handler on import, which answers SIGTERM with a C++ stack dump instead of
the clean stop (cpast_studio/utils/stop_signals.py).
"""

import cv2  # noqa: F401  (before pycolmap, see above)
import pycolmap

from cpast_studio.utils.stop_signals import reinstall_python_handlers

reinstall_python_handlers()

__all__ = ["pycolmap"]
