"""The hub of ``mavts_tcp``: a CAN bus between processes over TCP on the loopback.

``python -m mavts_swarmlink.tcp_hub [--port 29536] [--queue-frames 4096]`` (or ``ros2 run mavts_swarmlink
can_hub``) serves 127.0.0.1:PORT. Every record a client sends (:mod:`mavts_swarmlink.tcp_wire`) goes to every
other connected client, in the order the hub read them, as a CAN bus delivers a frame to every other node.
The clients are python-can buses, ``can.Bus(interface="mavts_tcp", channel="127.0.0.1:PORT")``
(:mod:`mavts_swarmlink.tcp_bus`).

One thread, non-blocking sockets: a client that reads slowly never holds the others up. Each client has a
queue of at most ``queue_frames`` frames beyond what its socket buffers hold (the hub's send buffer per client
is fixed at ``SEND_BUFFER_BYTES``); a frame that finds the queue
full is dropped for that client and counted (a receiver that falls that far behind has lost frames on a
real bus too). A client whose stream breaks the format is disconnected and counted. The hub only listens on
a loopback address. It prints ``can hub listening on HOST:PORT`` once it accepts connections and, as each
client leaves and at exit, what it relayed and dropped.
"""
from __future__ import annotations

import argparse
import selectors
import signal
import socket
import sys
import threading
from collections import deque
from dataclasses import dataclass, field
from typing import Callable

from mavts_swarmlink.tcp_wire import DEFAULT_HOST, DEFAULT_PORT, WireError, loopback_host, split_records

DEFAULT_QUEUE_FRAMES = 4096
"""Frames queued per client beyond its socket buffers (about 4 s of Swarmlink traffic at 1 kframe/s)."""
READ_BYTES = 65536
SEND_BUFFER_BYTES = 32768
"""Kernel send buffer per client (Linux doubles it): with the queue, what a slow client may hold up in memory."""
SEND_BATCH_FRAMES = 256


@dataclass
class _Client:
    number: int
    sock: socket.socket
    peer: str
    inbox: bytearray = field(default_factory=bytearray)
    queue: deque = field(default_factory=deque)
    pending: bytearray = field(default_factory=bytearray)
    received: int = 0
    """Frames this client sent to the bus."""
    delivered: int = 0
    """Frames handed to this client's socket."""
    dropped: int = 0
    """Frames for this client dropped because its queue was full."""
    writing: bool = False


