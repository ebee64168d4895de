"""Which URLs a webhook may have and which addresses a delivery may connect to: the SSRF checks.

A URL is accepted only if it is http(s) and its host is one of ``DSE_WEBHOOK_ALLOWED_HOSTS``. A listed
literal address is reached as it is: the operator named it. A listed name must resolve to global
addresses only; one that resolves to a loopback, private, link-local or other non-global address is
refused unless that address lies in one of ``DSE_WEBHOOK_ALLOWED_NETWORKS``. The check runs when an
endpoint is registered and again before every attempt, on the addresses the delivery then connects
to (:func:`AddressPolicy.resolve`), so a name that later resolves elsewhere (DNS rebinding) is refused.
"""

from __future__ import annotations

import asyncio
import socket
from dataclasses import dataclass
from ipaddress import IPv4Address, IPv4Network, IPv6Address, IPv6Network, ip_address
from urllib.parse import urlsplit

from service.config import Settings

IPAddress = IPv4Address | IPv6Address
ENABLE = "set DSE_WEBHOOK_ALLOWED_HOSTS to the comma-separated hosts that webhook URLs may name"


class Refused(ValueError):
    """A URL or an address that webhooks may not reach; the message says why."""


@dataclass(frozen=True)
class Target:
    scheme: str
    host: str  # lower case, without brackets
    port: int


def _literal(host: str) -> IPAddress | None:
    try:
        address = ip_address(host)
    except ValueError:
        return None
    if isinstance(address, IPv6Address) and address.ipv4_mapped is not None:
        return address.ipv4_mapped
    return address


def _kind(address: IPAddress) -> str:
    """What a non-global address is, for the refusal."""
    for kind in ("loopback", "link_local", "private", "multicast", "unspecified", "reserved"):
        if getattr(address, f"is_{kind}"):
            return kind.replace("_", "-")
    return "non-global"


@dataclass(frozen=True)
class AddressPolicy:
    hosts: frozenset[str]
    networks: tuple[IPv4Network | IPv6Network, ...]

    @classmethod
    def of(cls, settings: Settings) -> AddressPolicy:
        return cls(frozenset(settings.webhook_allowed_host_list), settings.webhook_allowed_network_list)

    @property
    def enabled(self) -> bool:
        return bool(self.hosts)

    def target(self, url: str) -> Target:
        """The URL's scheme, host and port, if webhooks may name it; :class:`Refused` otherwise."""
        if not self.enabled:
            raise Refused(f"webhooks are off on this service; to enable them, {ENABLE}")
        parts = urlsplit(url)
        if parts.scheme not in ("http", "https"):
            raise Refused(f"the URL must be http:// or https://, not {parts.scheme or 'without a scheme'}")
        if parts.username is not None or parts.password is not None:
            raise Refused("the URL must not carry credentials (user:password@)")
        try:
            port = parts.port or (443 if parts.scheme == "https" else 80)
        except ValueError as error:
            raise Refused(f"the URL's port is invalid: {error}") from None
        host = (parts.hostname or "").lower()
        if not host:
            raise Refused("the URL has no host")
        if host not in self.hosts:
            allowed = ", ".join(sorted(self.hosts))
            raise Refused(f"host {host} is not one of DSE_WEBHOOK_ALLOWED_HOSTS ({allowed})")
        return Target(parts.scheme, host, port)

    def check(self, host: str, addresses: list[IPAddress]) -> None:
        """Refuse unless every address the host resolved to may be reached."""
        if not addresses:
            raise Refused(f"host {host} resolves to no address")
        literal = _literal(host)
        for address in addresses:
            if address == literal or address.is_global or any(address in net for net in self.networks):
                continue
            raise Refused(
                f"host {host} resolves to {address}, a {_kind(address)} address; list that address itself in"
                " DSE_WEBHOOK_ALLOWED_HOSTS, or its network in DSE_WEBHOOK_ALLOWED_NETWORKS, to allow it"
            )

    def resolve_now(self, target: Target) -> list[IPAddress]:
        """Resolve (blocking) and check: for the registration of an endpoint."""
        try:
            infos = socket.getaddrinfo(target.host, target.port, type=socket.SOCK_STREAM)
        except OSError as error:
            raise Refused(f"host {target.host} does not resolve: {error}") from None
        return self._checked(target, [str(info[4][0]) for info in infos])

    async def resolve(self, target: Target) -> list[IPAddress]:
        """Resolve and check, before an attempt: the delivery connects to these addresses only."""
        loop = asyncio.get_running_loop()
        try:
            infos = await loop.getaddrinfo(target.host, target.port, type=socket.SOCK_STREAM)
        except OSError as error:
            raise Refused(f"host {target.host} does not resolve: {error}") from None
        return self._checked(target, [str(info[4][0]) for info in infos])

    def _checked(self, target: Target, found: list[str]) -> list[IPAddress]:
        # An IPv6 address may carry a zone ("fe80::1%eth0"); the address without it is what is checked.
        addresses = list(dict.fromkeys(a for a in (_literal(entry.split("%", 1)[0]) for entry in found) if a))
        self.check(target.host, addresses)
        return addresses
