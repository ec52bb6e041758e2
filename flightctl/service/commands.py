"""What the service accepts from and says to its peers on the bus: commands, their
acknowledgements, status texts and the heartbeat's system status.

* Commands (COMMAND_LONG, COMMAND_INT) addressed to our system and component are taken only
  from the configured command sources (`link.command_sources`, system/component pairs;
  component 0 means any component of that system). Every one of them is answered with a
  COMMAND_ACK: ACCEPTED, DENIED (not a command source), UNSUPPORTED (a command we do not
  implement) or TEMPORARILY_REJECTED (arming without an estimate). Every rejection is also
  a STATUSTEXT, so a ground station shows why.
* Every failsafe transition is a STATUSTEXT (severity by the mode entered).
* HEARTBEAT system_status follows the failsafe mode: STANDBY disarmed, ACTIVE nominal,
  CRITICAL while the command is degraded (fallback, level, descend), EMERGENCY once handed
  over to the autopilot.

Commands addressed to another system or component, or broadcast, are not ours and get no
answer (the MAVLink command protocol: only the addressee acknowledges).
"""

from __future__ import annotations

import enum
import logging
from dataclasses import dataclass

from flightctl.service.failsafe import Mode, Transition, announcement
from hw_interface._mavlink import mavlink

log = logging.getLogger("flightctl.serve")

STATUSTEXT_MAX_CHARS = 50
"""STATUSTEXT.text is 50 bytes; longer texts would need chunking (id/chunk_seq)."""

HEARTBEAT_STATUS = {
    Mode.DISARMED: mavlink.MAV_STATE_STANDBY,
    Mode.NOMINAL: mavlink.MAV_STATE_ACTIVE,
    Mode.FALLBACK: mavlink.MAV_STATE_CRITICAL,
    Mode.LEVEL: mavlink.MAV_STATE_CRITICAL,
    Mode.DESCEND: mavlink.MAV_STATE_CRITICAL,
    Mode.HANDOVER: mavlink.MAV_STATE_EMERGENCY,
}

_TRANSITION_SEVERITY = {
    Mode.DISARMED: mavlink.MAV_SEVERITY_NOTICE,
    Mode.NOMINAL: mavlink.MAV_SEVERITY_INFO,
    Mode.FALLBACK: mavlink.MAV_SEVERITY_WARNING,
    Mode.LEVEL: mavlink.MAV_SEVERITY_CRITICAL,
    Mode.DESCEND: mavlink.MAV_SEVERITY_CRITICAL,
    Mode.HANDOVER: mavlink.MAV_SEVERITY_EMERGENCY,
}


class Request(enum.Enum):
    """What an accepted command asks of the loop."""

    ARM = "arm"
    DISARM = "disarm"


@dataclass(frozen=True)
class CommandResult:
    request: Request | None
    result: int                     # MAV_RESULT
    reason: str = ""


class CommandHandler:
    """Authorises and answers commands; the loop acts on the returned `Request`.

    Parameters
    ----------
    link
        Has `mav` and `send`.
    system_id, component_id : int
        Ours: only commands addressed to exactly this pair are handled.
    sources : iterable of (system, component)
        Who may command us; component 0 is any component of that system.
    """

    def __init__(self, link, system_id: int, component_id: int, sources):
        self.link = link
        self.system_id, self.component_id = system_id, component_id
        self.sources = frozenset((int(s), int(c)) for s, c in sources)
        self.counts = {"accepted": 0, "denied": 0, "unsupported": 0,
                       "temporarily_rejected": 0}

    def allowed(self, system: int, component: int) -> bool:
        return (system, component) in self.sources or (system, 0) in self.sources

    def handle(self, msg, estimate_available: bool) -> Request | None:
        """Answer one COMMAND_LONG/COMMAND_INT; return what the loop should do."""
        if msg.target_system != self.system_id or msg.target_component != self.component_id:
            return None
        src = (msg.get_srcSystem(), msg.get_srcComponent())
        outcome = self._decide(msg, src, estimate_available)
        self.link.send(self.link.mav.command_ack_encode(msg.command, outcome.result, 0, 0,
                                                        *src))
        name = _command_name(msg.command)
        if outcome.result == mavlink.MAV_RESULT_ACCEPTED:
            self.counts["accepted"] += 1
            log.info("%s from %d/%d: accepted", name, *src)
        else:
            key = {mavlink.MAV_RESULT_DENIED: "denied",
                   mavlink.MAV_RESULT_UNSUPPORTED: "unsupported"}.get(
                outcome.result, "temporarily_rejected")
            self.counts[key] += 1
            log.warning("%s from %d/%d: %s (%s)", name, *src, key, outcome.reason)
            self.status_text(mavlink.MAV_SEVERITY_WARNING,
                             f"{name.removeprefix('MAV_CMD_')} {key}: {outcome.reason}")
        return outcome.request

    def _decide(self, msg, src, estimate_available: bool) -> CommandResult:
        if not self.allowed(*src):
            return CommandResult(None, mavlink.MAV_RESULT_DENIED,
                                 f"{src[0]}/{src[1]} not a command source")
        if msg.command != mavlink.MAV_CMD_COMPONENT_ARM_DISARM:
            return CommandResult(None, mavlink.MAV_RESULT_UNSUPPORTED, "not implemented")
        if msg.param1 >= 0.5:
            if not estimate_available:
                return CommandResult(None, mavlink.MAV_RESULT_TEMPORARILY_REJECTED,
                                     "no estimate")
            return CommandResult(Request.ARM, mavlink.MAV_RESULT_ACCEPTED)
        return CommandResult(Request.DISARM, mavlink.MAV_RESULT_ACCEPTED)

    def status_text(self, severity: int, text: str) -> None:
        data = text.encode("ascii", "replace")[:STATUSTEXT_MAX_CHARS]
        self.link.send(self.link.mav.statustext_encode(severity, data))

    def announce(self, transition: Transition) -> None:
        """A STATUSTEXT for one failsafe transition."""
        self.status_text(_TRANSITION_SEVERITY[transition.new],
                         announcement(transition.new, transition.cause.value))


def heartbeat_fields(mode: Mode) -> tuple[int, int]:
    """(system_status, base_mode) of our HEARTBEAT in failsafe mode `mode`."""
    base_mode = 0 if mode is Mode.DISARMED else mavlink.MAV_MODE_FLAG_SAFETY_ARMED
    return HEARTBEAT_STATUS[mode], base_mode


def _command_name(command: int) -> str:
    entry = mavlink.enums["MAV_CMD"].get(command)
    return entry.name if entry is not None else f"command {command}"
