"""The MAVLink parameter protocol, both roles, as sans-IO state machines.

Reference: the MAVLink developer guide, "Parameter Protocol"
(https://mavlink.io/en/services/parameter.html), and MAVSDK's ``ParamValue`` for the two ways
autopilots carry integer parameters in the float ``param_value`` field:

* ``"bytewise"`` (PX4, ``MAV_PROTOCOL_CAPABILITY_PARAM_ENCODE_BYTEWISE``): the integer's own
  little-endian bytes, zero-padded to four, reinterpreted as a float32;
* ``"cast"`` (ArduPilot, ``..._PARAM_ENCODE_C_CAST``): the integer converted to float (exact up
  to 2**24).

Vehicle role: :class:`ParamServer` (list, read, set with its checks and each autopilot's
addressing and type rule; described in full in :mod:`.server`).

Ground role, :class:`ParamClient`: ``start_list`` collects the whole list; when the stream stops
(``gap_timeout_s``) it re-requests the missing indices one by one with ``PARAM_REQUEST_READ``
and fails only after ``retries`` rounds in a row bring nothing new. ``start_read`` and
``start_set`` retry every ``timeout_s``; a set is confirmed by a ``PARAM_VALUE`` carrying the
requested value, and a ``PARAM_VALUE`` with another value ends it with :class:`ParamRejected`.

Limits: 64-bit types (``UINT64``/``INT64``/``REAL64``) do not fit ``PARAM_VALUE`` and are
refused. With ``"bytewise"``, the int32/uint32 values whose bit pattern is a signalling NaN
(about 8.4 million of the 4.3 billion) are changed by pymavlink's float field (Python quiets the
NaN), so they are refused too (:func:`encodable`).

The package, by concern: :mod:`.values` (:class:`Param`, the two encodings, the limits),
:mod:`.server` (:class:`ParamServer`, the vehicle role), :mod:`.client` (:class:`ParamClient`,
the ground role). Every public name is re-exported here.
"""

from mavswarm.mavlink.params.client import (
    ParamClient,
    ParamConfig,
    ParamEvent,
    ParamListComplete,
    ParamReadComplete,
    ParamSetComplete,
    ParamTransferFailed,
)
from mavswarm.mavlink.params.server import ParamChanged, ParamServer, ParamSetRefused, VetoHook
from mavswarm.mavlink.params.values import (
    MAX_NAME_LEN,
    REAL32,
    SUPPORTED_TYPES,
    Encoding,
    InvalidParam,
    Param,
    ParamRejected,
    Value,
    decode_value,
    encodable,
    encode_value,
)

__all__ = [
    "MAX_NAME_LEN",
    "REAL32",
    "SUPPORTED_TYPES",
    "Encoding",
    "InvalidParam",
    "Param",
    "ParamChanged",
    "ParamClient",
    "ParamConfig",
    "ParamEvent",
    "ParamListComplete",
    "ParamReadComplete",
    "ParamRejected",
    "ParamServer",
    "ParamSetComplete",
    "ParamSetRefused",
    "ParamTransferFailed",
    "Value",
    "VetoHook",
    "decode_value",
    "encodable",
    "encode_value",
]
