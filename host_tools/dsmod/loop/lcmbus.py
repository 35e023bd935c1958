"""LCM for dsmod's Python tools: the ``lcm`` wheel's ``liblcm`` driven through cffi, with a receive handler
that drops what the library hands over with an impossible size.

Why not ``lcm.LCM``. ``liblcm`` (1.5.3, the current wheel) parses a short datagram (magic ``LC02``) without
checking that the channel name ends inside it: an 8-byte datagram (magic + sequence number, no channel)
makes it read the channel name from stale bytes of its receive ring buffer and compute the payload length
``datagram size - (8 + channel length + 1)`` in unsigned 32-bit arithmetic, i.e. about 4 GiB. The wheel's
Python binding copies that many bytes into a ``bytes`` object before any Python code runs: SIGSEGV, in every
Python subscriber on the bus (see docs/lcm-python-segfault.md). This module calls the same library (the
shared ``liblcm.so.1`` of the wheel, the one ``dsm_node`` links) from a handler that looks at the size first:
a payload longer than ``LCM_MAX_MESSAGE_SIZE`` (the library's own bound on fragmented messages; a short
message holds less than 64 KiB) is not a message, and is counted in :attr:`LCM.dropped` instead of delivered.
Nothing else changes: URLs, subscriptions (channel regexes), publishing and the dispatch order are liblcm's.

The interface is that of ``lcm.LCM`` (``subscribe``, ``unsubscribe``, ``publish``, ``handle``,
``handle_timeout``, ``fileno``), so code written for it runs unchanged. An exception raised by a handler
(or by a signal handler while a handler runs, e.g. KeyboardInterrupt) propagates out of ``handle`` /
``handle_timeout``, as with ``lcm.LCM``.
"""

from __future__ import annotations

import importlib.util
from collections.abc import Callable
from pathlib import Path
from typing import Any

__all__ = ["LCM", "Subscription", "LcmError", "MAX_MESSAGE_SIZE", "library_path"]

MAX_MESSAGE_SIZE = 1 << 28  # LCM_MAX_MESSAGE_SIZE of lcm/lcm.h: liblcm drops larger fragmented messages

_CDEF = """
typedef struct _lcm_t lcm_t;
typedef struct _lcm_subscription_t lcm_subscription_t;
typedef struct _lcm_recv_buf_t {
    void *data;
    uint32_t data_size;
    int64_t recv_utime;
    lcm_t *lcm;
} lcm_recv_buf_t;
typedef void (*lcm_msg_handler_t)(const lcm_recv_buf_t *rbuf, const char *channel, void *user_data);
lcm_t *lcm_create(const char *provider);
void lcm_destroy(lcm_t *lcm);
int lcm_get_fileno(lcm_t *lcm);
lcm_subscription_t *lcm_subscribe(lcm_t *lcm, const char *channel, lcm_msg_handler_t handler, void *userdata);
int lcm_unsubscribe(lcm_t *lcm, lcm_subscription_t *handler);
int lcm_publish(lcm_t *lcm, const char *channel, const void *data, unsigned int datalen);
int lcm_handle(lcm_t *lcm);
int lcm_handle_timeout(lcm_t *lcm, int timeout_millis);
int lcm_subscription_set_queue_capacity(lcm_subscription_t *handler, int num_messages);
"""

Handler = Callable[[str, bytes], Any]


class LcmError(OSError):
    """liblcm cannot be found or loaded, or a call into it failed."""


def library_path() -> Path:
    """The shared liblcm of the installed ``lcm`` wheel (``site-packages/lib/liblcm.so.1``)."""
    spec = importlib.util.find_spec("lcm")
    if spec is None or spec.origin is None:
        raise LcmError("the 'lcm' package is not installed (pip install lcm)")
    lib_dir = Path(spec.origin).resolve().parent.parent / "lib"
    for name in ("liblcm.so.1", "liblcm.so", "liblcm.dylib"):
        if (lib_dir / name).is_file():
            return lib_dir / name
    raise LcmError(f"liblcm not found in {lib_dir} (the 'lcm' wheel ships it there)")


_FFI: Any = None
_LIB: Any = None


def _lib() -> tuple[Any, Any]:
    global _FFI, _LIB
    if _LIB is None:
        from cffi import FFI

        ffi = FFI()
        ffi.cdef(_CDEF)
        path = library_path()
        try:
            lib = ffi.dlopen(str(path))
        except OSError as exc:
            raise LcmError(f"cannot load {path}: {exc}") from None
        _FFI, _LIB = ffi, lib
    return _FFI, _LIB


