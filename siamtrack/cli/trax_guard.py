"""A guard between a TraX client and libtrax's message reader: whole messages only, bounded, with a timeout.

vot-trax 4.0.2's C reader (libtrax) does not notice the end of its input in
the middle of a message: a client that sends a truncated message and closes
the stream (``printf '@@TRAX:initialize \\n'``), or a socket client that
resets mid-message, sent ``siamtrack-trax`` into a loop that grew 3 GB in 8 s
and ended in SIGSEGV. So libtrax never reads the client here. The server
reads it (:class:`GuardedInput`, a thread) and hands libtrax, through a pipe
that is never closed, only what :class:`TraxFramer` has seen end at a message
boundary. When the client is gone (end of stream, connection reset), stops in
the middle of a message for ``message_timeout_s``, or sends a message larger
than ``max_message_mb``, the guard records why and hands libtrax a ``quit``
message instead: the session then ends the usual way, with exit status 1 and
the reason on stderr. Should libtrax still be waiting after
:data:`GRACE_S` seconds, the guard ends the process itself (status 1).

:func:`open_server` connects the transport the client chose (stdin/stdout,
or the TCP port in ``TRAX_SOCKET``, to which the server connects) and builds
the ``trax.server.Server`` on the pipe and the client's output stream.
"""

from __future__ import annotations

import logging
import os
import re
import select
import socket
import sys
import threading
import time
from typing import Callable

__all__ = ["GRACE_S", "GuardedInput", "TraxFramer", "open_server"]

log = logging.getLogger("siamtrack.trax")

_PREFIX = b"@@TRAX:"
#: Message types libtrax knows (compared case-insensitively, as libtrax does).
_TYPES = {b"hello", b"initialize", b"state", b"status", b"frame", b"quit"}
#: What the guard hands libtrax to end the session. The newlines first end any line libtrax may be passing
#: over (a message it could not parse is skipped up to the next end of line).
QUIT = b"\n\n@@TRAX:quit \n"
#: Seconds the guard gives the session to end on its own after handing over ``quit``.
GRACE_S = 10.0

# Parser states (libtrax's read_message, except that key=value arguments need no states of their own).
_LINE, _TYPE, _SPACE, _TOKEN, _QUOTED, _AFTER_QUOTE, _PASS = range(7)
_QUOTED_STOP = re.compile(rb'["\\]')


class TraxFramer:
    """Splits a client's byte stream at the points where libtrax's reader is between messages.

    A message is ``@@TRAX:<type>`` then space-separated arguments up to an
    end of line outside quotes; a quote opens only at the start of an
    argument; a backslash escapes the next byte, and a backslash before an end
    of line (or a message libtrax would refuse: an unknown type, text right
    after a closing quote) makes the reader pass over everything up to the
    next end of line. Lines that do not start with the prefix are passed over.

    Args:
        max_bytes: Largest message (or passed-over line) held before it is complete.

    Attributes:
        last_type: Type of the last complete message (``"quit"`` ...), ``None`` before one.
    """

    def __init__(self, max_bytes: int) -> None:
        self.max_bytes = int(max_bytes)
        self.last_type: str | None = None
        self._held = bytearray()
        self._scanned = 0
        self._state, self._prefix_at, self._type = _LINE, 0, bytearray()
        self._escaped = False

    @property
    def pending(self) -> int:
        """Bytes received since the last boundary (a message not complete yet)."""
        return len(self._held)

    @property
    def current_type(self) -> str | None:
        """Type of the message being received, ``None`` between messages or before its type is read."""
        if not self._held or self._state in (_LINE, _TYPE, _PASS):
            return None
        return self._type.decode("ascii").lower()

    def feed(self, data: bytes) -> bytes:
        """Take ``data``; return the bytes up to the last boundary reached (possibly empty).

        Raises:
            ValueError: when the message being received exceeds ``max_bytes``.
        """
        self._held += data
        cut = self._scan()
        ready = bytes(self._held[:cut])
        del self._held[:cut]
        self._scanned -= cut
        if len(self._held) > self.max_bytes:
            raise ValueError(f"a {self.current_type or 'TraX'} message exceeds {self.max_bytes} bytes")
        return ready

    def _complete(self) -> None:
        self.last_type = self._type.decode("ascii").lower()
        self._state, self._prefix_at = _LINE, 0

    def _scan(self) -> int:
        """Advance the parser over the unscanned bytes; the index after the last boundary (0: none)."""
        buf, i, cut = self._held, self._scanned, 0
        while i < len(buf):
            state = self._state
            if state == _QUOTED and not self._escaped:
                found = _QUOTED_STOP.search(buf, i)  # the long arguments (images) are quoted: skip to the end
                if found is None:
                    i = len(buf)
                    break
                i = found.start()
            elif state == _PASS:
                end = buf.find(b"\n", i)
                if end < 0:
                    i = len(buf)
                    break
                i = end
            byte = buf[i:i + 1]
            i += 1
            self._step(byte)
            if self._state == _LINE and self._prefix_at == 0:
                cut = i
        self._scanned = i
        return cut

    def _step(self, byte: bytes) -> None:
        """One byte of libtrax's state machine (reduced to what decides where a message ends)."""
        state, newline = self._state, byte == b"\n"
        if state == _LINE:
            if byte == _PREFIX[self._prefix_at:self._prefix_at + 1]:
                self._prefix_at += 1
                if self._prefix_at == len(_PREFIX):
                    self._state, self._type = _TYPE, bytearray()
            else:
                self._prefix_at = 0
                self._state = _LINE if newline else _PASS
        elif state == _TYPE:
            if byte.isalnum():
                self._type += byte
            elif byte == b" " or newline:
                known = bytes(self._type).lower() in _TYPES
                if not known:
                    self._state = _PASS  # libtrax passes over the next line too after an unknown type + newline
                elif newline:
                    self._complete()
                else:
                    self._state = _SPACE
            else:
                self._state = _PASS
        elif state == _SPACE:
            if newline:
                self._complete()
            elif byte == b'"':
                self._state, self._escaped = _QUOTED, False
            elif byte not in (b" ", b"\r"):
                self._state, self._escaped = _TOKEN, False  # libtrax keeps a leading backslash as text
        elif state in (_TOKEN, _QUOTED):
            if self._escaped:
                self._escaped = False
                if newline:
                    self._state = _PASS
            elif byte == b"\\":
                self._escaped = True
            elif state == _QUOTED and byte == b'"':
                self._state = _AFTER_QUOTE
            elif state == _TOKEN and newline:
                self._complete()
            elif state == _TOKEN and byte == b" ":
                self._state = _SPACE
        elif state == _AFTER_QUOTE:
            if newline:
                self._complete()
            else:
                self._state = _SPACE if byte == b" " else _PASS
        elif state == _PASS and newline:
            self._state, self._prefix_at = _LINE, 0


