<?xml version='1.0' encoding='UTF-8'?>
<root>
 <tabbed_widget name="Main Window" parent="main_window">
  <Tab containers="1" tab_name="hydro_ftc">
   <Container>
   <DockSplitter orientation="-" count="2" sizes="0.5;0.5">
    <DockSplitter orientation="|" count="3" sizes="0.333333;0.333333;0.333333">
     <DockArea name="Fault detection: V3 (39) vs Vr (42), flag I_m (45)">
      <plot mode="TimeSeries" style="Lines" flip_x="false" flip_y="false">
       <range left="0" right="1" top="1" bottom="0"/>
       <limitY/>
       <curve name="/hydro/plot/detector_status/v3/position" color="#1f77b4"/>
       <curve name="/hydro/plot/detector_status/vr/position" color="#2ca02c"/>
       <curve name="/hydro/plot/detector_status/i_m/position" color="#d62728"/>
      </plot>
     </DockArea>
     <DockArea name="Tracking: y vs y_ref (m), z1 (m)">
      <plot mode="TimeSeries" style="Lines" flip_x="false" flip_y="false">
       <range left="0" right="1" top="1" bottom="0"/>
       <limitY/>
       <curve name="/hydro/plot/state/y_m/position" color="#1f77b4"/>
       <curve name="/hydro/plot/controller_status/y_ref_m/position" color="#000000"/>
       <curve name="/hydro/plot/controller_status/z1_m/position" color="#ff7f0e"/>
      </plot>
     </DockArea>
     <DockArea name="Fault estimate: theta_hat (47) vs C_t (m^3/(s sqrt(Pa)))">
      <plot mode="TimeSeries" style="Lines" flip_x="false" flip_y="false">
       <range left="0" right="1" top="1" bottom="0"/>
       <limitY/>
       <curve name="/hydro/plot/controller_status/theta_hat/position" color="#1f77b4"/>
       <curve name="/hydro/plot/plant_truth/ct_true/position" color="#000000"/>
      </plot>
     </DockArea>
    </DockSplitter>
    <DockSplitter orientation="|" count="3" sizes="0.333333;0.333333;0.333333">
     <DockArea name="Chamber pressures P1, P2 (Pa)">
      <plot mode="TimeSeries" style="Lines" flip_x="false" flip_y="false">
       <range left="0" right="1" top="1" bottom="0"/>
       <limitY/>
       <curve name="/hydro/plot/state/p1_pa/position" color="#9467bd"/>
       <curve name="/hydro/plot/state/p2_pa/position" color="#8c564b"/>
      </plot>
     </DockArea>
     <DockArea name="Valve command u (V)">
      <plot mode="TimeSeries" style="Lines" flip_x="false" flip_y="false">
       <range left="0" right="1" top="1" bottom="0"/>
       <limitY/>
       <curve name="/hydro/plot/command/u_v/position" color="#1f77b4"/>
      </plot>
     </DockArea>
     <DockArea name="Internal leakage (L/min)">
      <plot mode="TimeSeries" style="Lines" flip_x="false" flip_y="false">
       <range left="0" right="1" top="1" bottom="0"/>
       <limitY/>
       <curve name="/hydro/plot/plant_truth/fault_leak_lpm/position" color="#d62728"/>
       <curve name="/hydro/plot/plant_truth/q_leak_lpm/position" color="#7f7f7f"/>
       <curve name="/hydro/plot/controller_status/leak_lpm_est/position" color="#1f77b4"/>
      </plot>
     </DockArea>
    </DockSplitter>
   </DockSplitter>
   </Container>
  </Tab>
  <currentTabIndex index="0"/>
 </tabbed_widget>
 <use_relative_time_offset enabled="1"/>
 <!-- data: the /hydro/plot/* series (sensor_msgs/JointState), live with the ROS2 topic subscriber or from the .mcap that hydro-ftc bag export writes in its mcap format; tick "use header.stamp" for simulated time -->
 <previouslyLoaded_Datafiles/>
 <customMathEquations/>
 <snippets/>
</root>
