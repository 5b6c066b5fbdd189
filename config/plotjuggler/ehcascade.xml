<?xml version='1.0' encoding='UTF-8'?>
<!-- ehcascade_ros: the test rig's signals, for a recording (File > Load data: the .mcap) or the
     live graph (Streaming: ROS 2 Topic Subscriber). Series names as PlotJuggler's ROS 2 parser
     gives them: sensor_msgs/JointState by joint name (/lvdt/piston/position), other messages by
     field path (/desired_force/vector/x). -->
<root>
 <tabbed_widget name="Main Window" parent="main_window">
  <Tab tab_name="ehcascade" containers="1">
   <Container>
    <DockSplitter orientation="-" count="7" sizes="0.142857;0.142857;0.142857;0.142857;0.142857;0.142857;0.142857">
     <DockArea name="Position x_p, x_d [m]">
      <plot style="Lines" mode="TimeSeries" flip_x="false" flip_y="false">
       <range left="0" right="1" top="1" bottom="0"/>
       <limitY/>
        <curve name="/lvdt/piston/position" color="#1f77b4"/>
        <curve name="/reference/points[0]/positions[0]" color="#d62728"/>
      </plot>
     </DockArea>
     <DockArea name="Position error [m]">
      <plot style="Lines" mode="TimeSeries" flip_x="false" flip_y="false">
       <range left="0" right="1" top="1" bottom="0"/>
       <limitY/>
        <curve name="/position_loop/state/position_error/position" color="#1f77b4"/>
      </plot>
     </DockArea>
     <DockArea name="Servovalve current [A]">
      <plot style="Lines" mode="TimeSeries" flip_x="false" flip_y="false">
       <range left="0" right="1" top="1" bottom="0"/>
       <limitY/>
        <curve name="/servovalve_current/servovalve/effort" color="#1f77b4"/>
      </plot>
     </DockArea>
     <DockArea name="Pressure force F_p, desired F_pd [N]">
      <plot style="Lines" mode="TimeSeries" flip_x="false" flip_y="false">
       <range left="0" right="1" top="1" bottom="0"/>
       <limitY/>
        <curve name="/force_loop/state/pressure_force/position" color="#1f77b4"/>
        <curve name="/desired_force/vector/x" color="#d62728"/>
      </plot>
     </DockArea>
     <DockArea name="Sliding surface S [N]">
      <plot style="Lines" mode="TimeSeries" flip_x="false" flip_y="false">
       <range left="0" right="1" top="1" bottom="0"/>
       <limitY/>
        <curve name="/force_loop/state/sliding_surface/position" color="#1f77b4"/>
      </plot>
     </DockArea>
     <DockArea name="Supply-port and chamber pressures [Pa, absolute]">
      <plot style="Lines" mode="TimeSeries" flip_x="false" flip_y="false">
       <range left="0" right="1" top="1" bottom="0"/>
       <limitY/>
        <curve name="/pressure/supply/fluid_pressure" color="#1f77b4"/>
        <curve name="/pressure/bottom/fluid_pressure" color="#d62728"/>
        <curve name="/pressure/top/fluid_pressure" color="#2ca02c"/>
      </plot>
     </DockArea>
     <DockArea name="Interlock level (0 OK, 2 tripped)">
      <plot style="Lines" mode="TimeSeries" flip_x="false" flip_y="false">
       <range left="0" right="1" top="1" bottom="0"/>
       <limitY/>
        <curve name="/plant/interlock/status[0]/level" color="#1f77b4"/>
      </plot>
     </DockArea>
    </DockSplitter>
   </Container>
  </Tab>
  <currentTabIndex index="0"/>
 </tabbed_widget>
 <use_relative_time_offset enabled="1"/>
 <Plugins>
  <plugin ID="DataLoad MCAP"/>
  <plugin ID="ROS2 Topic Subscriber">
   <use_header_stamp value="true"/>
  </plugin>
 </Plugins>
 <previouslyLoaded_Datafiles/>
 <customMathEquations/>
 <snippets/>
</root>
