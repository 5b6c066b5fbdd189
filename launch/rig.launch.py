"""Start the graph's nodes as separate processes with the package's params files (full ROS install).

    ros2 launch ehcascade_ros rig.launch.py scenario:=cv_friction gains:=rate_aware controller:=robust

Layers config/scenarios/nominal.yaml, config/scenarios/<scenario>.yaml, config/gains/<gains>.yaml and
config/controllers/<controller>.yaml, in that order, as the in-process runner and `make demo` do.
With controller:=pidf the position loop drives the valve and no force loop is started.
"""

from launch import LaunchDescription
from launch.actions import DeclareLaunchArgument
from launch.conditions import UnlessCondition
from launch.substitutions import LaunchConfiguration, PathJoinSubstitution, PythonExpression
from launch_ros.actions import Node
from launch_ros.substitutions import FindPackageShare


def generate_launch_description():
    config = PathJoinSubstitution([FindPackageShare('ehcascade_ros'), 'config'])
    scenario = LaunchConfiguration('scenario')
    gains = LaunchConfiguration('gains')
    controller = LaunchConfiguration('controller')
    params = [
        PathJoinSubstitution([config, 'scenarios', 'nominal.yaml']),
        PathJoinSubstitution([config, 'scenarios', [scenario, '.yaml']]),
        PathJoinSubstitution([config, 'gains', [gains, '.yaml']]),
        PathJoinSubstitution([config, 'controllers', [controller, '.yaml']]),
    ]
    is_pidf = PythonExpression(["'", controller, "' == 'pidf'"])

    def node(name, **kw):
        return Node(package='ehcascade_ros', executable=name, name=name, parameters=params,
                    output='screen', **kw)

    return LaunchDescription([
        DeclareLaunchArgument('scenario', default_value='nominal',
                              description='nominal | cv_friction | supply_valve | experiment | '
                                          'experiment_close_coupled | ideal_sensors'),
        DeclareLaunchArgument('gains', default_value='rate_aware',
                              description='rate_aware (designed for the rate and the delay) | '
                                          'simulation | experiment (the paper\'s fixed sets)'),
        DeclareLaunchArgument('controller', default_value='robust',
                              description='robust | nominal | pidf | adaptive_robust'),
        node('reference'),
        node('position_loop'),
        node('force_loop', condition=UnlessCondition(is_pidf)),
        node('plant'),
    ])
