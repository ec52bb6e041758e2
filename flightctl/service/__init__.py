"""The onboard service (`flightctl serve`): the controller in a fixed-rate loop over MAVLink.

This is the one part of `flightctl` that imports `hw_interface`: it is the product layer
that joins the controller core to the link. The core itself stays free of I/O.

Modules
-------
config
    `ServiceConfig`, the frozen, validated `config/flightctl.yaml`.
failsafe
    The failsafe state machine (estimate stale/invalid, QP failures, arming).
loop
    `Service`: the fixed-rate loop (poll, filter, feedback, command, heartbeat,
    preparation, record).
stats
    Per-cycle records (JSON lines) and the period/latency/overrun summary.
rt
    Real-time hygiene: SCHED_FIFO, CPU affinity, mlockall, garbage collector.
notify
    systemd notification (READY, WATCHDOG, STOPPING) over NOTIFY_SOCKET.
"""
