"""drivers.sources: allowed_hosts resolved to addresses (names, v4, v6, v4-mapped, "any"),
clear errors naming the entry, and address comparison independent of the spelling."""

from __future__ import annotations

import ipaddress
import socket

import pytest

from vrfighter.drivers.sources import (AllowedHostsError, SourceFilter, normalize_address,
                                       resolve_allowed_hosts)


def _fake_resolver(table):
    def resolve(name):
        if name not in table:
            raise socket.gaierror(socket.EAI_NONAME, "Name or service not known")
        return table[name]
    return resolve


def test_literals_of_every_family_compare_by_address():
    f = resolve_allowed_hosts(["127.0.0.1", "::1", "::ffff:10.0.0.7", "fe80::1%eth0"])
    assert f.allows("127.0.0.1") and f.allows("::ffff:127.0.0.1")
    assert f.allows("::1") and f.allows("0:0:0:0:0:0:0:1")
    assert f.allows("10.0.0.7") and f.allows("::ffff:10.0.0.7") and f.allows("::FFFF:0a00:0007")
    assert f.allows("fe80::1%eth1") and f.allows("fe80::1")
    assert not f.allows("127.0.0.2") and not f.allows("::2") and not f.allows("not an address")
    assert not f.accepts_any


def test_names_resolve_to_all_their_addresses():
    resolver = _fake_resolver({"dtrack.lab": ["192.168.1.20", "fd00::20"]})
    f = resolve_allowed_hosts(["dtrack.lab"], resolver=resolver)
    assert f.addresses == {ipaddress.ip_address("192.168.1.20"), ipaddress.ip_address("fd00::20")}
    assert f.allows("::ffff:192.168.1.20") and f.allows("fd00::20") and not f.allows("192.168.1.21")


def test_localhost_resolves_with_the_system_resolver():
    f = resolve_allowed_hosts(["localhost"])
    assert f.allows("127.0.0.1") or f.allows("::1")


def test_any_is_explicit_and_empty_is_nobody():
    assert resolve_allowed_hosts(["any"]).accepts_any
    assert resolve_allowed_hosts(["ANY"]).allows("203.0.113.9")
    assert resolve_allowed_hosts(None).accepts_any
    nobody = resolve_allowed_hosts([])
    assert not nobody.accepts_any and not nobody.allows("127.0.0.1")
    assert nobody.describe() == "no host" and resolve_allowed_hosts(None).describe() == "any host"


@pytest.mark.parametrize("entries, index, words", [
    (["127.0.0.1", "no-such-host.invalid"], 1, "'no-such-host.invalid' does not resolve"),
    ([""], 0, "is not a host name or address"),
    ([7], 0, "is not a host name or address"),
])
def test_errors_name_the_entry(entries, index, words):
    resolver = _fake_resolver({})
    with pytest.raises(AllowedHostsError) as info:
        resolve_allowed_hosts(entries, resolver=resolver)
    assert f"allowed_hosts[{index}]" in str(info.value) and words in str(info.value)
    assert isinstance(info.value, ValueError)


def test_normalize_folds_v4_mapped():
    assert normalize_address("::ffff:127.0.0.1") == ipaddress.ip_address("127.0.0.1")
    assert normalize_address("::1") == ipaddress.ip_address("::1")
    with pytest.raises(ValueError):
        normalize_address("localhost")


def test_answers_are_cached_and_bounded():
    f = SourceFilter(frozenset({ipaddress.ip_address("127.0.0.1")}))
    for i in range(5000):
        f.allows(f"10.0.{i // 256}.{i % 256}")
    assert len(f._cache) <= 4096
    assert f.allows("127.0.0.1")
