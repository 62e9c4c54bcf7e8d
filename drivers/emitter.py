"""NVIDIA 3D Vision USB IR emitter (USB 0955:0007) for frame-sequential stereo, over pyusb.

The protocol is the one published by the open-source libnvstusb work (Bjoern Paetzel, 2010), see
``docs/rendering.md`` section 4. The emitter is a Cypress EZ-USB FX2 that boots without firmware
(its active configuration has no endpoints); the firmware is proprietary, extracted by the user
from NVIDIA's Windows driver with libnvstusb's ``extractfw``, and never shipped or downloaded here.

Two layers, as elsewhere in ``drivers/``:

- pure functions over bytes: :func:`parse_firmware`, :func:`refresh_rate_packets`,
  :func:`eye_packet`, :func:`parse_buttons` and the timer arithmetic :func:`t0_count` /
  :func:`t2_count`; they know nothing of USB and are tested with bytes;
- a thin shell: :func:`open_emitter` (find, upload firmware, wait for re-enumeration, configure,
  set the refresh rate) returning an :class:`Emitter`, whose :meth:`Emitter.set_eye` the
  frame-sequential presenter calls just after each vsync.

Rig-file fields this module expects (table ``[devices.emitter]``; the rig loader maps them onto
:func:`open_emitter`'s keyword arguments): ``kind = "nvstusb"``, ``firmware`` (path, required),
``refresh_hz`` (default 120), ``vendor_id`` / ``product_id`` (default 0x0955 / 0x0007),
``swap_eyes`` (default false).
"""

from __future__ import annotations

import enum
import errno
import logging
import struct
import time
from dataclasses import dataclass
from pathlib import Path
from typing import Callable

import usb.backend.libusb1
import usb.core
import usb.util

VENDOR_ID = 0x0955
PRODUCT_ID = 0x0007

#: Vendor control OUT request of the FX2 boot loader that writes ``data`` to RAM at ``wValue``.
FIRMWARE_REQUEST_TYPE = 0x40
FIRMWARE_REQUEST = 0xA0
#: The FX2's CPU control/status register: 0x01 holds the 8051 in reset, 0x00 lets it run.
CPUCS = 0xE600

EP_EYE = 0x01      # bulk OUT: eye toggles
EP_CONFIG = 0x02   # bulk OUT: writes to / reads from the firmware's variables at 0x2007 + offset
EP_STATUS = 0x84   # bulk IN: answers to read commands

CMD_WRITE = 0x01
CMD_READ = 0x02
CMD_CLEAR = 0x40
CMD_SET_EYE = 0xAA

#: Read-and-clear the 3 status bytes at 0x201F (wheel, wheel with button pressed, buttons).
BUTTONS_REQUEST = bytes([CMD_READ | CMD_CLEAR, 0x18, 0x03, 0x00])
BUTTONS_REPLY_LENGTH = 7

#: Refresh rates the firmware accepts (libnvstusb asserts > 60 Hz; the glasses are made for 100-120).
MIN_REFRESH_HZ = 60.0
MAX_REFRESH_HZ = 240.0

#: The first record of every nvstusb.fw: 1 byte, to CPUCS, value 0x01 (hold the 8051 in reset).
HALT_RECORD = bytes([0x00, 0x01, 0xE6, 0x00, 0x01])

#: Largest firmware file we read (the FX2's whole address space plus record headers is far less).
MAX_FIRMWARE_BYTES = 1 << 20

LIBUSB_ERROR_ACCESS = -3
LIBUSB_ERROR_NO_DEVICE = -4

DEBIAN_PACKAGE = "libusb-1.0-0"

log = logging.getLogger("vrfighter.emitter")


class EmitterError(Exception):
    """Any failure of the emitter; the message says what to do about it."""


class EmitterBackendMissing(EmitterError):
    """pyusb found no libusb backend."""


class EmitterAbsent(EmitterError):
    """No emitter with the requested vendor/product id is plugged in (or it went away)."""


class EmitterPermissionDenied(EmitterError):
    """The device exists but this user may not open it; the message holds the udev rule."""


class FirmwareError(EmitterError):
    """The firmware file is missing, unreadable or not in the ``nvstusb.fw`` format."""


class Eye(enum.Enum):
    """Which shutter is open for the frame about to be shown."""

    LEFT = "left"
    RIGHT = "right"


