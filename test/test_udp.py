"""The UDP rig (``ehcascade_ros.hardware.udp``) and the HIL server (``ehcascade_ros.tools.hil``), no ROS:
the frame codec; the lockstep HIL against the in-process simulated rig, bit for bit; the
component's handling of lost, duplicated, out-of-order and malformed frames, of silence and of
the end; the server's refusal of duplicated, out-of-order and stale commands; the clock mode's
watchdog; the executable. Everything on loopback; tests wait for frames and answers with
timeouts, never for a fixed time."""

import math
import select
import signal
import socket
import struct
import subprocess
import sys
import threading
import time
from contextlib import contextmanager
from pathlib import Path

import pytest

from ehcascade_ros.core.config import CommonParams, build_groups, layered_params
from ehcascade_ros.core.hardware import HardwareError, HardwareInfo, SimulatedRig
from ehcascade_ros.core.lines import LineParams
from ehcascade_ros.core.rig import PlantParams, SensorParams
from ehcascade_ros.core.spec import ParamError
from ehcascade_ros.core.timebase import sample_stamp_ns
from ehcascade_ros.hardware.udp import (COMMAND_SIZE, FLAG_ENABLE, MEASUREMENT_SIZE,
                                        STATUS_ENABLED, STATUS_FAULT, STATUS_WATCHDOG,
                                        CommandFrame, FrameError, MeasurementFrame, UdpRig,
                                        decode_command, decode_measurement, encode_command,
                                        encode_measurement)
from ehcascade_ros.tools.hil import HilServer

from helpers import CONFIG

REPO = Path(__file__).resolve().parents[1]
NAN = math.nan
WAIT = 5.0          # s: the longest any expected frame or answer may take to come


def bits(*values) -> bytes:
    """The float64 bit patterns (NaN compares by its bits)."""
    return struct.pack(f'<{len(values)}d', *values)


class Peer:
    """A raw UDP socket on loopback playing the rig or the controller."""

    def __init__(self):
        self.sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        self.sock.bind(('127.0.0.1', 0))
        self.port = self.sock.getsockname()[1]
        self.to = None          # where send() sends

    def send(self, data: bytes, to=None):
        self.sock.sendto(data, to or self.to)

    def receive(self, timeout: float = WAIT) -> bytes:
        ready, _, _ = select.select([self.sock], [], [], timeout)
        assert ready, f'nothing came in {timeout} s'
        data, source = self.sock.recvfrom(2048)
        self.to = self.to or source
        return data

    def frame(self, timeout: float = WAIT) -> MeasurementFrame:
        return decode_measurement(self.receive(timeout))

    def command(self, timeout: float = WAIT) -> CommandFrame:
        return decode_command(self.receive(timeout))

    def close(self):
        self.sock.close()


def measurement(tick, status=STATUS_ENABLED, **fields) -> bytes:
    """A crafted measurement frame: tick-dependent readings, the rest as given."""
    f = dict(tick=tick, stamp_ns=tick * 500_000, position=1e-3 * tick, p_b=2e6 + tick,
             p_t=1e6 - tick, p_s=21.1e6, status=status, late_commands=0, valve=1e-3 * tick,
             true_position=NAN, true_velocity=NAN)
    f.update(fields)
    return encode_measurement(MeasurementFrame(**f))


def command(seq, tick, current, flags=FLAG_ENABLE) -> bytes:
    return encode_command(CommandFrame(seq, tick, current, flags))


def udp_rig(port, lockstep=False, rate=2000.0, **parameters) -> UdpRig:
    hw = UdpRig()
    hw.configure(HardwareInfo('udp', rate, lockstep, dict(address=f'127.0.0.1:{port}',
                                                          bind='127.0.0.1:0', **parameters)))
    return hw


@contextmanager
def serving(server: HilServer):
    """The server running in a thread; stopped and joined at the end."""
    th = threading.Thread(target=server.run, name='hil', daemon=True)
    th.start()
    try:
        yield th
    finally:
        server.stop()
        th.join(WAIT)
        assert not th.is_alive(), 'the HIL server did not end'


# --- the codec -----------------------------------------------------------------------------------

