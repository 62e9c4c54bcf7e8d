"""`vrfighter devices`, and the runtime's optional-device opening: every device absent is fine."""

from __future__ import annotations

import json
import struct
from types import SimpleNamespace

import hid
import pytest
import serial.tools.list_ports
import usb.backend.libusb1

from vrfighter.drivers import emitter as em
from fake_nvstusb import FakeBackend, FakeEmitter
from vrfighter.runtime.app import devices as app_devices

HID_DEVICES = [
    {"path": b"1-2:1.0", "vendor_id": 0x05AC, "product_id": 0x0250, "serial_number": "",
     "release_number": 0x0100, "manufacturer_string": "Apple", "product_string": "Keypad",
     "usage_page": 1, "usage": 6, "interface_number": 0},
    {"path": b"1-3:1.1", "vendor_id": 0x046D, "product_id": 0xC52B, "serial_number": "ABC",
     "release_number": 0x1201, "manufacturer_string": "Logitech", "product_string": "Receiver",
     "usage_page": 0, "usage": 0, "interface_number": 1},
]
PORTS = [SimpleNamespace(device="/dev/ttyUSB0", description="FT232R USB UART",
                         hwid="USB VID:PID=0403:6001 SER=A1")]


def cli(argv):
    """Run ``vrfighter devices ...`` through the real command line; its exit code."""
    from vrfighter.runtime import cli as main_cli
    return main_cli.main(["devices", *argv])


@pytest.fixture
def plugged(monkeypatch):
    """One emitter without firmware, two HID devices, one serial port."""
    backend = FakeBackend(FakeEmitter(bus=3, address=7))
    monkeypatch.setattr(em, "default_backend", lambda: backend)
    monkeypatch.setattr(hid, "enumerate", lambda *a, **k: HID_DEVICES)
    monkeypatch.setattr(serial.tools.list_ports, "comports", lambda *a, **k: PORTS)
    return backend


@pytest.fixture
def nothing(monkeypatch):
    monkeypatch.setattr(em, "default_backend", lambda: FakeBackend())
    monkeypatch.setattr(hid, "enumerate", lambda *a, **k: [])
    monkeypatch.setattr(serial.tools.list_ports, "comports", lambda *a, **k: [])


@pytest.fixture
def firmware(tmp_path):
    path = tmp_path / "nvstusb.fw"
    path.write_bytes(b"".join(struct.pack(">HH", len(d), a) + d for a, d in
                              [(0xE600, b"\x01"), (0, b"\x02\x00\x10"), (0xE600, b"\x00")]))
    return path


def test_json_listing(plugged, capsys):
    assert cli(["--json"]) == 0
    out = json.loads(capsys.readouterr().out)
    assert out["errors"] == {}
    assert out["emitters"] == [{"bus": 3, "address": 7, "vendor_id": 0x0955, "product_id": 7,
                                "has_firmware": False,
                                "state": "needs firmware (uploaded when the rig starts)",
                                "rig": {"devices": {"emitter": {
                                    "kind": "nvstusb", "firmware": "/path/to/nvstusb.fw", "refresh_hz": 120}}}}]
    pad, receiver = out["hid"]
    assert pad["path"] == "1-2:1.0" and pad["keyboard"] is True
    assert pad["rig"] == {"devices": {"keypad": {"vendor_id": "0x05ac", "product_id": "0x0250"}}}
    assert receiver["keyboard"] is None and receiver["rig"]["devices"]["keypad"]["serial"] == "ABC"
    assert out["serial"] == [{"port": "/dev/ttyUSB0", "description": "FT232R USB UART",
                              "hwid": "USB VID:PID=0403:6001 SER=A1",
                              "rig": {"devices": {"trigger": {"port": "/dev/ttyUSB0", "baudrate": 115200}}}}]