@dataclass(frozen=True)
class FirmwareRecord:
    """One record of an ``nvstusb.fw`` file: ``data`` to write to FX2 RAM at ``address``."""

    address: int
    data: bytes


@dataclass(frozen=True)
class EmitterButtons:
    """What changed on the emitter since the last read.

    ``wheel``: signed wheel steps turned without the front button held; ``wheel_pressed``: signed
    steps turned with it held; ``button``: the front button was pressed at least once.
    """

    wheel: int
    wheel_pressed: int
    button: bool


# ---- pure protocol ----------------------------------------------------------------------------

def t0_count(us: float) -> int:
    """Timer-0 count (4 MHz, counting up to overflow) for ``us`` microseconds, as a signed int.

    Truncates toward zero, as the C original's float-to-integer conversion does.
    """
    return int(-us * 4 + 1)


def t2_count(us: float) -> int:
    """Timer-2 count (12 MHz, counting up to overflow) for ``us`` microseconds, as a signed int."""
    return int(-us * 12 + 1)


def _i32(value: int) -> bytes:
    """``value`` as 4 bytes, little-endian two's complement (the firmware's 32-bit counters)."""
    return struct.pack("<I", value & 0xFFFFFFFF)


def udev_rule(vendor_id: int = VENDOR_ID, product_id: int = PRODUCT_ID) -> str:
    """The udev rule line that lets every user open the USB device ``vendor_id:product_id``."""
    return (f'SUBSYSTEM=="usb", ATTR{{idVendor}}=="{vendor_id:04x}", '
            f'ATTR{{idProduct}}=="{product_id:04x}", MODE="0666"')


def permission_help(vendor_id: int = VENDOR_ID, product_id: int = PRODUCT_ID) -> str:
    """Multi-line instructions for installing :func:`udev_rule` (file, reload, replug)."""
    return ("add this udev rule to /etc/udev/rules.d/70-vrfighter-emitter.rules:\n"
            f"  {udev_rule(vendor_id, product_id)}\n"
            "then run: sudo udevadm control --reload-rules && sudo udevadm trigger, "
            "and replug the emitter")


def parse_firmware(data: bytes, source: str = "<firmware>") -> list[FirmwareRecord]:
    """Split an ``nvstusb.fw`` file (bytes) into its records.

    Format (libnvstusb's ``extractfw``): records of ``length (u16 BE), address (u16 BE),
    data[length]``, the first writing 0x01 to CPUCS (0xE600, 8051 held in reset) and the last
    writing 0x00 there (run). Raises :class:`FirmwareError` naming ``source``, the byte offset
    and the record number when the file is truncated or is not such a file.
    """
    hint = ("not an nvstusb.fw file (extract it from NVIDIA's nvstusb.sys with libnvstusb's "
            "extractfw; the .sys file itself is not accepted)")
    if not data:
        raise FirmwareError(f"{source}: empty firmware file")
    if bytes(data[:5]) != HALT_RECORD:
        raise FirmwareError(f"{source}: {hint}: it must start with the record writing 0x01 to "
                            f"0xE600 (CPU reset), bytes {HALT_RECORD.hex(' ')}; "
                            f"it starts {bytes(data[:5]).hex(' ')}")
    records: list[FirmwareRecord] = []
    offset = 0
    while offset < len(data):
        if len(data) - offset < 4:
            raise FirmwareError(f"{source}: truncated record header at byte {offset} "
                                f"(record {len(records) + 1}): {len(data) - offset} of 4 bytes")
        length, address = struct.unpack_from(">HH", data, offset)
        start = offset + 4
        if length == 0:
            raise FirmwareError(f"{source}: record {len(records) + 1} at byte {offset} is empty")
        if start + length > len(data):
            raise FirmwareError(f"{source}: record {len(records) + 1} at byte {offset} declares "
                                f"{length} bytes for address 0x{address:04X} but only "
                                f"{len(data) - start} remain (truncated file?)")
        if address + length > 0x10000:
            raise FirmwareError(f"{source}: record {len(records) + 1} at byte {offset} runs past "
                                f"the 64 KiB address space (0x{address:04X} + {length})")
        records.append(FirmwareRecord(address, bytes(data[start:start + length])))
        offset = start + length
    if len(records) < 3 or records[-1] != FirmwareRecord(CPUCS, b"\x00"):
        raise FirmwareError(f"{source}: {hint}: it must end with a record writing 0x00 to 0xE600 "
                            f"(CPU run) after at least one code record")
    return records