def test_frames_round_trip():
    m = MeasurementFrame(2**64 - 1, -5, 0.0123, 2.1e7, 1.01325e5, NAN,
                         STATUS_ENABLED | STATUS_FAULT, 2**32 - 1, -0.05, math.inf, -0.25)
    data = encode_measurement(m)
    assert len(data) == MEASUREMENT_SIZE == 84 and data[:4] == b'EHM1'
    assert encode_measurement(decode_measurement(data)) == data
    back = decode_measurement(data)
    assert back[:5] == m[:5] and math.isnan(back.p_s) and back[6:] == m[6:]
    c = CommandFrame(7, 2**64 - 2, -0.0375, FLAG_ENABLE)
    data = encode_command(c)
    assert len(data) == COMMAND_SIZE == 32 and data[:4] == b'EHC1'
    assert decode_command(data) == c
    # little endian, at the documented offsets (doc/udp.md)
    assert struct.unpack_from('<Q', data, 4)[0] == 7 and struct.unpack_from('<d', data, 20)[0] \
        == -0.0375 and struct.unpack_from('<I', data, 28)[0] == FLAG_ENABLE
    assert struct.unpack_from('<I', encode_measurement(m), 52)[0] == STATUS_ENABLED | STATUS_FAULT


def test_decode_refuses_a_wrong_size_or_magic():
    good_m, good_c = measurement(3), command(1, 2, 0.01)
    with pytest.raises(FrameError, match='measurement frame: 83 bytes, expected 84'):
        decode_measurement(good_m[:-1])
    with pytest.raises(FrameError, match='measurement frame: 32 bytes'):
        decode_measurement(good_c)
    with pytest.raises(FrameError, match=r"magic b'EHC1', expected b'EHM1'"):
        decode_measurement(b'EHC1' + good_m[4:])
    with pytest.raises(FrameError, match='command frame: 84 bytes, expected 32'):
        decode_command(good_m)
    with pytest.raises(FrameError, match=r"command frame: magic b'EHM1'"):
        decode_command(b'EHM1' + good_c[4:])
    with pytest.raises(FrameError, match='0 bytes'):
        decode_command(b'')


# --- lockstep HIL = the in-process rig -----------------------------------------------------------

def law(m, k, rate, state):
    """A PI law on the LVDT to a 5 mm, 5 Hz sine, a little pressure damping and a dither [A]:
    any deterministic function of the readings does."""
    t = k / rate
    e = 0.005 * math.sin(2 * math.pi * 5.0 * t) - m.position
    state['i'] += e / rate
    u = 2.0 * e + 30.0 * state['i'] - 2e-10 * (m.p_b_abs - m.p_t_abs) \
        + 0.002 * math.sin(2 * math.pi * 37.0 * t)
    return max(-0.05, min(0.05, u))


def test_lockstep_hil_drives_the_in_process_rig_bit_for_bit(tmp_path):
    """A controller reading frame n and writing the command for tick n + 1 through ``udp`` drives
    exactly the plant of SimulatedRig stepped in process with the same law (read, then write the
    answer to the previous reading: one tick of lead), noisy filtered sensors included."""
    extra = tmp_path / 'rig.yaml'
    extra.write_text('plant:\n  ros__parameters:\n    sensor_seed: 7\n    supply_transducer: true\n'
                     '    initial_position: 0.002\n    pressure_noise: 5.0e+4\n')
    files = [CONFIG / 'scenarios' / 'nominal.yaml', extra]
    g = build_groups('plant', layered_params(files)['plant'])
    rate = g[CommonParams].control_rate
    assert g[SensorParams].lvdt_noise > 0 and g[SensorParams].pressure_noise > 0
    assert g[SensorParams].pressure_filter_frequency > 0 and g[SensorParams].sensor_seed == 7
    n = 2000

    sim = SimulatedRig(g[PlantParams], g[SensorParams], g[LineParams], 1.0 / rate)
    ref_rows, state = [], dict(i=0.0)
    u = 0.0             # the hello's 0 A acts over period 0
    valve = 0.0         # the current over the period that ended at the sample (frame 0: 0)
    for k in range(n):
        m = sim.read()
        ref_rows.append((bits(m.position, m.p_b_abs, m.p_t_abs, m.p_s_abs, m.velocity),
                         bits(*sim.truth()), bits(valve)))
        sim.write(u)
        valve, u = u, law(m, k, rate, state)

    server = HilServer.from_params(files, bind='127.0.0.1:0', mode='lockstep', log=lambda s: None)
    rows, state = [], dict(i=0.0)
    with serving(server) as th:
        hw = udp_rig(server.port, lockstep=True, rate=rate, supply_sensor='true',
                     lockstep_timeout='5')
        hw.activate()
        for k in range(n):
            m = hw.read()
            assert m.tick == k and m.stamp_ns == sample_stamp_ns(k, rate)
            rows.append((bits(m.position, m.p_b_abs, m.p_t_abs, m.p_s_abs, m.velocity),
                         bits(*hw.truth()), bits(hw.valve_acting)))
            hw.write(law(m, k, rate, state))
        hw.deactivate()
        hw.cleanup()
        th.join(WAIT)
    first = next((k for k in range(n) if rows[k] != ref_rows[k]), None)
    assert first is None, f'tick {first}: {rows[first]} != {ref_rows[first]}'
    assert server.end_reason == 'disabled'
    c = server.counts
    assert c['late_commands'] == 0 and c['commands_duplicated'] == c['commands_out_of_order'] == \
        c['commands_stale'] == c['datagrams_malformed'] == c['frames_resent'] == 0
    hc = hw.counters()
    assert hc['frames_received'] == n and hc['frames_lost'] == hc['frames_superseded'] == \
        hc['frames_duplicated'] == hc['frames_out_of_order'] == hc['frames_malformed'] == 0
    assert hc['commands_sent'] == n + 4 and hc['rig_late_commands'] == 0
    # the plant moved: the law did something
    assert max(abs(struct.unpack('<d', r[1][:8])[0] - 0.002) for r in rows) > 1e-3


