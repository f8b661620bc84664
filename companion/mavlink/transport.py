"""asyncio byte transports for MAVLink: UDP (listen or send), TCP client, serial.

No thread polls a socket: UDP uses a DatagramProtocol, TCP a Protocol, serial the loop's
add_reader on the device's file descriptor. Each delivers (bytes, source address) to one
callback; what the bytes mean is the MAVLink layer's business (companion.mavlink.link).
"""

from __future__ import annotations

import asyncio
import logging
import os
import termios
import time
import tty
from collections.abc import Callable
from typing import Any

from companion.errors import RuntimeFailure
from companion.mavlink.url import Endpoint

Address = tuple[str, int] | None
OnData = Callable[[bytes, Address], None]

log = logging.getLogger("companion")

TCP_RETRY_S = 1.0  # a refused TCP connection is tried again this often (MAVProxy: 1 s)
TCP_RETRY_LOG_S = 30.0  # while retrying, a reminder this often


class Transport:
    """Send bytes to the link's peer; received bytes go to on_data."""

    peer: Address = None

    def send(self, data: bytes) -> bool:  # pragma: no cover - interface
        """Queue bytes for the peer; False if there is no peer yet (nothing sent)."""
        raise NotImplementedError

    def close(self) -> None:  # pragma: no cover - interface
        raise NotImplementedError


class _Datagram(asyncio.DatagramProtocol):
    def __init__(self, on_data: OnData, on_error: Callable[[Exception], None]) -> None:
        self.on_data = on_data
        self.on_error = on_error

    def datagram_received(self, data: bytes, addr: Any) -> None:
        self.on_data(data, (addr[0], addr[1]))

    def error_received(self, exc: Exception) -> None:
        # ICMP port unreachable and the like: the peer is not there yet; count, go on.
        self.on_error(exc)


class UdpTransport(Transport):
    """udpin (bind, answer one chosen peer) or udpout (send to a fixed address)."""

    def __init__(self, transport: asyncio.DatagramTransport, peer: Address) -> None:
        self._t = transport
        self.peer = peer

    def send(self, data: bytes) -> bool:
        if self.peer is None or self._t.is_closing():
            return False
        self._t.sendto(data, self.peer)
        return True

    @property
    def local_address(self) -> tuple[str, int]:
        host, port = self._t.get_extra_info("sockname")[:2]
        return host, port

    def close(self) -> None:
        self._t.close()


class _Stream(asyncio.Protocol):
    def __init__(self, on_data: OnData, peer: Address, on_lost: Callable[[], None]) -> None:
        self.on_data = on_data
        self.peer = peer
        self.on_lost = on_lost

    def data_received(self, data: bytes) -> None:
        self.on_data(data, self.peer)

    def connection_lost(self, exc: Exception | None) -> None:
        self.on_lost()


class TcpTransport(Transport):
    """A TCP client stream (ArduPilot SITL's SERIAL0 on 5760)."""

    def __init__(self, transport: asyncio.Transport, peer: Address) -> None:
        self._t = transport
        self.peer = peer

    def send(self, data: bytes) -> bool:
        if self._t.is_closing():
            return False
        self._t.write(data)
        return True

    def close(self) -> None:
        self._t.close()


class SerialTransport(Transport):
    """A serial device in raw mode, read through the loop's add_reader.

    A device that goes away (USB adapter unplugged) reads as an error (EIO) or end of file:
    the reader is removed at once (a readable-forever descriptor would spin the loop) and
    on_lost is called."""

    def __init__(
        self, loop: asyncio.AbstractEventLoop, fd: int, on_data: OnData, on_lost: Callable[[], None]
    ) -> None:
        self._loop = loop
        self._fd = fd
        self._on_data = on_data
        self._on_lost = on_lost
        self.lost = False
        self.peer = ("serial", fd)
        loop.add_reader(fd, self._readable)

    def _readable(self) -> None:
        try:
            data = os.read(self._fd, 4096)
        except BlockingIOError:
            return
        except OSError:
            data = b""
        if data:
            self._on_data(data, self.peer)
        else:
            self._lose()

    def _lose(self) -> None:
        if not self.lost:
            self.lost = True
            self._loop.remove_reader(self._fd)
            self._on_lost()

    def send(self, data: bytes) -> bool:
        if self.lost:
            return False
        try:
            os.write(self._fd, data)
        except BlockingIOError:
            return False  # the UART is full: a setpoint dropped now is replaced in 20 ms
        except OSError:
            self._lose()
            return False
        return True

    def close(self) -> None:
        if not self.lost:
            self._loop.remove_reader(self._fd)
        self.lost = True
        os.close(self._fd)


