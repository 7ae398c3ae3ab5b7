<?xml version="1.0" encoding="UTF-8"?>
<tasks xmlns="urn:cell:tasks:1" version="1">
  <references>
    <location id="centre"><position x="4100" y="0" z="100"/><quaternion q0="0" q1="0" q2="1" q3="0"/></location>
    <location id="centre"><position x="4100" y="0" z="150"/><quaternion q0="0" q1="0" q2="1" q3="0"/></location>
  </references>
  <sequence>
    <move id="go" to="centre"/>
    <move id="go" to="centre"/>
  </sequence>
</tasks>
