"""Start the graph's nodes as separate processes with the package's params files (full ROS install).

    ros2 launch ehcascade_ros rig.launch.py scenario:=cv_friction gains:=rate_aware controller:=robust
    ros2 launch ehcascade_ros rig.launch.py record:=run.mcap        # the recorder too
    ros2 launch ehcascade_ros rig.launch.py stay_up:=true           # for reset and tuning

Layers config/scenarios/nominal.yaml, config/scenarios/<scenario>.yaml, config/gains/<gains>.yaml and
config/controllers/<controller>.yaml, in that order, as the in-process runner and `make demo` do.
With controller:=pidf the position loop drives the valve and no force loop is started. With
record:=FILE.mcap the recorder starts too and the plant waits for it. A finite scenario's launch
ends by itself when the plant reports the scenario complete (or ended by its interlock), after
two seconds for the last counters to reach the recorder, unless stay_up:=true.
"""

from launch import LaunchDescription
from launch.actions import (DeclareLaunchArgument, EmitEvent, OpaqueFunction,
                            RegisterEventHandler, TimerAction)
from launch.conditions import IfCondition, UnlessCondition
from launch.event_handlers import OnProcessIO
from launch.events import Shutdown
from launch.substitutions import LaunchConfiguration, PathJoinSubstitution, PythonExpression
from launch_ros.actions import Node
from launch_ros.substitutions import FindPackageShare

#: what the plant logs when its run ends (nodes/plant.py, _complete)
ENDED = ('scenario complete', 'ended by the interlock')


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

    plant = node('plant', [{'wait_for_recorder': recording}])

    def end_with_the_scenario(context):
        if LaunchConfiguration('stay_up').perform(context).lower() in ('true', '1', 'yes'):
            return []

        def on_output(event):
            text = event.text.decode(errors='replace')
            if any(e in text for e in ENDED):
                return [TimerAction(period=2.0, actions=[
                    EmitEvent(event=Shutdown(reason='the scenario ended'))])]
            return None
        return [RegisterEventHandler(OnProcessIO(target_action=plant, on_stdout=on_output,
                                                 on_stderr=on_output))]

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
        OpaqueFunction(function=end_with_the_scenario),
    ])
