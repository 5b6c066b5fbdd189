"""Hardware-in-the-loop server: the simulated rig behind the UDP frame protocol (doc/udp.md).

``hil`` serves :class:`~.core.hardware.SimulatedRig`, built from params files as the plant node
builds it, to a controller using the ``udp`` hardware component (or anything speaking the
protocol). At tick n it reads the sensors, sends frame n, then advances the plant one period with
the command for tick n. ``lockstep``: each period waits for its command, so the plant is bit for
bit the in-process rig's; ``clock``: absolute deadlines n·T from the hello, and a watchdog nulls
the valve after ``--timeout`` s without a command. No ROS import.

    hil --params-file config/scenarios/nominal.yaml --mode lockstep --bind 127.0.0.1:50320
"""

from __future__ import annotations

import argparse
import math
import os
import select
import signal
import socket
import sys
import threading
import time
from collections import deque

from ..core.config import CommonParams, build_groups, layered_params
from ..core.hardware import SimulatedRig
from ..core.lines import LineParams
from ..core.rig import PlantParams, SensorParams
from ..core.spec import ParamError
from ..core.timebase import NS, sample_stamp_ns
from ..realtime import grant_realtime
from ..hardware.udp import (FLAG_ENABLE, STATUS_ENABLED, STATUS_WATCHDOG, CommandFrame, FrameError,
                           MeasurementFrame, RECEIVE_BUFFER, decode_command, encode_measurement,
                           resolve)

DEFAULT_BIND = '127.0.0.1:50320'
#: clock mode: the last part of a period waited by spinning, not sleeping [ns]
SPIN_NS = 0
#: the longest a wait blocks before looking at the stop flag [s]
POLL = 0.05
#: how many command seqs are remembered, to tell a duplicate from an out-of-order one
SEQ_WINDOW = 4096


def build_rig(files=(), rate: float | None = None) -> tuple[SimulatedRig, float]:
    """The simulated rig of the plant node's parameter groups in ``files`` (layered; defaults if
    none), and its control rate [Hz] (``rate`` overrides control_rate)."""
    values = layered_params(list(files))['plant'] if files else {}
    g = build_groups('plant', values)
    rate = float(rate) if rate else g[CommonParams].control_rate
    return SimulatedRig(g[PlantParams], g[SensorParams], g[LineParams], 1.0 / rate), rate


