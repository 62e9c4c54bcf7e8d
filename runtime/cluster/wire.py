"""The bounded msgpack reader every cluster message goes through, and its error (no numpy here:
a node says hello before it imports the renderer)."""

from __future__ import annotations

#: Largest message accepted, bytes (a 100-joint fighter with a long HUD is ~3 kB).
MAX_MESSAGE_BYTES = 64 * 1024
#: Longest text field (names, HUD strings, scene values), characters.
MAX_TEXT = 200


class StateError(ValueError):
    """A message that is not valid; ``field`` names the offending field ("" for the whole)."""

    def __init__(self, field_name: str, reason: str):
        self.field = field_name
        super().__init__(f"{field_name}: {reason}" if field_name else reason)


def unpack_limited(data: bytes):
    """msgpack bytes -> object, refusing oversized input before reading it and bounding every
    container (needs msgpack). Raises :class:`StateError`."""
    import msgpack

    if not isinstance(data, (bytes, bytearray, memoryview)):
        raise StateError("", "expected bytes")
    if len(data) > MAX_MESSAGE_BYTES:
        raise StateError("", f"message of {len(data)} bytes (at most {MAX_MESSAGE_BYTES})")
    try:
        return msgpack.unpackb(bytes(data), raw=False, strict_map_key=True, max_bin_len=MAX_MESSAGE_BYTES,
                               max_str_len=MAX_TEXT * 4, max_array_len=64, max_map_len=64, max_ext_len=0)
    except Exception as err:   # msgpack raises several unrelated types for bad bytes
        raise StateError("", f"not msgpack: {type(err).__name__}: {err}") from None
