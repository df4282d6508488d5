"""Degree/radian conversion: the one place these constants live.

Inside the library every angle is in radians; degrees appear only at the
user-facing edges (CLI flags, config keys and columns named ``*_deg``).
Multiply a value in degrees by ``RAD_PER_DEG`` to get radians, and a value in
radians by ``DEG_PER_RAD`` to get degrees.
"""

import math

#: Radians in one degree, π/180: ``angle_rad = angle_deg * RAD_PER_DEG``.
RAD_PER_DEG = math.pi / 180
#: Degrees in one radian, 180/π: ``angle_deg = angle_rad * DEG_PER_RAD``.
DEG_PER_RAD = 180 / math.pi
