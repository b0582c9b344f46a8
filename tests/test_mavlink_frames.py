"""ENU <-> LOCAL_NED and geodetic conversions, both ways."""

import math

import numpy as np
import pytest

from dcdc.mavlink.frames import (GeoReference, LocalFrame, enu_to_ned, ned_to_enu, parse_reference,
                                 yaw_enu_to_ned, yaw_ned_to_enu)


def test_enu_to_ned_known_values_and_back():
    assert enu_to_ned([1.0, 2.0, 3.0]).tolist() == [2.0, 1.0, -3.0]
    assert ned_to_enu([2.0, 1.0, -3.0]).tolist() == [1.0, 2.0, 3.0]
    v = np.random.default_rng(1).normal(size=(5, 7, 3))
    np.testing.assert_array_equal(ned_to_enu(enu_to_ned(v)), v)
    np.testing.assert_array_equal(enu_to_ned(ned_to_enu(v)), v)


def test_yaw_conversion():
    assert yaw_enu_to_ned(0.0) == pytest.approx(math.pi / 2)      # facing east
    assert yaw_enu_to_ned(math.pi / 2) == pytest.approx(0.0)      # facing north
    assert yaw_ned_to_enu(math.pi) == pytest.approx(-math.pi / 2)  # facing south
    for y in np.linspace(-3, 3, 13):
        assert yaw_ned_to_enu(yaw_enu_to_ned(y)) == pytest.approx(y)


def test_local_frame_round_trip():
    frame = LocalFrame([10.0, -4.0, 0.5])
    p = np.array([12.0, -1.0, 10.5])
    local = frame.position_to_local(p)
    assert local.tolist() == [3.0, 2.0, -10.0]  # 3 m north, 2 m east, 10 m up
    np.testing.assert_allclose(frame.position_to_shared(local), p)


def test_geodetic_round_trip_and_scale():
    ref = GeoReference(47.397742, 8.545594, 488.0)
    p = np.array([[0.0, 0.0, 0.0], [1000.0, -2500.0, 30.0], [-3.0, 7.0, -1.0]])
    lla = ref.enu_to_geodetic(p)
    np.testing.assert_allclose(ref.geodetic_to_enu(lla), p, atol=1e-6)
    north = ref.enu_to_geodetic([0.0, 1000.0, 0.0])
    assert math.radians(north[0] - 47.397742) * 6371000.0 == pytest.approx(1000.0, rel=1e-6)
    assert lla[1, 2] == pytest.approx(518.0)


def test_parse_reference_errors():
    assert parse_reference("1,2").alt_m == 0.0
    with pytest.raises(ValueError, match="LAT,LON"):
        parse_reference("1")
    with pytest.raises(ValueError, match="out of range"):
        parse_reference("95,0,0")


