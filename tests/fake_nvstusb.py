"""A pyusb backend emulating the NVIDIA 3D Vision emitter (an EZ-USB FX2), for tests.

``usb.core.find(..., backend=FakeBackend(FakeEmitter()))`` gives real :class:`usb.core.Device`
objects whose traffic lands here. The emulated device behaves as the real one does:

- it enumerates with configuration 1 whose interface 0 has **zero endpoints** (no firmware);
- vendor request 0xA0 writes to its RAM; writing 0x00 to CPUCS (0xE600) after code was loaded
  starts the firmware, and the device **re-enumerates**: handles opened before become stale
  (``No such device``), and it comes back at a new address with bulk endpoints 0x01, 0x02, 0x84;
- bulk writes to 0x02 starting ``42 18 03 00`` queue the 7-byte button/wheel status for 0x84.

Every operation is appended to ``FakeEmitter.log`` as a tuple, so tests assert exact bytes.
"""

from __future__ import annotations

import errno
from types import SimpleNamespace

import usb.backend
import usb.core

CPUCS = 0xE600


def _no_device() -> usb.core.USBError:
    return usb.core.USBError("No such device (it may have been disconnected)", -4, errno.ENODEV)


class FakeEmitter:
    """State of one emulated emitter; ``log`` records every operation on it."""

    def __init__(self, firmware_running: bool = False, bus: int = 1, address: int = 5,
                 vendor_id: int = 0x0955, product_id: int = 0x0007, deny_open: bool = False,
                 starts_on_run: bool = True):
        self.firmware_running = firmware_running
        self.bus, self.address = bus, address
        self.vendor_id, self.product_id = vendor_id, product_id
        self.deny_open = deny_open
        self.starts_on_run = starts_on_run  # False: firmware never starts (a wrong file)
        self.present = True
        self.generation = 0
        self.in_reset = False
        self.ram: dict[int, int] = {}
        self.log: list[tuple] = []
        self.configuration = 1
        self.claimed: set[int] = set()
        self.open_handles = 0
        self.wheel = 0
        self.wheel_pressed = 0
        self.button = False
        self._status: bytes | None = None
        self.fail_writes = False

    def unplug(self) -> None:
        """The cable is pulled: the device disappears and every handle becomes stale."""
        self.present = False
        self.generation += 1

    def reenumerate(self) -> None:
        """Drop off the bus and come back at the next address (the FX2's renumeration)."""
        self.generation += 1
        self.address += 1
        self.claimed.clear()
        self.configuration = 1

    def writes(self, endpoint: int) -> list[bytes]:
        """Payloads of the bulk writes to ``endpoint``, in order."""
        return [entry[2] for entry in self.log if entry[0] == "bulk_write" and entry[1] == endpoint]

    def control_transfers(self) -> list[tuple]:
        """``(bmRequestType, bRequest, wValue, wIndex, data)`` of every control transfer."""
        return [entry[1:] for entry in self.log if entry[0] == "ctrl"]


class _Ref:
    """What ``enumerate_devices`` yields: one emitter as seen at one enumeration."""

    def __init__(self, emitter: FakeEmitter):
        self.emitter = emitter
        self.generation = emitter.generation
        self.running = emitter.firmware_running
        self.address = emitter.address


class _Handle:
    def __init__(self, ref: _Ref):
        self.ref = ref

    def check(self) -> FakeEmitter:
        emitter = self.ref.emitter
        if not emitter.present or emitter.generation != self.ref.generation:
            raise _no_device()
        return emitter


