"""Everything that touches MAVLink (MAVLink 2, pymavlink ``common`` dialect).

Modules
-------
frames
    NED/FRD <-> ENU/FLU conversions (pure numpy; the only place that knows both).
odometry
    ODOMETRY -> validated ``StateEstimate`` (``OdometryFilter``) and the encoder
    used by the SITL plant.
actuators
    Rotor controls -> HIL_ACTUATOR_CONTROLS / SET_ACTUATOR_CONTROL_TARGET and the
    vehicle-side decoder.
link
    ``MavlinkLink``: UDP endpoint with per-reason drop counters, heartbeats,
    optional signing and .tlog.
signing
    Key files, persistent signing timestamps.
reject
    ``RejectReason``, shared by ``odometry`` and ``link``.

Typical control-loop use::

    link = MavlinkLink("udpin:127.0.0.1:14550", system_id=1, peer_system_id=1)
    gate = OdometryFilter(vehicle_system_id=1)
    output = ActuatorOutput()           # controls from flightctl.rotors.RotorUnits
    while running:
        now_s = time.monotonic()
        for msg in link.poll():
            if msg.get_type() == "ODOMETRY":
                result = gate.process(msg)   # StateEstimate or Rejected
        link.send(output.encode(link.mav, time_usec, controls, armed))
        link.send_heartbeat_if_due(now_s)
        if not link.peer_alive(now_s):
            ...  # failsafe

Importing ``odometry``, ``actuators`` or ``link`` sets ``MAVLINK20=1`` in the
process environment (see ``_mavlink``); ``frames`` does not import pymavlink.
"""
