"""Message fuzzing with counts: malformed per-sample messages sent over DDS to each loop
and to the plant, each node alone with this test in the places of its peers; seeded, the counts
printed.

Kinds: NaN, ±inf and 1e308 values, negative absolute pressures, positions outside the stroke,
wrong or missing joint names, empty and too long arrays, stamps from the future, out of order and
repeated. Asserted: no node exits; each node's own counts equal what was sent (refused samples,
refused stamps, repeats, answers published); the answer to every good sample equals the core's
answer to the good samples alone (the loops), or the plant's measurements equal those of the same
plant run with the good commands alone. ``EHCASCADE_FUZZ_MESSAGES`` malformed messages per node
(make test: 600; make fuzz: 20,000).
"""

from __future__ import annotations

import math
import os
from pathlib import Path

import numpy as np
import pytest

from ehcascade_ros.tools.graph import Graph

from helpers import CONFIG

REPO = Path(__file__).resolve().parents[1]
INSTALL = Path(os.environ.get('EHCASCADE_INSTALL', REPO / 'install'))
BAD_MESSAGES = int(os.environ.get('EHCASCADE_FUZZ_MESSAGES', '600'))
T_NS = 500_000                     # 2 kHz
K0 = 1_000_000                     # first sample index: its stamp 500 s, so old stamps stay > 0
FILES = [CONFIG / 'scenarios' / 'nominal.yaml', CONFIG / 'gains' / 'simulation.yaml',
         CONFIG / 'controllers' / 'robust.yaml']
NON_FINITE = (math.nan, math.inf, -math.inf)


def _diag_values(diags, name):
    for d in reversed(diags):
        for st in d.status:
            if st.name == f'/{name}':
                return {kv.key: kv.value for kv in st.values}
    return {}


def _wait_matched(g, pubs, diags, node, answer_topic):
    """Both sides matched: this test's writers see the node's readers, and the node's answer
    writer has matched this test's reader (its own count on its once-a-second /diagnostics)."""
    assert g.spin_until(lambda: all(p.get_subscription_count() for p in pubs.values()), 30)
    assert g.spin_until(lambda: int(_diag_values(diags, node).get(
        f'subscribers /{answer_topic}', 0)) >= 1, 30), _diag_values(diags, node)