def test_frames_are_pymavlinks_byte_for_byte():
    """wire.Packer (one message), wire.pack_frames (many payload rows, several
    senders) and the Decoder's own checks agree with pymavlink: the same
    frames, signed and not, and the same decoded messages."""
    import os

    from dcdc.mavlink.wire import Decoder, Packer, Signing, mavlink2, pack_frames, payload_dtype

    mav = mavlink2.MAVLink(None)
    msgs = []
    for k in range(50):
        msgs += [mav.local_position_ned_encode(k, 1.5, -2.0, 0.0, 0.0, 0.0, 0.0),
                 mav.attitude_quaternion_encode(k, 1, 0, 0, 0, 0.1, 0.0, 0.0),
                 mav.heartbeat_encode(2, 12, 129, 393216, 4, 3),
                 mav.statustext_encode(4, b"hello world"),
                 mav.set_position_target_local_ned_encode(k, 3, 1, 1, 3072, 1, 2, 3, 0, 0, 0, 0, 0,
                                                          0, 0.5, 0),
                 mav.home_position_encode(1, 2, 3, 0, 0, 0, [1, 0, 0, 0], 0, 0, 0)]

    def reference(msgs, key=None, stamps=None):
        ref = mavlink2.MAVLink(None, srcSystem=7, srcComponent=1)
        out = []
        for k, m in enumerate(msgs):
            if key:
                ref.signing.secret_key, ref.signing.sign_outgoing = key, True
                ref.signing.link_id, ref.signing.timestamp = 0, stamps[k]
            out.append(m.pack(ref))
            ref.seq = (ref.seq + 1) % 256
        return out

    packer = Packer(7, 1)
    assert [packer.pack(m) for m in msgs] == reference(msgs)
    key = os.urandom(32)
    signing = Signing(key)
    packer, frames, stamps = Packer(7, 1, signing), [], []
    for m in msgs:
        frames.append(packer.pack(m))
        stamps.append(signing.timestamp)
    assert frames == reference(msgs, key, stamps)
    decoder = Decoder()
    for frame in reference(msgs):
        mine, theirs = decoder.decode(frame)[0], mav.decode(bytearray(frame))
        assert mine.to_dict() == theirs.to_dict()
        assert (mine.get_seq(), mine.get_crc(), bytes(mine.get_msgbuf())) == \
            (theirs.get_seq(), theirs.get_crc(), bytes(theirs.get_msgbuf()))
    T = mavlink2.MAVLink_local_position_ned_message
    for senders in (np.array([0, 1, 1, 4, 0, 2, 2, 2, 3]), np.array([0, 1, 1, 4, 0, 2, 2, 2, 3] * 5)):
        rows = np.zeros(len(senders), payload_dtype(T))  # (a few framed one at a time, many at once)
        rows["time_boot_ms"] = np.arange(len(senders)) * 1000
        rows["x"] = np.linspace(-1, 1, len(senders))
        batch = pack_frames(T.id, T.crc_extra, rows.view(np.uint8).reshape(len(senders), -1),
                            [Packer(s, 1) for s in range(1, 6)], senders)
        one = [Packer(s, 1) for s in range(1, 6)]
        assert batch == [one[s].pack(T(*(r[name].item() for name in T.fieldnames)))
                         for s, r in zip(senders.tolist(), rows)]


def test_crc_of_many_rows_is_x25crc_of_each():
    from dcdc.mavlink.wire import x25crc, x25crc_rows

    rng = np.random.default_rng(5)
    for width in (1, 7, 40, 63, 265):
        rows = rng.integers(0, 256, (60, width), dtype=np.uint8)
        lengths = rng.integers(0, width + 1, 60)
        extra = int(rng.integers(256))
        assert x25crc_rows(rows, lengths, extra).tolist() == \
            [x25crc(bytes(r[:n]), extra) for r, n in zip(rows, lengths)]


def test_frame_blocks_and_outbox_cut_datagrams_as_one_frame_at_a_time():
    """pack_blocks: each destination's frames are pack_frames' in row order,
    whatever the order of the destinations; an Outbox of single frames and
    blocks cuts the datagrams a frame-by-frame packer would (greedy, a frame
    too large alone), by its Python path and its numpy path."""
    from dcdc.mavlink.wire import (Outbox, Packer, Packers, Signing, mavlink2, pack_blocks, pack_frames,
                                   payload_dtype)

    rng = np.random.default_rng(9)
    T = mavlink2.MAVLink_local_position_ned_message
    rows = np.zeros(40, payload_dtype(T))
    rows["x"] = rng.normal(size=40)
    rows["vz"] = np.where(rng.random(40) < 0.5, 0.0, 1.0)  # some payloads trimmed
    payloads = rows.view(np.uint8).reshape(40, -1)
    senders = rng.integers(0, 3, 40)
    groups = rng.integers(0, 4, 40)

    for many in (40, 7):  # (many at once, a few one at a time)
        _blocks_as_frames(T, payloads[:many], senders[:many], groups[:many])

    def reference(frames, most):
        out, current = [], b""
        for f in frames:
            if current and len(current) + len(f) > most:
                out.append(current)
                current = b""
            current += f
        return out + [current]

    unsigned = pack_frames(T.id, T.crc_extra, payloads, [Packer(1, 1)], np.zeros(40, dtype=int))
    for count in (5, Outbox.NUMPY_FROM + 30):
        box, queued = Outbox(), []
        while len(queued) < count:
            if rng.random() < 0.5:
                k = int(rng.integers(1, 12))
                _, data, lengths = pack_blocks(T.id, T.crc_extra, payloads[:k], [Packer(1, 1)],
                                               np.zeros(k, dtype=int))[0]
                box.add_block(data, lengths)
                queued += pack_frames(T.id, T.crc_extra, payloads[:k], [Packer(1, 1)],
                                      np.zeros(k, dtype=int))
            else:
                frame = unsigned[int(rng.integers(40))] * int(rng.integers(1, 3))  # (one too large)
                box.add(frame)
                queued.append(frame)
        assert len(box) == len(queued)
        for most in (40, 200, 1400):
            again = Outbox()
            for f in queued:
                again.add(f)
            assert again.datagrams(most) == reference(queued, most)
        assert box.datagrams(1400) == reference(queued, 1400) and len(box) == 0


