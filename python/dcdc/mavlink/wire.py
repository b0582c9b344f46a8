"""MAVLink 2 on the wire: framing of datagrams, the signature check, and
message packing, shared by the harness and the bridge.

pymavlink (its generated ``common`` dialect) packs and unpacks payloads and
checks CRCs. Framing and signing are done here, because pymavlink's parser
keeps a byte stream across datagrams (one truncated datagram can swallow the
next) and records a stream's signing timestamp *before* checking the
signature (one forged packet with a far-future timestamp then locks the
genuine sender out). Here the signature is verified first, as the MAVLink C
library does, and only a verified packet may advance a stream's timestamp.

Frames are built and checked here too, byte for byte what pymavlink
makes and accepts (tests/test_mavlink_frames.py compares them): pymavlink
computes its CRC one byte at a time in Python and builds a message object
and a header object per frame, which at show scale (a thousand vehicles,
about 200,000 frames per simulated second) was most of a flight's time.
:func:`x25crc` runs at C speed, :meth:`Packer.frame` frames a packed
payload without a message object, :meth:`Packer.frames` frames many
payloads of one message at once (numpy rows, e.g. one stream for every
vehicle; their CRCs in one table gather, :func:`x25crc_rows`), and the
:class:`Decoder` checks the CRC itself and unpacks array-free messages
without pymavlink's generic path. :func:`pack_blocks` leaves such frames
back to back, one block per destination, and an :class:`Outbox` cuts what
is queued for one destination into datagrams (the harness and the bridge
both send through one), so a thousand frames are never a thousand Python
objects.
"""

from __future__ import annotations

import binascii
import hashlib
import hmac
import os
import struct
import time
from collections import Counter
from pathlib import Path as FilePath
from collections import namedtuple
from typing import NamedTuple

os.environ.setdefault("MAVLINK20", "1")  # before anything imports mavutil

import numpy as np  # noqa: E402
from pymavlink.dialects.v20 import common as mavlink2  # noqa: E402

MAGIC_V1 = 0xFE
MAGIC_V2 = 0xFD
SIGNATURE_LEN = 13
IFLAG_SIGNED = 0x01
_SIGNING_EPOCH = 1420070400  # 2015-01-01 00:00:00 UTC
_NEW_STREAM_WINDOW = 6_000_000  # 60 s in 10 us units, as the C library


#: Each byte bit-reversed (bytes.translate table).
_REVERSED = bytes(int(f"{b:08b}"[::-1], 2) for b in range(256))
_HEADER_V2 = struct.Struct("<BBBBBBBHB")
_CRC = struct.Struct("<H")
_SIGN_TAIL = struct.Struct("<BQ")


def x25crc(data: bytes, crc_extra: int | None = None) -> int:
    """MAVLink's checksum (CRC-16/MCRF4XX, "X.25") of data, then crc_extra.

    MCRF4XX is the bit-reflected form of CRC-16/CCITT with initial value
    0xFFFF, so it is ``binascii.crc_hqx`` (CCITT, unreflected) of the
    bit-reversed bytes, bit-reversed: one pass in C instead of pymavlink's
    loop over the bytes in Python."""
    if crc_extra is not None:
        data = data + bytes((crc_extra,))
    c = binascii.crc_hqx(data.translate(_REVERSED), 0xFFFF)
    return _REVERSED[c >> 8] | _REVERSED[c & 0xFF] << 8


def _crc_tables(most: int) -> tuple[np.ndarray, np.ndarray]:
    """x25crc as a sum: the CRC is linear over GF(2) in its initial value and
    in each byte, so the CRC of m bytes is ``INIT[m]`` XOR, for each byte b
    followed by d more bytes, ``SHARE[d, b]``. Row ``most`` of SHARE is zero
    (the share of a byte past a row's end)."""
    table = np.zeros(256, dtype=np.uint16)  # one byte from 0: reflected CRC-CCITT, poly 0x8408
    for b in range(256):
        c = b
        for _ in range(8):
            c = (c >> 1) ^ 0x8408 if c & 1 else c >> 1
        table[b] = c
    share = np.zeros((most + 1, 256), dtype=np.uint16)
    share[0] = table
    init = np.zeros(most + 2, dtype=np.uint16)
    init[0] = 0xFFFF
    for d in range(1, most + 2):  # one more byte: c -> (c >> 8) ^ table[c & 0xFF]
        init[d] = (init[d - 1] >> 8) ^ table[init[d - 1] & 0xFF]
        if d < most:
            share[d] = (share[d - 1] >> 8) ^ table[share[d - 1] & 0xFF]
    return init, share


_CRC_MOST = 10 + 255 + 1  # bytes of a MAVLink 2 header and payload, and one more
_CRC_INIT, _CRC_SHARE = _crc_tables(_CRC_MOST)
_CRC_SHARE_FLAT = _CRC_SHARE.ravel()


