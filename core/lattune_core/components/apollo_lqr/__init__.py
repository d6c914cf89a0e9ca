"""Apollo's lateral LQR controller (``LatController``, forward gear), ported from its C++.

:func:`control_step` is one step of a freshly reset controller, as Apollo's golden tests
run it: give it a control conf, a vehicle and one frame of a record (localization,
chassis, planning) and compare its ``simple_lat_debug`` fields with the car's.
"""

from .reference import control_step

__all__ = ["control_step"]
