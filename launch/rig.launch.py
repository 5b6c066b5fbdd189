"""Start the graph's nodes as separate processes with the package's params files (full ROS install).

    ros2 launch ehcascade_ros rig.launch.py scenario:=cv_friction gains:=rate_aware controller:=robust
    ros2 launch ehcascade_ros rig.launch.py record:=run.mcap        # the recorder too
    ros2 launch ehcascade_ros rig.launch.py stay_up:=true           # for reset and tuning

Layers config/scenarios/nominal.yaml, config/scenarios/<scenario>.yaml, config/gains/<gains>.yaml and
config/controllers/<controller>.yaml, in that order, as the in-process runner and `make demo` do.
With controller:=pidf the position loop drives the valve and no force loop is started. With
record:=FILE.mcap the recorder starts too and the plant waits for it to be active. The plant is a
managed node brought up through its transitions (configure, then activate once configured). A
finite scenario's launch ends by itself when the plant deactivates at the scenario's end (or at
the end of a trip), after two seconds for the last counters to reach the recorder, unless
stay_up:=true (then `ros2 lifecycle set /plant deactivate` holds and `activate` resumes).
"""

from launch import LaunchDescription
from launch.actions import (DeclareLaunchArgument, EmitEvent, OpaqueFunction,
                            RegisterEventHandler, TimerAction)
from launch.conditions import IfCondition, UnlessCondition
from launch.events import Shutdown, matches_action
from launch.substitutions import LaunchConfiguration, PathJoinSubstitution, PythonExpression
from launch_ros.actions import LifecycleNode, Node
from launch_ros.event_handlers import OnStateTransition
from launch_ros.events.lifecycle import ChangeState
from launch_ros.substitutions import FindPackageShare
from lifecycle_msgs.msg import Transition


def generate_launch_description():
    config = PathJoinSubstitution([FindPackageShare('ehcascade_ros'), 'config'])
    scenario = LaunchConfiguration('scenario')
    gains = LaunchConfiguration('gains')
    controller = LaunchConfiguration('controller')
    record = LaunchConfiguration('record')
    # (Jazzy's PathJoinSubstitution takes no nested lists: a file name built of substitutions is
    # a concatenated list)
    params = [
        [config, '/scenarios/nominal.yaml'],
        [config, '/scenarios/', scenario, '.yaml'],
        [config, '/gains/', gains, '.yaml'],
        [config, '/controllers/', controller, '.yaml'],
    ]
    is_pidf = PythonExpression(["'", controller, "' == 'pidf'"])
    recording = PythonExpression(["'", record, "' != ''"])

    def node(name, extra=(), **kw):
        return Node(package='ehcascade_ros', executable=name, name=name,
                    parameters=params + list(extra), output='screen', **kw)

    plant = LifecycleNode(package='ehcascade_ros', executable='plant', name='plant', namespace='',
                          parameters=params + [{'wait_for_recorder': recording,
                                                'autostart': False}], output='screen')

    def transition(transition_id):
        return EmitEvent(event=ChangeState(lifecycle_node_matcher=matches_action(plant),
                                           transition_id=transition_id))

    # configure at start, activate once configured (sample 0 then waits for the peers, and with
    # a recording for the recorder to be active)
    bring_up = [transition(Transition.TRANSITION_CONFIGURE),
                RegisterEventHandler(OnStateTransition(
                    target_lifecycle_node=plant, start_state='configuring', goal_state='inactive',
                    entities=[transition(Transition.TRANSITION_ACTIVATE)]))]

    def end_with_the_scenario(context):
        if LaunchConfiguration('stay_up').perform(context).lower() in ('true', '1', 'yes'):
            return []
        # the plant deactivates itself when its run ends (complete, or ended by the interlock)
        return [RegisterEventHandler(OnStateTransition(
            target_lifecycle_node=plant, start_state='deactivating', goal_state='inactive',
            entities=[TimerAction(period=2.0, actions=[
                EmitEvent(event=Shutdown(reason='the scenario ended'))])]))]

    return LaunchDescription([
        DeclareLaunchArgument('scenario', default_value='nominal',
                              description='nominal | cv_friction | supply_valve | experiment | '
                                          'experiment_close_coupled | ideal_sensors'),
        DeclareLaunchArgument('gains', default_value='rate_aware',
                              description='rate_aware (designed for the rate and the delay) | '
                                          'simulation | experiment (the paper\'s fixed sets)'),
        DeclareLaunchArgument('controller', default_value='robust',
                              description='robust | nominal | pidf | adaptive_robust'),
        DeclareLaunchArgument('record', default_value='',
                              description='record the run to this MCAP file (the recorder '
                                          'starts, the plant waits for it); empty: no recorder'),
        DeclareLaunchArgument('stay_up', default_value='false',
                              description='keep the nodes up after the scenario ends (reset, '
                                          'tuning); false: the launch ends with the scenario'),
        node('recorder', [{'output': record, 'scenario': scenario, 'controller': controller}],
             condition=IfCondition(recording)),
        node('reference'),
        node('position_loop'),
        node('force_loop', condition=UnlessCondition(is_pidf)),
        plant,
        *bring_up,
        OpaqueFunction(function=end_with_the_scenario),
    ])
