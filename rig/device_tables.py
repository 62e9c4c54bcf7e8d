"""The rig file's device tables checked by the drivers that will read them.

A rig file's ``[supervisor] keys``, ``[devices.keypad] keys``, ``[devices.trigger] codes`` and
``[devices.emitter] refresh_hz`` are only meaningful to their drivers, so the drivers' own parsers
judge them (imported when called; a driver whose device library is not installed is skipped).
``vrfighter rig check`` reports these beside the rig file's own validation.
"""

from __future__ import annotations


def device_problems(rig) -> list[str]:
    """What the drivers themselves say about the device tables of a loaded rig (a
    :class:`vrfighter.rig.rigfile.Rig`): one message per bad table, each naming its field; a
    driver that is not installed is skipped. Returns an empty list when every table is good."""
    out = []
    try:
        from vrfighter.drivers import keypad
        for where, table in (("supervisor.keys", rig.supervisor.keys),
                             ("devices.keypad.keys", rig.devices.keypad.options.get("keys"))):
            if table:
                try:
                    keypad.parse_key_map(table, where)
                except keypad.KeyMapError as err:
                    out.append(str(err))
    except ImportError:
        pass
    try:
        from vrfighter.drivers import trigger
        codes = rig.devices.trigger.options.get("codes")
        if codes:
            try:
                trigger.parse_codes(codes, "devices.trigger.codes")
            except trigger.TriggerError as err:
                out.append(str(err))
    except ImportError:
        pass
    try:
        from vrfighter.drivers import emitter
        hz = rig.devices.emitter.options.get("refresh_hz")
        if rig.devices.emitter.enabled and hz is not None:
            try:
                emitter.check_refresh_hz(hz)
            except ValueError as err:
                out.append(f"devices.emitter.refresh_hz: {err}")
    except ImportError:
        pass
    return out
