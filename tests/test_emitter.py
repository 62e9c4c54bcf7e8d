"""NVIDIA 3D Vision emitter: exact bytes against a pyusb backend emulating the FX2 device."""

from __future__ import annotations

import logging
import struct

import pytest
from hypothesis import given, settings, strategies as st
import usb.backend.libusb1

from vrfighter.drivers import emitter as em
from vrfighter.drivers.emitter import Eye
from fake_nvstusb import FakeBackend, FakeEmitter

CODE = bytes(range(16))
DATA = bytes((i * 7) & 0xFF for i in range(600))
RECORDS = [(0xE600, b"\x01"), (0x0000, CODE), (0x0100, b"\x02\x00\x10"), (0x1000, DATA),
           (0xE600, b"\x00")]

# The four set-rate writes at 120 Hz, worked out by hand from libnvstusb's nvstusb_set_rate:
# w = T2(4568.50) = -54821, x = T0(4774.25) = -19096 (the source's "68 b5 ff ff"),
# y = T0(2080) = -8319 ("81 df ff ff"), z = T2(8333) = -99995, idle timeout 240 frames.
RATE_120 = [
    bytes.fromhex("01001800" "db29ffff" "68b5ffff" "81dfffff" "30282422" "0a080504" "6579feff"),
    bytes.fromhex("011c0200" "0200"),
    bytes.fromhex("011e0200" "f000"),
    bytes.fromhex("011b0100" "07"),
]
LEFT_120 = bytes.fromhex("aaff0000fe26ffff")    # rendering.md section 4
RIGHT_120 = bytes.fromhex("aafe0000fe26ffff")


def firmware_bytes(records) -> bytes:
    return b"".join(struct.pack(">HH", len(data), addr) + data for addr, data in records)


@pytest.fixture
def firmware(tmp_path):
    path = tmp_path / "nvstusb.fw"
    path.write_bytes(firmware_bytes(RECORDS))
    return path


class Sleeps:
    """Injected sleep/clock: records the waits, advances a fake clock."""

    def __init__(self):
        self.now = 0.0
        self.calls = []

    def sleep(self, seconds):
        self.calls.append(seconds)
        self.now += seconds

    def clock(self):
        return self.now


def open_fake(firmware, device=None, **kwargs):
    device = device or FakeEmitter()
    sleeps = Sleeps()
    emitter = em.open_emitter(firmware, backend=FakeBackend(device), sleep=sleeps.sleep,
                              clock=sleeps.clock, **kwargs)
    return emitter, device, sleeps


# ---- pure protocol ----------------------------------------------------------------------------

def test_timer_counts_match_libnvstusb():
    assert em.t0_count(4774.25) == -19096
    assert em.t0_count(2080) == -8319
    assert em.t2_count(4568.50) == -54821
    assert em.t2_count((1e6 / 120) / 1.8) == -55554   # truncation toward zero, as in C


def test_eye_packets_exact():
    assert em.eye_packet(Eye.LEFT, 120) == LEFT_120
    assert em.eye_packet(Eye.RIGHT, 120) == RIGHT_120
    # 100 Hz: r = int(-(1e4/1.8)*12 + 1) = -66665 = 0xfffefb97
    assert em.eye_packet(Eye.LEFT, 100) == bytes.fromhex("aaff000097fbfeff")


def test_refresh_rate_packets_exact():
    assert em.refresh_rate_packets(120) == RATE_120
    rate_100 = em.refresh_rate_packets(100)
    assert rate_100[0][-4:] == bytes.fromhex("412bfeff")   # T2(10000) = -119999
    assert rate_100[2] == bytes.fromhex("011e0200c800")   # 200 frames
    assert rate_100[1] == RATE_120[1] and rate_100[3] == RATE_120[3]


@pytest.mark.parametrize("hz", [60, 59.9, 0, -120, 241, float("nan")])
def test_refresh_rate_out_of_range(hz):
    with pytest.raises(ValueError, match="refresh rate"):
        em.refresh_rate_packets(hz)


def test_parse_buttons():
    assert em.parse_buttons(bytes([0x18, 3, 0, 4, 0xFD, 0x02, 0x01])) == em.EmitterButtons(-3, 2, True)
    assert em.parse_buttons(bytes([0x18, 3, 0, 4, 0, 0, 0x06])) == em.EmitterButtons(0, 0, False)
    with pytest.raises(em.EmitterError, match="7"):
        em.parse_buttons(b"\x18\x03")


def test_parse_firmware_records():
    records = em.parse_firmware(firmware_bytes(RECORDS))
    assert [(r.address, r.data) for r in records] == RECORDS