def x25crc_rows(rows: np.ndarray, lengths: np.ndarray, crc_extra: int) -> np.ndarray:
    """:func:`x25crc` of many byte strings at once: row r of the (M, W)
    uint8 `rows`, its first ``lengths[r]`` bytes, then `crc_extra`; (M,)
    uint16. One gather from a table instead of a call per row (``_crc_tables``)."""
    m, w = rows.shape
    lengths = np.asarray(lengths, dtype=np.int64)
    if m == 0:
        return np.zeros(0, dtype=np.uint16)
    if w >= _CRC_MOST or lengths.max() > w:
        raise ValueError(f"rows of {w} bytes (lengths up to {lengths.max()}): at most {_CRC_MOST - 1}")
    after = lengths[:, None] - np.arange(w)  # bytes after column j, the extra byte included
    after = np.where(after >= 1, after, _CRC_MOST)  # past the end: the zero row
    shares = _CRC_SHARE_FLAT.take(after * 256 + rows)
    return (np.bitwise_xor.reduce(shares, axis=1) ^ _CRC_INIT[lengths + 1]
            ^ _CRC_SHARE[0, crc_extra])


def _payload_only(mav, crc_extra, payload, force_mavlink1=False):
    """Stands in for a message's ``_pack`` so its ``pack`` returns the payload."""
    return payload


def signing_timestamp_now() -> int:
    """MAVLink signing time: 10 us units since 2015-01-01 UTC."""
    return int((time.time() - _SIGNING_EPOCH) * 100_000)


def key_from_passphrase(passphrase: str) -> bytes:
    """The 32-byte secret key MAVProxy derives from a passphrase (SHA-256)."""
    return hashlib.sha256(passphrase.encode("utf-8")).digest()


def load_key(path: str | FilePath) -> bytes:
    """A key file: 32 raw bytes, 64 hex digits, or a passphrase (one line,
    hashed with SHA-256 as MAVProxy's ``signing key PASSPHRASE``)."""
    path = FilePath(path)
    try:
        data = path.read_bytes()
    except OSError as error:
        raise ValueError(f"{path}: cannot read the signing key: {error.strerror}") from None
    if len(data) == 32:
        return data
    text = data.decode("utf-8", errors="strict").strip() if data else ""
    if not text:
        raise ValueError(f"{path}: the signing key file is empty")
    if len(text) == 64:
        try:
            return bytes.fromhex(text)
        except ValueError:
            pass
    return key_from_passphrase(text)


class Signing:
    """One end's signing state: its secret key, its outgoing link id and
    timestamp, and the last timestamp of every incoming (system, component,
    link) stream. ``verify`` returns None for an accepted frame or the reason
    it is rejected: 'unsigned', 'bad_signature', 'replay', 'stale'."""

    def __init__(self, key: bytes, link_id: int = 0, allow_unsigned: bool = False):
        if len(key) != 32:
            raise ValueError(f"signing key must be 32 bytes, got {len(key)}")
        self.key = bytes(key)
        self.link_id = link_id
        self.allow_unsigned = allow_unsigned
        self.timestamp = signing_timestamp_now()
        self.streams: dict[tuple[int, int, int], int] = {}
        self.rejected: Counter[str] = Counter()
        self.accepted = 0

    def verify(self, frame: bytes, sysid: int, compid: int) -> str | None:
        if frame[0] != MAGIC_V2 or not frame[2] & IFLAG_SIGNED:
            if self.allow_unsigned:
                return None
            return self._reject("unsigned")
        link_id = frame[-13]
        tstamp = int.from_bytes(frame[-12:-6], "little")
        expected = hashlib.sha256(self.key + frame[:-6]).digest()[:6]
        # The signature first: nothing from an unverified frame is trusted.
        if not hmac.compare_digest(expected, frame[-6:]):
            return self._reject("bad_signature")
        stream = (sysid, compid, link_id)
        last = self.streams.get(stream)
        if last is None:
            if tstamp + _NEW_STREAM_WINDOW < self.timestamp:
                return self._reject("stale")
        elif tstamp <= last:
            return self._reject("replay")
        self.streams[stream] = tstamp
        if tstamp > self.timestamp:
            self.timestamp = tstamp
        self.accepted += 1
        return None

    def _reject(self, reason: str) -> str:
        self.rejected[reason] += 1
        return reason

    def next_timestamp(self) -> int:
        """Timestamp for the next outgoing frame: never behind the clock,
        strictly increasing."""
        self.timestamp = max(self.timestamp + 1, signing_timestamp_now())
        return self.timestamp


