"""The bridge's UDP transport: it listens where PX4 SITL's vehicles send and
finds each vehicle by its system id on whichever of those ports its packets
arrive, replying to the address it heard that vehicle from.

Without shared ports it listens on ``HOST:PORT + i`` for every vehicle i
(0-based): PX4's start-up script sends instance i to PORT + i for i <= 9 and
every instance above 9 to PORT + 9, ArduPilot SITL instances are usually
given PORT + i each; either way the port says little and the system id says
who it is (key ``(0, system id)``, 1..250). With shared
ports, link k of up to 250 vehicles is ``HOST:PORT + k`` (key ``(k, system
id)``). Traffic from system ids not in the plan, from components other
than the autopilot (1), ground-station heartbeats, and a second address
claiming a system id already heard elsewhere are counted
(:meth:`traffic_stats`) and dropped, never flown.

Any object with ``open()``, ``send(key, msg)``, ``flush()`` (send what is
queued), ``poll(timeout_s) -> [(key, msg)]`` (flushes, then reads),
``expected(n) -> [key]``, ``describe(key)`` and ``close()`` can be handed to
:class:`dcdc.mavlink.bridge.Bridge` instead; one that also has
``send_payloads(keys, msgtype, payloads)`` (one message to many vehicles,
as numpy payload rows) gets the setpoints that way. A poll may also hand
out ``(None, wire.Rows)``: many vehicles' messages of one kind at once,
``Rows.index`` saying whose (the vehicle index: agent - 1; UdpLinks does so
for LOCAL_POSITION_NED).
"""

from __future__ import annotations

import selectors
import socket
from collections import Counter

import numpy as np

from .px4 import AUTOPILOT_PX4
from .wire import Decoder, Outbox, Packer, Rows, Signing, mavlink2, pack_blocks

MAX_DATAGRAM = 1400  # bytes of MAVLink frames per UDP datagram
#: What the bridge reads: HEARTBEAT, SYS_STATUS, LOCAL_POSITION_NED, TIMESYNC, COMMAND_ACK,
#: HOME_POSITION, EXTENDED_SYS_STATE, STATUSTEXT. Other telemetry is skipped undecoded.
BRIDGE_MESSAGES = frozenset({0, 1, 32, 77, 111, 242, 245, 253})
#: Read as light records (wire.light_type: the fields as attributes, no pymavlink
#: object): LOCAL_POSITION_NED, every vehicle's at 30 Hz.
BRIDGE_LIGHT = frozenset({32})
#: Read as numpy rows for all vehicles at once (wire.Rows) where a datagram
#: allows it (whole unsigned frames): LOCAL_POSITION_NED.
BRIDGE_ROWS = frozenset({32})
#: Datagrams read per socket per poll: sending on time comes before reading
#: every telemetry packet (the kernel drops what a slow reader leaves).
POLL_BUDGET = 256
#: Ports PX4's start-up script gives its first instances (the rest share the last).
PX4_PORTS = 10


