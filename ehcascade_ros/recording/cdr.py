"""CDR encoders for the composed rig's per-sample messages, with precompiled layouts.

Why not rclpy's ``serialize_message``: measured in the rig at 2 kHz it took about 38 µs a message
(it converts the Python message to C first), 0.3 ms of every 0.5 ms period for the eight messages
of a sample. Every per-sample message of one publisher has the same layout (constant frame_id and
joint names, arrays of constant length), so these encoders pack it with one precompiled
``struct.pack`` (a few µs). The bytes are checked against ``serialize_message`` in the tests, and
the recordings against an independent decoder.

Format: ROS 2's, XCDR1 little endian (encapsulation 00 01 00 00), each primitive aligned to its size
from the start of the payload (after the encapsulation), strings as a uint32 length counting the
closing NUL, sequences as a uint32 count and the elements.
"""

from __future__ import annotations

import struct

ENCAPSULATION = b'\x00\x01\x00\x00'


class Encoder:
    """A message layout: constants fixed once, values filled in per message (``encode``)."""

    def __init__(self):
        self._fmt = ['<']
        self._off = 0
        self._template: list = []

    def _put(self, code: str, value, align: int) -> 'Encoder':
        pad = (-self._off) % align
        if pad:
            self._fmt.append(f'{pad}x')
            self._off += pad
        self._fmt.append(code)
        self._off += struct.calcsize('<' + code)
        self._template.append(value)
        return self

    def value(self, code: str) -> 'Encoder':
        """A primitive filled in per message ('i', 'I', 'd')."""
        return self._put(code, None, struct.calcsize('<' + code))

    def const(self, code: str, v) -> 'Encoder':
        return self._put(code, v, struct.calcsize('<' + code))

    def string(self, text: str) -> 'Encoder':
        b = text.encode() + b'\x00'
        self.const('I', len(b))
        return self._put(f'{len(b)}s', b, 1)

    def stamp_header(self, frame_id: str) -> 'Encoder':
        """std_msgs/Header: stamp (sec, nanosec filled in), constant frame_id."""
        return self.value('i').value('I').string(frame_id)

    def doubles(self, n: int) -> 'Encoder':
        """A float64[] of constant length n, the values filled in."""
        self.const('I', n)
        for _ in range(n):
            self.value('d')
        return self

    def done(self) -> 'Encoder':
        """Compile: ``encode(*values)`` becomes one function that packs the values and the
        constants in layout order (generated, so no per-message list building)."""
        pack = struct.Struct(''.join(self._fmt)).pack
        n = sum(1 for t in self._template if t is None)
        params = [f'v{i}' for i in range(n)]
        args, consts, vi = [], {}, 0
        for i, t in enumerate(self._template):
            if t is None:
                args.append(params[vi])
                vi += 1
            else:
                consts[f'c{i}'] = t
                args.append(f'c{i}')
        src = f'def encode({", ".join(params)}):\n    return E + pack({", ".join(args)})\n'
        scope = dict(consts, E=ENCAPSULATION, pack=pack)
        exec(src, scope)       # noqa: S102 - the source is built above from names only
        self.encode = scope['encode']
        self.n_values = n
        return self

    def encode(self, *values) -> bytes:     # replaced by done()
        raise RuntimeError('Encoder.done() not called')


def fluid_pressure(frame_id: str) -> Encoder:
    """sensor_msgs/FluidPressure: encode(sec, nanosec, fluid_pressure, variance)."""
    return Encoder().stamp_header(frame_id).value('d').value('d').done()


def vector3_stamped(frame_id: str) -> Encoder:
    """geometry_msgs/Vector3Stamped: encode(sec, nanosec, x, y, z)."""
    return Encoder().stamp_header(frame_id).value('d').value('d').value('d').done()


def joint_state(frame_id: str, names, n_position: int, n_velocity: int, n_effort: int) -> Encoder:
    """sensor_msgs/JointState, constant names and array lengths: encode(sec, nanosec, *position,
    *velocity, *effort)."""
    e = Encoder().stamp_header(frame_id).const('I', len(names))
    for n in names:
        e.string(n)
    return e.doubles(n_position).doubles(n_velocity).doubles(n_effort).done()


def clock() -> Encoder:
    """rosgraph_msgs/Clock: encode(sec, nanosec)."""
    return Encoder().value('i').value('I').done()


def joint_trajectory(frame_id: str, joint: str, n_points: int) -> Encoder:
    """trajectory_msgs/JointTrajectory of one joint and n points, each with one position,
    velocity, acceleration and effort, no joint names per point: encode(sec, nanosec, then per
    point x, v, a, effort, tfs_sec, tfs_nanosec)."""
    e = Encoder().stamp_header(frame_id).const('I', 1).string(joint).const('I', n_points)
    for _ in range(n_points):
        e.doubles(1).doubles(1).doubles(1).doubles(1).value('i').value('I')
    return e.done()
