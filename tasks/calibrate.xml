<?xml version="1.0" encoding="UTF-8"?>
<!-- Calibrate the cell (thesis ch. 6), in the order each relation needs the ones before it:
     1. co-optimise T_world_base and T_flange_c2 (6.1.1) from 10 poses of the reflector on c2;
     2. the reflector's Capto adapter T_capto_reflector, on the drill frame's Capto;
     3. the drill frame T_capto_frame (6.3), through the adapter;
     4. the chuck T_c2_capto (6.4, eq. 6.19), with the reflector in the chuck;
     5. the drill's bushing T_reflector_bushing (6.2) for 3 mm holes.
     tasks/hexapod.xml and tasks/drill.xml use what this saves in the store. Angles in
     degrees here, to show the unit attribute. -->
<tasks xmlns="urn:cell:tasks:1" version="1" name="cell calibration"
       length-unit="mm" angle-unit="deg">
  <references>
    <!-- centre of the poses: c2 in front of the robot, the reflector facing the tracker -->
    <location id="calibration-centre">
      <position x="4000.000" y="-100.000" z="-250.000"/>
      <quaternion q0="0" q1="0" q2="0.70710678" q3="-0.70710678"/>
    </location>
    <!-- the rough starting guess of the optimisation (thesis 6.1.1: x0) -->
    <offset from="flange" to="c2">
      <position x="0" y="-100" z="50"/>
      <euler-zyx alpha="0" beta="0" gamma="90"/>
    </offset>
    <!-- where the robot presents the bushing to the ball: 80 mm above hole h2 of frame-1,
         turned as for drilling, so that the reflector on c2 faces the tracker -->
    <location id="bushing-presented">
      <position x="4090.000" y="-20.000" z="-320.000"/>
      <quaternion q0="0" q1="0" q2="1" q3="0"/>
    </location>
  </references>
  <sequence>
    <message id="prepare">
      <text>Mount the 6DOF reflector on the robot's c2 mount and clear the work zone.</text>
      <simulate action="mount-reflector" body="c2"/>
    </message>
    <calibrate id="calibrate" around="calibration-centre" mount="c2" poses="10"
               spread="250" tilt="17"/>
    <calibrate-adapter id="adapter" target="frame-1" flat-points="6"/>
    <calibrate-frame id="frame" frame="frame-1"/>
    <message id="reflector-to-robot">
      <text>Move the 6DOF reflector from the drill frame's capto to the robot's c2 mount.</text>
      <simulate action="mount-reflector" body="c2"/>
    </message>
    <!-- eq. 6.19 with the reflector's own Capto in the chuck: nothing is docked, so nothing
         is pushed. The thesis's docking (method="dock" module="hexapod-1" at="<a probe>")
         needs the clamp under soft servo to leave the module unmoved (docs/calibration.md) -->
    <calibrate-chuck id="chuck" method="chuck" probe-window="4"/>
    <message id="drill-and-reflector">
      <text>Mount the drill in the robot chuck and move the reflector to c2.</text>
      <simulate action="mount-tool" tool="drill"/>
      <simulate action="mount-reflector" body="c2"/>
    </message>
    <calibrate-bushing id="bushing" depth="3" at="bushing-presented" window="6"/>
    <message id="remove-drill">
      <text>Remove the drill from the robot chuck.</text>
      <simulate action="unmount-tool"/>
    </message>
  </sequence>
</tasks>
