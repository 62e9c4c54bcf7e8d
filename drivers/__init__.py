"""Hardware I/O.

Owns the ART DTrack protocol (a pure parser/encoder over bytes) and its thin shells: the UDP
receiver and the TCP command client; the USB shutter-glasses emitter (pyusb), the HID supervisor
keypad (hidapi) and the serial trigger (pyserial). Imports the standard library, numpy and the
device library of each driver.
"""