class Subscription:
    """One subscription (returned by :meth:`LCM.subscribe`, passed to :meth:`LCM.unsubscribe`)."""

    def __init__(self, owner: LCM, channel: str, handler: Handler) -> None:
        self.channel = channel
        self.handler = handler
        self._owner = owner
        self._callback: Any = None  # the cffi callback: must live as long as the C subscription
        self._c: Any = None

    def set_queue_capacity(self, num_messages: int) -> None:
        if self._c is None:
            raise ValueError("subscription was removed")
        _, lib = _lib()
        if lib.lcm_subscription_set_queue_capacity(self._c, int(num_messages)) != 0:
            raise LcmError("lcm_subscription_set_queue_capacity failed")


class LCM:
    """An LCM instance (``url`` as for ``lcm.LCM``: None or "" takes $LCM_DEFAULT_URL or liblcm's default)."""

    def __init__(self, url: str | None = None) -> None:
        ffi, lib = _lib()
        self._ffi, self._lib = ffi, lib
        self._lcm: Any = ffi.NULL
        self._subs: list[Subscription] = []
        self._pending: BaseException | None = None
        self.dropped = 0  # deliveries refused: a payload size no datagram can have
        self.url = url or ""
        c = lib.lcm_create(self.url.encode() if self.url else ffi.NULL)
        if c == ffi.NULL:
            raise LcmError(f"cannot create LCM for {self.url or 'the default URL'!r}")
        self._lcm = c

    # ---- receiving --------------------------------------------------------------------------------
    def subscribe(self, channel: str, handler: Handler) -> Subscription:
        """Call ``handler(channel, data)`` for every message on channels matching the regex ``channel``."""
        if not callable(handler):
            raise ValueError("handler is not callable")
        self._alive()
        sub = Subscription(self, channel, handler)
        ffi = self._ffi

        def on_message(rbuf: Any, chan: Any, _user: Any) -> None:
            size = int(rbuf.data_size)
            if size > MAX_MESSAGE_SIZE:  # see the module docstring: not a message
                self.dropped += 1
                return
            if self._pending is not None:  # a handler raised: deliver nothing more in this call
                return
            sub.handler(ffi.string(chan).decode("utf-8", "replace"), bytes(ffi.buffer(rbuf.data, size)))

        def on_error(exc_type: type[BaseException], exc: BaseException, tb: Any) -> None:
            if self._pending is None:
                self._pending = exc if exc is not None else exc_type()
                if tb is not None:
                    self._pending = self._pending.with_traceback(tb)

        sub._callback = ffi.callback("lcm_msg_handler_t", on_message, onerror=on_error)
        c = self._lib.lcm_subscribe(self._lcm, channel.encode(), sub._callback, ffi.NULL)
        if c == ffi.NULL:
            raise LcmError(f"cannot subscribe to {channel!r}")
        sub._c = c
        self._subs.append(sub)
        return sub

    def unsubscribe(self, sub: Subscription) -> None:
        if sub not in self._subs:
            raise ValueError("not a subscription of this LCM instance")
        self._alive()
        self._lib.lcm_unsubscribe(self._lcm, sub._c)
        sub._c = None
        self._subs.remove(sub)

    def _raise_pending(self) -> None:
        exc, self._pending = self._pending, None
        if exc is not None:
            raise exc

    def handle(self) -> None:
        """Wait for and dispatch one message."""
        self._alive()
        rc = self._lib.lcm_handle(self._lcm)
        self._raise_pending()
        if rc != 0:
            raise LcmError("lcm_handle failed")

    def handle_timeout(self, timeout_millis: int) -> int:
        """Dispatch one message if one arrives within ``timeout_millis``: > 0 if one was dispatched, 0 if
        none came."""
        self._alive()
        rc = int(self._lib.lcm_handle_timeout(self._lcm, int(timeout_millis)))
        self._raise_pending()
        if rc < 0:
            raise LcmError("lcm_handle_timeout failed")
        return rc

    def fileno(self) -> int:
        self._alive()
        return int(self._lib.lcm_get_fileno(self._lcm))

    # ---- sending ----------------------------------------------------------------------------------
    def publish(self, channel: str, data: bytes) -> None:
        self._alive()
        buf = bytes(data)
        if self._lib.lcm_publish(self._lcm, channel.encode(), buf, len(buf)) != 0:
            raise LcmError(f"cannot publish on {channel!r}")

    # ---- lifetime ---------------------------------------------------------------------------------
    def _alive(self) -> None:
        if self._lcm == self._ffi.NULL:
            raise ValueError("LCM instance is closed")

    def close(self) -> None:
        if self._lcm != self._ffi.NULL:
            self._lib.lcm_destroy(self._lcm)
            self._lcm = self._ffi.NULL
            for s in self._subs:
                s._c = None
            self._subs.clear()

    def __enter__(self) -> LCM:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()

    def __del__(self) -> None:
        try:
            self.close()
        except Exception:  # interpreter shutdown: the library may be gone already
            pass
