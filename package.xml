<?xml version="1.0"?>
<?xml-model href="http://download.ros.org/schema/package_format3.xsd" schematypens="http://www.w3.org/2001/XMLSchema"?>
<package format="3">
  <name>ehcascade_ros</name>
  <version>0.1.0</version>
  <description>
    Cascaded robust nonlinear position control of an electrohydraulic actuator (sliding-mode force
    loop inside a feedback + feed-forward position loop), with a simulated servo test rig, as separate
    rclpy nodes; runs recorded to MCAP.
  </description>
  <maintainer email="maintainers@users.noreply.ehcascaderos.example">ehcascade_ros maintainers</maintainer>
  <license>Apache-2.0</license>

  <exec_depend>rclpy</exec_depend>
  <exec_depend>std_msgs</exec_depend>
  <exec_depend>sensor_msgs</exec_depend>
  <exec_depend>geometry_msgs</exec_depend>
  <exec_depend>rosgraph_msgs</exec_depend>
  <exec_depend>diagnostic_msgs</exec_depend>
  <exec_depend>std_srvs</exec_depend>
  <exec_depend>trajectory_msgs</exec_depend>
  <exec_depend>builtin_interfaces</exec_depend>
  <exec_depend>rcl_interfaces</exec_depend>
  <exec_depend>launch</exec_depend>
  <exec_depend>launch_ros</exec_depend>
  <exec_depend>ament_index_python</exec_depend>
  <exec_depend>python3-numpy</exec_depend>
  <exec_depend>python3-scipy</exec_depend>
  <exec_depend>python3-yaml</exec_depend>
  <exec_depend>python3-matplotlib</exec_depend>
  <!-- The recorder, replay, report and regress also need the Python mcap package (pip install
       mcap==1.6.0), the viewer foxglove-sdk (pip install foxglove-sdk==0.30.3); no rosdep keys
       for them are assumed here. -->

  <test_depend>python3-pytest</test_depend>

  <export>
    <build_type>ament_python</build_type>
  </export>
</package>