class Packer:
    """Packs messages from one system/component (its own sequence number),
    signed with ``signing`` when given. The frames are pymavlink's, byte for
    byte (MAVLink 2, trailing zero bytes of the payload trimmed, the
    signature as pymavlink signs)."""

    def __init__(self, sysid: int, compid: int, signing: Signing | None = None, _seqs=None,
                 _row: int = 0):
        self.mav = mavlink2.MAVLink(None, srcSystem=sysid, srcComponent=compid)  # for *_encode
        self.sysid, self.compid = sysid, compid
        self.signing = signing
        # The sequence number: row _row of _seqs (a Packers' array), else its own.
        self._seqs, self._row = (np.zeros(1, dtype=np.int64), 0) if _seqs is None else (_seqs, _row)

    @property
    def seq(self) -> int:
        return int(self._seqs[self._row])

    @seq.setter
    def seq(self, value: int) -> None:
        self._seqs[self._row] = value

    def pack(self, msg) -> bytes:
        """A pymavlink message object, framed with this sender's next sequence number."""
        msg._pack = _payload_only  # its pack() packs the payload only (see _payload_only)
        try:
            payload = msg.pack(self.mav)
        finally:
            del msg._pack
        cls = type(msg)  # (not msg.id: STATUSTEXT has a field of that name)
        return self.frame(cls.id, cls.crc_extra, payload)

    def frame(self, msgid: int, crc_extra: int, payload: bytes) -> bytes:
        """One frame of a packed payload (the message's full wire layout)."""
        plen = len(payload.rstrip(b"\0")) or 1  # MAVLink 2 trims trailing zeros, keeps one byte
        signing = self.signing
        header = _HEADER_V2.pack(MAGIC_V2, plen, IFLAG_SIGNED if signing else 0, 0, self.seq,
                                 self.sysid, self.compid, msgid & 0xFFFF, msgid >> 16)
        self.seq = (self.seq + 1) & 0xFF
        frame = header + payload[:plen]
        frame += _CRC.pack(x25crc(frame[1:], crc_extra))
        if signing is not None:
            frame += _SIGN_TAIL.pack(signing.link_id, signing.next_timestamp())[:7]
            frame += hashlib.sha256(signing.key + frame).digest()[:6]
        return frame

    def frames(self, msgid: int, crc_extra: int, payloads: np.ndarray) -> list[bytes]:
        """Frames of (M, size) uint8 payload rows, in order, from this sender."""
        return pack_frames(msgid, crc_extra, payloads, [self], np.zeros(len(payloads), dtype=int))


class Packers:
    """Many senders (system id, component id, signing each), their sequence
    numbers in one array, so that pack_blocks frames for a thousand of them
    without a Python step per sender; ``packers[i]`` is sender i's Packer
    (which numbers its frames from the same array)."""

    def __init__(self, senders):
        senders = list(senders)  # (sysid, compid, signing or None) each
        self.seqs = np.zeros(len(senders), dtype=np.int64)
        self.sysids = np.array([s for s, _, _ in senders], dtype=np.uint8)
        self.compids = np.array([c for _, c, _ in senders], dtype=np.uint8)
        self.signed = np.array([g is not None for _, _, g in senders], dtype=bool)
        self._packers = [Packer(s, c, g, self.seqs, i) for i, (s, c, g) in enumerate(senders)]

    def __getitem__(self, i: int) -> Packer:
        return self._packers[i]

    def __len__(self) -> int:
        return len(self._packers)


def pack_frames(msgid: int, crc_extra: int, payloads: np.ndarray, packers, senders) -> list[bytes]:
    """Frames of many payloads of one message at once: row r of the (M,
    size) uint8 `payloads` from ``packers[senders[r]]``, each sender's
    sequence numbers consecutive in row order (as if each row were packed
    in turn with its sender's :meth:`Packer.frame`)."""
    if len(payloads) == 0:
        return []
    ((_, data, lengths),) = pack_blocks(msgid, crc_extra, payloads, packers, senders)
    ends = np.cumsum(lengths).tolist()
    return [data[a:b] for a, b in zip([0] + ends[:-1], ends)]


#: pack_blocks frames fewer rows than this one at a time (Packer.frame: numpy's
#: fixed cost is more than a few frames' own).
FRAME_ROWS_FROM = 32


def pack_blocks(msgid: int, crc_extra: int, payloads: np.ndarray, packers, senders,
                groups: np.ndarray | None = None) -> list[tuple[int, bytes, np.ndarray]]:
    """:func:`pack_frames`' frames as blocks, one per destination: for each
    distinct value g of `groups` (M,) int (default: all in one), ascending,
    ``(g, data, lengths)``: the frames of g's rows in row order, back to
    back in `data`, and their lengths (for an :class:`Outbox`). Sequence
    numbers are counted in row order over all rows, as pack_frames."""
    m = len(payloads)
    if m == 0:
        return []
    if m < FRAME_ROWS_FROM:  # a few: each by its Packer.frame (the same bytes, without numpy's cost)
        frames = [packers[s].frame(msgid, crc_extra, row.tobytes())
                  for s, row in zip(np.asarray(senders).tolist(), payloads)]
        keys = [0] * m if groups is None else np.asarray(groups).tolist()
        out = {}
        for g, frame in zip(keys, frames):
            out.setdefault(g, []).append(frame)
        return [(g, b"".join(fs), np.array([len(f) for f in fs])) for g, fs in sorted(out.items())]
    buf, lengths = _frame_rows(msgid, crc_extra, payloads, packers, np.asarray(senders))
    if groups is None:
        return [(0, buf[np.arange(buf.shape[1]) < lengths[:, None]].tobytes(), lengths)]
    groups = np.asarray(groups)
    if m > 1 and np.any(groups[1:] < groups[:-1]):  # each destination's rows together, in order
        order = np.argsort(groups, kind="stable")
        buf, lengths, groups = buf[order], lengths[order], groups[order]
    data = buf[np.arange(buf.shape[1]) < lengths[:, None]].tobytes()  # every frame, back to back
    cuts = np.flatnonzero(np.diff(groups)) + 1
    starts, stops = np.r_[0, cuts].tolist(), np.r_[cuts, m].tolist()
    ends = np.r_[0, np.cumsum(lengths)].tolist()
    return [(g, data[ends[a]:ends[b]], lengths[a:b])
            for g, a, b in zip(groups[starts].tolist(), starts, stops)]


