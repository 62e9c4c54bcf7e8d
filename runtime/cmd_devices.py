"""`vrfighter devices [--json] [--rig FILE]`: the optional rig devices that are plugged in.

Lists shutter-glasses emitters (NVIDIA 3D Vision, USB 0955:0007), HID devices (supervisor
keypads and keyboards) and serial ports (event triggers), each with the rig-file fields that
would use it. With ``--rig FILE`` it also says whether the devices that rig file configures are
present. Nothing is opened or changed (opening a serial port may reset a trigger box).

For the runtime: :func:`open_optional_devices` opens whatever the rig file configures and is
present, and returns the others as absent with a one-line reason; :func:`absent_line` is the
single line the rig prints about them. The rig-file tables read are ``[devices.emitter]``,
``[devices.keypad]`` and ``[devices.trigger]`` (also accepted at the top level), each with
``enabled? true``; see the driver modules for their fields. In ``--json`` output each device's
``rig`` is the rig-file fragment that would use it.
"""

from __future__ import annotations

import json
import sys
import tomllib
from dataclasses import asdict, dataclass, field
from typing import Mapping

from vrfighter.drivers import emitter as emitter_driver
from vrfighter.drivers import keypad as keypad_driver
from vrfighter.drivers import trigger as trigger_driver

DEVICE_KINDS = ("emitter", "keypad", "trigger")


def register(sub) -> None:
    """Add ``devices`` to the subcommand parser ``sub``."""
    parser = sub.add_parser("devices", help="emitters, HID keypads and serial ports found, and the "
                                            "rig-file fields that would use them")
    parser.add_argument("--json", action="store_true", help="print one JSON object")
    parser.add_argument("--rig", metavar="FILE", help="also check the devices this rig file configures")
    parser.set_defaults(func=run)


@dataclass
class DeviceStatus:
    """One optional device: its kind, whether it is usable, and why (one line)."""

    kind: str
    found: bool
    reason: str


def device_tables(rig) -> dict[str, Mapping | None]:
    """The ``emitter``/``keypad``/``trigger`` tables of a rig, ``None`` for each one not in use.

    ``rig``: a parsed rig file (a mapping; tables at the top level or under ``devices``), or a
    loaded rig object whose ``devices.<kind>`` have ``enabled`` and ``options`` (``vrfighter.rig.rigfile``).
    A table with ``enabled = false``, or an emitter of ``kind = "none"``, counts as not in use.
    """
    tables: dict[str, Mapping | None] = {}
    devices = getattr(rig, "devices", None)
    for kind in DEVICE_KINDS:
        if devices is not None and not isinstance(rig, Mapping):
            device = getattr(devices, kind, None)
            table = dict(device.options) if device is not None and device.enabled else None
        else:
            nested = rig.get("devices") if isinstance(rig.get("devices"), Mapping) else {}
            table = rig.get(kind, nested.get(kind))
            if table is not None and not table.get("enabled", True):
                table = None
        if kind == "emitter" and table is not None and table.get("kind") == "none":
            table = None
        tables[kind] = table
    return tables


def probe_devices(rig, *, usb_backend=None, hid_enumerate=None) -> list[DeviceStatus]:
    """Probe the devices ``rig`` (see :func:`device_tables`) uses, opening none of them."""
    tables = device_tables(rig)
    found, reason = emitter_driver.probe(tables["emitter"], usb_backend)
    statuses = [DeviceStatus("emitter", found, reason)]
    found, reason = keypad_driver.probe(tables["keypad"], hid_enumerate)
    statuses.append(DeviceStatus("keypad", found, reason))
    found, reason = trigger_driver.probe(tables["trigger"])
    statuses.append(DeviceStatus("trigger", found, reason))
    return statuses


def absent_line(statuses: list[DeviceStatus]) -> str | None:
    """``"optional devices absent: emitter (reason); ..."``, or ``None`` if every one is there."""
    absent = [f"{s.kind} ({s.reason})" for s in statuses if not s.found]
    return "optional devices absent: " + "; ".join(absent) if absent else None


@dataclass
class OptionalDevices:
    """What :func:`open_optional_devices` opened (``None`` when absent) and every status."""

    emitter: object | None = None
    keypad: object | None = None
    trigger: object | None = None
    statuses: list[DeviceStatus] = field(default_factory=list)

    def close(self) -> None:
        """Close every open device."""
        if self.keypad is not None:
            self.keypad.stop()
        if self.trigger is not None:
            self.trigger.close()
        if self.emitter is not None:
            self.emitter.close()


