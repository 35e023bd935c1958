"""LCM's ``udpm`` transport on one plain UDP socket, for an orchestrator that handles every message itself in
one thread (the persistent workers of :mod:`dsmod.loop.workers`).

liblcm (:mod:`dsmod.loop.lcmbus`) receives on a thread of its own and hands each datagram to the caller's
thread through a queue and a notify pipe: two wake-ups per datagram, for every datagram on the group (a
subscriber filters by channel after receiving). In lockstep every tick's messages pass through the
orchestrator one after the other, so those wake-ups are on the loop's critical path. :class:`Udpm` reads the
group's socket in the caller's thread instead: one wake-up per datagram, the same datagrams in the same order
(one socket, the kernel's order), the same dispatch (:meth:`handle_timeout` dispatches at most one message of
a subscribed channel, waiting up to the timeout for one), the same wire format (LCM's short messages:
magic ``LC02``, sequence number, channel, NUL, payload; the loop's messages are all far below the 64 KiB
that would need LCM's fragments). A datagram that is not such a message (another magic, a fragment, no NUL
within it) is counted in :attr:`Udpm.dropped`, never delivered. The interface is that of
:class:`dsmod.loop.lcmbus.LCM` as the loop uses it: ``subscribe`` (exact channel names), ``handle_timeout``,
``publish``, ``close``.
"""

from __future__ import annotations

import math
import os
import select
import socket
import struct
import time
from collections.abc import Callable
from typing import Any
from urllib.parse import parse_qs, urlparse

__all__ = ["DEFAULT_URL", "Udpm", "parse_url"]

DEFAULT_URL = "udpm://239.255.76.67:7667?ttl=0"  # liblcm's default
MAGIC_SHORT = 0x4C433032  # "LC02"
MAX_SHORT = 65499  # the largest short message liblcm sends in one datagram (LCM_SHORT_MESSAGE_MAX_SIZE)
RECV_BUF = 2 * 1024 * 1024

Handler = Callable[[str, bytes], Any]


def parse_url(url: str | None) -> tuple[str, int, int]:
    """(group, port, ttl) of an ``udpm://GROUP:PORT?ttl=N`` URL; None or "" is $LCM_DEFAULT_URL or liblcm's
    default. ValueError for another provider."""
    text = url or os.environ.get("LCM_DEFAULT_URL") or DEFAULT_URL
    u = urlparse(text)
    if u.scheme != "udpm":
        raise ValueError(f"{text}: only the udpm provider is read without liblcm")
    group = u.hostname or "239.255.76.67"
    port = u.port or 7667
    ttl = int(parse_qs(u.query).get("ttl", ["0"])[0])
    return group, port, ttl


class Udpm:
    """One LCM udpm endpoint (see the module docstring)."""

    def __init__(self, url: str | None = None) -> None:
        group, port, ttl = parse_url(url)
        self.url = url or ""
        self.dropped = 0
        self._subs: dict[str, list[Handler]] = {}
        self._seq = 0
        self._dest = (group, port)
        rx = socket.socket(socket.AF_INET, socket.SOCK_DGRAM, socket.IPPROTO_UDP)
        try:
            rx.setsockopt(socket.SOL_SOCKET, socket.SO_REUSEADDR, 1)
            if hasattr(socket, "SO_REUSEPORT"):
                rx.setsockopt(socket.SOL_SOCKET, socket.SO_REUSEPORT, 1)
            rx.setsockopt(socket.SOL_SOCKET, socket.SO_RCVBUF, RECV_BUF)
            rx.bind(("", port))
            mreq = struct.pack("4s4s", socket.inet_aton(group), socket.inet_aton("0.0.0.0"))
            rx.setsockopt(socket.IPPROTO_IP, socket.IP_ADD_MEMBERSHIP, mreq)
            tx = socket.socket(socket.AF_INET, socket.SOCK_DGRAM, socket.IPPROTO_UDP)
            tx.setsockopt(socket.IPPROTO_IP, socket.IP_MULTICAST_TTL, ttl)
            tx.setsockopt(socket.IPPROTO_IP, socket.IP_MULTICAST_LOOP, 1)
        except OSError:
            rx.close()
            raise
        self._rx, self._tx = rx, tx
        self._poll = select.poll()
        self._poll.register(rx.fileno(), select.POLLIN)

    def subscribe(self, channel: str, handler: Handler) -> None:
        """``handler(channel, data)`` for every message on exactly ``channel``."""
        self._subs.setdefault(channel, []).append(handler)

    def _dispatch(self, datagram: bytes) -> bool:
        if len(datagram) < 9 or struct.unpack_from(">I", datagram)[0] != MAGIC_SHORT:
            self.dropped += 1
            return False
        end = datagram.find(b"\0", 8)
        if end < 0:
            self.dropped += 1
            return False
        channel = datagram[8:end].decode("utf-8", "replace")
        handlers = self._subs.get(channel)
        if not handlers:
            return False
        payload = datagram[end + 1:]
        for h in handlers:
            h(channel, payload)
        return True

    def handle_timeout(self, timeout_millis: int) -> int:
        """Dispatch one message of a subscribed channel if one arrives within ``timeout_millis``: 1 if one was
        dispatched, 0 if none came (datagrams of other channels are read and passed over meanwhile)."""
        deadline = time.monotonic() + max(0, int(timeout_millis)) / 1000.0
        wait = max(0, int(timeout_millis))
        while True:
            if not self._poll.poll(wait):
                return 0
            if self._dispatch(self._rx.recv(65536)):
                return 1
            wait = max(0, math.ceil((deadline - time.monotonic()) * 1000.0))

    def publish(self, channel: str, data: bytes) -> None:
        name = channel.encode()
        if len(name) + 1 + len(data) + 8 > MAX_SHORT:
            raise ValueError(f"{channel}: {len(data)} bytes: more than one short LCM message")
        self._seq = (self._seq + 1) & 0xFFFFFFFF
        self._tx.sendto(struct.pack(">II", MAGIC_SHORT, self._seq) + name + b"\0" + bytes(data), self._dest)

    def close(self) -> None:
        for s in (self._rx, self._tx):
            s.close()

    def __enter__(self) -> Udpm:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()