class UdpLinks:
    def __init__(self, host: str, port: int, vehicles: int, shared_port: bool = False,
                 per_link: int = 250, signing_key: bytes | None = None, sysid: int = 255,
                 compid: int = 190, wanted=BRIDGE_MESSAGES, light=BRIDGE_LIGHT, rows=BRIDGE_ROWS):
        if not 1 <= per_link <= 250:
            raise ValueError(f"per_link must be 1..250, got {per_link}")
        self.host, self.port, self.vehicles = host, port, vehicles
        self.shared_port, self.per_link = shared_port, per_link
        if not shared_port and vehicles > 250:
            raise ValueError(f"{vehicles} vehicles: system ids are 1..250 on one link; more "
                             "need shared ports (links of up to 250)")
        self.count = -(-vehicles // per_link) if shared_port else vehicles
        self.signing_key = signing_key
        self.wanted = None if wanted is None else set(wanted)
        self.light = frozenset(light)
        self.rows = frozenset(rows)
        # socket index and address -> (256,) bool: system ids heard there whose
        # messages pass (known, their peer that address), for rows at once
        self._passing: dict[tuple, np.ndarray] = {}
        self._destinations: dict = {}  # send_payloads' keys -> where they go (while peers stay)
        self.signing = Signing(signing_key) if signing_key else None
        self.packer = Packer(sysid, compid, self.signing)
        self.mav = self.packer.mav  # for *_encode
        self.socks: list[socket.socket] = []
        self.decoders: list[Decoder] = []
        self.peers: dict[tuple[int, int], tuple] = {}   # key -> (socket index, address)
        self.known: set | None = None                    # keys of the plan's vehicles
        self.outbox: dict[tuple[int, tuple], Outbox] = {}  # by peer: (socket index, address)
        self.stats: Counter[str] = Counter()
        self.selector = None

    def open(self) -> None:
        self.selector = selectors.DefaultSelector()
        for k in range(self.count):
            sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
            sock.setsockopt(socket.SOL_SOCKET, socket.SO_RCVBUF, 1 << 21)
            sock.setsockopt(socket.SOL_SOCKET, socket.SO_SNDBUF, 1 << 21)
            try:
                sock.bind((self.host, self.port + k))
            except OSError as error:
                sock.close()
                self.close()
                raise OSError(f"cannot listen on {self.host}:{self.port + k}: {error.strerror}") \
                    from None
            sock.setblocking(False)
            self.socks.append(sock)
            self.decoders.append(Decoder(Signing(self.signing_key) if self.signing_key else None,
                                         self.wanted, light=self.light, batch=self.rows))
            self.selector.register(sock, selectors.EVENT_READ, k)

    def expected(self, n: int) -> list[tuple[int, int]]:
        """Keys of agents 1..n: agent a is vehicle index a - 1 (system id a,
        or a's place in its link of shared ports). Traffic from other keys is
        dropped from now on."""
        if self.shared_port:
            keys = [((a - 1) // self.per_link, (a - 1) % self.per_link + 1) for a in range(1, n + 1)]
        else:
            keys = [(0, a) for a in range(1, n + 1)]
        self.known = set(keys)
        return keys

    def describe(self, key) -> str:
        peer = self.peers.get(key)
        if peer is not None:
            k = peer[0]
        else:  # where it should send: its link's port, or PX4's rule
            k = key[0] if self.shared_port else min(key[1] - 1, PX4_PORTS - 1)
        return f"system id {key[1]} on {self.host}:{self.port + k}"

    def send(self, key, msg) -> None:
        """Queue msg for vehicle key; queued frames leave, several per
        datagram, on the next flush() or poll()."""
        peer = self.peers.get(key)
        if peer is None:
            self.stats["unaddressed"] += 1
            return
        box = self.outbox.get(peer)
        if box is None:
            box = self.outbox[peer] = Outbox()
        box.add(self.packer.pack(msg))

    def send_payloads(self, keys, msgtype, payloads) -> None:
        """Queue one message of type `msgtype` per key, its payload a row of
        the (len(keys), size) uint8 `payloads` (wire layout: see
        wire.payload_dtype): the frames send() would queue, framed at once."""
        keys = tuple(keys)
        # Where each goes: the same every tick until a vehicle is heard at a new
        # address (peers grows or is rehomed), so worked out once for those.
        seen = (len(self.peers), self.stats["rehomed"])
        cached = self._destinations.get(keys)
        if cached is None or cached[0] != seen:
            peers = [self.peers.get(key) for key in keys]
            known = [k for k, peer in enumerate(peers) if peer is not None]
            number: dict = {}  # peer -> its group (first seen first)
            groups = np.array([number.setdefault(peers[k], len(number)) for k in known],
                              dtype=np.int64)
            cached = self._destinations[keys] = (seen, np.array(known, dtype=np.int64), groups,
                                                 list(number))
            if len(self._destinations) > 8:
                self._destinations.pop(next(iter(self._destinations)))
        _, known, groups, by_number = cached
        if len(known) < len(keys):
            self.stats["unaddressed"] += len(keys) - len(known)
            payloads = payloads[known]
        for g, data, lengths in pack_blocks(msgtype.id, msgtype.crc_extra, payloads, [self.packer],
                                            np.zeros(len(known), dtype=int), groups=groups):
            peer = by_number[g]
            box = self.outbox.get(peer)
            if box is None:
                box = self.outbox[peer] = Outbox()
            box.add_block(data, lengths)

    def flush(self) -> None:
        for (k, addr), box in self.outbox.items():
            for datagram in box.datagrams(MAX_DATAGRAM):
                try:
                    self.socks[k].sendto(datagram, addr)
                    self.stats["sent"] += 1
                except (BlockingIOError, OSError):
                    self.stats["send_errors"] += 1
        self.outbox.clear()

    def poll(self, timeout_s: float) -> list:
        self.flush()
        out = []
        rows: dict[int, list] = {}  # message id -> Rows read at once (Decoder.take_rows), each socket's
        for skey, _ in self.selector.select(max(0.0, timeout_s)):
            k = skey.data
            sock, decoder = self.socks[k], self.decoders[k]
            addrs = []  # of each datagram decoded
            for _ in range(POLL_BUDGET):
                try:
                    data, addr = sock.recvfrom(4096)
                except (BlockingIOError, InterruptedError):
                    break
                except OSError:
                    continue
                addrs.append(addr)
                for msg in decoder.decode(data):
                    key = (k if self.shared_port else 0, msg.get_srcSystem())
                    if self.known is not None and key not in self.known:
                        self.stats["unknown_system"] += 1
                        continue
                    if msg.get_srcComponent() != 1:
                        self.stats["other_component"] += 1
                        continue
                    if msg.get_msgId() == 0 and msg.type == 6:  # MAV_TYPE_GCS
                        self.stats["gcs_heartbeat"] += 1
                        continue
                    peer = self.peers.setdefault(key, (k, addr))
                    if peer != (k, addr):
                        if (msg.get_msgId() == 0 and self._own_port(key, k, msg.autopilot)
                                and not self._own_port(key, peer[0], msg.autopilot)):
                            # Heard first elsewhere (PX4's GCS link sends every instance
                            # to 14550 too, inside PORT .. PORT + N - 1 when N > 10):
                            # its own port (PX4's rule, or one each) wins, once.
                            self.peers[key] = (k, addr)
                            self.stats["rehomed"] += 1
                            self._passing.clear()
                        else:
                            self.stats["duplicate_system"] += 1
                            continue
                    out.append((key, msg))
            for mid, batch in decoder.take_rows().items():
                rows.setdefault(mid, []).append(self._rows(k, addrs, batch))
        for mid, parts in rows.items():  # one for all sockets (a vehicle's are all on one)
            out.append((None, Rows(mid, *(np.concatenate(x) for x in list(zip(*parts))[1:]))))
        return out

    def _rows(self, k: int, addrs: list, rows: Rows) -> Rows:
        """The rows of socket k (from addrs[rows.datagram]) that poll's checks
        of one message pass (a known system id, component 1, heard from its
        peer), with their vehicle index; the others counted as those checks
        count them."""
        if all(a == addrs[0] for a in addrs):  # (one sender, as a rule)
            passing = self._passing.get((k, addrs[0]))
            if passing is None:
                passing = self._passing[(k, addrs[0])] = np.zeros(256, dtype=bool)
            ok = passing[rows.sysid] & (rows.compid == 1)
        else:
            ok = np.zeros(len(rows.sysid), dtype=bool)
        if not ok.all():  # a system id not seen here yet, or a row to count and drop
            link = k if self.shared_port else 0
            for r in np.flatnonzero(~ok).tolist():
                key, addr = (link, int(rows.sysid[r])), addrs[rows.datagram[r]]
                if self.known is not None and key not in self.known:
                    self.stats["unknown_system"] += 1
                elif rows.compid[r] != 1:
                    self.stats["other_component"] += 1
                elif self.peers.setdefault(key, (k, addr)) != (k, addr):
                    self.stats["duplicate_system"] += 1
                else:
                    ok[r] = True
                    self._passing.setdefault((k, addr), np.zeros(256, dtype=bool))[key[1]] = True
        sysid = rows.sysid[ok].astype(np.int64)
        index = (k * self.per_link if self.shared_port else 0) + sysid - 1
        return Rows(rows.msgid, rows.sysid[ok], rows.compid[ok], rows.fields[ok], index,
                    rows.datagram[ok])

    def _own_port(self, key, k: int, autopilot: int) -> bool:
        """Socket k is where vehicle key sends: with shared ports its link's;
        a PX4 by PX4's rule (PORT + min(i, 9)); others by that rule or one
        port each (PORT + i)."""
        if self.shared_port:
            return k == key[0]
        rule = min(key[1] - 1, PX4_PORTS - 1)
        return k == rule if autopilot == AUTOPILOT_PX4 else k in (key[1] - 1, rule)

    def traffic_stats(self) -> dict:
        """Datagrams sent and dropped traffic: unknown_system (not in the
        plan), other_component, gcs_heartbeat, duplicate_system (a second
        address for a system id), rehomed (a vehicle first heard off its own port,
        then on it: replies go there from then on), unaddressed (to a vehicle not
        yet heard)."""
        return dict(self.stats)

    def decode_stats(self) -> dict:
        total: Counter[str] = Counter()
        for d in self.decoders:
            total.update(d.stats)
        return dict(total)

    def close(self) -> None:
        if self.socks:
            self.flush()
        if self.selector is not None:
            self.selector.close()
        for s in self.socks:
            s.close()
        self.socks = []


__all__ = ["UdpLinks", "mavlink2"]
