"""Pilot input of one simulated vehicle: MANUAL_CONTROL and RC_CHANNELS_OVERRIDE as each
autopilot reads them, the RC channel values it reports, and whether RC counts as present.

Pure and sans-IO: :class:`RcInput` takes the decoded fields and the time (simulated seconds)
and answers what the sticks are and when the last input arrived; the autopilots' reactions
(mode refusals, failsafes) live in :mod:`sim.flight.pilot`.

References:
- MAVLink common.xml: MANUAL_CONTROL (x pitch, y roll, z thrust, r yaw, -1000..1000, INT16_MAX
  "invalid"), RC_CHANNELS_OVERRIDE (UINT16_MAX ignore; 0 release on channels 1-8; on channels
  9-18 0 and UINT16_MAX ignore, UINT16_MAX - 1 release), RC_CHANNELS.
- PX4 v1.14 ``MavlinkReceiver::handle_message_manual_control``: target 0 or the system id;
  pitch = x / 1000, roll = y / 1000, yaw = r / 1000, throttle = z / 1000 * 2 - 1 (z read as
  0..1000); ``ManualControlSelector::isInputValid``: valid for ``COM_RC_LOSS_T`` after the
  sample and only from a source ``COM_RC_IN_MODE`` admits (0 RC only, 1 joystick only, 2 both
  with fallback, 3 the first source kept, 4 none).
- ArduPilot 4.5 ``GCS_MAVLINK::handle_manual_control`` / ``manual_override`` and
  ``GCS_MAVLINK_Copter::handle_manual_control_axes``: only from ``SYSID_MYGCS`` and aimed at
  the system id; a message with z < 0 is dropped; each axis becomes an RC override
  ``RC_MIN + (RC_MAX - RC_MIN) * (value + offset) / scale`` (roll, yaw: offset 1000, scale
  2000; pitch the same, reversed; throttle offset 0, scale 1000), INT16_MAX releases it;
  ``GCS_MAVLINK::handle_rc_channels_override``; ``RC_Channel::has_override`` (an override
  lasts ``RC_OVERRIDE_TIME``: 0 disables overrides, a negative value never expires);
  ``RC_Channels::read_input`` (a new override is a new RC frame).
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass

INT16_MAX = 32767
UINT16_MAX = 65535
COPTER_CHANNELS = 16  # ArduPilot SITL's RC input has 16 channels
RC_MIN_PWM, RC_TRIM_PWM, RC_MAX_PWM = 1100, 1500, 1900  # RCn_MIN / RCn_TRIM / RCn_MAX defaults
ROLL_CH, PITCH_CH, THROTTLE_CH, YAW_CH = 0, 1, 2, 3  # RCMAP_* defaults (0-based)
STICK_DZ_PWM = 20  # Copter::init_rc_in: roll, pitch, yaw dead zone
THROTTLE_DZ_PWM = 30  # ... throttle dead zone
SITL_NEUTRAL_THROTTLE_PWM = 950  # SIM_RC_FAIL 2: all channels neutral, throttle 950 us
COM_RC_IN_JOYSTICK_MODES = (1, 2, 3)  # COM_RC_IN_MODE values that admit MAVLink joysticks


def _clamp(x: float, lo: float, hi: float) -> float:
    return lo if not x >= lo else hi if x > hi else x  # NaN -> lo


@dataclass(frozen=True)
class Sticks:
    """Normalised pilot sticks: ``pitch`` (+1 forward, nose down), ``roll`` (+1 right),
    ``yaw`` (+1 clockwise) in -1..1; ``throttle`` 0..1 (0.5 centre)."""

    pitch: float = 0.0
    roll: float = 0.0
    throttle: float = 0.5
    yaw: float = 0.0


CENTRED = Sticks()


def px4_sticks(x: float, y: float, z: float, r: float) -> Sticks | None:
    """PX4's reading of MANUAL_CONTROL (``handle_message_manual_control``), saturated to the
    stick ranges; None when a field is not a finite number."""
    if not all(math.isfinite(float(c)) for c in (x, y, z, r)):
        return None
    return Sticks(
        pitch=_clamp(x / 1000.0, -1.0, 1.0),
        roll=_clamp(y / 1000.0, -1.0, 1.0),
        throttle=_clamp(z / 1000.0, 0.0, 1.0),
        yaw=_clamp(r / 1000.0, -1.0, 1.0),
    )


def copter_manual_override(x: float, y: float, z: float, r: float) -> dict[int, int] | None:
    """ArduCopter's MANUAL_CONTROL as RC overrides: channel index -> PWM (0: release); None
    when the message is dropped (z < 0: Copter has no negative thrust; not a number)."""
    if not all(math.isfinite(float(c)) for c in (x, y, z, r)) or z < 0:
        return None

    def axis(value: float, offset: float, scale: float, reverse: bool = False) -> int:
        if value == INT16_MAX:
            return 0
        v = -value if reverse else value
        pwm = RC_MIN_PWM + (RC_MAX_PWM - RC_MIN_PWM) * (v + offset) / scale
        return round(_clamp(pwm, 1, UINT16_MAX - 2))

    return {
        ROLL_CH: axis(y, 1000, 2000),
        PITCH_CH: axis(x, 1000, 2000, reverse=True),
        THROTTLE_CH: axis(z, 0, 1000),
        YAW_CH: axis(r, 1000, 2000),
    }


def override_channels(raw: list[int]) -> dict[int, int]:
    """RC_CHANNELS_OVERRIDE fields (chan1_raw ..) as channel index -> PWM (0: release), as
    ``handle_rc_channels_override`` applies them (up to the 16 channels Copter has)."""
    out: dict[int, int] = {}
    for i, value in enumerate(raw[:COPTER_CHANNELS]):
        v = int(value)
        if i < 8:
            if v != UINT16_MAX:
                out[i] = v
        elif v not in (0, UINT16_MAX):
            out[i] = 0 if v == UINT16_MAX - 1 else v
    return out


def _dz_norm(pwm: float, dz: float) -> float:
    """-1..1 from a PWM around the trim with a dead zone (``RC_Channel::pwm_to_angle_dz``)."""
    hi, lo = RC_TRIM_PWM + dz, RC_TRIM_PWM - dz
    if pwm > hi:
        return _clamp((pwm - hi) / (RC_MAX_PWM - hi), 0.0, 1.0)
    if pwm < lo:
        return _clamp((pwm - lo) / (lo - RC_MIN_PWM), -1.0, 0.0)
    return 0.0


def copter_sticks(pwm: Sequence[int]) -> Sticks:
    """Sticks from ArduCopter's channel PWMs (roll, pitch, throttle, yaw on channels 1-4;
    channel 2 low is nose down, i.e. forward)."""
    thr = _clamp((pwm[THROTTLE_CH] - RC_MIN_PWM) / (RC_MAX_PWM - RC_MIN_PWM), 0.0, 1.0)
    return Sticks(
        pitch=-_dz_norm(pwm[PITCH_CH], STICK_DZ_PWM),
        roll=_dz_norm(pwm[ROLL_CH], STICK_DZ_PWM),
        throttle=thr,
        yaw=_dz_norm(pwm[YAW_CH], STICK_DZ_PWM),
    )


class RcInput:
    """The pilot input one vehicle has received (times in simulated seconds)."""

    def __init__(self) -> None:
        self.joystick: Sticks | None = None  # PX4: the newest MANUAL_CONTROL sample
        self.joystick_s = -math.inf
        self.override_pwm = [0] * COPTER_CHANNELS  # ArduCopter overrides (0: none)
        self.override_s = [-math.inf] * COPTER_CHANNELS
        self.override_msg_s = -math.inf  # the newest override message (an RC frame)
        # the autopilot's RC state, kept by sim.flight.pilot
        self.signal = False  # RC counts as present
        self.failsafe = False  # ArduCopter's radio failsafe is on
        self.low_throttle_frames = 0  # ArduCopter's FS_THR_VALUE counter
        self.lost_at_arming = False  # PX4: no RC when armed (its loss failsafe is off)
        self.lost_since_s: float | None = None
        self.last_frame_s = -math.inf  # ArduCopter: last RC frame
        self.last_receiver_pwm: Sequence[int] | None = None  # ... and the receiver's last values

    def joystick_sample(self, sticks: Sticks, now_s: float) -> None:
        self.joystick = sticks
        self.joystick_s = now_s

    def joystick_valid(self, now_s: float, loss_s: float, in_mode: int) -> bool:
        """PX4 ``ManualControlSelector::isInputValid`` for the MAVLink joystick source."""
        if in_mode not in COM_RC_IN_JOYSTICK_MODES or self.joystick is None:
            return False
        return 0.0 <= now_s - self.joystick_s < loss_s

    def override(self, channels: dict[int, int], now_s: float) -> None:
        for ch, pwm in channels.items():
            if 0 <= ch < COPTER_CHANNELS:
                self.override_pwm[ch] = int(_clamp(pwm, 0, UINT16_MAX))
                self.override_s[ch] = now_s
        self.override_msg_s = now_s

    def override_active(self, ch: int, now_s: float, timeout_s: float) -> bool:
        """``RC_Channel::has_override`` with ``RC_OVERRIDE_TIME`` = ``timeout_s``."""
        if self.override_pwm[ch] == 0 or timeout_s == 0:
            return False
        return timeout_s < 0 or now_s - self.override_s[ch] < timeout_s

    def copter_value(self, ch: int, now_s: float, timeout_s: float, receiver: Sequence[int]) -> int:
        """A channel's value: its live override, else the receiver's value."""
        if self.override_active(ch, now_s, timeout_s):
            return self.override_pwm[ch]
        return receiver[ch]

    def copter_pwm(self, now_s: float, timeout_s: float, receiver: Sequence[int]) -> list[int]:
        """Every channel's value (:meth:`copter_value`)."""
        return [self.copter_value(ch, now_s, timeout_s, receiver) for ch in range(COPTER_CHANNELS)]

    def any_stick_override(self, now_s: float, timeout_s: float) -> bool:
        return any(
            self.override_active(ch, now_s, timeout_s)
            for ch in (ROLL_CH, PITCH_CH, THROTTLE_CH, YAW_CH)
        )


def _receiver(throttle_pwm: int) -> tuple[int, ...]:
    pwm = [RC_TRIM_PWM] * COPTER_CHANNELS
    pwm[THROTTLE_CH] = throttle_pwm
    return tuple(pwm)


_SITL_RECEIVER = {0: _receiver(RC_TRIM_PWM), 2: _receiver(SITL_NEUTRAL_THROTTLE_PWM)}


def sitl_receiver(rc_fail: int) -> tuple[int, ...] | None:
    """ArduPilot SITL's simulated receiver by ``SIM_RC_FAIL`` (0 ok, 1 no pulses: None, 2 all
    channels neutral, throttle 950 us). With 0 every channel is at its trim, the throttle
    included (1500 us: the stub's stand-in for a pilot who holds the sticks centred)."""
    return _SITL_RECEIVER.get(rc_fail, _SITL_RECEIVER[0]) if rc_fail != 1 else None
