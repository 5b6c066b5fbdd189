"""A rig reached over UDP: the hardware component ``udp`` and its frame protocol.

Two fixed-size little-endian datagrams (the byte tables: doc/udp.md): the rig sends a
measurement frame (``EHM1``) each sample, numbered by its tick; the controller answers with a
command frame (``EHC1``) for the tick it acts from. :class:`UdpRig` is the controller's side
(``lead`` 1: the command written after reading tick n acts from tick n + 1); ``ehcascade_ros.tools.hil``
serves the simulated rig behind the same protocol. No ROS import.
"""

from __future__ import annotations

import math
import select
import socket
import struct
import time
from typing import NamedTuple

from ..core.hardware import Hardware, HardwareError, HardwareInfo
from ..core.sensors import Measurement
from ..core.spec import ParamError

MEASUREMENT_MAGIC = b'EHM1'
COMMAND_MAGIC = b'EHC1'
#: magic, tick, stamp_ns, position, p_b, p_t, p_s, status, late_commands, valve, true_position,
#: true_velocity
MEASUREMENT_FORMAT = '<4sQqddddIIddd'
#: magic, seq, tick, current, flags
COMMAND_FORMAT = '<4sQQdI'
MEASUREMENT_SIZE = struct.calcsize(MEASUREMENT_FORMAT)     # 84 bytes
COMMAND_SIZE = struct.calcsize(COMMAND_FORMAT)             # 32 bytes

# measurement status bits
STATUS_ENABLED = 1 << 0     # the valve follows commands
STATUS_WATCHDOG = 1 << 1    # no command within the rig's timeout: the valve at null
STATUS_FAULT = 1 << 2       # a fault the rig reports
# command flag bits
FLAG_ENABLE = 1 << 0

_MEASUREMENT = struct.Struct(MEASUREMENT_FORMAT)
_COMMAND = struct.Struct(COMMAND_FORMAT)

#: the receive buffer asked for [bytes] (the kernel caps it at net.core.rmem_max)
RECEIVE_BUFFER = 4 * 1024 * 1024
#: how many ticks back a lost tick is remembered (a late arrival of it is out of order, not new)
MISSING_WINDOW = 4096
#: [s] until the first frame, the hello is sent again this often
HELLO_EVERY = 0.1


class FrameError(ValueError):
    """A datagram that is not a frame of the protocol (wrong size or magic)."""


class MeasurementFrame(NamedTuple):
    """One sample of the rig (rig -> controller)."""
    tick: int               # the rig's sample index (0 at the first sample; the sequence number)
    stamp_ns: int           # the rig's clock at the sample [ns]
    position: float         # LVDT [m]
    p_b: float              # bottom-chamber pressure, absolute [Pa]
    p_t: float              # top-chamber pressure, absolute [Pa]
    p_s: float              # supply-port pressure, absolute [Pa] (NaN: none fitted)
    status: int             # STATUS_* bits
    late_commands: int      # ticks whose command had not arrived by the tick
    valve: float            # the current the valve got over the period that ended here [A]
    true_position: float    # a simulation's truth [m] (NaN on a real rig)
    true_velocity: float    # a simulation's truth [m/s] (NaN on a real rig)


class CommandFrame(NamedTuple):
    """One valve command (controller -> rig)."""
    seq: int                # the command's own counter, strictly increasing from 0
    tick: int               # the rig tick from which it acts (until the next command acts)
    current: float          # valve current [A]
    flags: int              # FLAG_* bits


def encode_measurement(f: MeasurementFrame) -> bytes:
    return _MEASUREMENT.pack(MEASUREMENT_MAGIC, *f)


def encode_command(f: CommandFrame) -> bytes:
    return _COMMAND.pack(COMMAND_MAGIC, *f)


def _unpack(kind: str, st: struct.Struct, magic: bytes, data: bytes) -> tuple:
    if len(data) != st.size:
        raise FrameError(f'{kind} frame: {len(data)} bytes, expected {st.size}')
    fields = st.unpack(data)
    if fields[0] != magic:
        raise FrameError(f'{kind} frame: magic {fields[0]!r}, expected {magic!r}')
    return fields[1:]


def decode_measurement(data: bytes) -> MeasurementFrame:
    """A measurement frame; :class:`FrameError` for a wrong size or magic."""
    return MeasurementFrame(*_unpack('measurement', _MEASUREMENT, MEASUREMENT_MAGIC, data))