def load_firmware(path: str | Path) -> list[FirmwareRecord]:
    """Read and check the user-supplied firmware file at ``path``; returns its records.

    Raises :class:`FirmwareError` when the file is missing, unreadable, too large or malformed.
    """
    path = Path(path).expanduser()
    try:
        size = path.stat().st_size
        if size > MAX_FIRMWARE_BYTES:
            raise FirmwareError(f"{path}: {size} bytes is far too large for emitter firmware")
        data = path.read_bytes()
    except FileNotFoundError:
        raise FirmwareError(f"{path}: firmware file not found. The 3D Vision firmware is not "
                            "shipped; extract nvstusb.fw from NVIDIA's Windows driver (nvstusb.sys) "
                            "with libnvstusb's extractfw and give its path as [devices.emitter] firmware "
                            "in the rig file") from None
    except IsADirectoryError:
        raise FirmwareError(f"{path}: is a directory, not a firmware file") from None
    except OSError as err:
        raise FirmwareError(f"{path}: cannot read the firmware file: {err.strerror or err}") from None
    return parse_firmware(data, str(path))


def check_refresh_hz(refresh_hz: float) -> float:
    """``refresh_hz`` as a float if the emitter can run at it, else :class:`ValueError`."""
    hz = float(refresh_hz)
    if not MIN_REFRESH_HZ < hz <= MAX_REFRESH_HZ:
        raise ValueError(f"emitter refresh rate {refresh_hz!r} Hz is outside "
                         f"({MIN_REFRESH_HZ:g}, {MAX_REFRESH_HZ:g}] Hz (use the display's rate, 100-120 Hz)")
    return hz


def refresh_rate_packets(refresh_hz: float) -> list[bytes]:
    """The four bulk writes to :data:`EP_CONFIG` that set the emitter to ``refresh_hz`` (Hz).

    As libnvstusb's ``nvstusb_set_rate``: the frame period is first truncated to whole
    microseconds (``int32_t frameTime``), the idle timeout of 2 s to whole frames (``uint16_t``).
    """
    hz = check_refresh_hz(refresh_hz)
    frame_us = int(1e6 / hz)
    timings = (bytes([CMD_WRITE, 0x00, 0x18, 0x00])
               + _i32(t2_count(4568.50))            # timer-2 count loaded by the firmware
               + _i32(t0_count(4774.25))            # timer-0 start value
               + _i32(t0_count(2080))               # 2.08 ms each eye is open
               + bytes([0x30, 0x28, 0x24, 0x22])    # IR waveforms: L off, L on, R off, R on
               + bytes([0x0A, 0x08, 0x05, 0x04])    # port-B pattern (no visible effect)
               + _i32(t2_count(frame_us)))          # timer-2 reload: one frame
    idle_frames = int(hz * 2) & 0xFFFF
    return [
        timings,
        bytes([CMD_WRITE, 0x1C, 0x02, 0x00, 0x02, 0x00]),
        bytes([CMD_WRITE, 0x1E, 0x02, 0x00]) + struct.pack("<H", idle_frames),
        bytes([CMD_WRITE, 0x1B, 0x01, 0x00, 0x07]),
    ]


def eye_packet(eye: Eye, refresh_hz: float) -> bytes:
    """The 8-byte bulk write to :data:`EP_EYE` opening ``eye`` at ``refresh_hz`` (Hz).

    ``AA, FF (left) / FE (right), 00, 00, r`` with ``r = T2_COUNT((1e6/rate)/1.8)`` as a 32-bit
    little-endian value; at 120 Hz, left: ``aa ff 00 00 fe 26 ff ff``.
    """
    hz = check_refresh_hz(refresh_hz)
    selector = 0xFF if eye is Eye.LEFT else 0xFE
    return bytes([CMD_SET_EYE, selector, 0x00, 0x00]) + _i32(t2_count((1e6 / hz) / 1.8))