# --- the component against a crafted rig --------------------------------------------------------

def test_udp_rig_uses_frames_in_order_drops_a_long_backlog_and_counts_the_others():
    rig = Peer()
    hw = udp_rig(rig.port, timeout='2.0', catch_up='0.0015')      # 3 ticks at 2 kHz
    try:
        hw.activate()
        assert rig.command() == CommandFrame(0, 0, 0.0, FLAG_ENABLE)       # the hello
        rig.send(measurement(0, p_s=21.2e6, true_position=0.01, true_velocity=-0.2))
        m = hw.read()
        assert (m.tick, m.stamp_ns, m.position, m.p_b_abs, m.p_t_abs) == (0, 0, 0.0, 2e6, 1e6)
        assert math.isnan(m.velocity) and math.isnan(m.p_s_abs)     # no supply sensor configured
        assert hw.truth() == (0.01, -0.2) and hw.valve_acting == 0.0
        rig.send(measurement(3))                       # 1 and 2 lost
        assert hw.read().tick == 3 and hw.truth() is None
        assert hw.counters()['frames_lost'] == 2
        rig.send(measurement(3))                       # a repeat of the tick used
        rig.send(measurement(4))
        assert hw.read().tick == 4
        rig.send(measurement(1))                       # a lost tick arriving late: dropped
        rig.send(measurement(5))
        m = hw.read()
        assert m.tick == 5 and m.position == 5e-3 and hw.valve_acting == 5e-3
        # queued when read (loopback delivers within sendto): the controller was behind, and
        # works the backlog off in order (its estimators take every sample)
        rig.send(measurement(6))
        rig.send(measurement(7))
        assert hw.read().tick == 6 and hw.read().tick == 7
        # a backlog of 3 ticks or more (catch_up): the older frames are dropped (superseded)
        for t in (10, 11, 12, 13):           # (8 and 9 lost)
            rig.send(measurement(t))
        assert [hw.read().tick for _ in range(3)] == [11, 12, 13]
        assert hw.counters()['frames_lost'] == 1 + 2            # (tick 2; 8 and 9)
        for t in (14, 15, 16, 17, 18):
            rig.send(measurement(t))
        assert [hw.read().tick for _ in range(3)] == [16, 17, 18]
        rig.send(b'junk')                              # malformed: size
        rig.send(command(9, 9, 0.0))                   # a command frame: size
        rig.send(b'EHX1' + measurement(8)[4:])         # magic
        other = Peer()
        other.send(measurement(8), ('127.0.0.1', hw.local_address[1]))   # not the rig
        other.close()
        rig.send(measurement(19))
        assert hw.read().tick == 19
        c = hw.counters()
        assert c == dict(c, frames_received=18, frames_lost=3, frames_superseded=3,
                         frames_duplicated=1, frames_out_of_order=1, frames_late=1,
                         frames_malformed=3,
                         frames_foreign=1, commands_sent=1, rig_status=STATUS_ENABLED)
        rig.send(measurement(20, status=STATUS_ENABLED | STATUS_FAULT, late_commands=4))
        with pytest.raises(HardwareError, match='FAULT at tick 20'):
            hw.read()
        assert hw.counters()['rig_late_commands'] == 4
    finally:
        hw.deactivate()
        hw.cleanup()
        rig.close()