def _frame_rows(msgid: int, crc_extra: int, payloads: np.ndarray, packers, senders):
    """(buf, lengths): frame r of pack_frames in ``buf[r, :lengths[r]]``
    (header, trimmed payload, CRC, the signature of a signing sender).
    `packers`: a Packers, or a list of Packer."""
    m, size = payloads.shape
    # Trailing zeros trimmed: the length is up to the last nonzero byte (at least 1).
    nonzero = payloads != 0
    plen = np.where(nonzero.any(axis=1), size - np.argmax(nonzero[:, ::-1], axis=1), 1)
    # Sequence numbers: each sender's next, counted on in row order.
    unique, inverse, counts = np.unique(senders, return_inverse=True, return_counts=True)
    order = np.argsort(inverse, kind="stable")
    rank = np.empty(m, dtype=np.int64)
    rank[order] = np.arange(m) - np.repeat(np.cumsum(counts) - counts, counts)
    if isinstance(packers, Packers):
        base = packers.seqs[unique]
        packers.seqs[unique] = (base + counts) & 0xFF
        sysids, compids = packers.sysids[unique], packers.compids[unique]
        signed = packers.signed[unique]
    else:
        sending = [packers[u] for u in unique.tolist()]
        base = np.array([p.seq for p in sending], dtype=np.int64)
        for p, c in zip(sending, counts.tolist()):
            p.seq = (p.seq + c) & 0xFF
        sysids = np.array([p.sysid for p in sending], dtype=np.uint8)
        compids = np.array([p.compid for p in sending], dtype=np.uint8)
        signed = np.array([p.signing is not None for p in sending])
    seqs = (base[inverse] + rank) & 0xFF
    buf = np.zeros((m, 10 + size + 2 + (SIGNATURE_LEN if signed.any() else 0)), dtype=np.uint8)
    buf[:, 0] = MAGIC_V2
    buf[:, 1] = plen
    buf[:, 4] = seqs
    buf[:, 5] = sysids[inverse]
    buf[:, 6] = compids[inverse]
    buf[:, 7], buf[:, 8], buf[:, 9] = msgid & 0xFF, (msgid >> 8) & 0xFF, msgid >> 16
    buf[:, 10:10 + size] = payloads
    if signed.any():
        buf[:, 2] = np.where(signed[inverse], IFLAG_SIGNED, 0)
    ends = 10 + plen
    crc = x25crc_rows(buf[:, 1:10 + size], ends - 1, crc_extra)
    r = np.arange(m)
    buf[r, ends], buf[r, ends + 1] = crc & 0xFF, crc >> 8
    lengths = ends + 2
    if signed.any():
        for k in np.flatnonzero(signed[inverse]).tolist():
            signing = packers[int(unique[inverse[k]])].signing
            n = int(lengths[k])
            buf[k, n:n + 7] = np.frombuffer(
                _SIGN_TAIL.pack(signing.link_id, signing.next_timestamp())[:7], np.uint8)
            buf[k, n + 7:n + 13] = np.frombuffer(
                hashlib.sha256(signing.key + buf[k, :n + 7].tobytes()).digest()[:6], np.uint8)
            lengths[k] = n + SIGNATURE_LEN
    return buf, lengths


class Outbox:
    """Frames queued for one destination, sent several per datagram: as
    many whole frames as fit in `max_size` bytes (PX4 fills its UDP packets
    so), one frame alone if it is larger. Frames come one at a time
    (:meth:`add`) or as blocks of pack_blocks (:meth:`add_block`)."""

    __slots__ = ("_data", "_lengths", "_count")

    #: Below this many frames the datagrams are cut in Python, else with numpy (the same cuts).
    NUMPY_FROM = 64

    def __init__(self):
        self._data: list[bytes] = []
        self._lengths: list = []  # an int per frame added alone, an array per block
        self._count = 0

    def __len__(self) -> int:
        return self._count

    def add(self, frame: bytes) -> None:
        self._data.append(frame)
        self._lengths.append(len(frame))
        self._count += 1

    def add_block(self, data: bytes, lengths: np.ndarray) -> None:
        self._data.append(data)
        self._lengths.append(lengths)
        self._count += len(lengths)

    def datagrams(self, max_size: int) -> list[bytes]:
        """What is queued, in order, cut into datagrams; the outbox is then empty."""
        if not self._count:
            return []
        data = b"".join(self._data)
        parts = self._lengths
        count = self._count
        self._data, self._lengths, self._count = [], [], 0
        if len(data) <= max_size:  # (all in one)
            return [data]
        if count < self.NUMPY_FROM:
            lengths = [n for part in parts for n in ((part,) if isinstance(part, int) else part.tolist())]
            out, start, size = [], 0, 0
            for n in lengths:
                if size + n > max_size and size:
                    out.append(data[start:start + size])
                    start, size = start + size, 0
                size += n
            out.append(data[start:start + size])
            return out
        chunks, run = [], []  # the lengths as arrays: a run of single frames as one
        for part in parts:
            if isinstance(part, int):
                run.append(part)
            else:
                if run:
                    chunks.append(np.array(run))
                    run = []
                chunks.append(part)
        if run:
            chunks.append(np.array(run))
        ends_arr = np.cumsum(np.concatenate(chunks))
        ends = ends_arr.tolist()
        out, first, start = [], 0, 0
        while first < count:
            # the frames first..last-1: as many as fit, at least one
            last = max(first + 1, int(np.searchsorted(ends_arr, start + max_size, side="right")))
            stop = ends[last - 1]
            out.append(data[start:stop])
            first, start = last, stop
        return out