def parse_buttons(reply: bytes) -> EmitterButtons:
    """Decode the 7-byte answer to :data:`BUTTONS_REQUEST`.

    Bytes 0-3 echo the offset, count and request size; 4 and 5 are signed wheel deltas; bit 0
    of byte 6 is the front button. Raises :class:`EmitterError` on a short reply.
    """
    if len(reply) < BUTTONS_REPLY_LENGTH:
        raise EmitterError(f"emitter status reply has {len(reply)} bytes, expected {BUTTONS_REPLY_LENGTH}")
    wheel, wheel_pressed = struct.unpack_from("<bb", bytes(reply), 4)
    return EmitterButtons(wheel, wheel_pressed, bool(reply[6] & 0x01))


# ---- the USB shell ----------------------------------------------------------------------------

def default_backend():
    """pyusb's libusb-1.0 backend; raises :class:`EmitterBackendMissing` naming the package."""
    backend = usb.backend.libusb1.get_backend()
    if backend is None:
        raise EmitterBackendMissing(
            "no libusb backend for pyusb: install the Debian package "
            f"{DEBIAN_PACKAGE} (sudo apt-get install {DEBIAN_PACKAGE})")
    return backend


def _translate(err: Exception, step: str, vendor_id: int, product_id: int) -> EmitterError:
    """A :class:`usb.core.USBError` during ``step`` as the matching :class:`EmitterError`."""
    ident = f"{vendor_id:04x}:{product_id:04x}"
    code = getattr(err, "backend_error_code", None)
    if getattr(err, "errno", None) == errno.EACCES or code == LIBUSB_ERROR_ACCESS:
        return EmitterPermissionDenied(
            f"permission denied opening the emitter (USB {ident}) while {step}; "
            + permission_help(vendor_id, product_id))
    if getattr(err, "errno", None) == errno.ENODEV or code == LIBUSB_ERROR_NO_DEVICE:
        return EmitterAbsent(f"the emitter (USB {ident}) went away while {step}: {err}")
    return EmitterError(f"USB error on the emitter ({ident}) while {step}: {err}")


def _endpoint_count(device) -> int:
    """Endpoints of interface 0 in the device's active configuration (0 = no firmware yet)."""
    return int(device.get_active_configuration()[(0, 0)].bNumEndpoints)


def open_emitter(firmware: str | Path, *, refresh_hz: float = 120.0,
                 vendor_id: int = VENDOR_ID, product_id: int = PRODUCT_ID,
                 swap_eyes: bool = False, backend=None, settle_s: float = 0.25,
                 reenumerate_timeout_s: float = 5.0, poll_s: float = 0.05,
                 transfer_timeout_ms: int = 1000,
                 sleep: Callable[[float], None] = time.sleep,
                 clock: Callable[[], float] = time.monotonic) -> "Emitter":
    """Find the emitter, upload ``firmware`` if it has none, configure it and set ``refresh_hz``.

    ``firmware``: path of the user-supplied ``nvstusb.fw`` (checked first, even when the device
    still runs firmware from an earlier upload). ``backend``: a pyusb backend (default: libusb-1.0).
    After the upload the FX2 re-enumerates: the device is reset, then looked up again every
    ``poll_s`` seconds after ``settle_s`` seconds until it shows endpoints or
    ``reenumerate_timeout_s`` seconds pass. ``sleep``/``clock`` (seconds) are injectable for tests.
    Returns an open :class:`Emitter`; raises :class:`FirmwareError`, :class:`EmitterBackendMissing`,
    :class:`EmitterAbsent`, :class:`EmitterPermissionDenied` or :class:`EmitterError`.
    """
    hz = check_refresh_hz(refresh_hz)
    records = load_firmware(firmware)
    backend = backend if backend is not None else default_backend()
    ident = f"{vendor_id:04x}:{product_id:04x}"

    def find():
        return usb.core.find(idVendor=vendor_id, idProduct=product_id, backend=backend)

    device = find()
    if device is None:
        raise EmitterAbsent(f"no NVIDIA 3D Vision emitter (USB {ident}) is plugged in")
    step = "reading its configuration"
    try:
        needs_firmware = _endpoint_count(device) == 0
        if needs_firmware:
            log.info("emitter %s has no firmware: uploading %d records from %s",
                     ident, len(records), firmware)
            for number, record in enumerate(records, 1):
                step = f"uploading firmware record {number} (address 0x{record.address:04X})"
                device.ctrl_transfer(FIRMWARE_REQUEST_TYPE, FIRMWARE_REQUEST, record.address, 0,
                                     record.data, transfer_timeout_ms)
            step = "resetting after the firmware upload"
            try:
                device.reset()
            except usb.core.USBError:
                pass  # the FX2 may already have dropped off the bus to re-enumerate
            usb.util.dispose_resources(device)
            device = _wait_for_firmware(find, ident, settle_s, reenumerate_timeout_s, poll_s,
                                        sleep, clock)
            step = "resetting the re-enumerated emitter"
            device.reset()
            sleep(settle_s)
        step = "setting configuration 1"
        device.set_configuration(1)
        step = "claiming interface 0"
        usb.util.claim_interface(device, 0)
        step = "checking its endpoints"
        interface = device.get_active_configuration()[(0, 0)]
        addresses = {ep.bEndpointAddress for ep in interface}
    except usb.core.USBError as err:
        usb.util.dispose_resources(device)
        raise _translate(err, step, vendor_id, product_id) from None
    missing = {EP_EYE, EP_CONFIG, EP_STATUS} - addresses
    if missing:
        usb.util.dispose_resources(device)
        raise EmitterError(f"emitter {ident} lacks endpoints "
                           f"{', '.join(f'0x{a:02X}' for a in sorted(missing))}: "
                           "the firmware file does not look like the 3D Vision firmware")
    emitter = Emitter(device, hz, swap_eyes=swap_eyes, vendor_id=vendor_id, product_id=product_id)
    emitter.set_refresh_rate(hz)
    return emitter


