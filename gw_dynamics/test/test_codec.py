"""The fast CDR codec against rclpy's own serialisation, for every gw_msgs type."""
import importlib

import numpy as np
import pytest
from rclpy.serialization import deserialize_message, serialize_message

from gw_dynamics.bag.codec import Codec, codec_for
from gw_dynamics.bag.msgdefs import MsgRegistry

REG = MsgRegistry()
GW_TYPES = sorted(p.stem for p in next(
    pr / 'share' / 'gw_msgs' / 'msg' for pr in REG.prefixes
    if (pr / 'share' / 'gw_msgs' / 'msg').is_dir()).glob('*.msg'))
FAST = [t for t in GW_TYPES if Codec('gw_msgs/' + t, REG).fast]
EXTRA = ['rosgraph_msgs/Clock', 'geometry_msgs/Quaternion', 'geometry_msgs/Vector3Stamped']


def msg_class(name):
    pkg, t = name.split('/')
    return getattr(importlib.import_module(f'{pkg}.msg'), t)


def fill(msg, rng, frame_id):
    """Random values in every field of an rclpy message (recursively)."""
    for fname, ftype in msg.get_fields_and_field_types().items():
        cur = getattr(msg, fname)
        if fname == 'frame_id':
            setattr(msg, fname, frame_id)
        elif fname == 'nanosec':
            setattr(msg, fname, int(rng.integers(0, 10**9)))
        elif hasattr(cur, 'get_fields_and_field_types'):
            fill(cur, rng, frame_id)
        elif isinstance(cur, list) and cur and hasattr(cur[0], 'get_fields_and_field_types'):
            for x in cur:
                fill(x, rng, frame_id)
        elif ftype.startswith('boolean'):
            if isinstance(cur, (list, np.ndarray)):
                setattr(msg, fname, [bool(rng.integers(2)) for _ in range(len(cur))])
            else:
                setattr(msg, fname, bool(rng.integers(2)))
        elif ftype.startswith('double') or ftype.startswith('float'):
            if isinstance(cur, np.ndarray):
                setattr(msg, fname, rng.normal(size=cur.shape) * 10.0 ** rng.integers(-12, 12))
            else:
                setattr(msg, fname, float(rng.normal()))
        elif 'int' in ftype or ftype in ('octet', 'char'):
            hi = {'uint8': 255, 'octet': 255, 'char': 255, 'uint16': 65535, 'int32': 2**31 - 1,
                  'uint32': 2**32 - 1, 'uint64': 2**63, 'int64': 2**62}.get(ftype.split('[')[0], 127)
            if isinstance(cur, np.ndarray):
                setattr(msg, fname, rng.integers(0, min(hi, 127), size=cur.shape).astype(cur.dtype))
            else:
                setattr(msg, fname, int(rng.integers(0, hi)))
        elif ftype == 'string':
            setattr(msg, fname, 'x' * int(rng.integers(0, 9)))
    return msg


def compare(rec, msg, path=''):
    for name in rec.dtype.names:
        if name.endswith('__len'):
            assert rec[name] == len(getattr(msg, name[:-5]).encode()) + 1
            continue
        a = rec[name]
        b = getattr(msg, name)
        if isinstance(b, str):
            assert a.decode() == b, path + name
        elif rec.dtype.fields[name][0].names:             # nested struct
            compare(a, b, path + name + '.')
        elif a.dtype.fields if hasattr(a, 'dtype') and a.dtype.fields else False:
            for i in range(len(b)):
                compare(a[i], b[i], f'{path}{name}[{i}].')
        elif isinstance(b, list) and b and hasattr(b[0], 'get_fields_and_field_types'):
            for i in range(len(b)):
                compare(a[i], b[i], f'{path}{name}[{i}].')
        else:
            np.testing.assert_array_equal(np.asarray(a), np.asarray(b), err_msg=path + name)


