<?xml version="1.0" encoding="UTF-8"?>
<!-- Drill the holes of drill frame frame-1 (thesis 2.4, 6.3, 8.3): 6 mm holes in a 3 mm
     aluminium plate. The frame is located by probing its capto (eq. 6.14). Frame z points
     into the plate, along the drilling direction; each hole is turned -90° about it so that
     the reflector on c2 faces the tracker while the drill is at the hole. The frame's and
     the bushing's relations are those tasks/calibrate.xml measured (run that first). The
     holes are verified at the end with the ball prism against the plate's own faces. -->
<tasks xmlns="urn:cell:tasks:1" version="1" name="frame-1 holes"
       length-unit="mm" angle-unit="rad">
  <references>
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
      <hole id="h3" diameter="6" depth="3">
        <position x="150" y="40" z="0"/><euler-zyx alpha="-1.5707963" beta="0" gamma="0"/>
      </hole>
      <hole id="h4" diameter="6" depth="3">
        <position x="100" y="80" z="0"/><euler-zyx alpha="-1.5707963" beta="0" gamma="0"/>
      </hole>
    </drill-frame>
    <!-- the bushing tip on the drill's capto: z along the drilling direction (fig. 6.2) -->
    <offset from="capto" to="bushing">
      <position x="30" y="0" z="-280"/>
      <quaternion q0="0" q1="1" q2="0" q3="0"/>
    </offset>
  </references>
  <sequence>
    <message id="reflector-to-frame">
      <text>Mount the 6DOF reflector on the capto of drill frame frame-1.</text>
      <simulate action="mount-reflector" body="frame-1"/>
    </message>
    <probe id="probe-frame" target="frame-1" save-as="frame-1.as-found"/>
    <message id="drill-and-reflector">
      <text>Mount the drill in the robot chuck and move the reflector to c2.</text>
      <simulate action="mount-tool" tool="drill"/>
      <simulate action="mount-reflector" body="c2"/>
    </message>
    <!-- window="2.5": with the bushing 356 mm from the reflector the tracker's 6DOF
         noise repeats to ±55 µm over the default 1.5 s window, more than a_p = 0.05 mm;
         2.5 s brings it to ±41 µm (cell validate says so). Three such measurements fill
         10 s, so the loop gets 20 s (thesis 8.2's 10 s is the hexapod's). -->
    <drill id="drill-h1" frame="frame-1" hole="h1" located-by="frame-1.as-found" window="2.5" timeout="20"/>
    <drill id="drill-h2" frame="frame-1" hole="h2" located-by="frame-1.as-found" window="2.5" timeout="20"/>
    <drill id="drill-h3" frame="frame-1" hole="h3" located-by="frame-1.as-found" window="2.5" timeout="20"/>
    <!-- thesis 8.3's test one, the bushing 0.1 mm above the plate (prepressure="false"), is
         refused by this cell's PLC, which feeds only under pre-pressure (its interlock) -->
    <drill id="drill-h4" frame="frame-1" hole="h4" located-by="frame-1.as-found" window="2.5" timeout="20"/>
    <message id="remove-drill">
      <text>Remove the drill from the robot chuck.</text>
      <simulate action="unmount-tool"/>
    </message>
    <verify id="verify-holes" frame="frame-1" holes="h1 h2 h3 h4" position-tolerance="0.1"/>
  </sequence>
</tasks>