def _blocks_as_frames(T, payloads, senders, groups):
    """pack_frames' frames are each sender's Packer.frame in turn,
    pack_blocks' blocks are those frames per destination, and Packers frame
    as a list of Packer (signed senders, a number that wraps)."""
    from dcdc.mavlink.wire import Packer, Packers, Signing, pack_blocks, pack_frames

    def packers():
        signing = Signing(bytes(range(32)))
        signing.timestamp = 1 << 46  # ahead of the clock: the next ones are this + 1, + 2, ...
        return [Packer(1, 1), Packer(2, 1, signing), Packer(3, 1)]

    frames = pack_frames(T.id, T.crc_extra, payloads, packers(), senders)
    assert len({len(f) for f in frames}) > 2  # signed, unsigned, trimmed
    each = packers()  # one at a time, each by its sender
    assert frames == [each[s].frame(T.id, T.crc_extra, row.tobytes()) for s, row in zip(senders, payloads)]
    # The same senders with their numbers in one array (Packers, the harness's).
    listed, bank = packers(), Packers([(p.sysid, p.compid, p.signing) for p in packers()])
    for p in (listed[2], bank[2]):
        p.seq = 250  # (wraps)
    for _ in range(2):
        assert pack_frames(T.id, T.crc_extra, payloads, bank, senders) == \
            pack_frames(T.id, T.crc_extra, payloads, listed, senders)
    assert [p.seq for p in listed] == [bank[k].seq for k in range(3)] == bank.seqs.tolist()
    assert bank[1].pack(T(*[1] * 7)) == listed[1].pack(T(*[1] * 7))
    blocks = pack_blocks(T.id, T.crc_extra, payloads, packers(), senders, groups=groups)
    assert [g for g, _, _ in blocks] == sorted(set(groups.tolist()))
    for g, data, lengths in blocks:
        mine = [frames[r] for r in np.flatnonzero(groups == g)]
        assert data == b"".join(mine) and lengths.tolist() == [len(f) for f in mine]