class _LoopFuzz:
    """Sends slots (one sample's messages each) to a loop and keeps what it must count."""

    def __init__(self, g, node, rng):
        from diagnostic_msgs.msg import DiagnosticArray
        from geometry_msgs.msg import Vector3Stamped
        from sensor_msgs.msg import FluidPressure, JointState
        from trajectory_msgs.msg import JointTrajectory

        from ehcascade_ros.nodes import common as c
        self.g, self.node, self.rng, self.c = g, node, rng, c
        from ehcascade_ros.nodes.position_loop import STATE_NAMES
        self.state_names = STATE_NAMES
        # the motion: the LVDT for the position loop, the position loop's state (its motion
        # estimate) for the force loop
        self.first = 'pos' if node == 'force_loop' else 'lvdt'
        self.keys = [self.first, 'p_b', 'p_t', 'extra']
        self.types = {self.first: JointState, 'p_b': FluidPressure, 'p_t': FluidPressure}
        topics = {self.first: c.POSITION_STATE if node == 'force_loop' else c.LVDT,
                  'p_b': c.PRESSURE_B, 'p_t': c.PRESSURE_T}
        if node == 'force_loop':
            self.types['extra'], topics['extra'] = Vector3Stamped, c.DESIRED_FORCE
            self.answer_topic, answer_type = c.CURRENT, JointState
            self.value_of = lambda m: m.effort[0]
        else:
            self.types['extra'], topics['extra'] = JointTrajectory, c.REFERENCE
            self.answer_topic, answer_type = c.DESIRED_FORCE, Vector3Stamped
            self.value_of = lambda m: (m.vector.x, m.vector.y, m.vector.z)
        self.pubs = {k: g.node.create_publisher(self.types[k], topics[k], c.SAMPLE_QOS)
                     for k in self.types}
        self.answers: dict[int, list] = {}
        g.node.create_subscription(answer_type, self.answer_topic, lambda m: self.answers.setdefault(
            c.stamp_ns(m.header.stamp), []).append(self.value_of(m)), c.SAMPLE_QOS)
        self.diags = []
        g.node.create_subscription(DiagnosticArray, c.DIAGNOSTICS, self.diags.append,
                                   c.MONITOR_QOS)
        self.sent = dict(bad=0, refused_samples=0, refused_stamps=0, repeats=0, good=0)
        self.good: list[tuple] = []         # (stamp, inputs) of the good samples, in order
        self.kinds: dict[str, int] = {}
        self.last_good = None

    def good_inputs(self, k):
        x = 1e-3 * math.sin(k / 40)
        inputs = dict(x=x, v=[0.04 * math.cos(k / 40)], p_b=10.7e6 + 2e4 * math.sin(k / 17), p_t=10.3e6,
                      names=['piston'], position=None)
        if self.node == 'force_loop':
            inputs.update(F=200.0 + 50 * math.sin(k / 25), dF=1e4, a=0.0,
                          acc=-0.04 / 40 * math.sin(k / 40), names=list(self.state_names))
        else:
            inputs.update(ref=(1.2e-3 * math.sin(k / 40), 1e-3, 0.0, 0.0), ref_names=['piston'],
                          points=1)
        return inputs

    def messages(self, stamp, i):
        from builtin_interfaces.msg import Duration
        from geometry_msgs.msg import Vector3Stamped
        from sensor_msgs.msg import FluidPressure, JointState
        from trajectory_msgs.msg import JointTrajectory, JointTrajectoryPoint
        t = self.c.to_time(stamp)
        if self.node == 'force_loop':
            state = dict.fromkeys(self.state_names, 0.0)
            state.update(position_estimate=i['x'], velocity=i['v'][0],
                         acceleration_estimate=i['acc'], acceleration_ahead=i['acc'])
            js = JointState(name=i['names'], position=i['position'] if i['position'] is not None
                            else [state[n] for n in self.state_names])
        else:
            js = JointState(name=i['names'], position=i['position'] if i['position'] is not None
                            else [i['x']], velocity=[] if i['v'] is None else i['v'])
        js.header.stamp = t
        out = {self.first: js}
        for k in ('p_b', 'p_t'):
            out[k] = FluidPressure(fluid_pressure=i[k])
            out[k].header.stamp = t
        if self.node == 'force_loop':
            f = Vector3Stamped()
            f.header.stamp = t
            f.vector.x, f.vector.y, f.vector.z = i['F'], i['dF'], i['a']
            out['extra'] = f
        else:
            r = JointTrajectory(joint_names=i['ref_names'])
            r.header.stamp = t
            x, v, a, j = i['ref']
            r.points = [JointTrajectoryPoint(positions=[x], velocities=[v], accelerations=[a],
                                             effort=[j], time_from_start=Duration())
                        for _ in range(i['points'])] if i['points'] >= 0 else [
                JointTrajectoryPoint(time_from_start=Duration())]     # a point with no values
            out['extra'] = r
        return out

    def send(self, msgs, keys=None):
        for k in keys or self.keys:
            self.pubs[k].publish(msgs[k])

    def bad_value(self, i):
        """One field of a good sample broken: the loop refuses the sample. Returns its kind."""
        r = self.rng
        v = float(r.choice([math.nan, math.inf, -math.inf, 1e308, -1e308]))
        choices = ['x', 'p_b', 'p_t', 'negative_pressure', 'outside_stroke', 'names', 'positions',
                   'velocity']
        choices += ['F', 'dF', 'accel'] if self.node == 'force_loop' else [
            'velocities', 'ref', 'ref_names', 'no_points', 'short_point']
        force = self.node == 'force_loop'
        kind = str(r.choice(choices))
        if kind == 'x':
            i['x'] = v                       # ±1e308 lies outside the stroke too
        elif kind in ('p_b', 'p_t'):
            i[kind] = float(r.choice([math.nan, math.inf, -math.inf, 1e308, -1e308]))
        elif kind == 'negative_pressure':
            i[str(r.choice(['p_b', 'p_t']))] = -float(r.uniform(1.0, 1e6))
        elif kind == 'outside_stroke':
            i['x'] = float(r.choice([-1, 1])) * float(r.uniform(0.0551, 10.0))
        elif kind == 'names':
            n = list(self.state_names)
            i['names'] = ([[], ['foo'], n[:-1], n[::-1]] if force else
                          [[], ['foo'], ['piston', 'piston'], ['']])[int(r.integers(0, 4))]
        elif kind == 'positions':
            i['position'] = [[], [0.0] * (len(self.state_names) + 1 if force else 2)][
                int(r.integers(0, 2))]
        elif kind == 'velocities':
            i['v'] = [0.0, 0.0]
        elif kind == 'velocity':
            # beyond max_velocity or not finite (the position loop: a NaN or missing velocity
            # is no velocity, which the observer does not need; the force loop: its motion
            # estimate's must be finite)
            i['v'] = [float(r.choice([math.nan, math.inf, -math.inf, 1e308, 11.0] if force
                                     else [math.inf, -math.inf, 1e308, 11.0]))]
        elif kind == 'accel':            # the motion estimate's acceleration: the prediction's
            i['acc'] = float(r.choice(NON_FINITE))
        elif kind in ('F', 'dF'):
            i[kind] = float(r.choice(NON_FINITE))
        elif kind == 'ref':
            ref = list(i['ref'])
            ref[int(r.integers(0, 4))] = float(r.choice(NON_FINITE))
            i['ref'] = tuple(ref)
        elif kind == 'ref_names':
            i['ref_names'] = [[], ['foo'], ['piston', 'x']][int(r.integers(0, 3))]
        elif kind == 'no_points':
            i['points'] = 0
        elif kind == 'short_point':
            i['points'] = -1                  # a point with no positions (below)
        return kind

    def run(self):
        r = self.rng
        k = K0
        last_done = None        # the newest sample sent with a good stamp, good or refused
        while self.sent['bad'] < BAD_MESSAGES:
            stamp = k * T_NS
            roll = r.random()
            if roll < 0.45 or last_done is None:          # a good sample, answered before the next
                i = self.good_inputs(k)
                self.send(self.messages(stamp, i))
                self.good.append((stamp, i))
                self.sent['good'] += 1
                assert self.g.spin_until(lambda: stamp in self.answers, 30), (self.node, stamp)
                self.last_good = (stamp, i)
                last_done = stamp
                k += 1
            elif roll < 0.75:                              # a bad value: the sample refused
                i = self.good_inputs(k)
                kind = self.bad_value(i)
                msgs = self.messages(stamp, i)
                self.send(msgs)
                self.kinds[kind] = self.kinds.get(kind, 0) + 1
                self.sent['bad'] += 1
                self.sent['refused_samples'] += 1
                last_done = stamp
                k += 1
            elif roll < 0.9:                               # a stamp from no run of the plant
                future = r.random() < 0.5
                if future:   # beyond 2 x 1000 periods ahead of the newest sample
                    bad_stamp = last_done + int(r.uniform(1.001, 1e6) * 1e9)
                else:        # more than the kept answers (4 periods at d = 0) behind the last
                    bad_stamp = last_done - int(r.uniform(0.01, 400.0) * 1e9)
                keys = list(self.keys)
                if r.random() < 0.5:
                    keys = [keys[int(r.integers(0, 4))]]
                msgs = self.messages(bad_stamp, self.good_inputs(k))
                self.send(msgs, keys)
                kind = 'future_stamp' if future else 'old_stamp'
                self.kinds[kind] = self.kinds.get(kind, 0) + len(keys)
                self.sent['bad'] += len(keys)
                self.sent['refused_stamps'] += len(keys)
            elif last_done == self.last_good[0]:           # the last sample again: a re-send
                stamp0, i = self.last_good
                n0 = len(self.answers[stamp0])
                self.send(self.messages(stamp0, i))
                self.kinds['repeated'] = self.kinds.get('repeated', 0) + 1
                self.sent['bad'] += 1
                self.sent['repeats'] += 1
                assert self.g.spin_until(lambda: len(self.answers[stamp0]) > n0, 30), stamp0
            # (a repeat of an older sample than the kept answers' span would be an old stamp)
        want = {'refused_samples': str(self.sent['refused_samples']),
                'refused_stamps': str(self.sent['refused_stamps']),
                'repeated_samples': str(self.sent['repeats']),
                'samples': str(self.sent['good']),
                f'published /{self.answer_topic}': str(self.sent['good'] + self.sent['repeats'])}
        ok = self.g.spin_until(lambda: all(_diag_values(self.diags, self.node).get(key) == v
                                           for key, v in want.items()), 30)
        got = _diag_values(self.diags, self.node)
        assert ok, {key: (v, got.get(key)) for key, v in want.items()}

    def core_answers(self):
        """The core's answers to the good samples alone, in order."""
        from ehcascade_ros.core.config import CommonParams, build_groups, layered_params
        from ehcascade_ros.core.rig import SensorChainParams
        g = build_groups(self.node, layered_params([str(f) for f in FILES])[self.node])
        T, delay, chain = T_NS * 1e-9, g[CommonParams].command_delay, g[SensorChainParams]
        out = []
        if self.node == 'force_loop':
            from ehcascade_ros.core.force_loop import ForceLoop, ForceLoopParams
            core = ForceLoop(g[ForceLoopParams], T, delay, chain.measurement_delay,
                             chain.pressure_filter_frequency)
            for stamp, i in self.good:
                out.append((stamp, core.step(i['x'], i['v'][0], i['acc'], i['acc'], i['p_b'],
                                             i['p_t'], i['F'], i['dF'], math.nan,
                                             i['a']).current))
        else:
            from ehcascade_ros.core.observer import ObserverParams
            from ehcascade_ros.core.pidf import PidfParams
            from ehcascade_ros.core.position_loop import PositionController, PositionLoopParams
            from ehcascade_ros.core.reference import RefSample
            from ehcascade_ros.core.velocity import VelocityParams
            core = PositionController(g[PositionLoopParams], g[PidfParams], g[VelocityParams], T,
                                      delay, chain, g[ObserverParams])
            for stamp, i in self.good:
                o = core.update(RefSample(*i['ref']), i['x'], i['p_b'], i['p_t'], i['v'][0], None)
                out.append((stamp, (o.F_pd, o.dF_pd, o.force_loop_accel)))
        return out