class GuardedInput:
    """Reads the client in a thread and writes whole messages into a pipe that libtrax reads.

    Args:
        read: ``read()`` returns the next bytes from the client (``b""`` at its end); it may raise
            :class:`OSError` (a reset connection) and must honour a readiness check by ``wait``.
        wait: ``wait(seconds)`` returns whether the client has bytes to read within ``seconds``
            (``None``: wait as long as it takes).
        max_bytes: Largest message accepted (:class:`TraxFramer`).
        timeout_s: Longest silence accepted in the middle of a message.
        exit: Ends the process when the session outlives :data:`GRACE_S` (``os._exit`` outside tests).

    Attributes:
        read_fd: The pipe end to give libtrax.
        failure: Why the session must end with an error (``None`` while the client behaves).
    """

    def __init__(self, read: Callable[[], bytes], wait: Callable[[float | None], bool], max_bytes: int,
                 timeout_s: float, exit: Callable[[int], None] = os._exit) -> None:
        self._read, self._wait, self._timeout, self._exit = read, wait, float(timeout_s), exit
        self.framer = TraxFramer(max_bytes)
        self.read_fd, self._write_fd = os.pipe()
        self.failure: str | None = None
        self._thread = threading.Thread(target=self._run, name="trax-guard", daemon=True)

    def start(self) -> "GuardedInput":
        """Start reading the client."""
        self._thread.start()
        return self

    def _forward(self, data: bytes) -> None:
        view = memoryview(data)
        while view:
            view = view[os.write(self._write_fd, view):]

    def _message(self) -> str:
        kind = self.framer.current_type
        return f"in the middle of a{'n' if (kind or 'x')[0] in 'aeiou' else ''} {kind or 'TraX'} message " \
               f"({self.framer.pending} bytes of it received)"

    def _run(self) -> None:
        try:
            self.failure = self._serve_client()
        except Exception as exc:  # a bug here must still end the session, not leave libtrax waiting
            self.failure = f"the TraX input guard failed: {type(exc).__name__}: {exc}"
        if self.failure is None:
            return
        # Armed first: handing over the quit may block too (a pipe that libtrax no longer reads).
        threading.Thread(target=self._backstop, name="trax-guard-backstop", daemon=True).start()
        self._forward(QUIT)

    def _backstop(self) -> None:
        time.sleep(GRACE_S)
        print(f"siamtrack-trax: error: {self.failure} (the session did not end on its own; stopping)",
              file=sys.stderr, flush=True)
        self._exit(1)

    def _serve_client(self) -> str | None:
        """Forward the client's messages; the reason to end the session, ``None`` after a proper quit."""
        while True:
            mid_message = self.framer.pending > 0
            if not self._wait(self._timeout if mid_message else None):
                return f"the client sent nothing for {self._timeout:g} s {self._message()}"
            try:
                data = self._read()
            except OSError as exc:
                where = self._message() if self.framer.pending else "between messages"
                return f"the connection failed {where}: {exc.strerror or exc}"
            if not data:
                if self.framer.pending:
                    return f"the client closed the connection {self._message()}"
                if self.framer.last_type == "quit":
                    return None  # the normal end: libtrax has the quit already
                return "the client closed the connection without sending quit"
            try:
                ready = self.framer.feed(data)
            except ValueError as exc:
                return f"{exc} (max_message_mb); the client is sending something that is not a TraX session"
            if ready:
                self._forward(ready)


