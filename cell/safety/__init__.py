"""The cell's own safety rules, as pure state machines and the PLC's local panel.

This software is not a safety function: hard e-stops belong to the safety chain. It
fails safe all the same, by these rules (docs/safety.md):

- `estop`: how a receiver follows the PLC's latched e-stop: active while its heartbeat is
  missing, on undecodable data and on a flood, and cleared only after a deliberate reset
  at the PLC, which no bus message can forge while the PLC's heartbeat says otherwise.
- `lease`: one owner for the robot: an exclusive lease renewed by a cyclic heartbeat,
  whose lapse during a motion stops the robot.
- `panel`: the PLC's local operator panel, a Unix socket on the PLC's host through which
  ``cell estop --reset`` resets the e-stop; nothing on the bus can.

`estop` and `lease` are pure (no I/O, the clock passed in) and tested alone.
"""