def test_text_listing_says_what_the_rig_file_needs(plugged, capsys):
    assert cli([]) == 0
    out = capsys.readouterr().out
    assert "bus 3 address 7: needs firmware" in out
    assert 'rig file: [devices.emitter] kind = "nvstusb", firmware = "/path/to/nvstusb.fw", refresh_hz = 120' in out
    assert "05ac:0250 Apple Keypad [keyboard]  path 1-2:1.0" in out
    assert 'rig file: [devices.keypad] vendor_id = 0x05ac, product_id = 0x0250  (or [devices.keypad] path = "1-2:1.0")' in out
    assert 'rig file: [devices.trigger] port = "/dev/ttyUSB0", baudrate = 115200' in out


def test_nothing_plugged_in(nothing, capsys):
    assert cli([]) == 0
    assert capsys.readouterr().out.count("none found") == 3


def test_no_libusb_is_reported_not_raised(nothing, monkeypatch, capsys):
    monkeypatch.undo()
    monkeypatch.setattr(usb.backend.libusb1, "get_backend", lambda *a, **k: None)
    monkeypatch.setattr(hid, "enumerate", lambda *a, **k: [])
    assert cli(["--json"]) == 0
    out = json.loads(capsys.readouterr().out)
    assert "libusb-1.0-0" in out["errors"]["emitters"] and out["emitters"] == []


def test_rig_file_check(plugged, firmware, tmp_path, capsys):
    rig = tmp_path / "lab.toml"
    rig.write_text(f'[devices.emitter]\nfirmware = "{firmware}"\n'
                   '[devices.keypad]\nvendor_id = 0x05ac\nproduct_id = 0x0250\n'
                   '[devices.keypad.keys]\nKP_4 = "left_punch"\n'
                   '[devices.trigger]\nport = "/dev/ttyNOPE"\n')
    assert cli(["--json", "--rig", str(rig)]) == 0
    configured = {s["kind"]: s for s in json.loads(capsys.readouterr().out)["configured"]}
    assert configured["emitter"]["found"] and "needs firmware" in configured["emitter"]["reason"]
    assert configured["keypad"] == {"kind": "keypad", "found": True,
                                    "reason": "HID device 05ac:0250: Apple Keypad at 1-2:1.0"}
    assert configured["trigger"] == {"kind": "trigger", "found": False,
                                     "reason": "serial port /dev/ttyNOPE does not exist"}
    assert cli(["--rig", str(rig)]) == 0
    assert "trigger  absent  serial port /dev/ttyNOPE does not exist" in capsys.readouterr().out


def test_unreadable_rig_file(tmp_path, nothing, capsys):
    bad = tmp_path / "bad.toml"
    bad.write_text("[emitter\n")
    assert cli(["--rig", str(bad)]) == 2
    assert f"error: {bad}:" in capsys.readouterr().err
    assert cli(["--rig", str(tmp_path / "none.toml")]) == 2


# ---- what the runtime calls -------------------------------------------------------------------

class FakePad:
    def __init__(self):
        self.closed = False

    def read(self, n, timeout_ms=0):
        import time
        time.sleep(timeout_ms / 1000)
        return []

    def close(self):
        self.closed = True


def absent_opener():
    raise OSError("open failed")


def test_no_devices_configured_runs_unchanged():
    devices = app_devices.open_optional_devices({})
    assert (devices.emitter, devices.keypad, devices.trigger) == (None, None, None)
    assert app_devices.absent_line(devices.statuses) == (
        "optional devices absent: emitter (not in use); keypad (not in use); trigger (not in use)")
    devices.close()