def _stdin_reader() -> tuple[Callable[[], bytes], Callable[[float | None], bool], int]:
    fd = sys.stdin.fileno()
    return (lambda: os.read(fd, 1 << 16)), (lambda t: bool(select.select([fd], [], [], t)[0])), sys.stdout.fileno()


def _socket_reader(value: str) -> tuple[Callable[[], bytes], Callable[[float | None], bool], int]:
    host, _, port = value.rpartition(":")
    if not port.isdigit():
        raise ConnectionError(f"TRAX_SOCKET={value!r} must be a port number (or host:port)")
    address = (host or "127.0.0.1", int(port))
    deadline = time.monotonic() + 10.0  # the toolkit listens before it starts the tracker
    while True:
        try:
            sock = socket.create_connection(address, timeout=5.0)
            break
        except OSError as exc:
            if time.monotonic() > deadline:
                raise ConnectionError(f"nothing accepts connections on {address[0]}:{address[1]} "
                                      f"(TRAX_SOCKET): {exc.strerror or exc}") from exc
            time.sleep(0.2)
    sock.settimeout(None)
    sock.setsockopt(socket.IPPROTO_TCP, socket.TCP_NODELAY, 1)
    return (lambda: sock.recv(1 << 16)), (lambda t: bool(select.select([sock], [], [], t)[0])), sock.fileno()


def open_server(max_bytes: int, timeout_s: float, **server_options):
    """The client's transport behind a :class:`GuardedInput`, and a ``trax.server.Server`` on it.

    Args:
        max_bytes: Largest message accepted.
        timeout_s: Longest silence accepted in the middle of a message.
        **server_options: ``trax.server.Server``'s (formats, channels, name, ...).

    Returns:
        ``(server, guard)``; the guard is already reading.

    Raises:
        ConnectionError: if ``TRAX_SOCKET`` names a port nothing listens on.
        trax.TraxException: if libtrax cannot set the session up.
    """
    value = os.environ.get("TRAX_SOCKET")
    # The socket stays open as long as the guard: its reader holds it.
    read, wait, output = _socket_reader(value) if value else _stdin_reader()
    guard = GuardedInput(read, wait, max_bytes, timeout_s)
    server = _server_on(guard.read_fd, output, **server_options)
    return server, guard.start()


def _server_on(input_fd: int, output_fd: int, region_formats, image_formats, image_channels, tracker_name="",
               tracker_description="", tracker_family="", multiobject=False):
    """``trax.server.Server`` on two given file descriptors.

    vot-trax's ``Server`` opens stdin/stdout or ``TRAX_SOCKET`` itself; this is its
    ``__init__`` with libtrax's ``trax_server_setup_file_v`` in place of ``trax_server_setup_v``.
    """
    import trax
    import trax.server
    from trax._ctypes import (TRAX_METADATA_MULTI_OBJECT, trax_get_error, trax_is_alive, trax_logger,
                              trax_logger_setup, trax_metadata_create, trax_metadata_release,
                              trax_server_setup_file_v)
    from trax.image import Image, ImageChannel
    from trax.region import Region
    from ctypes import byref

    server = trax.server.Server.__new__(trax.server.Server)
    server._logger = trax_logger()
    metadata = trax_metadata_create(Region.encode_list(region_formats), Image.encode_list(image_formats),
                                    ImageChannel.encode_list(image_channels), tracker_name.encode("utf-8"),
                                    tracker_description.encode("utf-8"), tracker_family.encode("utf-8"),
                                    TRAX_METADATA_MULTI_OBJECT if multiobject else 0)
    handle = trax_server_setup_file_v(metadata, input_fd, output_fd, trax_logger_setup(server._logger, None, 0), 0)
    trax_metadata_release(byref(metadata))
    if not handle:
        raise trax.TraxException("Exception when setting up.")
    if trax_is_alive(handle) == 0:
        message = trax_get_error(handle)
        raise trax.TraxException(f"Exception when setting up: {message.decode('utf-8') if message else 'Unknown'}")
    server._handle = trax.HandleWrapper(handle)
    return server