_DTYPES: dict = {}


def frame_dtype(msgtype) -> np.dtype:
    """The numpy dtype of a whole unsigned MAVLink 2 frame of a message
    whose payload is not trimmed: payload_dtype's fields where they are in
    the frame, and the sender's ``sysid`` and ``compid`` (header bytes 5
    and 6); Decoder.rows' records."""
    key = ("frame", msgtype.id)
    if key not in _DTYPES:
        payload = payload_dtype(msgtype)
        fields = {name: (payload.fields[name][0], 10 + payload.fields[name][1])
                  for name in payload.names}
        fields["sysid"], fields["compid"] = (np.dtype("u1"), 5), (np.dtype("u1"), 6)
        _DTYPES[key] = np.dtype({"names": list(fields), "formats": [f for f, _ in fields.values()],
                                 "offsets": [o for _, o in fields.values()],
                                 "itemsize": 12 + payload.itemsize})
    return _DTYPES[key]


def payload_dtype(msgtype) -> np.dtype:
    """The numpy dtype of a message's payload as it is on the wire (fields
    in wire order, little-endian, packed), for :func:`pack_frames` rows:
    ``np.zeros(m, payload_dtype(T)).view(np.uint8).reshape(m, -1)``."""
    if ("payload", msgtype.id) in _DTYPES:
        return _DTYPES[("payload", msgtype.id)]
    fmt = msgtype.unpacker.format
    fmt = fmt.decode() if isinstance(fmt, bytes) else fmt
    fields, k = [], 0
    for count, code in _struct_items(fmt.lstrip("<")):
        name = msgtype.ordered_fieldnames[k]
        k += 1
        kind = {"d": "<f8", "f": "<f4", "Q": "<u8", "q": "<i8", "I": "<u4", "i": "<i4",
                "H": "<u2", "h": "<i2", "B": "u1", "b": "i1", "s": "S", "c": "S1"}[code]
        if code == "s":
            fields.append((name, f"S{count}"))
        elif count > 1:
            fields.append((name, kind, (count,)))
        else:
            fields.append((name, kind))
    dtype = np.dtype(fields)
    if dtype.itemsize != msgtype.unpacker.size:
        raise ValueError(f"{msgtype.msgname}: payload layout {dtype} is not {fmt}")
    _DTYPES[("payload", msgtype.id)] = dtype
    return dtype


def _struct_items(fmt: str):
    count = ""
    for ch in fmt:
        if ch.isdigit():
            count += ch
        else:
            yield int(count or 1), ch
            count = ""


