"""``force_loop``: the inner pressure-force loop, sliding mode (eq 16) or nominal near-IO (eq 11).

Per sample it waits for both transducers, the desired force and the position loop's state with the
same stamp (and the supply transducer with ``supply_pressure: measured``), runs the core force loop
on the position loop's motion estimate (one estimate for the cascade: its position, velocity and
acceleration in /position_loop/state), and publishes the servovalve current and its state (S, e_F,
the equivalent and switching parts, f̂_F, ĝ_F), both stamped with the sample. With latency and
``predict``, the law acts on the state predicted for the instant the command acts (core.predictor),
with the commands this node sent that are still in flight.
"""

from __future__ import annotations

from diagnostic_msgs.msg import DiagnosticStatus
from sensor_msgs.msg import JointState

from ..core import topics
from ..core.force_loop import ForceLoop, ForceLoopParams
from ..core.inputs import InputLimits, check_measurement, check_pressure, check_values
from ..core.rig import SensorChainParams
from ..core.robust_check import RobustCheckParams, startup_check
from ..core.spec import ParamError
from .common import LoopNode, run_node, to_time
from .position_loop import STATE_NAMES as POSITION_STATE_NAMES

#: Names of the values in force_loop/state (JointState.position), with their units.
STATE_FIELDS = (('sliding_surface', 'N'), ('force_error', 'N'), ('pressure_force', 'N'),
                ('current_equivalent', 'A'), ('current_switching', 'A'), ('f_F', 'N/s'),
                ('g_F', 'N/(s*A)'), ('current', 'A'), ('velocity', 'm/s'),
                ('predicted_pressure_force', 'N'), ('valve_step_current', 'A'),
                ('valve_gain_scale', '1'))

#: where the force loop finds the position loop's motion estimate in its state message
_MOTION = tuple(POSITION_STATE_NAMES.index(n) for n in
                ('position_estimate', 'velocity', 'acceleration_estimate', 'acceleration_ahead'))


class ForceLoopNode(LoopNode):

    def __init__(self, **kwargs):
        super().__init__('force_loop', **kwargs)
        g = self.groups
        chain = g[SensorChainParams]
        self.core = ForceLoop(g[ForceLoopParams], self.period, self.command_delay,
                              chain.measurement_delay, chain.pressure_filter_frequency)
        self.pub_cmd = self.sample_publisher(topics.CURRENT)
        self.pub_state = self.sample_publisher(topics.FORCE_STATE)
        p = g[ForceLoopParams]
        self.get_logger().info(f'mode {p.mode}, K {p.K:g} N/s, phi {p.phi:g} N, k_o {p.k_o:g} 1/s'
                               + (', measured supply pressure' if self.measured_supply else ''))
        # eq (18) for the law as configured, once: a warning when the sliding law cannot promise
        # what the paper's proof does (core.robust_check)
        try:
            self.eq18 = startup_check(p, g[RobustCheckParams])
        except (OSError, ValueError, KeyError) as exc:
            raise ParamError(f'force_loop.eq18_bounds_from: {exc}') from None
        if self.eq18 is not None:
            log = self.get_logger().info if self.eq18.met else self.get_logger().warning
            log(self.eq18.verdict())

    def base_inputs(self) -> list:
        return [('p_b', topics.PRESSURE_B), ('p_t', topics.PRESSURE_T)]

    def extra_inputs(self) -> list:
        self.measured_supply = self.groups[ForceLoopParams].supply_pressure == 'measured'
        return [('F_pd', topics.DESIRED_FORCE), ('pos', topics.POSITION_STATE)] + (
            [('p_s', topics.PRESSURE_S)] if self.measured_supply else [])

    def on_params_changed(self) -> None:
        self.core.params = self.groups[ForceLoopParams]

    def _on_sample(self, stamp: int, m: dict) -> None:
        self.refresh_params(stamp)
        fd, pos = m['F_pd'], m['pos']
        if list(pos.name) != POSITION_STATE_NAMES or len(pos.position) != len(POSITION_STATE_NAMES):
            return self._refuse(stamp, f'/position_loop/state has names {list(pos.name)} and '
                                       f'{len(pos.position)} values, expected {POSITION_STATE_NAMES}')
        x, v, a, a_end = (pos.position[i] for i in _MOTION)
        pb, pt = m['p_b'].fluid_pressure, m['p_t'].fluid_pressure
        ps = m['p_s'].fluid_pressure if self.measured_supply else float('nan')
        lim = self.groups[InputLimits]
        reason = (check_measurement(lim, x, pb, pt, v)
                  or check_values(F_pd=fd.vector.x, dF_pd=fd.vector.y)
                  or (self.measured_supply and check_pressure(lim, 'supply pressure', ps)))
        if reason:
            return self._refuse(stamp, reason)
        try:
            out = self.core.step(x, v, a, a_end, pb, pt, fd.vector.x, fd.vector.y, ps,
                                 fd.vector.z)
        except ValueError as exc:     # e.g. the acceleration estimate missing while predicting
            return self._refuse(stamp, str(exc))
        t = to_time(stamp)
        cmd = JointState()
        cmd.header.stamp = t
        cmd.name = ['servovalve']
        cmd.effort = [out.current]
        st = JointState()
        st.header.stamp = t
        st.name = [n for n, _ in STATE_FIELDS]
        st.position = [out.S, out.e_F, out.F_p_measured, out.i_eq, out.i_sw, out.f_F, out.g_F,
                       out.current, v, out.F_p, out.i_valve, out.valve_gain_scale]
        self.answered(stamp, [(self.pub_cmd, cmd), (self.pub_state, st)])

    def counters(self) -> tuple[int, dict]:
        c = self.core
        level = DiagnosticStatus.WARN[0] if (c.current_limit_hits or c.gain_guard_hits) \
            else DiagnosticStatus.OK[0]
        out = dict(_message=f'mode {c.params.mode}', current_limit_hits=c.current_limit_hits,
                   gain_guard_hits=c.gain_guard_hits)
        if self.eq18 is not None and c.params.mode == 'sliding':
            # K_min of the estimates at start-up, against the K the law runs with now
            out.update(eq18='met' if c.params.K >= self.eq18.K_min else 'not met',
                       eq18_K_min_N_s=self.eq18.K_min)
        return level, out


def main(args=None):
    return run_node(ForceLoopNode, args)


if __name__ == '__main__':
    raise SystemExit(main())