def open_optional_devices(rig, *, usb_backend=None, keypad_opener=None,
                          emitter_options: Mapping | None = None) -> OptionalDevices:
    """Open the configured devices that are present; never raises for an absent or bad one.

    ``rig``: a parsed rig file or a loaded rig (see :func:`device_tables`). The emitter is opened (firmware upload included) when its table
    is present; the keypad is started whenever configured, present or not (its reader keeps
    retrying, so it may be plugged in later); the trigger port is opened. ``keypad_opener`` and
    ``usb_backend`` replace hidapi and libusb in tests; ``emitter_options`` are extra keyword
    arguments for :func:`vrfighter.drivers.emitter.open_emitter`. The caller prints :func:`absent_line`
    of the result's ``statuses`` once.
    """
    tables = device_tables(rig)
    out = OptionalDevices()
    table = tables["emitter"]
    if not table:
        out.statuses.append(DeviceStatus("emitter", False, "not in use"))
    else:
        try:
            kwargs = _emitter_kwargs(table)
            kwargs.update(emitter_options or {})
            out.emitter = emitter_driver.open_emitter(backend=usb_backend, **kwargs)
            out.statuses.append(DeviceStatus("emitter", True, f"running at {out.emitter.refresh_hz:g} Hz"))
        except (emitter_driver.EmitterError, ValueError, TypeError) as err:
            out.statuses.append(DeviceStatus("emitter", False, str(err).replace("\n", " ")))
    table = tables["keypad"]
    if not table:
        out.statuses.append(DeviceStatus("keypad", False, "not in use"))
    else:
        try:
            keypad = keypad_driver.keypad_from_config(table, open_device=keypad_opener)
            out.keypad = keypad.start()
            if keypad.wait_first_attempt(1.0):
                out.statuses.append(DeviceStatus("keypad", True, keypad.name))
            else:
                out.statuses.append(DeviceStatus(
                    "keypad", False, f"{keypad.name} not plugged in ({keypad.last_error}); "
                                     "it is used as soon as it appears"))
        except (keypad_driver.KeyMapError, ValueError, ImportError) as err:
            out.statuses.append(DeviceStatus("keypad", False, str(err)))
    table = tables["trigger"]
    if not table:
        out.statuses.append(DeviceStatus("trigger", False, "not in use"))
    else:
        try:
            out.trigger = trigger_driver.trigger_from_config(table)
            out.statuses.append(DeviceStatus("trigger", True, out.trigger.url))
        except trigger_driver.TriggerError as err:
            out.statuses.append(DeviceStatus("trigger", False, str(err)))
    return out


def _emitter_kwargs(table: Mapping) -> dict:
    kind = table.get("kind", "nvstusb")
    if kind != "nvstusb":
        raise ValueError(f"[devices.emitter] kind {kind!r}: only \"nvstusb\" is driven over USB "
                         "(VESA-sync emitters need no driver: leave [devices.emitter] out)")
    if "firmware" not in table:
        raise ValueError("[devices.emitter] firmware is not set (path of the user-supplied nvstusb.fw)")
    return {"firmware": table["firmware"],
            "refresh_hz": float(table.get("refresh_hz", 120.0)),
            "vendor_id": int(table.get("vendor_id", emitter_driver.VENDOR_ID)),
            "product_id": int(table.get("product_id", emitter_driver.PRODUCT_ID)),
            "swap_eyes": bool(table.get("swap_eyes", False))}


# ---- the listing ------------------------------------------------------------------------------

def collect(usb_backend=None) -> dict:
    """Everything ``devices`` reports, as a JSON-ready dict; a missing library is an entry in
    ``errors``, not an exception."""
    report: dict = {"emitters": [], "hid": [], "serial": [], "errors": {}}
    try:
        for entry in emitter_driver.list_emitters(usb_backend):
            state = {True: "firmware running", False: "needs firmware (uploaded when the rig starts)",
                     None: "firmware state unknown"}[entry["has_firmware"]]
            entry["state"] = state
            entry["rig"] = {"devices": {"emitter": {"kind": "nvstusb", "firmware": "/path/to/nvstusb.fw",
                                                    "refresh_hz": 120}}}
            report["emitters"].append(entry)
    except emitter_driver.EmitterError as err:
        report["errors"]["emitters"] = str(err)
    except Exception as err:  # a USB stack that cannot enumerate at all
        report["errors"]["emitters"] = f"cannot list USB devices: {err}"
    try:
        for entry in keypad_driver.list_hid_devices():
            table = {"vendor_id": f"0x{entry['vendor_id']:04x}", "product_id": f"0x{entry['product_id']:04x}"}
            if entry["serial"]:
                table["serial"] = entry["serial"]
            entry["rig"] = {"devices": {"keypad": table}}
            entry["rig_by_path"] = {"devices": {"keypad": {"path": entry["path"]}}}
            report["hid"].append(entry)
    except Exception as err:
        report["errors"]["hid"] = f"cannot list HID devices: {err}"
    try:
        for entry in trigger_driver.list_serial_ports():
            entry["rig"] = {"devices": {"trigger": {"port": entry["port"], "baudrate": 115200}}}
            report["serial"].append(entry)
    except Exception as err:
        report["errors"]["serial"] = f"cannot list serial ports: {err}"
    return report


def _toml_line(fragment: Mapping) -> str:
    """``{"devices": {"emitter": {...}}}`` as one line ``[devices.emitter] key = value, ...``."""
    (name, fields), = fragment["devices"].items()
    parts = []
    for key, value in fields.items():
        literal = value if isinstance(value, str) and value.startswith("0x") else json.dumps(value)
        parts.append(f"{key} = {literal}")
    return f"[devices.{name}] " + ", ".join(parts)


def read_rig(path: str) -> Mapping:
    """The rig file at ``path`` parsed as TOML; :class:`ValueError` naming the file on errors."""
    try:
        with open(path, "rb") as f:
            return tomllib.load(f)
    except OSError as err:
        raise ValueError(f"{path}: {err.strerror or err}") from None
    except tomllib.TOMLDecodeError as err:
        raise ValueError(f"{path}: {err}") from None


def run(args) -> int:
    """Print the listing (and the rig file's device check); 0, or 2 for an unreadable rig file."""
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
