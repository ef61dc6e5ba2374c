"""A userspace delay line for TCP and UDP: what ``tc netem delay`` does, for kernels
without ``sch_netem``.

    python deploy/netns/relay.py --listen 10.77.1.1:7448 --to 127.0.0.1:7447 --delay 20
    python deploy/netns/relay.py --listen 0.0.0.0:7448 --to 127.0.0.1:7447 --delay 50 --jitter 10 --proto udp

It listens on ``--listen`` (TCP, UDP or both) and forwards to ``--to``; every TCP chunk and
every UDP datagram, in either direction, is sent on ``--delay`` +/- ``--jitter`` ms after it
arrived (the jitter uniform, never below zero). On TCP a chunk never overtakes the one
before it on its connection (its due time is at least the previous chunk's), as TCP keeps
order; UDP datagrams may overtake each other, as on a real network. Loss is not its job
(iptables or netem do that on the link). Runs until SIGINT or SIGTERM.

Prints ``relay: ready ...`` on stderr once it listens; netns.py waits for that line.
"""

from __future__ import annotations

import argparse
import asyncio
import random
import signal
import sys
from collections.abc import Callable
from dataclasses import dataclass

CHUNK = 65536  # [bytes] largest TCP read
UDP_IDLE = 120.0  # [s] a UDP client silent this long loses its upstream socket
SWEEP_PERIOD = 10.0  # [s] between sweeps for idle UDP clients


@dataclass(frozen=True)
class Delay:
    """One-way delay of the relay."""

    delay: float
    """[s] added to every chunk or datagram."""
    jitter: float = 0.0
    """[s] half-width of the uniform spread around ``delay``."""

    def __post_init__(self) -> None:
        if self.delay < 0 or self.jitter < 0:
            raise ValueError("--delay and --jitter must be 0 or more milliseconds")


class DelayLine:
    """Due times for the chunks of one direction of one connection.

    ``ordered`` (TCP): a chunk is never due before the one before it, so the stream keeps
    its order however the jitter falls; unordered (UDP): each datagram on its own.
    """

    def __init__(self, delay: Delay, rng: random.Random, *, ordered: bool) -> None:
        self.delay, self.rng, self.ordered = delay, rng, ordered
        self._last_due = float("-inf")

    def due(self, now: float) -> float:
        """The time [s, same clock as ``now``] at which something received at ``now`` leaves."""
        d = self.delay
        wait = max(0.0, d.delay + (self.rng.uniform(-d.jitter, d.jitter) if d.jitter > 0 else 0.0))
        due = now + wait
        if self.ordered:
            due = max(due, self._last_due)
            self._last_due = due
        return due


def log(message: str) -> None:
    print(f"relay: {message}", file=sys.stderr, flush=True)


# --- TCP ---------------------------------------------------------------------------------

async def _pipe(reader: asyncio.StreamReader, writer: asyncio.StreamWriter, line: DelayLine) -> None:
    """Copy ``reader`` to ``writer``, each chunk held until its due time; half-close
    ``writer`` at the end of the input."""
    loop = asyncio.get_running_loop()
    queue: asyncio.Queue[tuple[float, bytes]] = asyncio.Queue()

    async def receive() -> None:
        try:
            while chunk := await reader.read(CHUNK):
                queue.put_nowait((line.due(loop.time()), chunk))
        except (ConnectionError, OSError):
            pass
        queue.put_nowait((line.due(loop.time()), b""))  # b"": the end, delayed like data

    async def send() -> None:
        while True:
            due, chunk = await queue.get()
            await asyncio.sleep(max(0.0, due - loop.time()))
            if not chunk:
                if writer.can_write_eof():
                    writer.write_eof()
                return
            writer.write(chunk)
            await writer.drain()

    receiver = asyncio.create_task(receive())
    try:
        await send()
    except (ConnectionError, OSError):
        pass
    finally:
        receiver.cancel()


async def _serve_tcp_client(client_r: asyncio.StreamReader, client_w: asyncio.StreamWriter,
                            target: tuple[str, int], delay: Delay, rng: random.Random) -> None:
    peer = client_w.get_extra_info("peername")
    try:
        upstream_r, upstream_w = await asyncio.open_connection(*target)
    except OSError as exc:
        log(f"tcp {peer}: cannot reach {target[0]}:{target[1]} ({exc}); closing")
        client_w.close()
        return
    log(f"tcp {peer}: connected")
    try:
        await asyncio.gather(_pipe(client_r, upstream_w, DelayLine(delay, rng, ordered=True)),
                             _pipe(upstream_r, client_w, DelayLine(delay, rng, ordered=True)))
    except asyncio.CancelledError:
        pass  # the relay is stopping; the streams' callback would report the cancellation
    finally:
        for w in (client_w, upstream_w):
            w.close()
        log(f"tcp {peer}: closed")


# --- UDP ---------------------------------------------------------------------------------

class _Upstream(asyncio.DatagramProtocol):
    """The relay's socket towards the target for one UDP client; replies go back to it."""

    def __init__(self, relay: "_UdpRelay", client: tuple[str, int]) -> None:
        self.relay, self.client = relay, client
        self.transport: asyncio.DatagramTransport | None = None
        self.pending: list[bytes] = []  # datagrams due before the socket was ready
        self.line = DelayLine(relay.delay, relay.rng, ordered=False)
        self.last_seen = relay.loop.time()

    def connection_made(self, transport: asyncio.BaseTransport) -> None:
        self.transport = transport  # type: ignore[assignment]
        for data in self.pending:
            self.transport.sendto(data)
        self.pending.clear()

    def datagram_received(self, data: bytes, addr: tuple[str, int]) -> None:
        self.last_seen = self.relay.loop.time()
        self.relay.later(self.line, self.relay.reply, data, self.client)

    def send(self, data: bytes) -> None:
        if self.transport is None:
            self.pending.append(data)
        else:
            self.transport.sendto(data)

    def error_received(self, exc: Exception) -> None:  # e.g. nobody listens on the target yet
        pass


