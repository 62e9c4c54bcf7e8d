"""Which hosts may send tracking data: the rig file's ``allowed_hosts`` resolved to addresses,
and the per-datagram check (pure, no sockets but the resolver it is given).

- :func:`resolve_allowed_hosts` turns entries such as ``"localhost"``, ``"dtrack.lab"``,
  ``"192.168.1.20"``, ``"::1"``, ``"::ffff:127.0.0.1"`` or the explicit ``"any"`` into a
  :class:`SourceFilter` (``"any"`` gives one that accepts everything). A name that does not
  resolve, or an entry that is neither a name nor an address, raises :class:`AllowedHostsError`
  naming the entry, so the rig file can call it when it loads (``rig check`` included).
- :class:`SourceFilter` answers "may this source address send?" comparing addresses, not
  strings: IPv4, IPv6 (scope ids dropped) and IPv4-mapped IPv6 (``::ffff:a.b.c.d`` is
  ``a.b.c.d``) compare equal when they are the same host. Answers are cached per source
  string, so a flood from one stranger costs a dict lookup per datagram.
"""

from __future__ import annotations

import ipaddress
import socket
from typing import Callable, Iterable

ANY = "any"
_MAX_CACHE = 4096


class AllowedHostsError(ValueError):
    """An ``allowed_hosts`` entry that names no address; the message names the entry."""


def normalize_address(text: str) -> ipaddress.IPv4Address | ipaddress.IPv6Address:
    """The address of a literal, IPv4-mapped IPv6 folded to IPv4, a ``%scope`` suffix dropped.
    Raises ValueError for anything that is not an address literal."""
    addr = ipaddress.ip_address(text.split("%", 1)[0])
    if addr.version == 6 and addr.ipv4_mapped is not None:
        return addr.ipv4_mapped
    return addr


def _system_resolver(name: str) -> list[str]:
    infos = socket.getaddrinfo(name, None, proto=socket.IPPROTO_UDP)
    return [info[4][0] for info in infos]


def resolve_allowed_hosts(entries: Iterable[str] | None,
                          resolver: Callable[[str], list[str]] = _system_resolver,
                          ) -> "SourceFilter":
    """A :class:`SourceFilter` for ``allowed_hosts``. ``None`` or an entry ``"any"`` accepts every
    source; an empty list accepts none. Names resolve with ``resolver`` (default: the system's,
    every address of the name, v4 and v6). Raises :class:`AllowedHostsError` naming the entry."""
    if entries is None:
        return SourceFilter(None)
    if isinstance(entries, str):
        entries = [entries]
    addresses = set()
    for i, entry in enumerate(entries):
        if not isinstance(entry, str) or not entry.strip():
            raise AllowedHostsError(f"allowed_hosts[{i}]: {entry!r} is not a host name or address")
        entry = entry.strip()
        if entry.lower() == ANY:
            return SourceFilter(None)
        try:
            addresses.add(normalize_address(entry))
            continue
        except ValueError:
            pass
        try:
            found = resolver(entry)
        except (OSError, UnicodeError) as exc:
            reason = getattr(exc, "strerror", None) or str(exc) or type(exc).__name__
            raise AllowedHostsError(f"allowed_hosts[{i}]: host {entry!r} does not resolve "
                                    f"({reason})") from None
        resolved = set()
        for text in found:
            try:
                resolved.add(normalize_address(text))
            except ValueError:
                continue
        if not resolved:
            raise AllowedHostsError(f"allowed_hosts[{i}]: host {entry!r} resolves to no address")
        addresses |= resolved
    return SourceFilter(frozenset(addresses))


class SourceFilter:
    """``allows(host)`` for the host string of a ``recvfrom`` source. ``addresses`` None means
    any source (see :func:`resolve_allowed_hosts`)."""

    def __init__(self, addresses: frozenset | None):
        self.addresses = addresses
        self._cache: dict[str, bool] = {}

    @property
    def accepts_any(self) -> bool:
        return self.addresses is None

    def allows(self, host: str) -> bool:
        """True when ``host`` (an address string as sockets report it) may send."""
        if self.addresses is None:
            return True
        ok = self._cache.get(host)
        if ok is None:
            try:
                ok = normalize_address(host) in self.addresses
            except ValueError:
                ok = False
            if len(self._cache) >= _MAX_CACHE:
                self._cache.clear()
            self._cache[host] = ok
        return ok

    def describe(self) -> str:
        """For messages: ``any host`` or the sorted addresses."""
        if self.addresses is None:
            return "any host"
        if not self.addresses:
            return "no host"
        return ", ".join(sorted(str(a) for a in self.addresses))