class Decoder:
    """Splits a datagram into MAVLink frames, checks each (length, CRC,
    signature) and decodes the good ones. ``stats`` counts every frame and
    every problem; ``bad_datagrams`` counts datagrams with at least one
    problem (bytes outside a frame, a truncated, corrupt, unknown or
    rejected frame). With ``wanted``, frames of other message ids are
    skipped without being checked (a ground station that reads few kinds).
    Frames of the ids in ``raw`` are checked the same way but handed out
    as :class:`RawFrame` (the payload undecoded), for a reader that decodes
    many of them at once; those in ``light`` as :func:`light_type` records
    (the fields as attributes, no pymavlink object: for the frequent ones);
    those in ``batch`` (array-free messages), in a datagram of whole
    unsigned MAVLink 2 frames with at least ROWS_FROM of them, are checked
    and counted the same but not handed out: they are kept, and
    :meth:`take_rows` decodes all kept since its last call at once, as
    :class:`Rows` (the telemetry of a thousand vehicles, a poll's datagrams
    in one numpy pass)."""

    #: Fewer frames than this in a datagram go one at a time (numpy's fixed
    #: cost is more than the per-frame cost of a few): whole, batch.
    ROWS_FROM = 16

    def __init__(self, signing: Signing | None = None, wanted: set[int] | None = None,
                 raw: frozenset[int] = frozenset(), light: frozenset[int] = frozenset(),
                 batch: frozenset[int] = frozenset()):
        self.mav = mavlink2.MAVLink(None)  # no key: signatures are checked here, first
        self.signing = signing
        self.wanted = wanted  # message ids to decode; others are skipped unread (None: all)
        self.raw = raw
        self.light = {mid: light_type(mavlink2.mavlink_map[mid]) for mid in light}
        self.raw = frozenset(raw) | frozenset(light)
        for mid in batch:
            if not _fast_decodable(mavlink2.mavlink_map[mid]):
                raise ValueError(f"{mavlink2.mavlink_map[mid].msgname} has arrays or strings: no rows")
        self.batch = frozenset(batch if wanted is None else set(batch) & set(wanted))
        self._decoded = 0                   # datagrams decoded since take_rows
        self._kept_data: list[bytes] = []   # those with frames kept for take_rows
        self._kept_number: list[int] = []   # their number among the decoded
        self._kept: dict[int, tuple[list[int], list[int]]] = {}  # id -> (which kept, frame start)
        self.stats: Counter[str] = Counter()
        self.bad_datagrams = 0
        self.datagrams = 0

    def whole(self, data: bytes, msgtype) -> int:
        """How many frames of msgtype a datagram is, when it is nothing but
        at least ROWS_FROM unsigned MAVLink 2 frames of that one message,
        each with its whole payload (none trimmed): checked as decode()
        checks them and counted the same; read them with :func:`rows_of`
        (the datagrams a ground station sends a thousand vehicles). 0 for
        any other datagram, or a bad frame in it: untouched, for decode."""
        size = msgtype.unpacker.size
        width = 12 + size
        n = len(data)
        if (self.signing is not None or n < self.ROWS_FROM * width or n % width
                or (self.wanted is not None and msgtype.id not in self.wanted)):
            return 0
        k = n // width
        mid = msgtype.id
        for offset, value in ((0, MAGIC_V2), (1, size), (2, 0), (7, mid & 0xFF), (8, (mid >> 8) & 0xFF),
                              (9, mid >> 16)):
            if data[offset::width] != bytes((value,)) * k:  # (each frame's header byte, at C speed)
                return 0
        if not _crcs_ok(data, range(0, n, width), width - 2, msgtype.crc_extra):
            return 0
        self.datagrams += 1
        self.stats["ok"] += k
        return k

    def decode(self, data: bytes) -> list:
        self.datagrams += 1
        self._decoded += 1
        if self.batch and self.signing is None:
            out = self._decode_batched(data)
            if out is not None:
                return out
        out: list = []
        if self._decode_frames(data, 0, len(data), out):
            self.bad_datagrams += 1
        return out

    def _decode_batched(self, data: bytes) -> list | None:
        """decode() of a datagram of whole, unsigned MAVLink 2 frames with at
        least ROWS_FROM of ``batch``: those checked, counted and kept for
        :meth:`take_rows`, the others decoded one at a time. None for any
        other datagram, or one with a bad frame of batch (for the
        frame-at-a-time path, which says what is wrong)."""
        n = len(data)
        if n < 13 * self.ROWS_FROM:  # (too short for that many frames)
            return None
        i, batch, wanted = 0, self.batch, self.wanted
        kept: dict[int, list[int]] = {}   # message id -> where its frames start
        others, skipped = [], 0
        while i < n:  # (a MAVLink 2 frame's length is in its second byte)
            if data[i] != MAGIC_V2 or n - i < 12 or data[i + 2]:
                return None
            mid = data[i + 7] | data[i + 8] << 8 | data[i + 9] << 16
            end = i + 12 + data[i + 1]
            if mid in batch:
                kept.setdefault(mid, []).append(i)
            elif wanted is not None and mid not in wanted:
                skipped += 1
            else:
                others.append((i, end))
            i = end
        if i != n or sum(map(len, kept.values())) < self.ROWS_FROM:
            return None
        for mid, starts in kept.items():
            size = mavlink2.mavlink_map[mid].unpacker.size
            if any(not 0 < data[at + 1] <= size for at in starts):
                return None
            if not _crcs_ok(data, starts, [10 + data[at + 1] for at in starts],
                            mavlink2.mavlink_map[mid].crc_extra):
                return None
        number = len(self._kept_data)
        self._kept_data.append(data)
        self._kept_number.append(self._decoded - 1)
        for mid, starts in kept.items():
            self.stats["ok"] += len(starts)
            where = self._kept.setdefault(mid, ([], []))
            where[0].extend([number] * len(starts))
            where[1].extend(starts)
        self.stats["skipped"] += skipped
        out: list = []
        bad = False
        for start, end in others:
            bad |= self._decode_frames(data, start, end, out)
        if bad:
            self.bad_datagrams += 1
        return out

    def take_rows(self) -> dict[int, Rows]:
        """The frames of ``batch`` kept since the last call, decoded at once:
        message id -> Rows, in the order they came, ``datagram`` saying which
        of the datagrams decoded since the last call (0, 1, ...) each came in."""
        self._decoded = 0
        if not self._kept_data:
            return {}
        sizes = [len(d) for d in self._kept_data]
        raw = np.frombuffer(b"".join(self._kept_data), np.uint8)
        base = np.r_[0, np.cumsum(sizes)[:-1]]
        number = np.array(self._kept_number, dtype=np.int64)
        out = {}
        for mid, (kept, starts) in self._kept.items():
            kept = np.array(kept, dtype=np.int64)
            out[mid] = _rows_at(raw, base[kept] + np.array(starts, dtype=np.int64),
                                mavlink2.mavlink_map[mid])._replace(datagram=number[kept])
        self._kept_data, self._kept_number, self._kept = [], [], {}
        return out

    def _decode_frames(self, data: bytes, i: int, n: int, out: list) -> bool:
        """Decode the frames of data[i:n] into out; True if any was bad."""
        bad = False
        while i < n:
            magic = data[i]
            if magic == MAGIC_V2:
                if n - i < 12:
                    self.stats["truncated"] += 1
                    bad = True
                    break
                mlen, iflags = data[i + 1], data[i + 2]
                total = 12 + mlen + (SIGNATURE_LEN if iflags & IFLAG_SIGNED else 0)
                if iflags & ~IFLAG_SIGNED:
                    self.stats["bad_flags"] += 1
                    bad = True
                    i += 1
                    continue
                sysid, compid = data[i + 5], data[i + 6]
                msgid = data[i + 7] | data[i + 8] << 8 | data[i + 9] << 16
            elif magic == MAGIC_V1:
                if n - i < 8:
                    self.stats["truncated"] += 1
                    bad = True
                    break
                mlen = data[i + 1]
                total = 8 + mlen
                sysid, compid, msgid = data[i + 3], data[i + 4], data[i + 5]
            else:
                self.stats["junk_bytes"] += 1
                bad = True
                i += 1
                continue
            if i + total > n:
                self.stats["truncated"] += 1
                bad = True
                break
            if self.wanted is not None and msgid not in self.wanted:
                self.stats["skipped"] += 1
                i += total
                continue
            frame = data[i:i + total]
            msgtype = mavlink2.mavlink_map.get(msgid)
            if msgtype is None:
                self.stats["unknown_id"] += 1
                bad = True
                i += total
                continue
            if mlen > msgtype.unpacker.size:
                self.stats["bad_length"] += 1
                bad = True
                i += 1
                continue
            try:
                if msgid in self.raw and magic == MAGIC_V2:
                    msg = self._raw(frame, msgtype, sysid, compid, mlen, total)
                    if msgid in self.light:
                        msg = self.light[msgid].from_raw(msg)
                else:
                    msg = self._decode(frame, msgtype, magic, mlen, total)
            except mavlink2.MAVError as error:
                self.stats["bad_crc" if "CRC" in str(error) else "bad_frame"] += 1
                bad = True
                i += 1  # resynchronise on the next magic byte
                continue
            except Exception:  # pymavlink raising something else on garbage
                self.stats["bad_frame"] += 1
                bad = True
                i += 1
                continue
            i += total
            if self.signing is not None:
                reason = self.signing.verify(frame, sysid, compid)
                if reason is not None:
                    self.stats[f"rejected_{reason}"] += 1
                    bad = True
                    continue
            self.stats["ok"] += 1
            out.append(msg)
        return bad

    def _raw(self, frame: bytes, msgtype, sysid: int, compid: int, mlen: int, total: int):
        end = total - 2 - (SIGNATURE_LEN if frame[2] & IFLAG_SIGNED else 0)
        crc = frame[end] | frame[end + 1] << 8
        if crc != x25crc(frame[1:end], msgtype.crc_extra) and not mavlink2.MAVLINK_IGNORE_CRC:
            raise mavlink2.MAVError(f"invalid MAVLink CRC in msgID {msgtype.id} 0x{crc:04x}")
        return RawFrame(msgtype.id, sysid, compid, frame[10:end])

    def _decode(self, frame: bytes, msgtype, magic: int, mlen: int, total: int):
        """pymavlink's decode of one whole frame: the same message object
        (fields, header, CRC, buffer), with the CRC computed at C speed and,
        for a message without arrays or strings, its fields unpacked here."""
        fast = _FAST_DECODE.get(msgtype.id)
        if magic != MAGIC_V2 or fast is None:
            return self.mav.decode(bytearray(frame))
        sig = SIGNATURE_LEN if frame[2] & IFLAG_SIGNED else 0
        end = total - 2 - sig
        crc = frame[end] | frame[end + 1] << 8
        if crc != x25crc(frame[1:end], msgtype.crc_extra) and not mavlink2.MAVLINK_IGNORE_CRC:
            raise mavlink2.MAVError(f"invalid MAVLink CRC in msgID {msgtype.id} 0x{crc:04x}")
        size, orders = fast
        payload = frame[10:end]
        if mlen < size:
            payload += bytes(size - mlen)
        t = msgtype.unpacker.unpack(payload)
        m = msgtype(*[t[k] for k in orders])
        m._signed = False
        m._msgbuf = bytearray(frame)
        m._payload = frame[6:end]
        m._crc = crc
        m._header = mavlink2.MAVLink_header(msgtype.id, frame[2], frame[3], mlen, frame[4],
                                            frame[5], frame[6])
        return m