class _UdpRelay(asyncio.DatagramProtocol):
    """The listening UDP socket: one :class:`_Upstream` per client address."""

    def __init__(self, target: tuple[str, int], delay: Delay, rng: random.Random) -> None:
        self.target, self.delay, self.rng = target, delay, rng
        self.loop = asyncio.get_running_loop()
        self.transport: asyncio.DatagramTransport | None = None
        self.upstreams: dict[tuple[str, int], _Upstream] = {}
        self.lines: dict[tuple[str, int], DelayLine] = {}  # client -> target direction

    def connection_made(self, transport: asyncio.BaseTransport) -> None:
        self.transport = transport  # type: ignore[assignment]

    def datagram_received(self, data: bytes, addr: tuple[str, int]) -> None:
        upstream = self.upstreams.get(addr)
        if upstream is None:
            upstream = self.upstreams[addr] = _Upstream(self, addr)
            self.lines[addr] = DelayLine(self.delay, self.rng, ordered=False)
            self.loop.create_task(self._open(upstream))
            log(f"udp {addr}: new client")
        upstream.last_seen = self.loop.time()
        self.later(self.lines[addr], upstream.send, data)

    async def _open(self, upstream: _Upstream) -> None:
        await self.loop.create_datagram_endpoint(lambda: upstream, remote_addr=self.target)

    def later(self, line: DelayLine, send: Callable[..., None], *args: object) -> None:
        due = line.due(self.loop.time())
        self.loop.call_at(due, send, *args)

    def reply(self, data: bytes, client: tuple[str, int]) -> None:
        if self.transport is not None:
            self.transport.sendto(data, client)

    def error_received(self, exc: Exception) -> None:
        pass

    def sweep(self) -> None:
        """Close the upstream sockets of clients silent for :data:`UDP_IDLE` seconds."""
        now = self.loop.time()
        for addr, upstream in list(self.upstreams.items()):
            if now - upstream.last_seen > UDP_IDLE:
                if upstream.transport is not None:
                    upstream.transport.close()
                del self.upstreams[addr], self.lines[addr]
                log(f"udp {addr}: idle, forgotten")


# --- the process -------------------------------------------------------------------------

def host_port(text: str) -> tuple[str, int]:
    host, sep, port = text.rpartition(":")
    if not sep or not host or not port.isdigit():
        raise argparse.ArgumentTypeError(f"{text!r} is not HOST:PORT, e.g. 127.0.0.1:7447")
    return host, int(port)


async def serve(listen: tuple[str, int], target: tuple[str, int], delay: Delay, protos: tuple[str, ...],
                seed: int | None) -> None:
    loop = asyncio.get_running_loop()
    stop = asyncio.Event()
    for sig in (signal.SIGINT, signal.SIGTERM):
        loop.add_signal_handler(sig, stop.set)
    rng = random.Random(seed)
    closers: list[Callable[[], None]] = []
    if "tcp" in protos:
        server = await asyncio.start_server(
            lambda r, w: _serve_tcp_client(r, w, target, delay, rng), *listen, reuse_address=True)
        closers.append(server.close)
    if "udp" in protos:
        transport, relay = await loop.create_datagram_endpoint(
            lambda: _UdpRelay(target, delay, rng), local_addr=listen)
        closers.append(transport.close)

        async def sweep() -> None:
            while True:
                await asyncio.sleep(SWEEP_PERIOD)
                relay.sweep()

        sweeper = loop.create_task(sweep())
        closers.append(sweeper.cancel)
    log(f"ready: {'+'.join(protos)} {listen[0]}:{listen[1]} -> {target[0]}:{target[1]}, "
        f"delay {delay.delay * 1e3:g} ms +/- {delay.jitter * 1e3:g} ms")
    await stop.wait()
    for close in closers:
        close()
    log("stopped")


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description="Forward TCP and UDP to a target, delaying "
                                                 "every chunk and datagram in both directions.")
    parser.add_argument("--listen", type=host_port, required=True, metavar="HOST:PORT")
    parser.add_argument("--to", type=host_port, required=True, metavar="HOST:PORT")
    parser.add_argument("--delay", type=float, required=True, metavar="MS",
                        help="one-way delay added in each direction [ms]")
    parser.add_argument("--jitter", type=float, default=0.0, metavar="MS",
                        help="uniform spread of the delay, +/- [ms] (default 0)")
    parser.add_argument("--proto", choices=("tcp", "udp", "both"), default="both")
    parser.add_argument("--seed", type=int, help="seeds the jitter (default: unseeded)")
    args = parser.parse_args(argv)
    try:
        delay = Delay(args.delay / 1e3, args.jitter / 1e3)
    except ValueError as exc:
        parser.error(str(exc))
    protos = ("tcp", "udp") if args.proto == "both" else (args.proto,)
    try:
        asyncio.run(serve(args.listen, args.to, delay, protos, args.seed))
    except OSError as exc:
        print(f"relay: error: cannot listen on {args.listen[0]}:{args.listen[1]}: {exc}", file=sys.stderr)
        return 1
    return 0


if __name__ == "__main__":
    sys.exit(main())