def test_udp_rig_supply_sensor_and_parameters():
    rig = Peer()
    hw = udp_rig(rig.port, supply_sensor='true', timeout='2')
    try:
        assert hw.lead == 1 and hw.paced and hw.supply_sensor and hw.timeout == 2.0
        hw.activate()
        rig.command()
        rig.send(measurement(0))
        assert hw.read().p_s_abs == 21.1e6
        rig.send(measurement(1, p_s=NAN))
        with pytest.raises(HardwareError, match='no supply pressure'):
            hw.read()
    finally:
        hw.deactivate()
        hw.cleanup()
        rig.close()
    info = HardwareInfo('udp', 2000.0, True, dict(address='127.0.0.1:9', bind='127.0.0.1:0'))
    with pytest.raises(ParamError, match='needs address'):
        UdpRig().configure(HardwareInfo('udp', 2000.0, False, {}))
    with pytest.raises(ParamError, match='supply_sensor'):
        UdpRig().configure(HardwareInfo('udp', 2000.0, False,
                                        dict(address='127.0.0.1:9', supply_sensor='maybe')))
    with pytest.raises(ParamError, match='is not HOST:PORT'):
        UdpRig().configure(HardwareInfo('udp', 2000.0, False, dict(address='localhost')))
    with pytest.raises(ParamError, match='timeout must be > 0'):
        UdpRig().configure(HardwareInfo('udp', 2000.0, False,
                                        dict(address='127.0.0.1:9', timeout='0')))
    hw = UdpRig()
    hw.configure(info)
    assert hw.timeout == 10.0           # lockstep: lockstep_timeout's default
    hw.deactivate()
    hw.cleanup()


def test_udp_rig_silence_raises_within_the_timeout():
    rig = Peer()
    hw = udp_rig(rig.port, timeout='0.2')
    try:
        hw.activate()
        rig.command()
        rig.send(measurement(0))
        hw.read()
        start = time.monotonic()
        with pytest.raises(HardwareError) as exc:
            hw.read()
        waited = time.monotonic() - start
        assert 0.2 <= waited < 0.2 + 0.3, waited
        text = str(exc.value)
        assert f'127.0.0.1:{rig.port}' in text and 'timeout 0.2 s' in text and \
            'last tick 0' in text, text
    finally:
        hw.deactivate()
        hw.cleanup()
        rig.close()


def test_udp_rig_writes_for_the_next_tick_and_ends_with_enable_cleared():
    rig = Peer()
    hw = udp_rig(rig.port, timeout='2')
    try:
        hw.activate()
        rig.command()
        rig.send(measurement(4))
        hw.read()
        hw.write(0.012)
        assert rig.command() == CommandFrame(1, 5, 0.012, FLAG_ENABLE)
        hw.write(math.nan)                         # never sent as NaN
        assert rig.command() == CommandFrame(2, 5, 0.0, FLAG_ENABLE)
        hw.on_error('the interlock tripped')       # 0 A, still enabled
        assert rig.command() == CommandFrame(3, 5, 0.0, FLAG_ENABLE)
        assert hw.counters()['nonfinite_currents'] == 1
        hw.deactivate()
        assert [rig.command() for _ in range(3)] == [CommandFrame(s, 5, 0.0, 0) for s in (4, 5, 6)]
        hw.deactivate()                            # again: nothing more
        ready, _, _ = select.select([rig.sock], [], [], 0.0)
        assert not ready
        assert hw._sock is not None                # (held until cleanup: activate resumes)
        hw.cleanup()
        assert hw._sock is None
    finally:
        hw.deactivate()
        hw.cleanup()
        rig.close()