def set_from(rec, msg):
    """Copy an rclpy message's values into a codec record (strings come with the template)."""
    for name in rec.dtype.names:
        if name.endswith('__len'):
            continue
        b = getattr(msg, name)
        if isinstance(b, str):
            continue
        sub = rec.dtype.fields[name][0]
        if sub.names:
            set_from(rec[name], b)
        elif sub.subdtype is not None and sub.subdtype[0].names:
            for i in range(len(b)):
                set_from(rec[name][i], b[i])
        else:
            rec[name] = b


def resolve(msg, path):
    v = msg
    for p in path.split('.'):
        if p.endswith(']'):
            name, i = p[:-1].split('[')
            v = getattr(v, name)[int(i)]
        else:
            v = getattr(v, p)
    return v


@pytest.mark.parametrize('typename', ['gw_msgs/' + t for t in FAST] + EXTRA)
@pytest.mark.parametrize('frame_id', ['', 'J2000', 'abc', 'x' * 7])
def test_roundtrip_matches_rclpy(typename, frame_id):
    rng = np.random.default_rng(abs(hash((typename, frame_id))) % 2**32)
    cls = msg_class(typename)
    codec = codec_for(typename, REG)
    assert codec.fast
    for _ in range(5):
        msg = fill(cls(), rng, frame_id)
        wire = bytes(serialize_message(msg))
        stamp, fid, rec = codec.decode(wire)
        body_fields = [n for n in msg.get_fields_and_field_types() if n != 'header']
        names = [n for n in rec.dtype.names if not n.endswith('__len')]
        assert names == (body_fields if codec.has_header else list(msg.get_fields_and_field_types()))
        if codec.has_header:
            assert fid == frame_id
            assert stamp == msg.header.stamp.sec * 10**9 + msg.header.stamp.nanosec
        compare(rec, msg)
        strings = {p: resolve(msg, p) for p in codec.string_paths}
        body = codec.template(frame_id if codec.has_header else '', strings)
        set_from(body[0], msg)
        out = codec.encode(stamp, body, frame_id if codec.has_header else '')
        # Fast CDR leaves alignment padding uninitialised; the codec writes zeros there.
        pad = codec.padding_mask(frame_id if codec.has_header else '', strings)
        assert len(out) == len(wire) == len(pad)
        o, w = np.frombuffer(out, np.uint8), np.frombuffer(wire, np.uint8)
        np.testing.assert_array_equal(o[~pad], w[~pad], err_msg=f'{typename}: bytes differ')
        assert not o[pad].any()
        back = deserialize_message(out, cls)
        compare(rec, back)


def test_every_gw_type_is_fast():
    assert set(FAST) == set(GW_TYPES)
    assert not Codec('std_msgs/Float64MultiArray', REG).fast     # sequences go through rclpy


def test_strings_change_the_layout_and_are_checked():
    codec = codec_for('gw_msgs/NodeStatus', REG)
    cls = msg_class('gw_msgs/NodeStatus')
    for node in ('/sc_a/plant', '/a', ''):
        m = cls(node=node, topic='/t' * len(node), message='x', state=3, step=7)
        stamp, _, rec = codec.decode(bytes(serialize_message(m)))
        assert rec['node'].decode() == node and rec['step'] == 7 and rec['state'] == 3
    wire = bytearray(serialize_message(cls(node='/abc', message='hello')))
    wire[-2] = 0x7f                                   # corrupt the last string's length
    with pytest.raises(ValueError):
        codec.decode(bytes(wire[:-1]))


def test_template_applies_definition_defaults():
    body = codec_for('gw_msgs/SpacecraftTruth', REG).template('J2000')
    assert body[0]['q_bi']['w'] == 1.0 and body[0]['q_bi']['x'] == 0.0


def test_truncated_and_foreign_bytes_are_rejected():
    codec = codec_for('gw_msgs/MosaAngle', REG)
    wire = bytes(serialize_message(msg_class('gw_msgs/MosaAngle')()))
    with pytest.raises(ValueError, match='truncated'):
        codec.decode(wire[:-3])
    with pytest.raises(ValueError, match='CDR'):
        codec.decode(b'\x00\x00\x00\x00' + wire[4:])
