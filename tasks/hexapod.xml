<?xml version="1.0" encoding="UTF-8"?>
<!-- Reconfigure hexapod-1 to its CAD reference, as thesis fig. 8.6 (a)-(f), and verify the
     released module. Coordinates are in the tracker (world) frame of the default cell. It
     uses the calibrations of tasks/calibrate.xml (run that first: without them the run is
     refused, unless cell execute is given allow-nominal). -->
<tasks xmlns="urn:cell:tasks:1" version="1" name="hexapod-1 reconfiguration"
       length-unit="mm" angle-unit="rad">
  <description>Probe hexapod-1, dock with it, move it to its reference within ±50 µm and
    ±0.0005 rad, lock it and release it (thesis 8.2, fig. 8.6), then measure the released
    module against its reference.</description>
  <references>
    <location id="hexapod-1.ref" module="hexapod-1">
      <position x="4003.000" y="352.500" z="-288.000"/>
      <euler-zyx alpha="3.151593" beta="-0.0040" gamma="0.0060"/>
    </location>
  </references>
  <sequence>
    <message id="reflector-to-hexapod">
      <text>Mount the 6DOF reflector on the capto of hexapod-1.</text>
      <simulate action="mount-reflector" body="hexapod-1"/>
    </message>
    <!-- (a) probing of the module -->
    <probe id="probe-hexapod" target="hexapod-1" save-as="hexapod-1.as-found"/>
    <message id="reflector-to-robot">
      <text>Move the 6DOF reflector from hexapod-1 to the robot's c2 mount.</text>
      <simulate action="mount-reflector" body="c2"/>
    </message>
    <!-- (b) going to dock, (c) docked and unlocked -->
    <dock id="dock-hexapod" module="hexapod-1" at="hexapod-1.as-found" standoff="50"/>
    <unlock id="unlock-hexapod" module="hexapod-1"/>
    <!-- (d) moving the hexapod with the robot, (e) adjusted inside the verification's ±50 µm /
         ±0.0005 rad to ±30 µm / ±0.0003 rad (the released module is measured through its own
         Capto and adapter, U(P) about 40 µm), judged at rest under soft servo (rest-rounds) -->
    <adjust id="adjust-hexapod" module="hexapod-1" to="hexapod-1.ref" rest-rounds="4"
            position-tolerance="0.03" rotation-tolerance="0.0003" gain="1" timeout="20"/>
    <!-- (f) locked and released -->
    <lock id="lock-hexapod" module="hexapod-1"/>
    <undock id="undock-hexapod" module="hexapod-1" retreat="50"/>
    <!-- the final state: the released module, measured through its own Capto -->
    <message id="reflector-to-released">
      <text>Move the 6DOF reflector from c2 to the capto of the released hexapod-1.</text>
      <simulate action="mount-reflector" body="hexapod-1"/>
    </message>
    <verify id="verify-hexapod" module="hexapod-1" against="hexapod-1.ref"
            position-tolerance="0.05" rotation-tolerance="0.0005"/>
  </sequence>
</tasks>