def test_udp_rig_in_lockstep_sends_its_command_again_for_a_repeated_frame():
    """A lockstep rig repeats its frame when the answer does not come (lost): the component
    answers a repeat of the frame it used with its last command, unchanged (same seq)."""
    rig = Peer()
    hw = udp_rig(rig.port, lockstep=True, lockstep_timeout='2')
    try:
        hw.activate()
        rig.command()
        rig.send(measurement(0))
        hw.read()
        hw.write(0.01)
        first = rig.receive()
        rig.send(measurement(0))                   # the rig asks again
        rig.send(measurement(1))
        assert hw.read().tick == 1
        assert rig.receive() == first
        assert hw.counters()['commands_resent'] == 1 and hw.counters()['frames_duplicated'] == 1
    finally:
        hw.deactivate()
        hw.cleanup()
        rig.close()


# --- the server against a crafted controller ----------------------------------------------------

def test_hil_refuses_duplicated_out_of_order_and_stale_commands():
    """Lockstep: a refused command neither releases the tick waiting for its command (the server
    repeats its last frame instead) nor ever acts; the valve field of each frame shows what
    acted over the period before it."""
    server = HilServer.from_params([], bind='127.0.0.1:0', mode='lockstep', resend=0.2,
                                   log=lambda s: None)
    ctl, other = Peer(), Peer()
    ctl.to = ('127.0.0.1', server.port)
    with serving(server) as th:
        ctl.send(command(0, 0, 0.0))               # the hello
        f = ctl.frame()
        assert (f.tick, f.valve, f.status) == (0, 0.0, STATUS_ENABLED)
        ctl.send(command(1, 1, 0.01))
        assert ctl.frame().tick == 1
        # tick 2 waits for its command: none of these is one
        ctl.send(command(1, 2, 0.02))              # seq seen: duplicated
        other.send(command(100, 2, 0.5), ctl.to)   # another controller: ignored
        ctl.send(b'\x00' * 32)                     # malformed
        ctl.send(command(2, 2, math.inf))          # a non-finite current: refused
        assert ctl.frame().tick == 1               # repeated: still waiting
        ctl.send(command(5, 2, 0.03))
        f = ctl.frame()
        assert (f.tick, f.valve) == (2, 0.01)
        ctl.send(command(4, 3, 0.06))              # below the newest seq, unseen: out of order
        assert ctl.frame().tick == 2               # repeated: still waiting
        ctl.send(command(6, 3, 0.04))
        f = ctl.frame()
        assert (f.tick, f.valve) == (3, 0.03)
        # tick 4: a stale command (tick 2 < the acting command's 3), then one for tick 5 only
        ctl.send(command(7, 2, 0.05))
        ctl.send(command(8, 5, 0.08))
        f = ctl.frame()
        assert (f.tick, f.valve, f.late_commands) == (4, 0.04, 0)
        f = ctl.frame()
        assert (f.tick, f.valve, f.late_commands) == (5, 0.04, 1)    # held over period 4
        ctl.send(command(9, 6, 0.09))
        f = ctl.frame()
        assert (f.tick, f.valve) == (6, 0.08)
        ctl.send(command(10, 7, 0.0, flags=0))     # ENABLE cleared: the end
        th.join(WAIT)
    assert server.end_reason == 'disabled'
    c = server.counts
    assert c == dict(c, commands_received=11, commands_duplicated=1, commands_out_of_order=1,
                     commands_stale=1, datagrams_malformed=2, datagrams_ignored=1,
                     late_commands=1, ticks=7), c
    assert c['frames_resent'] >= 2
    ctl.close()
    other.close()


def test_hil_in_lockstep_ends_after_a_silence():
    log = []
    server = HilServer.from_params([], bind='127.0.0.1:0', mode='lockstep', lockstep_timeout=0.3,
                                   log=log.append)
    ctl = Peer()
    ctl.to = ('127.0.0.1', server.port)
    with serving(server) as th:
        ctl.send(command(0, 0, 0.0))
        assert ctl.frame().tick == 0
        start = time.monotonic()
        th.join(WAIT)
        assert not th.is_alive()
        assert time.monotonic() - start >= 0.3 - 0.05
    assert server.end_reason == 'silence'
    assert any('no command for tick 1 in 0.3 s' in line for line in log), log
    assert any('1 ticks' in line for line in log), log
    ctl.close()


