"""The rig's optional devices: which the rig file configures, which are present, opening them.

Shutter-glasses emitters (NVIDIA 3D Vision, USB 0955:0007), HID devices (supervisor keypads and
keyboards) and serial ports (event triggers). :func:`open_optional_devices` opens whatever the rig
file configures and is present, and returns the others as absent with a one-line reason;
:func:`absent_line` is the single line the rig prints about them; :func:`collect` lists what is
plugged in (``vrfighter devices``). The rig-file tables read are ``[devices.emitter]``,
``[devices.keypad]`` and ``[devices.trigger]`` (also accepted at the top level), each with
``enabled? true``; see the driver modules for their fields.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Mapping

from vrfighter.drivers import emitter as emitter_driver
from vrfighter.drivers import keypad as keypad_driver
from vrfighter.drivers import trigger as trigger_driver

DEVICE_KINDS = ("emitter", "keypad", "trigger")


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