class CanHub:
    """The relay (see the module docstring); ``serve()`` in this thread or ``start()`` one of its own.

    Parameters
    ----------
    host, port
        Where to listen: a loopback address (ValueError otherwise); port 0 binds a free one (``address``).
    queue_frames
        Per-client bound of queued frames (>= 1).
    log
        Told one line per event (connect, first drop, leave, exit); None = quiet.
    """

    def __init__(self, host: str = DEFAULT_HOST, port: int = DEFAULT_PORT,
                 queue_frames: int = DEFAULT_QUEUE_FRAMES, log: Callable[[str], None] | None = None) -> None:
        if isinstance(queue_frames, bool) or not isinstance(queue_frames, int) or queue_frames < 1:
            raise ValueError(f"queue_frames = {queue_frames!r} must be an integer >= 1")
        host = loopback_host(host, "host")
        self.queue_frames = queue_frames
        self._log = log or (lambda _line: None)
        family = socket.AF_INET6 if ":" in host else socket.AF_INET
        self._listener = socket.socket(family, socket.SOCK_STREAM)
        self._listener.setsockopt(socket.SOL_SOCKET, socket.SO_REUSEADDR, 1)  # rebind at once after a restart
        try:
            self._listener.bind((host, port))
        except OSError as error:
            self._listener.close()
            raise OSError(error.errno, f"can hub cannot listen on {host}:{port}: {error.strerror} "
                                       "(another hub there? choose another port)") from None
        self._listener.listen(16)
        self._listener.setblocking(False)
        self.address: tuple[str, int] = self._listener.getsockname()[:2]
        self._wake_r, self._wake_w = socket.socketpair()
        self._selector = selectors.DefaultSelector()
        self._selector.register(self._listener, selectors.EVENT_READ, None)
        self._selector.register(self._wake_r, selectors.EVENT_READ, None)
        self._clients: dict[int, _Client] = {}
        self._stopping = threading.Event()
        self._thread: threading.Thread | None = None
        self._connections = 0
        self.totals = {"clients": 0, "frames": 0, "delivered": 0, "dropped": 0, "corrupt_streams": 0}
        """Over the hub's life: clients accepted, frames read, handed on, dropped; streams cut for bad records."""

    # ------------------------------------------------------------------ running
    def serve(self) -> None:
        """Relay until :meth:`stop`; then close every socket."""
        self._log(f"can hub listening on {self.address[0]}:{self.address[1]} "
                  f"(queue {self.queue_frames} frames per client)")
        try:
            while not self._stopping.is_set():
                for key, events in self._selector.select(timeout=1.0):
                    if key.fileobj is self._listener:
                        self._accept()
                    elif key.fileobj is self._wake_r:
                        self._wake_r.recv(64)
                    else:
                        client = key.data
                        if events & selectors.EVENT_READ and client.number in self._clients:
                            self._read(client)
                        if events & selectors.EVENT_WRITE and client.number in self._clients:
                            self._flush(client)
        finally:
            for client in list(self._clients.values()):
                self._drop_client(client, "hub stopped")
            self._selector.close()
            for sock in (self._listener, self._wake_r, self._wake_w):
                sock.close()
            self._log("can hub stopped: " + ", ".join(f"{k} {v}" for k, v in self.totals.items()))

    def start(self) -> "CanHub":
        """Serve in a daemon thread (tests, or a hub inside another program)."""
        self._thread = threading.Thread(target=self.serve, name="can-hub", daemon=True)
        self._thread.start()
        return self

    def stop(self) -> None:
        """Ask :meth:`serve` to end (safe from a signal handler or another thread); joins a started thread."""
        self._stopping.set()
        try:
            self._wake_w.send(b"x")
        except OSError:
            pass  # already closed: serve() has ended
        if self._thread is not None and self._thread is not threading.current_thread():
            self._thread.join(timeout=5.0)

    def __enter__(self) -> "CanHub":
        return self.start()

    def __exit__(self, *exc: object) -> None:
        self.stop()

    def clients(self) -> dict[int, dict[str, int | str]]:
        """Per connected client: peer, frames received from it, delivered to it, queued for it, dropped for it."""
        return {c.number: {"peer": c.peer, "received": c.received, "delivered": c.delivered,
                           "queued": len(c.queue), "dropped": c.dropped}
                for c in list(self._clients.values())}

    # ------------------------------------------------------------------ events
    def _accept(self) -> None:
        try:
            sock, peer = self._listener.accept()
        except BlockingIOError:
            return
        sock.setblocking(False)
        sock.setsockopt(socket.IPPROTO_TCP, socket.TCP_NODELAY, 1)  # a frame goes out now, not with the next
        sock.setsockopt(socket.SOL_SOCKET, socket.SO_SNDBUF, SEND_BUFFER_BYTES)  # no autotuning to megabytes
        self._connections += 1
        client = _Client(self._connections, sock, f"{peer[0]}:{peer[1]}")
        self._clients[client.number] = client
        self._selector.register(sock, selectors.EVENT_READ, client)
        self.totals["clients"] += 1
        self._log(f"client {client.number} ({client.peer}) connected; {len(self._clients)} on the bus")

    def _read(self, client: _Client) -> None:
        try:
            data = client.sock.recv(READ_BYTES)
        except BlockingIOError:
            return
        except OSError as error:
            self._drop_client(client, f"receive failed: {error}")
            return
        if not data:
            self._drop_client(client, "closed the connection")
            return
        client.inbox.extend(data)
        try:
            records = split_records(client.inbox)
        except WireError as error:
            self.totals["corrupt_streams"] += 1
            self._drop_client(client, f"sent a bad record: {error}")
            return
        client.received += len(records)
        self.totals["frames"] += len(records)
        others = [c for c in self._clients.values() if c is not client]
        for other in others:
            for record in records:
                if len(other.queue) >= self.queue_frames:
                    other.dropped += 1
                    self.totals["dropped"] += 1
                    if other.dropped == 1:
                        self._log(f"client {other.number} ({other.peer}) reads too slowly: its queue of "
                                  f"{self.queue_frames} frames is full, frames for it are dropped and counted")
                else:
                    other.queue.append(record)
            self._flush(other)

    def _flush(self, client: _Client) -> None:
        """Hand queued frames to the socket as far as it takes them; wait for it to be writable otherwise."""
        while True:
            if not client.pending and client.queue:
                batch = [client.queue.popleft() for _ in range(min(SEND_BATCH_FRAMES, len(client.queue)))]
                client.pending.extend(b"".join(batch))
                client.delivered += len(batch)
                self.totals["delivered"] += len(batch)
            if not client.pending:
                break
            try:
                sent = client.sock.send(client.pending)
            except BlockingIOError:
                break
            except OSError as error:
                self._drop_client(client, f"send failed: {error}")
                return
            del client.pending[:sent]
        want_write = bool(client.pending or client.queue)
        if want_write != client.writing:
            client.writing = want_write
            self._selector.modify(client.sock, selectors.EVENT_READ | (selectors.EVENT_WRITE if want_write else 0),
                                  client)

    def _drop_client(self, client: _Client, why: str) -> None:
        if self._clients.pop(client.number, None) is None:
            return
        self._selector.unregister(client.sock)
        client.sock.close()
        self._log(f"client {client.number} ({client.peer}) left: {why}; sent {client.received} frames, "
                  f"{client.delivered} delivered to it, {client.dropped} dropped for it (queue full); "
                  f"{len(self._clients)} on the bus")


