"""The fixture module agent (hexapod, pogo stick): a passive body, braked by the PLC."""
