"""`vrfighter devices [--json] [--rig FILE]`: the optional rig devices that are plugged in.

Lists shutter-glasses emitters (NVIDIA 3D Vision, USB 0955:0007), HID devices (supervisor
keypads and keyboards) and serial ports (event triggers), each with the rig-file fields that
would use it. With ``--rig FILE`` it also says whether the devices that rig file configures are
present. Nothing is opened or changed (opening a serial port may reset a trigger box).

The listing and the opening of the devices are :mod:`vrfighter.runtime.app.devices`. In
``--json`` output each device's ``rig`` is the rig-file fragment that would use it.
"""

from __future__ import annotations

import json
import sys
from typing import Mapping


def register(sub) -> None:
    """Add ``devices`` to the subcommand parser ``sub``."""
    parser = sub.add_parser("devices", help="emitters, HID keypads and serial ports found, and the "
                                            "rig-file fields that would use them")
    parser.add_argument("--json", action="store_true", help="print one JSON object")
    parser.add_argument("--rig", metavar="FILE", help="also check the devices this rig file (or shipped rig: "
                                                      "wall, laptop, cave, ...) configures")
    parser.set_defaults(func=run)


def _toml_line(fragment: Mapping) -> str:
    """``{"devices": {"emitter": {...}}}`` as one line ``[devices.emitter] key = value, ...``."""
    (name, fields), = fragment["devices"].items()
    parts = []
    for key, value in fields.items():
        literal = value if isinstance(value, str) and value.startswith("0x") else json.dumps(value)
        parts.append(f"{key} = {literal}")
    return f"[devices.{name}] " + ", ".join(parts)


def read_rig(path: str) -> Mapping:
    """The rig file at ``path`` (or the shipped rig of that name, as every command takes) parsed
    as TOML (a fragment with only ``[devices]`` will do); :class:`ValueError` naming the file
    otherwise (missing, not a rig name, unreadable, not UTF-8, not TOML)."""
    import tomllib

    from vrfighter.rig.rigfile import RigFileError, resolve_rig_path

    try:
        resolved = resolve_rig_path(path)
        with open(resolved, "rb") as f:
            return tomllib.load(f)
    except RigFileError as err:
        raise ValueError(" ".join(str(err).split())) from None
    except OSError as err:
        raise ValueError(f"{path}: {err.strerror or err}") from None
    except UnicodeDecodeError as err:
        raise ValueError(f"{path}: not UTF-8 text (byte {err.start})") from None
    except tomllib.TOMLDecodeError as err:
        raise ValueError(f"{path}: {err}") from None


def run(args) -> int:
    """Print the listing (and the rig file's device check); 0, or 2 for an unreadable rig file."""
    from vrfighter.drivers import emitter as emitter_driver
    from dataclasses import asdict

    from vrfighter.runtime.app.devices import collect, probe_devices

    report = collect()
    if getattr(args, "rig", None):
        try:
            rig = read_rig(args.rig)
        except ValueError as err:
            print(f"error: {err}", file=sys.stderr)
            return 2
        report["rig_file"] = args.rig
        report["configured"] = [asdict(s) for s in probe_devices(rig)]
    if args.json:
        json.dump(report, sys.stdout, indent=2)
        sys.stdout.write("\n")
        return 0
    print(f"Shutter-glasses emitters (NVIDIA 3D Vision, USB "
          f"{emitter_driver.VENDOR_ID:04x}:{emitter_driver.PRODUCT_ID:04x}):")
    _section(report, "emitters", lambda e: f"bus {e['bus']} address {e['address']}: {e['state']}")
    print("HID devices (supervisor keypad):")
    _section(report, "hid", lambda h: (
        f"{h['vendor_id']:04x}:{h['product_id']:04x} "
        f"{' '.join(x for x in (h['manufacturer'], h['product']) if x) or '(unnamed)'}"
        f"{' [keyboard]' if h['keyboard'] else ''}  path {h['path']}"),
        alternative="rig_by_path")
    print("Serial ports (event trigger; loop:// and socket://HOST:PORT also work):")
    _section(report, "serial", lambda s: f"{s['port']}  {s['description']}")
    if "configured" in report:
        print(f"Devices configured in {report['rig_file']}:")
        for status in report["configured"]:
            print(f"  {status['kind']:<8} {'found ' if status['found'] else 'absent'}  {status['reason']}")
    return 0


def _section(report: dict, key: str, describe, alternative: str | None = None) -> None:
    if key in report["errors"]:
        print(f"  {report['errors'][key]}")
    if not report[key]:
        if key not in report["errors"]:
            print("  none found")
        return
    for entry in report[key]:
        print(f"  {describe(entry)}")
        line = f"    rig file: {_toml_line(entry['rig'])}"
        if alternative:
            line += f"  (or {_toml_line(entry[alternative])})"
        print(line)