@pytest.mark.parametrize("data, message", [
    (b"", "empty firmware file"),
    (firmware_bytes(RECORDS) + b"\x00\x01\xe6", r"truncated record header at byte 641 \(record 6\): 3 of 4"),
    (firmware_bytes(RECORDS)[:-3], r"truncated record header at byte \d+ \(record 5\): 2 of 4"),
    (firmware_bytes(RECORDS)[:-1], "record 5 at byte 636 declares 1 bytes for address 0xE600 but only 0 remain"),
    (firmware_bytes(RECORDS[1:]), "must start with the record writing 0x01 to 0xE600"),
    (firmware_bytes(RECORDS[:-1]), "must end with a record writing 0x00 to 0xE600"),
    (firmware_bytes([RECORDS[0], RECORDS[-1]]), "at least one code record"),
    (b"MZ\x90\x00" + bytes(200), "not an nvstusb.fw file"),
    (firmware_bytes(RECORDS[:1]) + b"\x00\x00\x01\x00" + firmware_bytes(RECORDS[1:]), "is empty"),
    (firmware_bytes(RECORDS[:1] + [(0xFFF0, bytes(32))] + RECORDS[1:]), "past the 64 KiB"),
])
def test_parse_firmware_malformed(data, message):
    with pytest.raises(em.FirmwareError, match="x.fw: .*" + message):
        em.parse_firmware(data, "x.fw")


def test_firmware_file_missing_or_directory(tmp_path):
    with pytest.raises(em.FirmwareError, match=r"nope\.fw: firmware file not found.*extractfw"):
        em.load_firmware(tmp_path / "nope.fw")
    with pytest.raises(em.FirmwareError, match="is a directory"):
        em.load_firmware(tmp_path)


# ---- against the emulated device --------------------------------------------------------------

def test_open_uploads_firmware_waits_and_configures(firmware):
    emitter, device, sleeps = open_fake(firmware)
    # exactly one vendor request per record, in file order, with the record's address and bytes
    assert device.control_transfers() == [(0x40, 0xA0, addr, 0, data) for addr, data in RECORDS]
    assert device.firmware_running and device.address == 6          # it re-enumerated
    log = device.log
    first_open, second_open = [i for i, e in enumerate(log) if e[0] == "open"][:2]
    assert log[first_open] == ("open", 5) and log[second_open] == ("open", 6)
    after = [e for e in log[second_open:] if e[0] in ("reset", "set_configuration", "claim_interface")]
    assert after == [("reset",), ("set_configuration", 1), ("claim_interface", 0)]
    assert device.writes(0x02) == RATE_120
    assert sleeps.calls[0] == 0.25 and sleeps.calls[-1] == 0.25        # libnvstusb's 250 ms waits
    assert emitter.refresh_hz == 120.0
    assert [emitter.flip() for _ in range(4)] == [Eye.LEFT, Eye.RIGHT, Eye.LEFT, Eye.RIGHT]
    assert device.writes(0x01) == [LEFT_120, RIGHT_120, LEFT_120, RIGHT_120]
    emitter.close()
    assert device.open_handles == 0 and device.claimed == set()


def test_device_with_firmware_running_is_only_configured(firmware):
    emitter, device, sleeps = open_fake(firmware, FakeEmitter(firmware_running=True), refresh_hz=100)
    assert device.control_transfers() == []
    assert sleeps.calls == []
    assert [e for e in device.log if e[0] in ("set_configuration", "claim_interface")] == [
        ("set_configuration", 1), ("claim_interface", 0)]
    assert device.writes(0x02) == em.refresh_rate_packets(100)
    assert emitter.set_eye(Eye.RIGHT) is True
    assert emitter.set_eye("left") is True        # the frame-sequential presenter's hook passes text
    assert device.writes(0x01) == [bytes.fromhex("aafe000097fbfeff"), bytes.fromhex("aaff000097fbfeff")]
    emitter.close()


def test_set_refresh_rate_again_changes_eye_packets(firmware):
    emitter, device, _ = open_fake(firmware)
    emitter.set_refresh_rate(100)
    assert device.writes(0x02)[4:] == em.refresh_rate_packets(100)
    emitter.set_eye(Eye.LEFT)
    assert device.writes(0x01)[-1] == bytes.fromhex("aaff000097fbfeff")


def test_swap_eyes(firmware):
    emitter, device, _ = open_fake(firmware, swap_eyes=True)
    emitter.set_eye(Eye.LEFT)
    assert device.writes(0x01) == [RIGHT_120]


def test_buttons_and_wheel(firmware):
    emitter, device, _ = open_fake(firmware)
    device.wheel, device.wheel_pressed, device.button = -3, 2, True
    assert emitter.read_buttons() == em.EmitterButtons(-3, 2, True)
    assert device.writes(0x02)[-1] == bytes.fromhex("42180300")
    assert ("bulk_read", 0x84, 7) in device.log
    assert emitter.read_buttons() == em.EmitterButtons(0, 0, False)   # read-and-clear


def test_firmware_that_never_starts_times_out(firmware):
    device = FakeEmitter(starts_on_run=False)
    with pytest.raises(em.EmitterError, match="did not come back with firmware running within 5 s"):
        open_fake(firmware, device)
    assert device.open_handles == 0


def test_absent_device(firmware):
    with pytest.raises(em.EmitterAbsent, match="0955:0007"):
        em.open_emitter(firmware, backend=FakeBackend())


def test_other_ids_are_not_the_emitter(firmware):
    with pytest.raises(em.EmitterAbsent):
        em.open_emitter(firmware, backend=FakeBackend(FakeEmitter(product_id=0x0008)))
    emitter, device, _ = open_fake(firmware, FakeEmitter(product_id=0x0008), product_id=0x0008)
    assert device.firmware_running
    emitter.close()