def free_port(host: str = DEFAULT_HOST) -> int:
    """A TCP port on ``host`` (loopback) that nothing listens on now, for a hub of one's own.

    The kernel picks it; between this call and the hub's bind another program could take it (the hub then
    fails to start, saying so), which on one test machine is rare enough.
    """
    with socket.socket(socket.AF_INET6 if ":" in host else socket.AF_INET, socket.SOCK_STREAM) as probe:
        probe.bind((loopback_host(host, "host"), 0))
        return int(probe.getsockname()[1])


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(prog="can_hub", description=__doc__.splitlines()[0].split(": ", 1)[1])
    parser.add_argument("--host", default=DEFAULT_HOST, help=f"loopback address to listen on (default {DEFAULT_HOST})")
    parser.add_argument("--port", type=int, default=DEFAULT_PORT,
                        help=f"TCP port (default {DEFAULT_PORT}; 0 = any free port, printed)")
    parser.add_argument("--queue-frames", type=int, default=DEFAULT_QUEUE_FRAMES, metavar="N",
                        help=f"frames queued per client before frames for it are dropped (default {DEFAULT_QUEUE_FRAMES})")
    return parser


def main(argv: list[str] | None = None) -> int:
    """Serve until SIGINT or SIGTERM; exit 2 on a bad option, 1 when the address cannot be bound."""
    args = build_parser().parse_args(argv)
    if not 0 <= args.port <= 65535:
        print(f"can_hub: error: --port {args.port} must be in [0, 65535]", file=sys.stderr)
        return 2
    try:
        hub = CanHub(args.host, args.port, args.queue_frames, log=lambda line: print(line, flush=True))
    except ValueError as error:
        print(f"can_hub: error: {error}", file=sys.stderr)
        return 2
    except OSError as error:
        print(f"can_hub: error: {error.strerror}", file=sys.stderr)
        return 1
    for sig in (signal.SIGINT, signal.SIGTERM):
        signal.signal(sig, lambda _signum, _frame: hub.stop())
    hub.serve()
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
