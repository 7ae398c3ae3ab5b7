"""The robot agent (ABB IRB4400 on an S4 controller): state at 250 Hz, motion commands."""