class FakeBackend(usb.backend.IBackend):
    """pyusb backend over a few :class:`FakeEmitter` (and nothing else on the bus)."""

    def __init__(self, *emitters: FakeEmitter):
        super().__init__()
        self.emitters = list(emitters)

    # -- descriptors --
    def enumerate_devices(self):
        for emitter in self.emitters:
            if emitter.present:
                yield _Ref(emitter)

    def get_parent(self, dev):
        return None

    def get_device_descriptor(self, dev):
        e = dev.emitter
        return SimpleNamespace(
            bLength=18, bDescriptorType=1, bcdUSB=0x0200, bDeviceClass=0xFF, bDeviceSubClass=0,
            bDeviceProtocol=0, bMaxPacketSize0=64, idVendor=e.vendor_id, idProduct=e.product_id,
            bcdDevice=0x0100, iManufacturer=0, iProduct=0, iSerialNumber=0, bNumConfigurations=1,
            address=dev.address, bus=e.bus, port_number=1, port_numbers=(1,), speed=3)

    def get_configuration_descriptor(self, dev, config):
        if config != 0:
            raise IndexError(config)
        return SimpleNamespace(bLength=9, bDescriptorType=2, wTotalLength=39 if dev.running else 18,
                               bNumInterfaces=1, bConfigurationValue=1, iConfiguration=0,
                               bmAttributes=0x80, bMaxPower=50, extra_descriptors=[])

    def get_interface_descriptor(self, dev, intf, alt, config):
        if (intf, alt, config) != (0, 0, 0):
            raise IndexError((intf, alt, config))
        return SimpleNamespace(bLength=9, bDescriptorType=4, bInterfaceNumber=0,
                               bAlternateSetting=0, bNumEndpoints=3 if dev.running else 0,
                               bInterfaceClass=0xFF, bInterfaceSubClass=0, bInterfaceProtocol=0,
                               iInterface=0, extra_descriptors=[])

    def get_endpoint_descriptor(self, dev, ep, intf, alt, config):
        addresses = (0x01, 0x02, 0x84) if dev.running else ()
        if (intf, alt, config) != (0, 0, 0) or ep >= len(addresses):
            raise IndexError(ep)
        return SimpleNamespace(bLength=7, bDescriptorType=5, bEndpointAddress=addresses[ep],
                               bmAttributes=0x02, wMaxPacketSize=512, bInterval=0, bRefresh=0,
                               bSynchAddress=0, extra_descriptors=[])

    # -- handles --
    def open_device(self, dev):
        emitter = dev.emitter
        if emitter.deny_open:
            raise usb.core.USBError("Access denied (insufficient permissions)", -3, errno.EACCES)
        handle = _Handle(dev)
        handle.check()
        emitter.open_handles += 1
        emitter.log.append(("open", dev.address))
        return handle

    def close_device(self, dev_handle):
        emitter = dev_handle.ref.emitter
        emitter.open_handles -= 1
        emitter.log.append(("close",))

    def get_configuration(self, dev_handle):
        return dev_handle.check().configuration

    def set_configuration(self, dev_handle, config_value):
        emitter = dev_handle.check()
        emitter.configuration = config_value
        emitter.log.append(("set_configuration", config_value))

    def set_interface_altsetting(self, dev_handle, intf, altsetting):
        dev_handle.check().log.append(("set_interface_altsetting", intf, altsetting))

    def claim_interface(self, dev_handle, intf):
        emitter = dev_handle.check()
        emitter.claimed.add(intf)
        emitter.log.append(("claim_interface", intf))

    def release_interface(self, dev_handle, intf):
        emitter = dev_handle.check()
        emitter.claimed.discard(intf)
        emitter.log.append(("release_interface", intf))

    def reset_device(self, dev_handle):
        emitter = dev_handle.check()
        emitter.log.append(("reset",))

    def clear_halt(self, dev_handle, ep):
        dev_handle.check()

    def is_kernel_driver_active(self, dev_handle, intf):
        return False

    # -- transfers --
    def ctrl_transfer(self, dev_handle, bmRequestType, bRequest, wValue, wIndex, data, timeout):
        emitter = dev_handle.check()
        payload = bytes(data)
        emitter.log.append(("ctrl", bmRequestType, bRequest, wValue, wIndex, payload))
        if bmRequestType == 0x40 and bRequest == 0xA0:
            for i, byte in enumerate(payload):
                emitter.ram[wValue + i] = byte
            if wValue == CPUCS and payload[:1] == b"\x01":
                emitter.in_reset = True
            elif wValue == CPUCS and payload[:1] == b"\x00":
                loaded = any(addr < CPUCS for addr in emitter.ram)
                if emitter.in_reset and loaded and emitter.starts_on_run:
                    emitter.firmware_running = True
                    emitter.reenumerate()
                emitter.in_reset = False
        return len(payload)

    def bulk_write(self, dev_handle, ep, intf, data, timeout):
        emitter = dev_handle.check()
        if emitter.fail_writes:
            raise usb.core.USBError("Input/Output Error", -1, errno.EIO)
        payload = bytes(data)
        emitter.log.append(("bulk_write", ep, payload))
        if ep == 0x02 and payload[:4] == bytes([0x42, 0x18, 0x03, 0x00]):
            emitter._status = bytes([0x18, 0x03, 0x00, 0x04, emitter.wheel & 0xFF,
                                     emitter.wheel_pressed & 0xFF, int(emitter.button)])
            emitter.wheel = emitter.wheel_pressed = 0
            emitter.button = False
        return len(payload)

    def bulk_read(self, dev_handle, ep, intf, buff, timeout):
        emitter = dev_handle.check()
        emitter.log.append(("bulk_read", ep, len(buff)))
        if ep != 0x84 or emitter._status is None:
            raise usb.core.USBError("Operation timed out", -7, errno.ETIMEDOUT)
        status, emitter._status = emitter._status, None
        n = min(len(buff), len(status))
        for i in range(n):
            buff[i] = status[i]
        return n