def decode_command(data: bytes) -> CommandFrame:
    """A command frame; :class:`FrameError` for a wrong size or magic."""
    return CommandFrame(*_unpack('command', _COMMAND, COMMAND_MAGIC, data))


def status_names(status: int) -> str:
    """The set bits of a status word by name ('none' if none)."""
    names = [n for bit, n in ((STATUS_ENABLED, 'ENABLED'), (STATUS_WATCHDOG, 'WATCHDOG'),
                              (STATUS_FAULT, 'FAULT')) if status & bit]
    other = status & ~(STATUS_ENABLED | STATUS_WATCHDOG | STATUS_FAULT)
    if other:
        names.append(f'0x{other:x}')
    return '|'.join(names) or 'none'


def split_address(text: str) -> tuple[str, int]:
    """'HOST:PORT' (or '[IPv6]:PORT') to (host, port); ValueError naming what is wrong."""
    host, sep, port = text.strip().rpartition(':')
    if not sep or not host:
        raise ValueError(f'{text!r} is not HOST:PORT')
    if host.startswith('[') and host.endswith(']'):
        host = host[1:-1]
    try:
        number = int(port)
    except ValueError:
        raise ValueError(f'{text!r}: port {port!r} is not a number') from None
    if not 0 <= number <= 65535:
        raise ValueError(f'{text!r}: port {number} is out of 0..65535')
    return host, number


def resolve(text: str, family: int = 0) -> tuple[int, tuple]:
    """(address family, socket address) of 'HOST:PORT' for a UDP socket."""
    host, port = split_address(text)
    try:
        info = socket.getaddrinfo(host, port, family, socket.SOCK_DGRAM)
    except socket.gaierror as exc:
        raise ValueError(f'{text!r}: {exc.strerror}') from None
    return info[0][0], info[0][4]


def boolean(text: str) -> bool:
    """'true'/'false' (and 1/0, yes/no, on/off) to a bool."""
    t = str(text).strip().lower()
    if t in ('true', '1', 'yes', 'on'):
        return True
    if t in ('false', '0', 'no', 'off'):
        return False
    raise ValueError('not true or false')