def _wait_for_firmware(find, ident: str, settle_s: float, timeout_s: float, poll_s: float,
                       sleep, clock):
    """The re-enumerated device once it shows endpoints; :class:`EmitterError` after ``timeout_s``."""
    sleep(settle_s)
    deadline = clock() + timeout_s
    last_error = None
    while True:
        device = find()
        if device is not None:
            try:
                if _endpoint_count(device) > 0:
                    return device
            except usb.core.USBError as err:
                last_error = err  # EACCES too: udev may not have applied its rule to the new node yet
            usb.util.dispose_resources(device)
        if clock() >= deadline:
            if last_error is not None and getattr(last_error, "errno", None) == errno.EACCES:
                raise last_error
            detail = f" (last error: {last_error})" if last_error else ""
            raise EmitterError(f"the emitter {ident} did not come back with firmware running "
                               f"within {timeout_s:g} s after the upload{detail}: check that the "
                               "firmware file is the 3D Vision nvstusb.fw, then replug the emitter")
        sleep(poll_s)


class Emitter:
    """An open, configured emitter. Not thread-safe: call it from the presenter's thread.

    Per frame the presenter calls :meth:`set_eye` just after vsync (or :meth:`flip` to alternate).
    A USB failure during a session is logged once and turns the emitter off (``lost`` is set,
    calls return ``False``/``None``), never raises into the frame loop.
    """

    def __init__(self, device, refresh_hz: float = 120.0, *, swap_eyes: bool = False,
                 vendor_id: int = VENDOR_ID, product_id: int = PRODUCT_ID,
                 frame_timeout_ms: int = 100):
        """Wrap a configured pyusb ``device``; ``frame_timeout_ms`` bounds each per-frame write."""
        self.device = device
        self.swap_eyes = swap_eyes
        self.vendor_id = vendor_id
        self.product_id = product_id
        self.frame_timeout_ms = frame_timeout_ms
        self.refresh_hz = check_refresh_hz(refresh_hz)
        self.lost: str | None = None
        self._next = Eye.LEFT
        self._packets = self._eye_packets(self.refresh_hz)

    def _eye_packets(self, hz: float) -> dict[Eye, bytes]:
        left, right = eye_packet(Eye.LEFT, hz), eye_packet(Eye.RIGHT, hz)
        if self.swap_eyes:
            left, right = right, left
        return {Eye.LEFT: left, Eye.RIGHT: right}

    def _lose(self, err: Exception, step: str) -> None:
        if self.lost is None:
            self.lost = str(_translate(err, step, self.vendor_id, self.product_id))
            log.warning("emitter: %s; stereo glasses stop switching", self.lost)

    def set_refresh_rate(self, refresh_hz: float) -> None:
        """Program the emitter for ``refresh_hz`` (Hz, the display's rate). Raises on USB errors."""
        hz = check_refresh_hz(refresh_hz)
        try:
            for packet in refresh_rate_packets(hz):
                self.device.write(EP_CONFIG, packet, 1000)
        except usb.core.USBError as err:
            raise _translate(err, "setting the refresh rate", self.vendor_id, self.product_id) from None
        self.refresh_hz = hz
        self._packets = self._eye_packets(hz)

    def set_eye(self, eye: Eye | str) -> bool:
        """Open ``eye``'s shutter (:class:`Eye`, or ``"left"``/``"right"`` as the frame-sequential
        presenter's hook passes it) for the frame now starting; ``True`` if the emitter took it."""
        eye = Eye(eye)
        if self.lost is not None:
            return False
        try:
            self.device.write(EP_EYE, self._packets[eye], self.frame_timeout_ms)
        except usb.core.USBError as err:
            self._lose(err, "switching eyes")
            return False
        self._next = Eye.RIGHT if eye is Eye.LEFT else Eye.LEFT
        return True

    def flip(self) -> Eye:
        """Show the eye after the last one shown (left first); returns the eye sent."""
        eye = self._next
        self.set_eye(eye)
        self._next = Eye.RIGHT if eye is Eye.LEFT else Eye.LEFT
        return eye

    def read_buttons(self, timeout_ms: int = 50) -> EmitterButtons | None:
        """Read and clear the wheel and front-button state; ``None`` if the emitter is lost."""
        if self.lost is not None:
            return None
        try:
            self.device.write(EP_CONFIG, BUTTONS_REQUEST, timeout_ms)
            reply = bytes(self.device.read(EP_STATUS, BUTTONS_REPLY_LENGTH, timeout_ms))
        except usb.core.USBError as err:
            self._lose(err, "reading the buttons")
            return None
        return parse_buttons(reply)

    def close(self) -> None:
        """Release the interface and the device handle; safe to call twice or after a loss."""
        device, self.device = self.device, None
        if device is None:
            return
        try:
            usb.util.release_interface(device, 0)
        except (usb.core.USBError, ValueError):
            pass
        usb.util.dispose_resources(device)
        if self.lost is None:
            self.lost = "closed"

    def __enter__(self) -> "Emitter":
        return self

    def __exit__(self, *exc) -> None:
        self.close()


