<?xml version='1.0' encoding='UTF-8'?>
<root>
 <tabbed_widget name="Main Window" parent="main_window">
  <Tab containers="1" tab_name="left arm">
   <Container>
    <DockSplitter count="3" orientation="-" sizes="0.3333;0.3333;0.3333">
     <DockArea name="angles">
      <plot flip_x="false" flip_y="false" mode="TimeSeries" style="Lines">
       <range bottom="0" left="0" right="1" top="1"/>
       <limitY/>
       <curve color="#1f77b4" name="/joint_states/left_j1/position"/>
       <curve color="#d62728" name="/exo/left_j1/set_position/data"/>
       <curve color="#2ca02c" name="/exo/joint_command/left_j1/position"/>
       <curve color="#ff7f0e" name="/joint_states/left_j2/position"/>
       <curve color="#9467bd" name="/exo/left_j2/set_position/data"/>
       <curve color="#8c564b" name="/exo/joint_command/left_j2/position"/>
       <curve color="#e377c2" name="/joint_states/left_j3/position"/>
       <curve color="#7f7f7f" name="/exo/left_j3/set_position/data"/>
       <curve color="#bcbd22" name="/exo/joint_command/left_j3/position"/>
       <curve color="#17becf" name="/joint_states/left_j4/position"/>
       <curve color="#1ac938" name="/exo/left_j4/set_position/data"/>
       <curve color="#f14cc1" name="/exo/joint_command/left_j4/position"/>
       <curve color="#1f77b4" name="/joint_states/left_j5/position"/>
       <curve color="#d62728" name="/exo/left_j5/set_position/data"/>
       <curve color="#2ca02c" name="/exo/joint_command/left_j5/position"/>
       <curve color="#ff7f0e" name="/joint_states/left_j6/position"/>
       <curve color="#9467bd" name="/exo/left_j6/set_position/data"/>
       <curve color="#8c564b" name="/exo/joint_command/left_j6/position"/>
      </plot>
     </DockArea>
     <DockArea name="pressures">
      <plot flip_x="false" flip_y="false" mode="TimeSeries" style="Lines">
       <range bottom="0" left="0" right="1" top="1"/>
       <limitY/>
       <curve color="#1f77b4" name="/exo/left_j1/pressure_a/fluid_pressure"/>
       <curve color="#d62728" name="/exo/left_j1/pressure_targets/data[0]"/>
       <curve color="#2ca02c" name="/exo/left_j1/pressure_b/fluid_pressure"/>
       <curve color="#ff7f0e" name="/exo/left_j1/pressure_targets/data[1]"/>
       <curve color="#9467bd" name="/exo/left_j2/pressure_a/fluid_pressure"/>
       <curve color="#8c564b" name="/exo/left_j2/pressure_targets/data[0]"/>
       <curve color="#e377c2" name="/exo/left_j2/pressure_b/fluid_pressure"/>
       <curve color="#7f7f7f" name="/exo/left_j2/pressure_targets/data[1]"/>
       <curve color="#bcbd22" name="/exo/left_j3/pressure_a/fluid_pressure"/>
       <curve color="#17becf" name="/exo/left_j3/pressure_targets/data[0]"/>
       <curve color="#1ac938" name="/exo/left_j3/pressure_b/fluid_pressure"/>
       <curve color="#f14cc1" name="/exo/left_j3/pressure_targets/data[1]"/>
       <curve color="#1f77b4" name="/exo/left_j4/pressure_a/fluid_pressure"/>
       <curve color="#d62728" name="/exo/left_j4/pressure_targets/data[0]"/>
       <curve color="#2ca02c" name="/exo/left_j4/pressure_b/fluid_pressure"/>
       <curve color="#ff7f0e" name="/exo/left_j4/pressure_targets/data[1]"/>
       <curve color="#9467bd" name="/exo/left_j5/pressure_a/fluid_pressure"/>
       <curve color="#8c564b" name="/exo/left_j5/pressure_targets/data[0]"/>
       <curve color="#e377c2" name="/exo/left_j5/pressure_b/fluid_pressure"/>
       <curve color="#7f7f7f" name="/exo/left_j5/pressure_targets/data[1]"/>
       <curve color="#bcbd22" name="/exo/left_j6/pressure_a/fluid_pressure"/>
       <curve color="#17becf" name="/exo/left_j6/pressure_targets/data[0]"/>
       <curve color="#1ac938" name="/exo/left_j6/pressure_b/fluid_pressure"/>
       <curve color="#f14cc1" name="/exo/left_j6/pressure_targets/data[1]"/>
      </plot>
     </DockArea>
     <DockArea name="stiffness_effort">
      <plot flip_x="false" flip_y="false" mode="TimeSeries" style="Lines">
       <range bottom="0" left="0" right="1" top="1"/>
       <limitY/>
       <curve color="#1f77b4" name="/exo/left_j1/stiffness/data"/>
       <curve color="#d62728" name="/exo/left_j1/effort/data"/>
       <curve color="#2ca02c" name="/exo/left_j2/stiffness/data"/>
       <curve color="#ff7f0e" name="/exo/left_j2/effort/data"/>
       <curve color="#9467bd" name="/exo/left_j3/stiffness/data"/>
       <curve color="#8c564b" name="/exo/left_j3/effort/data"/>
       <curve color="#e377c2" name="/exo/left_j4/stiffness/data"/>
       <curve color="#7f7f7f" name="/exo/left_j4/effort/data"/>
       <curve color="#bcbd22" name="/exo/left_j5/stiffness/data"/>
       <curve color="#17becf" name="/exo/left_j5/effort/data"/>
       <curve color="#1ac938" name="/exo/left_j6/stiffness/data"/>
       <curve color="#f14cc1" name="/exo/left_j6/effort/data"/>
      </plot>
     </DockArea>
    </DockSplitter>
   </Container>
  </Tab>
  <Tab containers="1" tab_name="right arm">
   <Container>
    <DockSplitter count="3" orientation="-" sizes="0.3333;0.3333;0.3333">
     <DockArea name="angles">
      <plot flip_x="false" flip_y="false" mode="TimeSeries" style="Lines">
       <range bottom="0" left="0" right="1" top="1"/>
       <limitY/>
       <curve color="#1f77b4" name="/joint_states/right_j1/position"/>
       <curve color="#d62728" name="/exo/right_j1/set_position/data"/>
       <curve color="#2ca02c" name="/exo/joint_command/right_j1/position"/>
       <curve color="#ff7f0e" name="/joint_states/right_j2/position"/>
       <curve color="#9467bd" name="/exo/right_j2/set_position/data"/>
       <curve color="#8c564b" name="/exo/joint_command/right_j2/position"/>
       <curve color="#e377c2" name="/joint_states/right_j3/position"/>
       <curve color="#7f7f7f" name="/exo/right_j3/set_position/data"/>
       <curve color="#bcbd22" name="/exo/joint_command/right_j3/position"/>
       <curve color="#17becf" name="/joint_states/right_j4/position"/>
       <curve color="#1ac938" name="/exo/right_j4/set_position/data"/>
       <curve color="#f14cc1" name="/exo/joint_command/right_j4/position"/>
       <curve color="#1f77b4" name="/joint_states/right_j5/position"/>
       <curve color="#d62728" name="/exo/right_j5/set_position/data"/>
       <curve color="#2ca02c" name="/exo/joint_command/right_j5/position"/>
       <curve color="#ff7f0e" name="/joint_states/right_j6/position"/>
       <curve color="#9467bd" name="/exo/right_j6/set_position/data"/>
       <curve color="#8c564b" name="/exo/joint_command/right_j6/position"/>
      </plot>
     </DockArea>
     <DockArea name="pressures">
      <plot flip_x="false" flip_y="false" mode="TimeSeries" style="Lines">
       <range bottom="0" left="0" right="1" top="1"/>
       <limitY/>
       <curve color="#1f77b4" name="/exo/right_j1/pressure_a/fluid_pressure"/>
       <curve color="#d62728" name="/exo/right_j1/pressure_targets/data[0]"/>
       <curve color="#2ca02c" name="/exo/right_j1/pressure_b/fluid_pressure"/>
       <curve color="#ff7f0e" name="/exo/right_j1/pressure_targets/data[1]"/>
       <curve color="#9467bd" name="/exo/right_j2/pressure_a/fluid_pressure"/>
       <curve color="#8c564b" name="/exo/right_j2/pressure_targets/data[0]"/>
       <curve color="#e377c2" name="/exo/right_j2/pressure_b/fluid_pressure"/>
       <curve color="#7f7f7f" name="/exo/right_j2/pressure_targets/data[1]"/>
       <curve color="#bcbd22" name="/exo/right_j3/pressure_a/fluid_pressure"/>
       <curve color="#17becf" name="/exo/right_j3/pressure_targets/data[0]"/>
       <curve color="#1ac938" name="/exo/right_j3/pressure_b/fluid_pressure"/>
       <curve color="#f14cc1" name="/exo/right_j3/pressure_targets/data[1]"/>
       <curve color="#1f77b4" name="/exo/right_j4/pressure_a/fluid_pressure"/>
       <curve color="#d62728" name="/exo/right_j4/pressure_targets/data[0]"/>
       <curve color="#2ca02c" name="/exo/right_j4/pressure_b/fluid_pressure"/>
       <curve color="#ff7f0e" name="/exo/right_j4/pressure_targets/data[1]"/>
       <curve color="#9467bd" name="/exo/right_j5/pressure_a/fluid_pressure"/>
       <curve color="#8c564b" name="/exo/right_j5/pressure_targets/data[0]"/>
       <curve color="#e377c2" name="/exo/right_j5/pressure_b/fluid_pressure"/>
       <curve color="#7f7f7f" name="/exo/right_j5/pressure_targets/data[1]"/>
       <curve color="#bcbd22" name="/exo/right_j6/pressure_a/fluid_pressure"/>
       <curve color="#17becf" name="/exo/right_j6/pressure_targets/data[0]"/>
       <curve color="#1ac938" name="/exo/right_j6/pressure_b/fluid_pressure"/>
       <curve color="#f14cc1" name="/exo/right_j6/pressure_targets/data[1]"/>
      </plot>
     </DockArea>
     <DockArea name="stiffness_effort">
      <plot flip_x="false" flip_y="false" mode="TimeSeries" style="Lines">
       <range bottom="0" left="0" right="1" top="1"/>
       <limitY/>
       <curve color="#1f77b4" name="/exo/right_j1/stiffness/data"/>
       <curve color="#d62728" name="/exo/right_j1/effort/data"/>
       <curve color="#2ca02c" name="/exo/right_j2/stiffness/data"/>
       <curve color="#ff7f0e" name="/exo/right_j2/effort/data"/>
       <curve color="#9467bd" name="/exo/right_j3/stiffness/data"/>
       <curve color="#8c564b" name="/exo/right_j3/effort/data"/>
       <curve color="#e377c2" name="/exo/right_j4/stiffness/data"/>
       <curve color="#7f7f7f" name="/exo/right_j4/effort/data"/>
       <curve color="#bcbd22" name="/exo/right_j5/stiffness/data"/>
       <curve color="#17becf" name="/exo/right_j5/effort/data"/>
       <curve color="#1ac938" name="/exo/right_j6/stiffness/data"/>
       <curve color="#f14cc1" name="/exo/right_j6/effort/data"/>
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
  <plugin ID="DataStreamROS2"/>
 </Plugins>
</root>