def test_hil_clock_mode_keeps_deadlines_and_its_watchdog_nulls_the_valve():
    rate, timeout = 1000.0, 0.05
    server = HilServer.from_params([], rate=rate, bind='127.0.0.1:0', mode='clock',
                                   timeout=timeout, log=lambda s: None)
    ctl = Peer()
    ctl.to = ('127.0.0.1', server.port)
    frames = []

    def until(pred, what):
        deadline = time.monotonic() + WAIT
        while time.monotonic() < deadline:
            frames.append(ctl.frame())
            if pred(frames[-1]):
                return frames[-1]
        raise AssertionError(f'no frame {what} in {WAIT} s')

    with serving(server) as th:
        ctl.send(command(0, 0, 0.0))
        ctl.send(command(1, 5, 0.01))              # acts from tick 5, then silence
        dog = until(lambda f: f.status & STATUS_WATCHDOG, 'with WATCHDOG')
        assert not dog.status & STATUS_ENABLED and dog.valve == 0.01
        before = [f for f in frames if f.tick < dog.tick]
        assert all(f.status == STATUS_ENABLED for f in before)
        assert [f.valve for f in before] == [0.0] * 6 + [0.01] * (dog.tick - 6)
        assert timeout <= dog.stamp_ns * 1e-9 < timeout + 0.25, dog.stamp_ns
        after = until(lambda f: f.tick == dog.tick + 3, 'three ticks on')
        assert after.valve == 0.0 and after.status == STATUS_WATCHDOG
        assert after.late_commands >= after.tick - 2          # none came for ticks 2...
        ctl.send(command(2, after.tick + 2, 0.02))            # commands again
        back = until(lambda f: f.valve == 0.02, 'with the new command acting')
        assert back.status == STATUS_ENABLED
        ctl.send(command(3, back.tick + 1, 0.0, flags=0))
        th.join(WAIT)
    assert server.end_reason == 'disabled'
    assert server.counts['watchdog_periods'] > 0
    # absolute deadlines n·T from the hello: never a sample before its instant, in order
    assert all(f.stamp_ns >= sample_stamp_ns(f.tick, rate) for f in frames)
    assert [f.tick for f in frames] == list(range(len(frames)))
    ctl.close()


# --- the executable ------------------------------------------------------------------------------

def _start_hil(tmp_path, *args):
    port_file = tmp_path / 'port'
    proc = subprocess.Popen([sys.executable, '-m', 'ehcascade_ros.tools.hil', '--bind', '127.0.0.1:0',
                             '--port-file', str(port_file), *args], cwd=REPO,
                            stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    ready, _, _ = select.select([proc.stdout], [], [], 30.0)      # its first line: serving
    assert ready, 'hil did not start'
    line = proc.stdout.readline()
    port = int(port_file.read_text())
    assert f'127.0.0.1:{port}' in line, line
    return proc, port


def test_hil_executable_serves_for_its_duration_and_ends_on_sigint(tmp_path):
    params = tmp_path / 'rate.yaml'
    params.write_text('/**:\n  ros__parameters:\n    control_rate: 1000.0\n')
    proc, port = _start_hil(tmp_path, '--params-file', str(params), '--mode', 'lockstep',
                            '--duration', '0.05')
    try:
        hw = udp_rig(port, lockstep=True, rate=1000.0, lockstep_timeout='10')
        hw.activate()
        for k in range(50):
            assert hw.read().tick == k
            hw.write(0.001)
        hw.timeout = 0.3
        with pytest.raises(HardwareError, match='last tick 49'):     # the rig served 50 ticks
            hw.read()
        hw.deactivate()
        hw.cleanup()
        out, err = proc.communicate(timeout=WAIT)
    finally:
        proc.kill() if proc.poll() is None else None
    assert proc.returncode == 0, err
    assert 'ended: the duration was served' in out and '50 ticks, 0.0500 s of rig time at 1000 Hz' \
        in out and 'late commands 0' in out, out

    proc, port = _start_hil(tmp_path)
    try:
        proc.send_signal(signal.SIGINT)
        out, err = proc.communicate(timeout=WAIT)
    finally:
        proc.kill() if proc.poll() is None else None
    assert proc.returncode == 0, err
    assert 'ended: stopped' in out and '0 ticks' in out and 'Traceback' not in err, (out, err)