class UdpRig(Hardware):
    """The controller's side of the protocol: reads the rig's measurement frames, writes command
    frames.

    hardware_parameters: ``address`` (HOST:PORT of the rig, required), ``bind`` (local
    HOST:PORT, default 0.0.0.0:0), ``timeout`` [s] (real time, default 0.1) or
    ``lockstep_timeout`` [s] (lockstep, default 10): silence beyond it is a
    :class:`HardwareError`; ``connect_timeout`` [s] (default 10) for the first frame;
    ``supply_sensor`` (true/false, default false); ``catch_up`` [s] (default 0.02): a backlog
    of frames is used in order up to this long, older frames are dropped. The rig's FAULT, and its watchdog's firing,
    are a :class:`HardwareError` too."""

    lead = 1
    paced = True
    supply_sensor = False

    def configure(self, info: HardwareInfo) -> None:
        super().configure(info)
        self.address_text = info.parameter('address')
        family, self.address = self._resolve('address', self.address_text)
        bind_text = info.parameter('bind', '[::]:0' if family == socket.AF_INET6 else '0.0.0.0:0')
        _, bind = self._resolve('bind', bind_text, family)
        self.timeout = (info.parameter('lockstep_timeout', 10.0, float) if info.lockstep
                        else info.parameter('timeout', 0.1, float))
        if not (math.isfinite(self.timeout) and self.timeout > 0.0):
            name = 'lockstep_timeout' if info.lockstep else 'timeout'
            raise ParamError(f'hardware {info.name!r}: hardware parameter {name} must be > 0 s')
        self.supply_sensor = info.parameter('supply_sensor', False, boolean)
        catch_up = info.parameter('catch_up', 0.02, float)
        if not (math.isfinite(catch_up) and catch_up >= 0.0):
            raise ParamError(f'hardware {info.name!r}: hardware parameter catch_up must be >= 0 s')
        self.catch_up_ticks = max(1, int(round(catch_up * info.rate)))
        self._queue: dict[int, MeasurementFrame] = {}    # frames come, not used yet
        self.connect_timeout = info.parameter('connect_timeout', 10.0, float)
        if not (math.isfinite(self.connect_timeout) and self.connect_timeout > 0.0):
            raise ParamError(f'hardware {info.name!r}: hardware parameter connect_timeout must '
                             f'be > 0 s')
        self._sock = socket.socket(family, socket.SOCK_DGRAM)
        try:
            self._sock.setsockopt(socket.SOL_SOCKET, socket.SO_RCVBUF, RECEIVE_BUFFER)
            self._sock.bind(bind)
        except OSError as exc:
            self._sock.close()
            raise HardwareError(f'udp rig {self.address_text}: cannot bind {bind}: {exc}') from None
        self._sock.setblocking(False)
        self._seq = -1                  # the last command's seq
        self._last_tick = -1            # the last measurement used (-1: none yet)
        self._missing: set[int] = set()   # ticks skipped over, counted lost (the newest window)
        self.last_frame: MeasurementFrame | None = None
        self.valve_acting = math.nan    # the last frame's valve current [A]
        self.frames_received = 0
        self.frames_lost = 0
        self.frames_superseded = 0
        self.frames_duplicated = 0
        self.frames_out_of_order = 0
        self.frames_late = 0           # of those, ticks counted lost before their frame came
        self.frames_malformed = 0
        self.frames_foreign = 0         # datagrams from another address than the rig's
        self.commands_sent = 0
        self.commands_resent = 0        # lockstep: the last command again, for a repeated frame
        self._last_command: bytes | None = None
        self.nonfinite_currents = 0     # currents written as NaN/inf, sent as 0 A
        self._watchdog = False          # the last frame had WATCHDOG set

    def _resolve(self, name: str, text: str, family: int = 0) -> tuple[int, tuple]:
        try:
            return resolve(text, family)
        except ValueError as exc:
            raise ParamError(f'hardware {self.info.name!r}: hardware parameter {name}: '
                             f'{exc}') from None

    @property
    def local_address(self) -> tuple:
        """The bound (host, port)."""
        return self._sock.getsockname()

    # --- commands ---------------------------------------------------------------------------

    def _send(self, current: float, flags: int) -> None:
        self._seq += 1
        data = encode_command(CommandFrame(self._seq, self._last_tick + 1, current, flags))
        try:
            self._sock.sendto(data, self.address)
        except OSError as exc:
            raise HardwareError(f'udp rig {self.address_text}: sending command {self._seq} '
                                f'failed: {exc}') from None
        self._last_command = data
        self.commands_sent += 1

    def _resend(self) -> None:
        try:
            self._sock.sendto(self._last_command, self.address)
        except OSError:
            return              # the silence that follows is reported by read()
        self.commands_resent += 1

    def activate(self) -> None:
        """The hello: command 0 for tick 0, 0 A, ENABLE (after a deactivate: 0 A, ENABLE, the
        sequence going on)."""
        if not getattr(self, '_activated', False):
            self._seq, self._last_tick = -1, -1
            self._activated = True
        self._enabled = True
        self._send(0.0, FLAG_ENABLE)

    def write(self, current: float) -> None:
        if not math.isfinite(current):
            self.nonfinite_currents += 1
            current = 0.0
        self._send(float(current), FLAG_ENABLE)

    def on_error(self, reason: str) -> None:
        """0 A at once (the valve stays enabled: the cycle goes on reading)."""
        try:
            self._send(0.0, FLAG_ENABLE)
        except (HardwareError, AttributeError):
            pass        # the link may be what failed

    def deactivate(self) -> None:
        """0 A with ENABLE cleared, three times (a lossy link); once."""
        if getattr(self, '_sock', None) is None or not getattr(self, '_enabled', False):
            return
        self._enabled = False
        try:
            for _ in range(3):
                self._send(0.0, 0)
        except HardwareError:
            pass

    def cleanup(self) -> None:
        """The socket closed."""
        if getattr(self, '_sock', None) is not None:
            self._sock.close()
            self._sock = None

    # --- measurements -----------------------------------------------------------------------

    def _drain(self, fresh: dict) -> None:
        """Take every queued datagram: valid frames newer than the last used into ``fresh``
        (tick -> frame), the rest counted."""
        last = self._last_tick
        while True:
            try:
                data, source = self._sock.recvfrom(2048)
            except (BlockingIOError, InterruptedError):
                return
            except ConnectionRefusedError:
                continue        # an ICMP error from an earlier send: nothing to read
            if source[:2] != self.address[:2]:
                self.frames_foreign += 1
                continue
            try:
                f = decode_measurement(data)
            except FrameError:
                self.frames_malformed += 1
                continue
            self.frames_received += 1
            t = f.tick
            if t > last:
                if t in fresh:
                    self.frames_duplicated += 1
                else:
                    fresh[t] = f
            elif t in self._missing:            # a tick counted lost arrives late
                self._missing.discard(t)
                self.frames_lost -= 1
                self.frames_out_of_order += 1
                self.frames_late += 1
            elif t > last - MISSING_WINDOW:     # seen (used or superseded) before
                self.frames_duplicated += 1
                if t == last and self.info.lockstep and self._last_command is not None:
                    self._resend()      # lockstep: the rig asks again for the command
            else:
                self.frames_out_of_order += 1

    def read(self) -> Measurement:
        """The next frame (the oldest come; see ``catch_up``), waiting up to the timeout for one (for
        the first, up to ``connect_timeout``, the hello sent again every ``HELLO_EVERY`` s: the
        rig may come up after the controller)."""
        start = time.monotonic()
        first = self._last_tick < 0
        deadline = start + (self.connect_timeout if first else self.timeout)
        hello = start + HELLO_EVERY
        fresh = self._queue
        while True:
            self._drain(fresh)
            if fresh:
                break
            now = time.monotonic()
            left = deadline - now
            if left <= 0.0:
                raise HardwareError(self._silence(now - start))
            if first and now >= hello:
                self._send(0.0, FLAG_ENABLE)           # the hello again (tick 0, 0 A)
                hello = now + HELLO_EVERY
            select.select([self._sock], [], [], min(left, HELLO_EVERY) if first else left)
        # the oldest frame come (the controllers' estimators are designed for every sample: a
        # cycle behind works its backlog off in order), unless the backlog is more than
        # catch_up long: then the older frames are dropped (superseded)
        ticks = sorted(fresh)
        newest = ticks[-1]
        dropped = [t for t in ticks if t <= newest - self.catch_up_ticks]
        for t in dropped:
            del fresh[t]
        self.frames_superseded += len(dropped)
        tick = min(fresh)
        f = fresh.pop(tick)
        gap = tick - self._last_tick - 1 - len(dropped)     # ticks skipped, never received
        self.frames_lost += gap
        if gap:
            self._missing.update(t for t in range(max(self._last_tick + 1, tick - MISSING_WINDOW),
                                                  tick) if t not in fresh)
        if len(self._missing) > MISSING_WINDOW:
            self._missing = {t for t in self._missing if t > tick - MISSING_WINDOW}
        self._last_tick = tick
        self.last_frame = f
        self.valve_acting = f.valve
        if f.status & STATUS_FAULT:
            raise HardwareError(f'udp rig {self.address_text}: the rig reports FAULT at tick '
                                f'{tick} (status {status_names(f.status)})')
        watchdog = bool(f.status & STATUS_WATCHDOG)
        if watchdog and not self._watchdog:
            self._watchdog = True
            raise HardwareError(f'udp rig {self.address_text}: the rig\'s watchdog put the '
                                f'valve to null at tick {tick} (no command within its timeout)')
        self._watchdog = watchdog
        if self.supply_sensor and math.isnan(f.p_s):
            raise HardwareError(f'udp rig {self.address_text}: supply_sensor:=true but the rig '
                                f'reports no supply pressure (NaN) at tick {tick}')
        return Measurement(f.position, f.p_b, f.p_t, math.nan,
                           f.p_s if self.supply_sensor else math.nan, tick, f.stamp_ns)

    def _silence(self, waited: float) -> str:
        last = self._last_tick if self._last_tick >= 0 else 'none'
        extra = ''
        if self.frames_malformed or self.frames_foreign:
            extra = (f' ({self.frames_malformed} malformed datagrams, {self.frames_foreign} from '
                     f'other addresses)')
        return (f'udp rig {self.address_text}: no measurement frame for {waited:.3f} s (timeout '
                f'{self.timeout:g} s); last tick {last}{extra}')

    # --- reports ----------------------------------------------------------------------------

    def truth(self) -> tuple[float, float] | None:
        f = self.last_frame
        if f is None or not (math.isfinite(f.true_position) and math.isfinite(f.true_velocity)):
            return None
        return f.true_position, f.true_velocity

    def counters(self) -> dict:
        f = self.last_frame
        return dict(frames_received=self.frames_received, frames_lost=self.frames_lost,
                    frames_superseded=self.frames_superseded,
                    frames_duplicated=self.frames_duplicated,
                    frames_out_of_order=self.frames_out_of_order, frames_late=self.frames_late,
                    frames_malformed=self.frames_malformed, frames_foreign=self.frames_foreign,
                    commands_sent=self.commands_sent, commands_resent=self.commands_resent,
                    nonfinite_currents=self.nonfinite_currents,
                    rig_late_commands=f.late_commands if f is not None else 0,
                    rig_status=f.status if f is not None else 0)