def test_permission_denied_prints_udev_rule(firmware):
    with pytest.raises(em.EmitterPermissionDenied) as info:
        open_fake(firmware, FakeEmitter(deny_open=True))
    message = str(info.value)
    assert 'SUBSYSTEM=="usb", ATTR{idVendor}=="0955", ATTR{idProduct}=="0007", MODE="0666"' in message
    assert "/etc/udev/rules.d/" in message and "udevadm" in message


def test_no_libusb_backend_names_debian_package(firmware, monkeypatch):
    monkeypatch.setattr(usb.backend.libusb1, "get_backend", lambda *a, **k: None)
    with pytest.raises(em.EmitterBackendMissing, match="libusb-1.0-0"):
        em.open_emitter(firmware)
    with pytest.raises(em.EmitterBackendMissing, match="apt-get install libusb-1.0-0"):
        em.list_emitters()


def test_bad_firmware_is_reported_before_touching_usb(tmp_path):
    bad = tmp_path / "nvstusb.sys"
    bad.write_bytes(b"MZ" + bytes(100))
    device = FakeEmitter()
    with pytest.raises(em.FirmwareError, match="nvstusb.sys: not an nvstusb.fw"):
        em.open_emitter(bad, backend=FakeBackend(device))
    assert device.log == []


def test_unplug_mid_session_turns_emitter_off_once(firmware, caplog):
    emitter, device, _ = open_fake(firmware)
    assert emitter.set_eye(Eye.LEFT)
    device.unplug()
    with caplog.at_level(logging.WARNING, logger="vrfighter.emitter"):
        assert emitter.set_eye(Eye.RIGHT) is False
        assert emitter.set_eye(Eye.LEFT) is False
        assert emitter.read_buttons() is None
    assert "went away" in emitter.lost
    assert len([r for r in caplog.records if r.name == "vrfighter.emitter"]) == 1
    emitter.close()
    emitter.close()


def test_write_error_mid_session_is_not_raised(firmware):
    emitter, device, _ = open_fake(firmware)
    device.fail_writes = True
    assert emitter.set_eye(Eye.LEFT) is False
    assert "USB error" in emitter.lost


def test_context_manager_closes(firmware):
    emitter, device, _ = open_fake(firmware)
    with emitter:
        emitter.flip()
    assert device.open_handles == 0


def test_list_and_probe(firmware, tmp_path):
    backend = FakeBackend(FakeEmitter(), FakeEmitter(firmware_running=True, bus=2, address=9))
    found = em.list_emitters(backend)
    assert [(e["bus"], e["address"], e["has_firmware"]) for e in found] == [(1, 5, False), (2, 9, True)]
    ok, reason = em.probe({"firmware": str(firmware)}, backend)
    assert ok and "bus 1 address 5 (needs firmware)" in reason
    assert em.probe(None, backend) == (False, "not in use (no enabled [devices.emitter] in the rig file)")
    ok, reason = em.probe({"firmware": str(tmp_path / "missing.fw")}, backend)
    assert not ok and "firmware file not found" in reason
    ok, reason = em.probe({"firmware": str(firmware)}, FakeBackend())
    assert not ok and reason == "no USB device 0955:0007 plugged in"


def test_permission_denied_after_reenumeration_is_retried_then_reported(firmware):
    device = FakeEmitter()
    backend = FakeBackend(device)
    sleeps = Sleeps()
    attempts = []
    real_open = backend.open_device

    def open_device(dev):
        if device.firmware_running:           # the new node, before udev applied the rule
            attempts.append(sleeps.now)
            if len(attempts) < 3:
                device.deny_open = True
        handle = None
        try:
            handle = real_open(dev)
        finally:
            device.deny_open = False
        return handle

    backend.open_device = open_device
    emitter = em.open_emitter(firmware, backend=backend, sleep=sleeps.sleep, clock=sleeps.clock)
    assert len(attempts) >= 3 and device.writes(0x02) == RATE_120
    emitter.close()

    device = FakeEmitter()
    backend = FakeBackend(device)
    real_open = backend.open_device

    def deny_after_upload(dev):
        device.deny_open = device.firmware_running
        return real_open(dev)

    backend.open_device = deny_after_upload
    sleeps = Sleeps()
    with pytest.raises(em.EmitterPermissionDenied, match="udev"):
        em.open_emitter(firmware, backend=backend, sleep=sleeps.sleep, clock=sleeps.clock)
    assert sleeps.now >= 5.0     # retried for the whole re-enumeration window first



@settings(max_examples=300, deadline=None)
@given(st.binary(max_size=64) | st.builds(lambda tail: firmware_bytes(RECORDS[:1]) + tail,
                                          st.binary(max_size=64)))
def test_parse_firmware_fuzz_only_raises_firmware_error(data):
    try:
        records = em.parse_firmware(data)
    except em.FirmwareError:
        return
    assert records[0].address == em.CPUCS and records[-1].data == b"\x00"
    assert firmware_bytes([(r.address, r.data) for r in records]) == data
