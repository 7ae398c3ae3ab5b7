<?xml version="1.0" encoding="UTF-8"?>
<tasks xmlns="urn:cell:tasks:1" version="1">
  <references>
    <location id="hexapod-1.ref" module="hexapod-1">
      <position x="4003" y="352.5" z="-288"/><euler-zyx alpha="3.151593" beta="-0.0040" gamma="0.0060"/>
    </location>
  </references>
  <sequence>
    <unlock module="pogo-1"/>
    <probe target="hexapod-1" save-as="hexapod-1.as-found"/>
    <dock module="hexapod-1" at="hexapod-1.as-found"/>
    <adjust module="hexapod-1" to="hexapod-1.ref"/>
    <lock module="hexapod-1"/>
    <unlock module="hexapod-1"/>
    <undock module="hexapod-1"/>
  </sequence>
</tasks>
