"""The one place that imports PyBullet, without its C-level "pybullet build time" banner.

The banner is printed on the process' stderr at import; CLI commands promise clean output, so the
import runs with file descriptor 2 pointed at /dev/null. Import errors still surface normally
once stderr is restored. Simulator back ends do ``from stack._pybullet import pybullet as p``;
policies, controllers and planners never import it.
"""

from __future__ import annotations

import os
import sys

__all__ = ["pybullet"]


def _import_pybullet_quietly():
    sys.stderr.flush()
    saved = os.dup(2)
    try:
        devnull = os.open(os.devnull, os.O_WRONLY)
        try:
            os.dup2(devnull, 2)
        finally:
            os.close(devnull)
        import pybullet as module
    finally:
        os.dup2(saved, 2)
        os.close(saved)
    return module


pybullet = _import_pybullet_quietly()
