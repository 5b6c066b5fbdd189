"""``position_loop``: the outer loop. In ``cascade`` mode it computes the desired pressure force
F_pd (eq 20) and its derivative for the force loop; in ``pidf`` mode (the industrial baseline) it
drives the servovalve directly.

Per sample it waits for the LVDT, both transducers and the reference with the same stamp. Its
motion estimate (the observer on the LVDT and the pressures, by default) goes out on
/position_loop/state, which the force loop takes. With latency (``measurement_delay`` +
``command_delay`` > 0) and ``predict``, eq (20) is written for the instant the command acts, with the
reference's second point (time_from_start d·T) (core.position_loop).
"""

from __future__ import annotations

from diagnostic_msgs.msg import DiagnosticStatus
from geometry_msgs.msg import Vector3Stamped
from sensor_msgs.msg import JointState

from ..core import topics
from ..core.inputs import InputLimits, check_measurement, check_values
from ..core.observer import ObserverParams
from ..core.pidf import PidfParams
from ..core.position_loop import PositionController, PositionLoopParams
from ..core.reference import RefSample
from ..core.rig import SensorChainParams
from ..core.timebase import sample_stamp_ns
from ..core.velocity import VelocityParams
from .common import LoopNode, run_node, to_time

#: Names of the values in position_loop/state (JointState.position), with their units.
#: position_error, position_estimate, velocity and acceleration_estimate are of the readings'
#: instant; acceleration_ahead at the end of the latency (what the force loop predicts with);
#: predicted_position/velocity where eq (20) was evaluated.
STATE_FIELDS = (('position_error', 'm'), ('velocity', 'm/s'), ('acceleration_estimate', 'm/s^2'),
                ('friction_estimate', 'N'), ('pidf_integral', 'A'), ('pidf_dp_term', 'A'),
                ('predicted_position', 'm'), ('predicted_velocity', 'm/s'),
                ('friction_scale', '1'), ('position_estimate', 'm'),
                ('acceleration_ahead', 'm/s^2'))
STATE_NAMES = [n for n, _ in STATE_FIELDS]


class PositionLoopNode(LoopNode):

    def __init__(self, **kwargs):
        super().__init__('position_loop', **kwargs)
        g = self.groups
        self.core = PositionController(g[PositionLoopParams], g[PidfParams], g[VelocityParams],
                                       self.period, self.command_delay, g[SensorChainParams],
                                       g[ObserverParams])
        self.horizon_ns = sample_stamp_ns(self.command_delay, 1.0 / self.period)
        self.cascade = g[PositionLoopParams].mode == 'cascade'
        if self.cascade:
            self.pub_out = self.sample_publisher(topics.DESIRED_FORCE)
        else:
            self.pub_out = self.sample_publisher(topics.CURRENT)
        self.pub_state = self.sample_publisher(topics.POSITION_STATE)
        p = g[PositionLoopParams]
        self.get_logger().info(f'mode {p.mode}, k_p {p.k_p:g} N/m, k_v {p.k_v:g} N*s/m, velocity '
                               f'{g[VelocityParams].velocity_source}')

    def extra_inputs(self) -> list:
        return [('ref', topics.REFERENCE)]

    def on_params_changed(self) -> None:
        self.core.set_params(self.groups[PositionLoopParams], self.groups[PidfParams],
                             self.groups[VelocityParams])

    def _on_sample(self, stamp: int, m: dict) -> None:
        self.refresh_params(stamp)
        lvdt = m['lvdt']
        names = list(m['ref'].joint_names)
        bad = self.check_lvdt(lvdt) or (
            names != ['piston'] and f"/reference names {names}, expected ['piston']")
        if bad:
            return self._refuse(stamp, bad)
        try:
            pts = m['ref'].points
            ref, ahead = _ref_sample(pts[0]), None
            if self.core.predicting and self.command_delay:
                tfs = pts[-1].time_from_start
                if len(pts) < 2 or tfs.sec * 1_000_000_000 + tfs.nanosec != self.horizon_ns:
                    return self._refuse(stamp, f'/reference has no point at time_from_start '
                                               f'{self.horizon_ns} ns (command_delay '
                                               f'{self.command_delay} periods); is the reference '
                                               f'node\'s command_delay the same?')
                ahead = _ref_sample(pts[-1])
            x = lvdt.position[0]
        except IndexError:
            return self._refuse(stamp, '/reference or /lvdt has missing fields (one point with '
                                       'position, velocity, acceleration, effort; one position)')
        pb, ptop = m['p_b'].fluid_pressure, m['p_t'].fluid_pressure
        v_meas = lvdt.velocity[0] if len(lvdt.velocity) else float('nan')
        reason = (check_measurement(self.groups[InputLimits], x, pb, ptop, v_meas)
                  or check_values(x_d=ref.x, v_d=ref.v, a_d=ref.a, j_d=ref.j)
                  or (ahead is not None and check_values(x_d_ahead=ahead.x, v_d_ahead=ahead.v,
                                                         a_d_ahead=ahead.a, j_d_ahead=ahead.j)))
        if reason:
            return self._refuse(stamp, reason)
        try:
            out = self.core.update(ref, x, pb, ptop, v_meas, ahead)
        except ValueError as exc:
            return self._refuse(stamp, str(exc))
        t = to_time(stamp)
        if self.cascade:
            msg = Vector3Stamped()
            msg.header.stamp = t
            msg.header.frame_id = 'piston'
            msg.vector.x, msg.vector.y, msg.vector.z = out.F_pd, out.dF_pd, out.force_loop_accel
        else:
            msg = JointState()
            msg.header.stamp = t
            msg.name = ['servovalve']
            msg.effort = [out.current]
        st = JointState()
        st.header.stamp = t
        st.name = STATE_NAMES
        st.position = [out.error, out.velocity, out.accel, out.F_f, out.pidf_integral,
                       out.pidf_dp_term, out.x_pred, out.v_pred, out.friction_scale,
                       out.position, out.accel_ahead]
        self.answered(stamp, [(self.pub_out, msg), (self.pub_state, st)])

    def counters(self) -> tuple[int, dict]:
        hits = self.core.current_limit_hits
        return (DiagnosticStatus.WARN[0] if hits else DiagnosticStatus.OK[0],
                dict(_message=f'mode {self.core.params.mode}', pidf_current_limit_hits=hits))


def _ref_sample(pt) -> RefSample:
    return RefSample(pt.positions[0], pt.velocities[0], pt.accelerations[0], pt.effort[0])


def main(args=None):
    return run_node(PositionLoopNode, args)


if __name__ == '__main__':
    raise SystemExit(main())