async def open_transport(
    ep: Endpoint,
    on_data: OnData,
    on_error: Callable[[Exception], None],
    on_lost: Callable[[], None],
    connect_timeout_s: float = 0.0,
) -> Transport:
    """Open the endpoint; raises RuntimeFailure with one line if it cannot. A TCP server that
    is not up yet (refused, unreachable) is retried: for connect_timeout_s, 0 for ever."""
    loop = asyncio.get_running_loop()
    try:
        if ep.kind == "udpin":
            t, _ = await loop.create_datagram_endpoint(
                lambda: _Datagram(on_data, on_error), local_addr=(ep.host, ep.port)
            )
            return UdpTransport(t, None)
        if ep.kind == "udpout":
            t, _ = await loop.create_datagram_endpoint(
                lambda: _Datagram(on_data, on_error), remote_addr=(ep.host, ep.port)
            )
            # The peer as datagrams from it are addressed (numeric), not as written (a host name).
            host, port = t.get_extra_info("peername")[:2]
            return UdpTransport(t, (host, port))
        if ep.kind == "tcp":
            peer = (ep.host, ep.port)
            tt = await _connect_tcp(ep, lambda: _Stream(on_data, peer, on_lost), connect_timeout_s)
            return TcpTransport(tt, peer)
        fd = os.open(ep.device, os.O_RDWR | os.O_NOCTTY | os.O_NONBLOCK)
        try:
            speed = getattr(termios, f"B{ep.baud}")
        except AttributeError:
            os.close(fd)
            raise RuntimeFailure(f"{ep}: baud rate {ep.baud} is not supported") from None
        tty.setraw(fd)
        attrs = termios.tcgetattr(fd)
        attrs[4] = attrs[5] = speed
        termios.tcsetattr(fd, termios.TCSANOW, attrs)
        return SerialTransport(loop, fd, on_data, on_lost)
    except OSError as exc:
        raise RuntimeFailure(f"{ep}: cannot open ({exc.strerror or exc})") from None


async def _connect_tcp(ep: Endpoint, protocol: Callable[[], _Stream], timeout_s: float) -> Any:
    """The TCP connection, retried every TCP_RETRY_S while refused (an autopilot or SITL that
    is not up yet), with a log line at the first refusal and every TCP_RETRY_LOG_S after;
    OSError once timeout_s (> 0) has passed."""
    loop = asyncio.get_running_loop()
    start_s = time.monotonic()
    next_log_s = start_s
    while True:
        try:
            tt, _ = await loop.create_connection(protocol, ep.host, ep.port)
        except OSError as exc:  # refused, unreachable, timed out
            why = os.strerror(exc.errno) if exc.errno else str(exc)  # not asyncio's "Connect call failed"
            now = time.monotonic()
            waited_s = now - start_s
            if timeout_s > 0.0 and waited_s + TCP_RETRY_S > timeout_s:
                raise OSError(exc.errno, f"{why}; gave up after {waited_s:.0f} s") from None
            if now >= next_log_s:
                until = f"for up to {timeout_s:g} s" if timeout_s > 0.0 else "until it answers (Ctrl-C stops)"
                log.warning(
                    "%s: cannot connect (%s); is the autopilot up? retrying every %g s %s",
                    ep, why, TCP_RETRY_S, until,
                )  # fmt: skip
                next_log_s = now + TCP_RETRY_LOG_S
            await asyncio.sleep(TCP_RETRY_S)  # the retry period itself, as MAVProxy's
            continue
        if time.monotonic() - start_s > TCP_RETRY_S:
            log.info("%s: connected after %.0f s", ep, time.monotonic() - start_s)
        return tt