def test_a_datagram_of_setpoints_read_whole_as_decode_reads_it():
    """Decoder.whole and rows_of: a datagram of 16 or more whole unsigned
    frames of one message gives decode()'s fields and the same counts; any
    other datagram (another message in it, a trimmed payload, a bad CRC,
    signed, too few) gives 0 and counts nothing."""
    from dcdc.mavlink.wire import Decoder, Packer, Signing, mavlink2, rows_of

    T = mavlink2.MAVLink_set_position_target_local_ned_message
    p = Packer(255, 190)

    def sp(k, frame=1):
        return p.pack(p.mav.set_position_target_local_ned_encode(k, k % 7 + 1, 1, frame, 3072, k, -k,
                                                                 2.5, 0, 0, 0, 0, 0, 0, 0.1 * k, 0))
    data = b"".join(sp(k) for k in range(20))
    more = b"".join(sp(k) for k in range(20, 36))
    decoder = Decoder()
    assert decoder.whole(data, T) == 20 and decoder.whole(more, T) == 16
    assert decoder.stats == {"ok": 36} and decoder.datagrams == 2
    rows = rows_of([data, more], T)
    msgs = Decoder().decode(data) + Decoder().decode(more)
    for row, msg in zip(rows, msgs, strict=True):
        assert [row[name].item() for name in T.fieldnames] == [getattr(msg, name) for name in T.fieldnames]
        assert (row["sysid"], row["compid"]) == (255, 190)
    bad = bytearray(data)
    bad[100] ^= 1
    hb = p.pack(p.mav.heartbeat_encode(6, 8, 0, 0, 4, 3))
    trimmed = sp(3, frame=0)  # coordinate_frame 0, the last byte: trimmed
    signed = Packer(255, 190, Signing(bytes(32)))
    signed_sp = signed.pack(signed.mav.set_position_target_local_ned_encode(1, 1, 1, 1, 3072, *[1.0] * 11))
    for other in (data + hb, hb + data, data[:-1], bytes(bad), data + trimmed, signed_sp * 20,
                  data[:63 * 15], b""):
        fresh = Decoder()
        assert fresh.whole(other, T) == 0 and not fresh.stats and fresh.datagrams == 0
    assert Decoder(Signing(bytes(32))).whole(data, T) == 0  # a signing decoder checks each


def test_telemetry_kept_and_read_at_once_as_decode_reads_it():
    """A Decoder's batch (LOCAL_POSITION_NED for the bridge): in datagrams
    of whole unsigned frames with 16 or more of them, they are checked,
    counted and kept, the others decoded in order, and take_rows reads all
    kept at once — the same fields, senders and counts as one at a time,
    and the datagram each came in; any other datagram decodes one at a time
    (a bad CRC among them counted as such)."""
    from dcdc.mavlink.wire import Decoder, Packer, mavlink2

    T = mavlink2.MAVLink_local_position_ned_message
    wanted = {0, 32, 253}
    senders = [Packer(s, 1) for s in (3, 4)]

    def datagram(count, first):
        frames = [senders[0].pack(senders[0].mav.heartbeat_encode(2, 12, 129, 393216, 4, 3))]
        for k in range(first, first + count):
            p = senders[k % 2]
            frames.append(p.pack(p.mav.local_position_ned_encode(k, 1.5 * k, -2.0, 0.0, 0.0, 0.0,
                                                                 0.0 if k % 3 else 1.0)))
            frames.append(p.pack(p.mav.attitude_quaternion_encode(k, 1, 0, 0, 0, 0.1, 0.0, 0.0)))
        frames.append(senders[1].pack(senders[1].mav.statustext_encode(4, b"hi")))
        return b"".join(frames)

    datagrams = [datagram(20, 0), datagram(5, 20), datagram(17, 25)]
    bad = bytearray(datagram(16, 42))
    bad[60] ^= 4  # in the second LOCAL_POSITION_NED
    datagrams.append(bytes(bad))
    mine, theirs = Decoder(wanted=wanted, batch=frozenset({32})), Decoder(wanted=wanted)
    out = [mine.decode(d) for d in datagrams]
    ref = [theirs.decode(d) for d in datagrams]
    assert mine.stats == theirs.stats and mine.bad_datagrams == theirs.bad_datagrams == 1
    assert [[m.get_msgId() for m in o] for o in out] == \
        [[0, 253], [m.get_msgId() for m in ref[1]], [0, 253], [m.get_msgId() for m in ref[3]]]
    rows = mine.take_rows()[32]
    kept = [m for k in (0, 2) for m in ref[k] if m.get_msgId() == 32]
    assert rows.datagram.tolist() == [0] * 20 + [2] * 17
    assert rows.sysid.tolist() == [m.get_srcSystem() for m in kept]
    for name in T.fieldnames:
        assert rows.fields[name].tolist() == [getattr(m, name) for m in kept]
    assert mine.take_rows() == {}