# ---- discovery --------------------------------------------------------------------------------

def list_emitters(backend=None, vendor_id: int = VENDOR_ID, product_id: int = PRODUCT_ID) -> list[dict]:
    """Every plugged-in emitter as ``{"bus", "address", "vendor_id", "product_id", "has_firmware"}``.

    ``has_firmware`` is ``True``/``False`` (endpoints present or not, read from the cached
    descriptors without opening the device) or ``None`` if unknown. Raises
    :class:`EmitterBackendMissing` without libusb.
    """
    backend = backend if backend is not None else default_backend()
    found = []
    for device in usb.core.find(find_all=True, idVendor=vendor_id, idProduct=product_id,
                                backend=backend):
        try:
            has_firmware = int(device[0][(0, 0)].bNumEndpoints) > 0
        except (usb.core.USBError, IndexError, NotImplementedError):
            has_firmware = None
        found.append({"bus": device.bus, "address": device.address,
                      "vendor_id": device.idVendor, "product_id": device.idProduct,
                      "has_firmware": has_firmware})
        usb.util.dispose_resources(device)
    return found


def probe(config: dict | None, backend=None) -> tuple[bool, str]:
    """Is the emitter that the rig file's ``[devices.emitter]`` table (``config``) describes usable?

    Checks, without opening or changing anything: the table, the firmware file, the libusb
    backend and the device's presence. Returns ``(found, one-line reason)``.
    """
    if not config:
        return False, "not in use (no enabled [devices.emitter] in the rig file)"
    vendor_id = int(config.get("vendor_id", VENDOR_ID))
    product_id = int(config.get("product_id", PRODUCT_ID))
    if "firmware" not in config:
        return False, "[devices.emitter] firmware is not set (path of the user-supplied nvstusb.fw)"
    try:
        load_firmware(config["firmware"])
        emitters = list_emitters(backend, vendor_id, product_id)
    except EmitterError as err:
        return False, str(err)
    if not emitters:
        return False, f"no USB device {vendor_id:04x}:{product_id:04x} plugged in"
    first = emitters[0]
    state = {True: "firmware running", False: "needs firmware", None: "firmware state unknown"}
    return True, (f"USB {vendor_id:04x}:{product_id:04x} on bus {first['bus']} address "
                  f"{first['address']} ({state[first['has_firmware']]})")
