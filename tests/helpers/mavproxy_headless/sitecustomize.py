"""Lets MAVProxy's ``gimbal`` module load without wxPython (tests only; on MAVProxy's PYTHONPATH).

MAVProxy's ``gimbal`` module (``MAVProxy/modules/mavproxy_gimbal.py``) imports
``MAVProxy.modules.mavproxy_map.mp_slipmap`` at import time, only to draw the camera's view
on a map window; ``mp_slipmap`` imports ``win_layout``, which imports wxPython, not installed
here (and not needed headless). This registers an empty module under that one name before
MAVProxy starts, so ``module load gimbal`` succeeds; the module draws nothing without a map
(its ``mavlink_packet`` returns first when no map is loaded), and every command it sends is
MAVProxy's own code. Nothing else of MAVProxy is touched.
"""

import sys
import types

_NAME = "MAVProxy.modules.mavproxy_map.mp_slipmap"
if _NAME not in sys.modules:
    sys.modules[_NAME] = types.ModuleType(_NAME, "stand-in: no map window headless (tests/helpers/mavproxy_headless)")
