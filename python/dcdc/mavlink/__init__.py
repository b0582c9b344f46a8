"""MAVLink for dcdc: the bridge that flies a plan on PX4 or ArduPilot
vehicles (``dcdc-mavlink``), frame conversions, and the wire layer (framing,
MAVLink 2 signing) shared with the loopback harness in ``sitl/``.

pymavlink is imported with ``MAVLINK20=1`` set, so it speaks MAVLink 2.
"""

from .frames import (DEFAULT_REFERENCE, GeoReference, LocalFrame, enu_to_ned, ned_to_enu,
                     yaw_enu_to_ned, yaw_ned_to_enu)
from .wire import Decoder, Packer, Signing, key_from_passphrase, load_key, mavlink2

__all__ = ["DEFAULT_REFERENCE", "Decoder", "GeoReference", "LocalFrame", "Packer", "Signing",
           "enu_to_ned", "key_from_passphrase", "load_key", "mavlink2", "ned_to_enu",
           "yaw_enu_to_ned", "yaw_ned_to_enu"]