@pytest.mark.parametrize('node', ['force_loop', 'position_loop'])
def test_malformed_samples_are_refused_and_counted_by_the_loop(tmp_path, node, figures):
    rng = np.random.default_rng({'force_loop': 131, 'position_loop': 132}[node])
    with Graph(FILES, install_dir=INSTALL, log_dir=tmp_path / 'logs', nodes=(node,),
               collect=False) as g:
        f = _LoopFuzz(g, node, rng)
        _wait_matched(g, f.pubs, f.diags, node, f.answer_topic)
        f.run()
        assert g.procs[node].alive()
    assert g.exit_codes[node] == 0, g.logs[node][-2000:]
    figures(f'{node}: {f.sent["bad"]} malformed messages ({f.sent["refused_samples"]} samples '
            f'refused, {f.sent["refused_stamps"]} stamps refused, {f.sent["repeats"]} repeats '
            f'answered again) among {f.sent["good"]} good samples; by kind '
            f'{dict(sorted(f.kinds.items()))}', node=node, kinds=dict(f.kinds), **f.sent)
    # every good sample answered once, a repeat with the same answer, nothing else answered
    core = f.core_answers()
    assert sorted(f.answers) == [s for s, _ in core]
    for stamp, want in core:
        got = f.answers[stamp]
        assert all(a == got[0] for a in got), (stamp, got)
        assert got[0] == want, (stamp, got[0], want)      # bit for bit: the same core, same inputs
    assert len(f.kinds) >= 10, f.kinds      # the seeded mix reached most kinds


