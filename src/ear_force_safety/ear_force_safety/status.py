"""The ``safety/status`` message both ways: what the supervisor publishes and what a driver reads from it.

diagnostic_msgs only, no rclpy: the supervisor node writes the status with :func:`status_message`, and the
actuator nodes (membrane_sim, usm_driver) read a retracting trip from it with :func:`retract_reason`, so that
no node module imports another package's node module.
"""

from __future__ import annotations

from diagnostic_msgs.msg import DiagnosticStatus, KeyValue

from .core import RETRACT_REASONS, Trip


def retract_reason(msg: DiagnosticStatus) -> str | None:
    """The trip reason of a safety/status message (as :func:`status_message` writes it) if it asks a driver
    to retract (:data:`RETRACT_REASONS`, level ERROR); None otherwise."""
    reason = next((kv.value for kv in msg.values if kv.key == 'reason'), None)
    return reason if msg.level == DiagnosticStatus.ERROR and reason in RETRACT_REASONS else None


def status_message(trip: Trip | None, message: str, hardware_id: str = 'safety_supervisor') -> DiagnosticStatus:
    """The latched safety/status: level ERROR with the trip's reason, time and values, or OK."""
    if trip is None:
        return DiagnosticStatus(level=DiagnosticStatus.OK, name='safety', message=message, hardware_id=hardware_id,
                                values=[KeyValue(key='reason', value='')])
    values = [KeyValue(key='reason', value=trip.reason), KeyValue(key='time_s', value=f'{trip.time_s:.9g}')]
    values += [KeyValue(key=k, value=f'{v:.9g}') for k, v in trip.values.items()]
    return DiagnosticStatus(level=DiagnosticStatus.ERROR, name='safety', message=message, hardware_id=hardware_id,
                            values=values)
