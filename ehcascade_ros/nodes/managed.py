"""The managed (lifecycle) node: the standard transitions mapped onto configure / activate /
deactivate / cleanup / shutdown hooks, a refusal with its reason."""

from __future__ import annotations

from rclpy.lifecycle import LifecycleNodeMixin, LifecycleState, TransitionCallbackReturn

from ..core.spec import ParamError
from .params import ParamNode


class Refused(Exception):
    """A lifecycle transition refused, with the reason (logged; the node stays where it was)."""


class ManagedNode(LifecycleNodeMixin, ParamNode):
    """A :class:`ParamNode` that is a managed (lifecycle) node: the standard services
    ``~/change_state``, ``~/get_state``, ``~/get_available_states``,
    ``~/get_available_transitions`` and ``~/transition_event`` (``ros2 lifecycle``), with the
    node's work in :meth:`configure`, :meth:`activate`, :meth:`deactivate`, :meth:`cleanup`,
    :meth:`shutdown`. A hook raises :class:`Refused` to refuse (the transition fails, the node
    stays in its state, the reason goes to the log); any other exception is an error (logged
    with its type; rclpy then runs :meth:`on_error`, which releases what the node holds)."""

    def __init__(self, schema: str, **kwargs):
        ParamNode.__init__(self, schema, **kwargs)
        LifecycleNodeMixin.__init__(self, enable_communication_interface=True)
        self.refusal = ''             # the last refused transition's reason
        # rclpy (Jazzy) raises out of the executor on a transition the state has not (activate
        # while unconfigured, through the service): answered here as refused, with the reason
        service = self._service_change_state
        service.callback = self._guarded_change_state(service.callback)

    def _guarded_change_state(self, change_state):
        def guarded(request, response):
            try:
                return change_state(request, response)
            except RuntimeError:         # rclpy's RCLError: 'Transition is not registered'
                t = request.transition
                self.refusal = (f'transition {t.label or t.id!r} is not available in state '
                                f'{self.lifecycle_state!r} (available: '
                                + ', '.join(label for _, label, *_ in
                                            self._state_machine.available_transitions) + ')')
                self.get_logger().error(f'refused: {self.refusal}')
                response.success = False
                return response
        return guarded

    @property
    def lifecycle_state(self) -> str:
        """'unconfigured', 'inactive', 'active', 'finalized' (or a transition's label)."""
        return self._state_machine.current_state[1]

    def _transition(self, name: str, hook) -> TransitionCallbackReturn:
        try:
            hook()
        except Refused as exc:
            self.refusal = str(exc)
            self.get_logger().error(f'{name} refused: {exc}')
            return TransitionCallbackReturn.FAILURE
        except Exception as exc:       # noqa: BLE001 - rclpy would drop it without a word
            self.refusal = f'{type(exc).__name__}: {exc}'
            self.get_logger().error(f'{name} failed: {self.refusal}')
            return TransitionCallbackReturn.ERROR
        self.get_logger().info(dict(configure='configured', activate='activated',
                                    deactivate='deactivated', cleanup='cleaned up',
                                    shutdown='shut down')[name])
        return TransitionCallbackReturn.SUCCESS

    def on_configure(self, state: LifecycleState) -> TransitionCallbackReturn:
        return self._transition('configure', self.configure)

    def on_activate(self, state: LifecycleState) -> TransitionCallbackReturn:
        return self._transition('activate', self.activate)

    def on_deactivate(self, state: LifecycleState) -> TransitionCallbackReturn:
        return self._transition('deactivate', self.deactivate)

    def on_cleanup(self, state: LifecycleState) -> TransitionCallbackReturn:
        return self._transition('cleanup', self.cleanup)

    def on_shutdown(self, state: LifecycleState) -> TransitionCallbackReturn:
        return self._transition('shutdown', self.shutdown)

    def on_error(self, state: LifecycleState) -> TransitionCallbackReturn:
        try:
            self.shutdown()
        except Exception as exc:       # noqa: BLE001
            self.get_logger().error(f'error processing failed: {exc}')
            return TransitionCallbackReturn.ERROR
        return TransitionCallbackReturn.SUCCESS

    def autostart(self, activate: bool = True) -> None:
        """The one-command path: configure (and activate) now; a refusal stops the node with its
        reason, as a bad parameter does (ParamError)."""
        steps = [(self.trigger_configure, 'configure')]
        if activate:
            steps.append((self.trigger_activate, 'activate'))
        for trigger, name in steps:
            if trigger() != TransitionCallbackReturn.SUCCESS:
                raise ParamError(f'{self.get_name()}: {name} failed: {self.refusal}')

    # the node's work in each transition (default: nothing to do)
    def configure(self) -> None:
        """unconfigured -> inactive."""

    def activate(self) -> None:
        """inactive -> active."""

    def deactivate(self) -> None:
        """active -> inactive."""

    def cleanup(self) -> None:
        """inactive -> unconfigured."""

    def shutdown(self) -> None:
        """any -> finalized; also after an error and when the process stops."""
