"""The monitor's output enums: command, state and abort/inhibit reason.

The integer values are the raw values of the value tables of the monitor's
command frame in ``dbc/stabmon.dbc`` (command, state, reason); keep them in
step. Order and values: command INHIBIT 0, ACTIVATE 1, ABORT 2; state INIT 0
.. FAULT 5; reason none 0 .. implausible_signal 14.

Which situation produces which reason (the enum is fixed by the bus
interface, so a few preconditions share a code):

=====================  ==========================================================
reason                 raised when
=====================  ==========================================================
none                   nothing prevents an excitation / normal end of one
outside_region         (beta, r) outside the region looked up, margin below the
                       required one before ACTIVATE, yaw rate above its ACTIVATE
                       limit, or a gating comparison monitor (envelope yaw bound,
                       beta phase plane) trips
rear_slip_limit        rear-axle slip-angle monitor tripped, or the gating
                       envelope monitor's rear slip-angle bound
rear_wheel_lock        a rear wheel's slip ratio below the lock-up threshold
                       for the configured time
signal_timeout         a required signal never arrived or timed out
signal_invalid         a required signal is counter/CRC/length/range-broken,
                       marked invalid, or not a finite number
esc_abs_active         ESC, ABS or TCS intervention (or its flag is unknown)
driver_intervention    hard braking, brake pedal, fast steering, or a
                       steering-wheel angle above its ACTIVATE limit
no_region              no region for the inputs (outside the table, no table),
                       or the speed outside the ACTIVATE speed window
max_duration           the excitation lasted longer than its maximum
internal_error         an estimate is NaN/inf, or the cycle raised
unpermitted_excitation the bus shows an excitation applied (excitation_active,
                       or estimated excitation torque above its threshold)
                       that the monitor had not permitted with ACTIVATE
friction_mismatch      the tires show less friction than the bus estimate and
                       the state is outside the region for the lower value
utilization_limit      the rear axle's combined utilization stayed above its
                       limit for the configured time
implausible_signal     signals contradict each other (cross-signal
                       plausibility checks)
=====================  ==========================================================
"""

from __future__ import annotations

import enum


class Command(enum.IntEnum):
    """What the monitor tells the excitation controller every cycle."""

    INHIBIT = 0  #: no excitation may run / start
    ACTIVATE = 1  #: the requested excitation may run
    ABORT = 2  #: stop the excitation now


class State(enum.IntEnum):
    """Activation state machine states."""

    INIT = 0  #: start-up, waiting for fresh valid signals
    STANDBY = 1  #: healthy, an ACTIVATE precondition is not met
    ARMED = 2  #: healthy, every precondition but the request (and region) met
    ACTIVE = 3  #: excitation allowed and running
    ABORTED = 4  #: an excitation was aborted; hold-off running
    FAULT = 5  #: a required signal is broken or an estimate is not a number


class Reason(enum.IntEnum):
    """Why the command is what it is."""

    NONE = 0
    OUTSIDE_REGION = 1
    REAR_SLIP_LIMIT = 2
    REAR_WHEEL_LOCK = 3
    SIGNAL_TIMEOUT = 4
    SIGNAL_INVALID = 5
    ESC_ABS_ACTIVE = 6
    DRIVER_INTERVENTION = 7
    NO_REGION = 8
    MAX_DURATION = 9
    INTERNAL_ERROR = 10
    UNPERMITTED_EXCITATION = 11
    FRICTION_MISMATCH = 12
    UTILIZATION_LIMIT = 13
    IMPLAUSIBLE_SIGNAL = 14

    @property
    def label(self) -> str:
        """The lower-case name used on the bus and in logs (e.g. ``outside_region``)."""
        return self.name.lower()


__all__ = ["Command", "State", "Reason"]