def _crcs_ok(data: bytes, starts, ends, crc_extra: int) -> bool:
    """Every frame's CRC right: the frames at `starts` of `data`, their CRC
    at `ends` (one for all, from each start, or one each) — one CRC call
    each on the datagram's bit-reversed bytes (x25crc without the reversals)."""
    if mavlink2.MAVLINK_IGNORE_CRC:
        return True
    flipped = data.translate(_REVERSED)
    extra = bytes((_REVERSED[crc_extra],))
    crc = binascii.crc_hqx
    if isinstance(ends, int):
        return all(crc(flipped[at + 1:at + ends] + extra, 0xFFFF)
                   == flipped[at + ends] << 8 | flipped[at + ends + 1] for at in starts)
    return all(crc(flipped[at + 1:at + end] + extra, 0xFFFF)
               == flipped[at + end] << 8 | flipped[at + end + 1] for at, end in zip(starts, ends))


def _rows_at(raw: np.ndarray, at: np.ndarray, msgtype) -> Rows:
    """The checked frames of msgtype starting at `at` in `raw` (uint8), decoded at once."""
    size = msgtype.unpacker.size
    mlen = raw[at + 1].astype(np.int64)
    cols = np.arange(size)
    payload = np.where(cols < mlen[:, None], raw[np.minimum(at[:, None] + 10 + cols, len(raw) - 1)],
                       0).astype(np.uint8)  # (trimmed zeros: zeros again)
    return Rows(msgtype.id, raw[at + 5], raw[at + 6], payload.view(payload_dtype(msgtype)).ravel())


