"""``force_loop``: the inner pressure-force loop, sliding mode (eq 16) or nominal near-IO (eq 11).

Per sample it waits for the LVDT, both transducers and the desired force with the same stamp, runs
the core force loop, and publishes the servovalve current and its state (S, e_F, the equivalent and
switching parts, f̂_F, ĝ_F), both stamped with the sample.
"""

from __future__ import annotations

from diagnostic_msgs.msg import DiagnosticArray, DiagnosticStatus
from geometry_msgs.msg import Vector3Stamped
from sensor_msgs.msg import FluidPressure, JointState
from std_msgs.msg import Bool

from ..core.config import CommonParams
from ..core.force_loop import ForceLoop, ForceLoopParams
from ..core.inputs import InputLimits, check_measurement, check_values
from ..core.velocity import VelocityParams
from .common import (CURRENT, DESIRED_FORCE, DIAG_QOS, DIAGNOSTICS, FORCE_STATE, LVDT, PRESSURE_B,
                     PRESSURE_S,
                     PRESSURE_T, SAMPLE_QOS, COMPLETE, LATCHED_QOS, ParamNode, SampleSync, run_node, stamp_ns, to_time)

#: Names of the values in force_loop/state (JointState.position), with their units.
STATE_FIELDS = (('sliding_surface', 'N'), ('force_error', 'N'), ('pressure_force', 'N'),
                ('current_equivalent', 'A'), ('current_switching', 'A'), ('f_F', 'N/s'),
                ('g_F', 'N/(s*A)'), ('current', 'A'), ('velocity', 'm/s'))


class ForceLoopNode(ParamNode):

    def __init__(self, **kwargs):
        super().__init__('force_loop', **kwargs)
        g = self.groups
        self.period = 1.0 / g[CommonParams].control_rate
        self.core = ForceLoop(g[ForceLoopParams], g[VelocityParams], self.period)
        self.refused = 0
        self.pub_cmd = self.create_publisher(JointState, CURRENT, SAMPLE_QOS)
        self.pub_state = self.create_publisher(JointState, FORCE_STATE, SAMPLE_QOS)
        self.pub_diag = self.create_publisher(DiagnosticArray, DIAGNOSTICS, DIAG_QOS)
        self.measured_supply = g[ForceLoopParams].supply_pressure == 'measured'
        keys = ('lvdt', 'p_b', 'p_t', 'F_pd') + (('p_s',) if self.measured_supply else ())
        self.sync = SampleSync(keys, self._on_sample, self._on_repeat,
                               max_lag_ns=int(10 * 1e9 / g[CommonParams].control_rate))
        self._last = None
        self._samples = 0
        # final counters when the plant reports the scenario complete
        self.create_subscription(Bool, COMPLETE, lambda m: m.data and self._publish_diagnostics(),
                                 LATCHED_QOS)
        self.create_subscription(JointState, LVDT, lambda m: self._add('lvdt', m), SAMPLE_QOS)
        self.create_subscription(FluidPressure, PRESSURE_B, lambda m: self._add('p_b', m), SAMPLE_QOS)
        self.create_subscription(FluidPressure, PRESSURE_T, lambda m: self._add('p_t', m), SAMPLE_QOS)
        self.create_subscription(Vector3Stamped, DESIRED_FORCE, lambda m: self._add('F_pd', m),
                                 SAMPLE_QOS)
        if self.measured_supply:
            self.create_subscription(FluidPressure, PRESSURE_S, lambda m: self._add('p_s', m),
                                     SAMPLE_QOS)
        self.get_logger().info(f'mode {g[ForceLoopParams].mode}, K {g[ForceLoopParams].K:g} N/s, '
                               f'phi {g[ForceLoopParams].phi:g} N, k_o {g[ForceLoopParams].k_o:g} 1/s')

    def on_params_changed(self) -> None:
        self.core.params = self.groups[ForceLoopParams]
        self.core.velocity.set_params(self.groups[VelocityParams], self.period)

    def _add(self, key, msg) -> None:
        self.sync.add(key, stamp_ns(msg.header.stamp), msg)

    def _on_sample(self, stamp: int, m: dict) -> None:
        self.refresh_params(stamp)
        lvdt, fd = m['lvdt'], m['F_pd']
        if len(lvdt.position) != 1:
            return self._refuse(stamp, f'/lvdt has {len(lvdt.position)} positions, expected 1')
        x, pb, pt = lvdt.position[0], m['p_b'].fluid_pressure, m['p_t'].fluid_pressure
        v_meas = lvdt.velocity[0] if len(lvdt.velocity) else float('nan')
        reason = (check_measurement(self.groups[InputLimits], x, pb, pt, v_meas)
                  or check_values(F_pd=fd.vector.x, dF_pd=fd.vector.y))
        if reason is not None:
            return self._refuse(stamp, reason)
        ps = m['p_s'].fluid_pressure if self.measured_supply else float('nan')
        if self.measured_supply:
            reason = check_measurement(self.groups[InputLimits], x, ps, pt, v_meas)
            if reason is not None:
                return self._refuse(stamp, f'supply transducer: {reason}')
        try:
            out, v = self.core.step(x, v_meas, pb, pt, fd.vector.x, fd.vector.y, ps)
        except ValueError as exc:     # e.g. velocity_source ideal but no velocity in the sample
            return self._refuse(stamp, str(exc))
        t = to_time(stamp)
        cmd = JointState()
        cmd.header.stamp = t
        cmd.name = ['servovalve']
        cmd.effort = [out.current]
        st = JointState()
        st.header.stamp = t
        st.name = [n for n, _ in STATE_FIELDS]
        st.position = [out.S, out.e_F, out.F_p, out.i_eq, out.i_sw, out.f_F, out.g_F, out.current, v]
        self._last = (cmd, st)
        self.publish(self.pub_cmd, cmd)
        self.publish(self.pub_state, st)
        self._samples += 1
        if self._samples % 2000 == 0:
            self._publish_diagnostics()

    def _refuse(self, stamp: int, reason: str) -> None:
        """A sample the control law must not see: counted, logged, reported, not answered (the
        plant's watchdog then trips on the missing answer)."""
        self.refused += 1
        if self.refused in (1, 10, 100) or self.refused % 1000 == 0:
            self.get_logger().error(f'refused sample {stamp} ns ({self.refused} so far): {reason}')
            self._publish_diagnostics(f'refused input: {reason}')

    def _on_repeat(self, stamp: int) -> None:
        if self._last is not None:
            self.publish(self.pub_cmd, self._last[0])

    def _publish_diagnostics(self, message: str = '') -> None:
        c = self.core
        level = DiagnosticStatus.ERROR[0] if self.refused else DiagnosticStatus.WARN[0] if (
            c.current_limit_hits or c.gain_guard_hits) else DiagnosticStatus.OK[0]
        self.pub_diag.publish(self.diagnostic(level, message or f'mode {c.params.mode}', dict(
            samples=self._samples, current_limit_hits=c.current_limit_hits,
            gain_guard_hits=c.gain_guard_hits, refused_samples=self.refused,
            dropped_incomplete_samples=self.sync.dropped,
            skipped_stale_samples=self.sync.skipped, **self.published_counts())))


def main(args=None):
    return run_node(ForceLoopNode, args)


if __name__ == '__main__':
    raise SystemExit(main())
