"""Every counter the gateway keeps, in one place, with what it counts.

The status (``vigateway monitor``, the link's ``status`` report, ROS 2's gateway status) carries
them all under ``counters``. A name ending in ``_*`` is a family: the rest of the name says which
(a code, a field, a message). ``tests/test_counters.py`` holds the code to this list, and
``docs/counters.md`` to it too.
"""

from __future__ import annotations

COUNTERS: dict[str, str] = {
    # --- the command link (link/server.py) -----------------------------------------------------
    "datagrams": "datagrams received on the link's sockets",
    "accepted": "datagrams accepted and queued to the safety task",
    "subscribe": "subscriptions taken or renewed",
    "rejected_*": "datagrams refused, by error code (rate_limited, busy, invalid, ...)",
    "kernel_drops": "datagrams the kernel dropped for a full receive buffer (SO_RXQ_OVFL)",
    "receive_failed": "reads of a socket that failed",
    "send_failed": "replies or reports that could not be sent",
    "unanswerable": "refusals with no address to answer (an unbound Unix client)",
    "descriptors_closed": "file descriptors sent along a Unix datagram, closed unused",
    # --- the intake and the node's decisions (node/core.py) ----------------------------------
    "mode_change_repeated": "mode requests that changed nothing, taken at no cost",
    "intake_busy_*": "commands refused busy: the budget of all senders spent (control, request)",
    "unstamped": "commands with no stamp, taken at their arrival",
    "old_data": "commands stamped longer ago than node.max_command_age_ms",
    "out_of_order": "control commands stamped before the newest one taken",
    "future_stamp": "commands stamped too far ahead of the gateway's clock",
    "violations": "commands refused by the safety state machine in raise mode",
    "report_*": "the safety state machine's findings, by kind",
    "envelope_*": "TX cycles in which a limit of the dynamics envelope acted, by limit",
    "implausible_*": "findings of the plausibility monitor that began, by finding",
    "emergency_requests": "emergency requests (of the stack or an operator) that began",
    "emergency_request_ended": "emergency requests that ended (the stop holds until a clear)",
    "emergency_cleared": "clears that ended a held emergency stop",
    "emergency_clear_refused": "clears refused (the request stood, or the heartbeat was silent)",
    "emergency_heartbeats": "beats of the external emergency heartbeat",
    "dbw_dropped_out": "times the vehicle left by-wire unasked, after it had engaged",
    "dbw_engage_refused": "engages the vehicle did not take",
    "rx_frames": "frames received from the bus (the gateway's own included)",
    "tx_*": "TX cycles by the platform's status (ok, not_engaged, bus_error, ...)",
    # --- the TX cycle's timing (node/tx.py) ----------------------------------------------------
    "tx_prompt": "frames sent at once for a fresh command, between cycles",
    "tx_overrun": "cycles so late that the schedule restarted from now",
    # --- the bus (bus.py, node/busguard.py, node/bushealth.py) ---------------------------------
    "tx_retry": "sends retried after a full transmit queue",
    "tx_failed": "sends that failed after their retries",
    "tx_bus_gone": "sends refused because the interface is gone",
    "bus_gone": "times the interface went away",
    "bus_reopened": "times the bus was opened again (then disengaged: control after an engage)",
    "bus_reopen_failed": "attempts to open the bus again that failed",
    "bus_off_recovered": "recoveries from bus-off (then disengaged: control after an engage)",
    "rx_error": "reads of the bus that failed",
    "error_frames": "error frames received",
    "error_*": "error frames by their class (bus_off, error_passive, ...)",
    # --- the platform (platforms/dbc.py) -------------------------------------------------------
    "rx_ok": "vehicle frames decoded and taken",
    "unknown_id": "frames with an id the mapping does not receive",
    "foreign_tx_id": "frames with one of the gateway's command ids that it did not send",
    "wrong_length": "vehicle frames of the wrong length, rejected",
    "bad_checksum": "vehicle frames whose checksum does not match, rejected",
    "bad_counter": "vehicle frames whose rolling counter skipped or stood still, rejected",
    "error_frame": "error frames seen by the platform",
    "unknown_*": "received values that were no value (NaN, infinite), by target: kept the last",
    "unsupported_*": "commands the platform cannot send, by kind",
    "rate_high_*": "vehicle messages arriving faster than twice their cycle, by message",
    "tx_refused": "frames the platform refused to send (not a mapped command message)",
    "tx_mismatch": "frames whose encoding did not decode back to the values meant: not sent",
    "tx_bus_error": "frames the bus did not take",
    "driver_override": "times the driver took over",
    "fault_*": "times a mapped fault bit was set, by fault",
    # --- the ROS 2 link (ros2/link.py) ---------------------------------------------------------
    "ros2_samples": "DDS samples taken",
    "ros2_superseded": "samples superseded by a newer one in the same take",
    "ros2_refused_*": "samples refused, by code",
    "ros2_malformed": "takes the binding could not decode",
    "ros2_mode_requests": "control-mode service requests answered",
    "ros2_emergency_clears": "clear-emergency service requests answered",
    "ros2_unpublished_*": "reports not published (a value past float32, not finite), by code",
    "ros2_other_gateway": "other participants seen with a vehicle interface's topics",
}
"""Each counter's name (or family, ``_*``) and what it counts."""


def describe(name: str) -> str | None:
    """What a counter counts (its family's text for a family member); None if it is unknown."""
    if name in COUNTERS:
        return COUNTERS[name]
    families = [f for f in COUNTERS if f.endswith("_*") and name.startswith(f[:-1])]
    return COUNTERS[max(families, key=len)] if families else None
