<?xml version="1.0" encoding="UTF-8"?>
<!-- The Bath seed's ballbar test (sec. 6.2, fig. 15) on the Bath cell
     (cell/data/bath_cell.toml): a 600 mm ballbar about a pivot 1.1 m above the floor and
     1.1 m in front of the robot, the circle tilted 45° away from it, two circles
     counter-clockwise, a 4 s pause, two clockwise, at 1000 mm/min with the path-error loop.
     Run it with: cell execute tasks/ballbar.xml with the cell cell/data/bath_cell.toml. -->
<tasks xmlns="urn:cell:tasks:1" version="1" name="ballbar 600 mm"
       length-unit="mm" angle-unit="deg">
  <sequence>
    <ballbar id="ballbar-1000" speed="16.6667" circles="2" radius="600" tilt="45"
             realtime="path">
      <position x="2500" y="0" z="-100"/>
    </ballbar>
  </sequence>
</tasks>