def rows_of(datagrams: list[bytes], msgtype) -> np.ndarray:
    """The frames of datagrams Decoder.whole counted, as (M,) rows of frame_dtype(msgtype)."""
    return np.frombuffer(b"".join(datagrams), frame_dtype(msgtype))


class Rows(NamedTuple):
    """Frames of one message decoded at once (Decoder.take_rows), in the
    order they came: the senders' system and
    component ids (M,) uint8, the payloads' fields (M,) payload_dtype; and
    ``index`` (M,), a reader's own numbering of the senders, where it has
    one (UdpLinks: the vehicle's index)."""
    msgid: int
    sysid: np.ndarray
    compid: np.ndarray
    fields: np.ndarray
    index: np.ndarray | None = None
    datagram: np.ndarray | None = None  # (M,) which datagram of a take_rows each came in

    def get_msgId(self) -> int:
        return self.msgid


def last_of_each(values: np.ndarray):
    """(the distinct values, ascending; the position of each one's last occurrence)."""
    u, first_from_end = np.unique(values[::-1], return_index=True)
    return u, len(values) - 1 - first_from_end


class RawFrame(NamedTuple):
    """A checked frame whose payload is left to its reader: ``payload`` as
    received (MAVLink 2 trims trailing zero bytes: pad it to the message's
    size before unpacking)."""
    msgid: int
    sysid: int
    compid: int
    payload: bytes

    def get_msgId(self) -> int:
        return self.msgid

    def get_srcSystem(self) -> int:
        return self.sysid

    def get_srcComponent(self) -> int:
        return self.compid


_LIGHT_TYPES: dict = {}


def light_type(msgtype):
    """A record type for one array-free message: a named tuple of its fields
    (pymavlink's names, in its order) and the sender, with pymavlink's
    ``get_msgId``, ``get_srcSystem``, ``get_srcComponent`` and ``get_type``;
    ``from_raw(RawFrame)`` decodes one. About a fifth of the cost of a
    pymavlink message object."""
    if msgtype.id in _LIGHT_TYPES:
        return _LIGHT_TYPES[msgtype.id]
    if not _fast_decodable(msgtype):
        raise ValueError(f"{msgtype.msgname} has arrays or strings: no light record")
    base = namedtuple(f"Light_{msgtype.msgname}", list(msgtype.fieldnames)
                      + ["mavlink_src_system", "mavlink_src_component"])
    unpack = msgtype.unpacker.unpack
    size = msgtype.unpacker.size
    orders = list(msgtype.orders)

    class Light(base):
        __slots__ = ()
        id = msgtype.id
        msgname = msgtype.msgname

        @classmethod
        def from_raw(cls, raw):
            p = raw.payload
            t = unpack(p if len(p) == size else p.ljust(size, b"\0"))
            return cls._make([t[k] for k in orders] + [raw.sysid, raw.compid])

        def get_msgId(self) -> int:
            return msgtype.id

        def get_type(self) -> str:
            return msgtype.msgname

        def get_srcSystem(self) -> int:
            return self.mavlink_src_system

        def get_srcComponent(self) -> int:
            return self.mavlink_src_component

    Light.__name__ = Light.__qualname__ = base.__name__
    _LIGHT_TYPES[msgtype.id] = Light
    return Light


def _fast_decodable(msgtype) -> bool:
    return (sum(msgtype.lengths) == len(msgtype.lengths)
            and not any(t.startswith("char") for t in msgtype.fieldtypes))


#: message id -> (payload size, field order) for the messages decoded without pymavlink's path.
_FAST_DECODE = {mid: (t.unpacker.size, list(t.orders)) for mid, t in mavlink2.mavlink_map.items()
                if _fast_decodable(t)}