class HilServer:
    """Serves one controller (the peer: the sender of the first ENABLE command) until it clears
    ENABLE, ``duration`` [s] of rig time passes (0: no limit), :meth:`stop`, or (lockstep) no
    command comes for ``lockstep_timeout`` [s]. The socket is bound at construction
    (``port``); :meth:`run` serves, in any thread."""

    def __init__(self, rig: SimulatedRig, rate: float, bind: str = DEFAULT_BIND,
                 mode: str = 'clock', timeout: float = 0.1, duration: float = 0.0,
                 lockstep_timeout: float = 10.0, resend: float = 0.5, port_file: str | None = None,
                 log=None, realtime: bool = False):
        if mode not in ('clock', 'lockstep'):
            raise ValueError(f'mode {mode!r}: clock or lockstep')
        self.rig, self.rate, self.mode = rig, float(rate), mode
        self.realtime = realtime                    # clock: SCHED_FIFO and a CPU of its own
        self.timeout = timeout                      # clock: the watchdog [s]
        self.lockstep_timeout = lockstep_timeout    # lockstep: silence that ends the run [s]
        self.resend = resend                        # lockstep: frame sent again after [s]
        self.total = int(round(duration * self.rate))   # ticks to serve (0: no limit)
        self.log = log or (lambda text: print(text, flush=True))
        family, address = resolve(bind)
        self.sock = socket.socket(family, socket.SOCK_DGRAM)
        self.sock.setsockopt(socket.SOL_SOCKET, socket.SO_RCVBUF, RECEIVE_BUFFER)
        self.sock.bind(address)
        self.sock.setblocking(False)
        self.port = self.sock.getsockname()[1]
        if port_file:
            tmp = f'{port_file}.tmp'
            with open(tmp, 'w') as fh:
                fh.write(f'{self.port}\n')
            os.replace(tmp, port_file)      # whole or absent to a reader
        self._stop = threading.Event()
        self.peer = None                    # the controller's address (from the hello)
        self.disabled = False               # ENABLE cleared by the controller
        self.tick = 0                       # the next tick to serve
        self._pending: list[CommandFrame] = []   # accepted commands not acting yet
        self.acting = 0.0                   # the command acting [A]
        self.acting_tick = -1               # the tick its command was for
        self._newest_seq = -1
        self._seqs: deque = deque(maxlen=SEQ_WINDOW)
        self._seq_set: set[int] = set()
        self._last_command_ns = 0           # monotonic time of the last accepted command
        self.counts = dict(ticks=0, late_commands=0, commands_received=0,
                           commands_duplicated=0, commands_out_of_order=0, commands_stale=0,
                           datagrams_malformed=0, datagrams_ignored=0, watchdog_periods=0,
                           frames_resent=0, send_errors=0, overruns=0)
        self.end_reason = ''

    @classmethod
    def from_params(cls, files=(), rate: float | None = None, **kwargs) -> 'HilServer':
        rig, rate = build_rig(files, rate)
        return cls(rig, rate, **kwargs)

    def stop(self) -> None:
        """End the run at the next look (any thread, a signal handler)."""
        self._stop.set()

    # --- commands ---------------------------------------------------------------------------

    def _receive(self) -> bool:
        """Take every queued datagram; True if any came from the peer."""
        got = False
        while True:
            try:
                data, source = self.sock.recvfrom(2048)
            except (BlockingIOError, InterruptedError):
                return got
            except ConnectionRefusedError:
                continue        # an ICMP error from an earlier send
            got |= self._take(data, source)

    def _take(self, data: bytes, source) -> bool:
        c = self.counts
        try:
            cmd = decode_command(data)
        except FrameError:
            c['datagrams_malformed'] += 1
            return False
        if self.peer is None:
            if not cmd.flags & FLAG_ENABLE:
                c['datagrams_ignored'] += 1         # before the hello
                return False
            self.peer = source
        elif source != self.peer:
            c['datagrams_ignored'] += 1             # another controller
            return False
        c['commands_received'] += 1
        if cmd.seq <= self._newest_seq:
            c['commands_duplicated' if cmd.seq in self._seq_set else 'commands_out_of_order'] += 1
            return True
        self._newest_seq = cmd.seq
        if len(self._seqs) == self._seqs.maxlen:
            self._seq_set.discard(self._seqs[0])
        self._seqs.append(cmd.seq)
        self._seq_set.add(cmd.seq)
        if not cmd.flags & FLAG_ENABLE:
            self.disabled = True
            return True
        if not math.isfinite(cmd.current):
            c['datagrams_malformed'] += 1
            return True
        if cmd.tick < self.acting_tick:
            c['commands_stale'] += 1
            return True
        self._pending.append(cmd)
        self._last_command_ns = time.monotonic_ns()
        return True

    def _command_for(self, n: int) -> None:
        """The command acting over period n: the newest accepted one with tick <= n; none for
        tick n: a late command, the acting one held."""
        due = [cmd for cmd in self._pending if cmd.tick <= n]
        if due:
            cmd = max(due, key=lambda x: (x.tick, x.seq))
            self.acting, self.acting_tick = cmd.current, cmd.tick
            self._pending = [x for x in self._pending if x.tick > cmd.tick]
        if self.acting_tick != n:
            self.counts['late_commands'] += 1

    def _has_command(self, n: int) -> bool:
        """Lockstep: tick n's command has come (or a later one: tick n's never will)."""
        return any(cmd.tick >= n for cmd in self._pending)

    def _send(self, frame: bytes) -> None:
        try:
            self.sock.sendto(frame, self.peer)
        except OSError:
            self.counts['send_errors'] += 1     # the controller's silence then tells

    # --- waits ------------------------------------------------------------------------------

    def _wait(self, seconds: float) -> bool:
        """Block up to ``seconds`` for a datagram, then take what came; True if from the peer."""
        if seconds > 0.0:
            select.select([self.sock], [], [], min(seconds, POLL))
        return self._receive()

    def _wait_hello(self) -> bool:
        while self.peer is None:
            if self._stop.is_set():
                return False
            self._wait(POLL)
        return True

    def _wait_deadline(self, deadline_ns: int) -> None:
        """Clock: sleep to ``deadline_ns`` taking commands as they come, spin the last part."""
        while not (self._stop.is_set() or self.disabled):
            left = deadline_ns - time.monotonic_ns() - SPIN_NS
            if left <= 0:
                break
            self._wait(left / NS)
        while time.monotonic_ns() < deadline_ns:
            pass
        self._receive()

    def _wait_command(self, n: int, frame: bytes | None) -> bool:
        """Lockstep: wait for tick n's command, sending the last frame (n - 1) again every
        ``resend`` s (lost, it is new to the controller; if the command was lost, the repeat
        asks for it again); False after ``lockstep_timeout`` s without one."""
        start = last_send = time.monotonic()
        while not (self._has_command(n) or self.disabled or self._stop.is_set()):
            now = time.monotonic()
            if now - start >= self.lockstep_timeout:
                return False
            if now - last_send >= self.resend and frame is not None:
                self._send(frame)
                self.counts['frames_resent'] += 1
                last_send = now
            self._wait(min(self.lockstep_timeout - (now - start),
                           self.resend - (now - last_send)))
        return True

    # --- the run ----------------------------------------------------------------------------

    def run(self) -> str:
        """Serve; returns why it ended ('disabled', 'duration', 'stopped', 'silence'), and logs
        its figures."""
        wall = time.monotonic()
        try:
            self.end_reason = self._serve()
        finally:
            self.sock.close()
        self._report(time.monotonic() - wall)
        return self.end_reason

    def _serve(self) -> str:
        if not self._wait_hello():
            return 'stopped'
        clock = self.mode == 'clock'
        if clock and self.realtime:
            # a rig's clock is its own hardware: here SCHED_FIFO and a CPU apart from the rig's
            # control cycle (which takes the last), where the OS grants them
            self.log(f'hil: serving thread: {grant_realtime(70, "first")}')
        t0_ns = time.monotonic_ns()
        self._last_command_ns = t0_ns
        timeout_ns = int(self.timeout * NS)
        period_ns = NS / self.rate
        valve = 0.0             # what the valve got over the period that ended [A]
        watchdog = False
        rig, c = self.rig, self.counts
        frame = None            # the last frame sent
        n = 0
        while True:
            if self.disabled:
                return 'disabled'
            if self._stop.is_set():
                return 'stopped'
            if self.total and n >= self.total:
                return 'duration'
            if clock:
                deadline = t0_ns + sample_stamp_ns(n, self.rate)
                if time.monotonic_ns() - deadline > period_ns:
                    c['overruns'] += 1
                self._wait_deadline(deadline)
                if self.disabled or self._stop.is_set():
                    continue
                now = time.monotonic_ns()
                stamp = now - t0_ns
                tripped = now - self._last_command_ns > timeout_ns
                if tripped and not watchdog:
                    self.acting = 0.0       # nothing held over the silence
                watchdog = tripped
            else:
                # the command for tick n answers frame n - 1: one frame in flight
                if not self._wait_command(n, frame):
                    self.log(f'hil: no command for tick {n} in {self.lockstep_timeout:g} s: '
                             f'ending')
                    return 'silence'
                if self.disabled or self._stop.is_set():
                    continue
                stamp = sample_stamp_ns(n, self.rate)
            if clock:
                self._receive()         # (a command that came while it woke)
            m = rig.read()
            x, v = rig.truth()
            status = STATUS_WATCHDOG if watchdog else STATUS_ENABLED
            frame = encode_measurement(MeasurementFrame(
                n, stamp, m.position, m.p_b_abs, m.p_t_abs, m.p_s_abs, status,
                c['late_commands'], valve, x, v))
            self._send(frame)
            self._command_for(n)
            valve = 0.0 if watchdog else self.acting
            c['watchdog_periods'] += watchdog
            rig.write(valve)
            n += 1
            self.tick = c['ticks'] = n

    def _report(self, wall: float) -> None:
        c = self.counts
        why = {'disabled': 'the controller cleared ENABLE (valve at null)',
               'duration': 'the duration was served', 'stopped': 'stopped',
               'silence': 'no command came (lockstep)'}.get(self.end_reason, self.end_reason)
        self.log(f'hil: ended: {why}')
        self.log(f'hil: {c["ticks"]} ticks, {c["ticks"] / self.rate:.4f} s of rig time at '
                 f'{self.rate:g} Hz ({self.mode}), {wall:.3f} s wall')
        self.log(f'hil: late commands {c["late_commands"]}; commands received '
                 f'{c["commands_received"]}, duplicated {c["commands_duplicated"]}, out of order '
                 f'{c["commands_out_of_order"]}, stale {c["commands_stale"]}; malformed datagrams '
                 f'{c["datagrams_malformed"]}, ignored datagrams {c["datagrams_ignored"]}')
        self.log(f'hil: watchdog periods {c["watchdog_periods"]} '
                 f'({c["watchdog_periods"] / self.rate:.4f} s), frames resent '
                 f'{c["frames_resent"]}, send errors {c["send_errors"]}, overruns '
                 f'{c["overruns"]}')


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(prog='hil', description=__doc__.split('\n\n')[0])
    ap.add_argument('--bind', default=DEFAULT_BIND, help='HOST:PORT to serve on (port 0: any '
                    f'free port, see --port-file; default {DEFAULT_BIND})')
    ap.add_argument('--params-file', action='append', default=[], metavar='FILE',
                    help='params file (ROS layout; repeat to layer): the plant node\'s groups '
                    'describe the rig; defaults if none')
    ap.add_argument('--mode', choices=('clock', 'lockstep'), default='clock',
                    help='clock: periods on the wall clock, a watchdog; lockstep: each period '
                    'waits for its command (default clock)')
    ap.add_argument('--rate', type=float, default=None, help='control rate [Hz] (default: '
                    'control_rate of the params files)')
    ap.add_argument('--timeout', type=float, default=0.1, help='clock: watchdog [s] (default 0.1)')
    ap.add_argument('--lockstep-timeout', type=float, default=10.0, help='lockstep: silence [s] '
                    'that ends the run (default 10)')
    ap.add_argument('--duration', type=float, default=0.0, help='rig time to serve [s] (0: until '
                    'the controller clears ENABLE, or SIGINT)')
    ap.add_argument('--port-file', default=None, metavar='FILE', help='write the bound port here')
    ap.add_argument('--no-realtime', action='store_true', help='clock: do not ask for SCHED_FIFO '
                    'and the first CPU for the serving thread (asked for by default, as a rig\'s '
                    'own clock is its hardware\'s)')
    a = ap.parse_args(argv)
    for name in ('rate', 'timeout', 'lockstep_timeout'):
        value = getattr(a, name)
        if value is not None and not (math.isfinite(value) and value > 0.0):
            ap.error(f'--{name.replace("_", "-")} must be > 0')
    if not (math.isfinite(a.duration) and a.duration >= 0.0):
        ap.error('--duration must be >= 0')
    try:
        server = HilServer.from_params(a.params_file, a.rate, bind=a.bind, mode=a.mode,
                                       timeout=a.timeout, duration=a.duration,
                                       lockstep_timeout=a.lockstep_timeout,
                                       port_file=a.port_file, realtime=not a.no_realtime)
    except (ParamError, ValueError, OSError) as exc:
        print(f'hil: {exc}', file=sys.stderr)
        return 2
    for sig in (signal.SIGINT, signal.SIGTERM):
        signal.signal(sig, lambda *_: server.stop())
    host, port = server.sock.getsockname()[:2]
    print(f'hil: serving the simulated rig on {host}:{port} at {server.rate:g} Hz ({a.mode}); '
          f'waiting for the hello', flush=True)
    return 1 if server.run() == 'silence' else 0


if __name__ == '__main__':
    sys.exit(main())
