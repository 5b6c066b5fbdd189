"""ament_python package set-up: installs the ROS layout (lib/<pkg>/<exe>, share/<pkg>, ament index)."""

from glob import glob
import os

from setuptools import find_packages, setup

package_name = 'ehcascade_ros'


def tree(src):
    """data_files entries that keep the folder structure of src under share/<pkg>/src."""
    out = {}
    for path in glob(os.path.join(src, '**', '*'), recursive=True):
        if os.path.isfile(path):
            out.setdefault(os.path.join('share', package_name, os.path.dirname(path)), []).append(path)
    return sorted(out.items())


setup(
    name=package_name,
    version='0.1.0',
    packages=find_packages(exclude=['test']),
    data_files=[
        ('share/ament_index/resource_index/packages', ['resource/' + package_name]),
        ('share/' + package_name, ['package.xml']),
        ('share/' + package_name + '/launch', glob('launch/*.launch.py')),
    ] + tree('config'),
    install_requires=['setuptools'],
    zip_safe=True,
    maintainer='ehcascade_ros maintainers',
    maintainer_email='maintainers@users.noreply.ehcascaderos.example',
    description='Cascaded robust nonlinear position control of an electrohydraulic test rig',
    license='Apache-2.0',
    tests_require=['pytest'],
    entry_points={
        'console_scripts': [
            'plant = ehcascade_ros.nodes.plant:main',
            'force_loop = ehcascade_ros.nodes.force_loop:main',
            'position_loop = ehcascade_ros.nodes.position_loop:main',
            'reference = ehcascade_ros.nodes.reference:main',
            'rig = ehcascade_ros.nodes.rig:main',
            'recorder = ehcascade_ros.nodes.recorder:main',
            'replay = ehcascade_ros.nodes.replay:main',
            'viewer = ehcascade_ros.nodes.viewer:main',
            'report = ehcascade_ros.tools.report:main',
            'regress = ehcascade_ros.tools.regress:main',
            'demo = ehcascade_ros.tools.demo:main',
            'design_gain = ehcascade_ros.tools.design_gain:main',
            'sweep = ehcascade_ros.tools.sweep:main',
            'hil = ehcascade_ros.tools.hil:main',
            'identify = ehcascade_ros.tools.identify:main',
        ],
        # hardware components, loaded by name (pluginlib's convention, as Python entry points)
        'ehcascade_ros.hardware': [
            'sim = ehcascade_ros.core.hardware:SimulatedRig',
            'udp = ehcascade_ros.hardware.udp:UdpRig',
        ],
    },
)