def test_configured_but_absent_devices_give_one_line(firmware, tmp_path):
    rig = {"emitter": {"firmware": str(firmware)},
           "keypad": {"vendor_id": 0x05AC, "product_id": 0x0250},
           "trigger": {"port": str(tmp_path / "ttyNOPE")}}
    devices = app_devices.open_optional_devices(rig, usb_backend=FakeBackend(), keypad_opener=absent_opener)
    try:
        assert devices.emitter is None and devices.trigger is None
        assert devices.keypad is not None and not devices.keypad.connected   # still retrying
        line = app_devices.absent_line(devices.statuses)
        assert line.startswith("optional devices absent: emitter (no NVIDIA 3D Vision emitter")
        assert "keypad (keypad 05ac:0250 not plugged in (open failed); it is used as soon as it appears)" in line
        assert f"trigger (cannot open trigger port {tmp_path}/ttyNOPE" in line
        assert "\n" not in line
    finally:
        devices.close()


def test_configured_and_present_devices_open(firmware):
    device = FakeEmitter()
    pad = FakePad()
    rig = {"devices": {"emitter": {"firmware": str(firmware), "refresh_hz": 100},
                       "keypad": {"path": "1-2:1.0"},
                       "trigger": {"port": "loop://"}}}
    devices = app_devices.open_optional_devices(
        rig, usb_backend=FakeBackend(device), keypad_opener=lambda: pad,
        emitter_options={"sleep": lambda s: None})
    try:
        assert app_devices.absent_line(devices.statuses) is None
        assert devices.emitter.refresh_hz == 100 and device.firmware_running
        assert devices.keypad.connected and devices.trigger.url == "loop://"
    finally:
        devices.close()
    assert pad.closed and device.open_handles == 0


def test_probe_devices_opens_nothing(firmware):
    device = FakeEmitter()
    statuses = app_devices.probe_devices({"emitter": {"firmware": str(firmware)},
                                          "trigger": {"port": "loop://"}},
                                         usb_backend=FakeBackend(device), hid_enumerate=lambda: [])
    assert [(s.kind, s.found) for s in statuses] == [("emitter", True), ("keypad", False), ("trigger", True)]
    assert device.log == []


def test_disabled_tables_and_vesa_emitters_are_not_in_use(firmware):
    rig = {"devices": {"emitter": {"kind": "none"},
                       "keypad": {"enabled": False, "path": "1-2:1.0"},
                       "trigger": {"enabled": True, "port": "loop://"}}}
    assert app_devices.device_tables(rig) == {"emitter": None, "keypad": None,
                                              "trigger": {"enabled": True, "port": "loop://"}}
    devices = app_devices.open_optional_devices(rig)
    try:
        assert devices.trigger is not None
        assert app_devices.absent_line(devices.statuses) == \
            "optional devices absent: emitter (not in use); keypad (not in use)"
    finally:
        devices.close()


def test_a_loaded_rig_object_is_accepted(firmware):
    device = lambda enabled, **options: SimpleNamespace(enabled=enabled, options=options)  # noqa: E731
    rig = SimpleNamespace(devices=SimpleNamespace(
        emitter=device(True, kind="nvstusb", firmware=str(firmware)),
        keypad=device(False, path="1-2:1.0"), trigger=device(True, port="loop://", codes={"hit": 7})))
    tables = app_devices.device_tables(rig)
    assert tables["keypad"] is None and tables["trigger"]["codes"] == {"hit": 7}
    statuses = app_devices.probe_devices(rig, usb_backend=FakeBackend(FakeEmitter()))
    assert [(s.kind, s.found) for s in statuses] == [("emitter", True), ("keypad", False), ("trigger", True)]


def test_shipped_rigs_run_without_devices():
    rigfile = pytest.importorskip("vrfighter.rig.rigfile")
    for name in ("laptop", "wall", "cave"):
        try:
            rig = rigfile.load_rig(name)
        except Exception as err:  # the rig-file module is another issue's; only its devices matter here
            pytest.skip(f"rig.rigfile.load_rig({name!r}) failed: {err}")
        devices = app_devices.open_optional_devices(rig, usb_backend=FakeBackend())
        try:
            line = app_devices.absent_line(devices.statuses)
            assert line is None or line.startswith("optional devices absent: ")
            assert devices.emitter is None
        finally:
            devices.close()
