"""The ``ros2`` verbs the README uses, for test_readme (the ros2 CLI is not on PyPI): each does what
ros2cli's verb does, through the same interfaces, and prints what it prints.

    ros2 run PKG EXE [ARGS]           the ament index's lib/PKG/EXE, exec'd (ros2run)
    ros2 pkg prefix PKG               the ament index's prefix (ros2pkg)
    ros2 param set NODE NAME VALUE    NODE/set_parameters, VALUE as YAML (ros2param)
    ros2 lifecycle set NODE LABEL     NODE/get_available_transitions, NODE/change_state (ros2lifecycle)
    ros2 bag info FILE.mcap           the MCAP summary, read by the mcap library (rosbag2's mcap
                                      storage reads the same records)
"""

import os
import sys


def _run(pkg, exe, *args):
    from ament_index_python.packages import PackageNotFoundError, get_package_prefix
    try:
        prefix = get_package_prefix(pkg)
    except PackageNotFoundError:
        return f'Package not found: {pkg}'
    path = os.path.join(prefix, 'lib', pkg, exe)
    if not (os.path.isfile(path) and os.access(path, os.X_OK)):
        return 'No executable found'
    os.execv(path, [path, *args])


def _pkg_prefix(pkg):
    from ament_index_python.packages import PackageNotFoundError, get_package_prefix
    try:
        print(get_package_prefix(pkg))
    except PackageNotFoundError:
        return 'Package not found'


def _node(name):
    import rclpy
    from rclpy.executors import SingleThreadedExecutor
    rclpy.init()
    node = rclpy.create_node(name)
    ex = SingleThreadedExecutor()
    ex.add_node(node)

    def spin_until(cond, timeout):
        import time
        t_end = time.monotonic() + timeout
        while not cond():
            if time.monotonic() > t_end:
                return False
            ex.spin_once(timeout_sec=0.05)
        return True
    return node, spin_until


def _param_set(node_name, name, value):
    from rcl_interfaces.msg import Parameter
    from rcl_interfaces.srv import SetParameters
    from rclpy.parameter import get_parameter_value

    from ehcascade_ros.tools.graph import call_service
    node, spin_until = _node('_ros2cli_param_set')
    client = node.create_client(SetParameters, f'{node_name}/set_parameters')
    req = SetParameters.Request(parameters=[Parameter(name=name,
                                                      value=get_parameter_value(value))])
    answer = call_service(spin_until, client, req, timeout=30.0)
    if answer is None:
        return 'Node not found'
    result = answer.results[0]
    if result.successful:
        print('Set parameter successful' + (f': {result.reason}' if result.reason else ''))
    else:
        print('Setting parameter failed' + (f': {result.reason}' if result.reason else ''),
              file=sys.stderr)


def _lifecycle_set(node_name, label):
    from lifecycle_msgs.srv import ChangeState, GetAvailableTransitions

    from ehcascade_ros.tools.graph import call_service
    node, spin_until = _node('_ros2cli_lifecycle_set')
    get = node.create_client(GetAvailableTransitions, f'{node_name}/get_available_transitions')
    answer = call_service(spin_until, get, GetAvailableTransitions.Request(), timeout=30.0)
    if answer is None:
        return 'Node not found'
    for t in answer.available_transitions:
        if t.transition.label == label:
            break
    else:
        return ('Unknown transition requested, available ones are:'
                + ''.join(f'\n- {t.transition.label} [{t.transition.id}]'
                          for t in answer.available_transitions))
    change = node.create_client(ChangeState, f'{node_name}/change_state')
    # one request (a transition is not idempotent)
    done = call_service(spin_until, change, ChangeState.Request(transition=t.transition),
                        timeout=30.0, resend_after=30.0)
    if done is None or not done.success:
        return 'Transitioning failed'
    print('Transitioning successful')


def _bag_info(path):
    from mcap.reader import make_reader
    with open(path, 'rb') as fh:
        summary = make_reader(fh).get_summary()
    if summary is None or summary.statistics is None:
        return f"'{path}' has no summary"
    st = summary.statistics
    print(f'Files:             {path}')
    print(f'Bag size:          {os.path.getsize(path) / 1024:.1f} KiB')
    print('Storage id:        mcap')
    print(f'Duration:          {(st.message_end_time - st.message_start_time) / 1e9:.9f}s')
    print(f'Messages:          {st.message_count}')
    print('Topic information: ', end='')
    for i, (cid, ch) in enumerate(sorted(summary.channels.items(), key=lambda c: c[1].topic)):
        schema = summary.schemas[ch.schema_id]
        print(('' if i == 0 else ' ' * 19) + f'Topic: {ch.topic} | Type: {schema.name} | '
              f'Count: {st.channel_message_counts.get(cid, 0)} | '
              f'Serialization Format: {ch.message_encoding}')


VERBS = {('run',): _run, ('pkg', 'prefix'): _pkg_prefix, ('param', 'set'): _param_set,
         ('lifecycle', 'set'): _lifecycle_set, ('bag', 'info'): _bag_info}


def main(argv):
    for words, verb in VERBS.items():
        if tuple(argv[:len(words)]) == words:
            return verb(*argv[len(words):])
    return f'ros2 {" ".join(argv[:2])}: not a verb the README uses'


if __name__ == '__main__':
    sys.exit(main(sys.argv[1:]))
