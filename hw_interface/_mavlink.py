"""Single place that selects pymavlink's MAVLink 2 ``common`` dialect.

pymavlink picks the wire protocol from the ``MAVLINK20`` environment variable
when ``mavutil`` is imported and when :func:`mavutil.set_dialect` runs: without
it, ``mavutil`` loads the ``dialects.v10`` package and every packet starts with
0xFE (MAVLink 1). Everything in :mod:`hw_interface` imports ``mavlink`` and
``mavutil`` from here so the choice is made once, before any connection exists,
regardless of who imported pymavlink first.
"""

import os

os.environ["MAVLINK20"] = "1"

from pymavlink import mavutil  # noqa: E402  (must follow the environment variable)
from pymavlink.dialects.v20 import common as mavlink  # noqa: E402

mavutil.set_dialect("common")

if mavutil.mavlink is not mavlink or mavlink.WIRE_PROTOCOL_VERSION != "2.0":
    raise ImportError("pymavlink did not select the MAVLink 2 'common' dialect")

__all__ = ["mavlink", "mavutil"]