def _plant_run(tmp_path, rng, commands, bad_share):
    """The plant alone in lockstep; this test answers each sample with commands[k] and, before
    that answer, sends malformed commands with a probability of bad_share. Returns (measurements
    by sample, counts sent, the plant's final /diagnostics)."""
    from diagnostic_msgs.msg import DiagnosticArray
    from sensor_msgs.msg import FluidPressure, JointState

    from ehcascade_ros.nodes import common as c
    n = len(commands)
    extra = tmp_path / 'plant.yaml'
    extra.write_text(f'plant:\n  ros__parameters:\n    duration: {n / 2000.0}\n')
    meas: dict[int, tuple] = {}
    sent = dict(bad=0, refused=0, stale=0, answers=0)
    kinds: dict[str, int] = {}
    with Graph(FILES + [extra], install_dir=INSTALL, log_dir=tmp_path / 'logs', nodes=('plant',),
               collect=False) as g:
        pub = g.node.create_publisher(JointState, c.CURRENT, c.SAMPLE_QOS)
        diags = []
        g.node.create_subscription(DiagnosticArray, c.DIAGNOSTICS, diags.append, c.MONITOR_QOS)
        press = {}

        def command(stamp, effort, name=('servovalve',)):
            m = JointState(name=list(name), effort=list(effort))
            m.header.stamp = c.to_time(stamp)
            pub.publish(m)

        answered: list[int] = []

        def on_lvdt(m):
            s = c.stamp_ns(m.header.stamp)
            k = round(s / T_NS)
            meas.setdefault(s, (m.position[0],))
            while rng.random() < bad_share:
                kind = str(rng.choice(['future', 'old', 'repeat', 'names', 'empty', 'long']))
                if kind == 'future':
                    command(s + int(rng.integers(1, 10**6)) * T_NS, [0.0])
                elif kind == 'old' and answered:
                    command(answered[-1] - int(rng.integers(0, 10**4)) * T_NS, [0.0])
                elif kind == 'repeat' and answered:
                    command(answered[-1], [commands[round(answered[-1] / T_NS)]])
                elif kind == 'names':
                    command(s, [commands[k]], [[], ['foo'], ['servovalve', 'x']][int(rng.integers(0, 3))])
                elif kind == 'empty':
                    command(s, [])
                elif kind == 'long':
                    command(s, [commands[k], 0.0])
                else:
                    continue
                kinds[kind] = kinds.get(kind, 0) + 1
                sent['bad'] += 1
                sent['stale' if kind in ('future', 'old', 'repeat') else 'refused'] += 1
            if s in answered:      # a re-send by the plant (its answer was late): answered again,
                sent['stale'] += 1   # and the plant counts the repeat as stale
            command(s, [commands[k]])
            answered.append(s)
            sent['answers'] += 1

        g.node.create_subscription(JointState, c.LVDT, on_lvdt, c.SAMPLE_QOS)
        for topic in (c.PRESSURE_B, c.PRESSURE_T):
            g.node.create_subscription(FluidPressure, topic, lambda m, t=topic: press.setdefault(
                (t, c.stamp_ns(m.header.stamp)), m.fluid_pressure), c.SAMPLE_QOS)
        g.start()
        assert g.spin_until(lambda: g.collector.completed, 120)
        assert g.spin_until(lambda: _diag_values(diags, 'plant').get('completed') == 'True'
                            and len(meas) >= int(_diag_values(diags, 'plant')['sample']), 30)
        final = _diag_values(diags, 'plant')
        assert g.procs['plant'].alive()
    assert g.exit_codes['plant'] == 0, g.logs['plant'][-2000:]
    full = {s: v + (press.get((c.PRESSURE_B, s)), press.get((c.PRESSURE_T, s)))
            for s, v in meas.items()}
    return full, sent, kinds, final


