<?xml version="1.0" encoding="UTF-8"?>
<!-- The whole cell in one run: calibrate (thesis ch. 6), reconfigure hexapod-1 and pogo-1 to
     their CAD references and verify them released, then drill the holes of frame-1 and verify
     them (thesis 8.1-8.4). World = tracker frame. -->
<tasks xmlns="urn:cell:tasks:1" version="1" name="full cell" length-unit="mm" angle-unit="rad">
  <description>Calibration, reconfiguration of two modules and drilling, with the operator
    moving the reflector between the modules, the drill frame and the robot.</description>
  <references>
    <location id="calibration-centre">
      <position x="4000.000" y="-100.000" z="-250.000"/>
      <quaternion q0="0" q1="0" q2="0.70710678" q3="-0.70710678"/>
    </location>
    <location id="hexapod-1.ref" module="hexapod-1">
      <position x="4003.000" y="352.500" z="-288.000"/>
      <euler-zyx alpha="3.151593" beta="-0.0040" gamma="0.0060"/>
    </location>
    <location id="pogo-1.ref" module="pogo-1">
      <position x="3998.000" y="-348.500" z="-175.000"/>
      <euler-zyx alpha="3.141593" beta="0.0050" gamma="-0.0030"/>
    </location>
    <drill-frame id="frame-1">
      <position x="4050.000" y="-120.000" z="-400.000"/>
      <quaternion q0="0" q1="0.70710678" q2="0.70710678" q3="0"/>
      <capto>
        <position x="-80.000" y="50.000" z="-20.000"/>
        <quaternion q0="0" q1="0.70710678" q2="-0.70710678" q3="0"/>
      </capto>
      <hole id="h1" diameter="6" depth="3">
        <position x="50" y="40" z="0"/><euler-zyx alpha="-1.5707963" beta="0" gamma="0"/>
      </hole>
      <hole id="h2" diameter="6" depth="3">
        <position x="100" y="40" z="0"/><euler-zyx alpha="-1.5707963" beta="0" gamma="0"/>
      </hole>
    </drill-frame>
    <location id="bushing-presented">
      <position x="4090.000" y="-20.000" z="-320.000"/>
      <quaternion q0="0" q1="0" q2="1" q3="0"/>
    </location>
    <offset from="capto" to="bushing">
      <position x="30" y="0" z="-280"/>
      <quaternion q0="0" q1="1" q2="0" q3="0"/>
    </offset>
  </references>
  <sequence>
    <!-- calibration (thesis 6.1.1, 9.2: part of the operator program) -->
    <message id="reflector-on-robot">
      <text>Mount the 6DOF reflector on the robot's c2 mount and clear the work zone.</text>
      <simulate action="mount-reflector" body="c2"/>
    </message>
    <calibrate id="calibrate" around="calibration-centre" mount="c2" poses="10" spread="250"/>
    <calibrate-adapter id="adapter" target="frame-1" flat-points="6"/>
    <calibrate-frame id="frame" frame="frame-1"/>
    <message id="reflector-back-to-robot">
      <text>Move the 6DOF reflector from the drill frame's capto to the robot's c2 mount.</text>
      <simulate action="mount-reflector" body="c2"/>
    </message>
    <calibrate-chuck id="chuck" method="chuck" probe-window="4"/>

    <!-- hexapod-1, fig. 8.6 -->
    <message id="reflector-to-hexapod">
      <text>Move the 6DOF reflector to the capto of hexapod-1.</text>
      <simulate action="mount-reflector" body="hexapod-1"/>
    </message>
    <probe id="probe-hexapod" target="hexapod-1" save-as="hexapod-1.as-found"/>
    <message id="reflector-from-hexapod">
      <text>Move the 6DOF reflector from hexapod-1 back to the robot's c2 mount.</text>
      <simulate action="mount-reflector" body="c2"/>
    </message>
    <dock id="dock-hexapod" module="hexapod-1" at="hexapod-1.as-found"/>
    <unlock id="unlock-hexapod" module="hexapod-1"/>
    <adjust id="adjust-hexapod" module="hexapod-1" to="hexapod-1.ref"/>
    <lock id="lock-hexapod" module="hexapod-1"/>
    <undock id="undock-hexapod" module="hexapod-1"/>
    <message id="reflector-to-released-hexapod">
      <text>Move the 6DOF reflector from c2 to the capto of the released hexapod-1.</text>
      <simulate action="mount-reflector" body="hexapod-1"/>
    </message>
    <verify id="verify-hexapod" module="hexapod-1" against="hexapod-1.ref"/>

    <!-- pogo-1, the same steps -->
    <message id="reflector-to-pogo">
      <text>Move the 6DOF reflector to the capto of pogo-1.</text>
      <simulate action="mount-reflector" body="pogo-1"/>
    </message>
    <probe id="probe-pogo" target="pogo-1" save-as="pogo-1.as-found"/>
    <message id="reflector-from-pogo">
      <text>Move the 6DOF reflector from pogo-1 back to the robot's c2 mount.</text>
      <simulate action="mount-reflector" body="c2"/>
    </message>
    <dock id="dock-pogo" module="pogo-1" at="pogo-1.as-found"/>
    <unlock id="unlock-pogo" module="pogo-1"/>
    <adjust id="adjust-pogo" module="pogo-1" to="pogo-1.ref"/>
    <lock id="lock-pogo" module="pogo-1"/>
    <undock id="undock-pogo" module="pogo-1"/>
    <message id="reflector-to-released-pogo">
      <text>Move the 6DOF reflector from c2 to the capto of the released pogo-1.</text>
      <simulate action="mount-reflector" body="pogo-1"/>
    </message>
    <verify id="verify-pogo" module="pogo-1" against="pogo-1.ref"/>

    <!-- drilling, thesis 8.3 -->
    <message id="reflector-to-frame">
      <text>Move the 6DOF reflector to the capto of drill frame frame-1.</text>
      <simulate action="mount-reflector" body="frame-1"/>
    </message>
    <probe id="probe-frame" target="frame-1" save-as="frame-1.as-found"/>
    <message id="drill-and-reflector">
      <text>Mount the drill in the robot chuck and move the reflector to c2.</text>
      <simulate action="mount-tool" tool="drill"/>
      <simulate action="mount-reflector" body="c2"/>
    </message>
    <calibrate-bushing id="bushing" depth="3" at="bushing-presented" window="6"/>
    <!-- window="2.5": with the bushing 356 mm from the reflector the tracker's 6DOF
         noise repeats to ±55 µm over the default 1.5 s window, more than a_p = 0.05 mm;
         2.5 s brings it to ±41 µm (cell validate says so). Three such measurements fill
         10 s, so the loop gets 20 s (thesis 8.2's 10 s is the hexapod's). -->
    <drill id="drill-h1" frame="frame-1" hole="h1" located-by="frame-1.as-found" window="2.5" timeout="20"/>
    <drill id="drill-h2" frame="frame-1" hole="h2" located-by="frame-1.as-found" window="2.5" timeout="20"/>
    <message id="remove-drill">
      <text>Remove the drill from the robot chuck.</text>
      <simulate action="unmount-tool"/>
    </message>
    <verify id="verify-holes" frame="frame-1" holes="h1 h2" position-tolerance="0.1"/>
  </sequence>
</tasks>
