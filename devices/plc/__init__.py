"""The PLC agent: the EtherCAT master, the cell's I/O and interlocks, and the e-stop key."""