def test_malformed_commands_are_refused_and_counted_by_the_plant(tmp_path, figures):
    n = 1000
    commands = [2e-3 * math.sin(k / 30) for k in range(n + 10)]
    share = BAD_MESSAGES / n / (1 + BAD_MESSAGES / n)    # malformed per sample ~ BAD_MESSAGES / n
    (tmp_path / 'a').mkdir()
    (tmp_path / 'b').mkdir()
    clean, _, _, _ = _plant_run(tmp_path / 'a', np.random.default_rng(1), commands, 0.0)
    fuzzed, sent, kinds, final = _plant_run(tmp_path / 'b', np.random.default_rng(133), commands,
                                            share)
    figures(f'plant: {sent["bad"]} malformed commands ({sent["refused"]} refused, '
            f'{sent["stale"]} stale stamps incl. answers to its own re-sends) among '
            f'{sent["answers"]} answers; by kind {dict(sorted(kinds.items()))}',
            kinds=dict(kinds), **sent)
    assert final['refused_commands'] == str(sent['refused']), final
    assert final['stale_commands'] == str(sent['stale']), final
    assert final['interlock'] == 'armed' and final['trips'] == '0', final
    # the malformed commands changed nothing: the same measurements, sample for sample
    assert len(clean) == len(fuzzed) >= n
    assert clean == fuzzed
    assert len(kinds) == 6 and sent['bad'] >= 0.8 * BAD_MESSAGES, (kinds, sent)
