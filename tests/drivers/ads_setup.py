"""A TwinCAT PLC for the ADS driver's tests: pyads's test server and a small PLC program.

`pyads.testserver.AdsTestServer` with its `AdvancedHandler` answers ADS on loopback (the
symbols, sum reads and writes, device notifications); it runs no program. `PlcProgram`
is one, scanning every 2 ms as a TwinCAT task would: it counts cycles, latches the
e-stop (requested, or the safety chain's ``estop_ok`` input low), drops every output
under it, and energises a requested output only through the emulated PLC's drill
interlock (feed needs the spindle and pre-pressure), giving its reason in ``sInterlock``.
Each test server listens on its own loopback address (127.0.x.y): ADS uses one TCP port.
"""

from __future__ import annotations

import itertools
import os
import struct
import threading
from pathlib import Path

from pyads import constants
from pyads.testserver import AdsTestServer, AdvancedHandler, PLCVariable

from devices.plc.ads import SLAVES, AdsConfig, symbol

_ADDRESSES = itertools.count(1 + os.getpid() % 200)


def _string(text: str) -> bytes:
    return text.encode()[:80].ljust(81, b"\0")


class PlcProgram:
    """The emulated PLC's program over a test server's variables."""

    def __init__(self, modules: list[str], ip_address: str | None = None) -> None:
        n = next(_ADDRESSES)
        self.ip_address = ip_address or f"127.0.{(n // 250) % 250 + 1}.{n % 250 + 1}"
        self.config = AdsConfig.for_modules(f"{self.ip_address}.1.1", self.ip_address, modules)
        self.handler = AdvancedHandler()
        p = self.config.prefix
        add = self.handler.add_variable
        add(PLCVariable(f"{p}nCycle", 0, constants.ADST_UINT32, "UDINT"))
        add(PLCVariable(f"{p}nWorkingCounter", 9, constants.ADST_UINT16, "UINT"))
        add(PLCVariable(f"{p}nExpectedWorkingCounter", 9, constants.ADST_UINT16, "UINT"))
        for slave in SLAVES:
            add(PLCVariable(f"{p}nSlave_{slave}", 8, constants.ADST_UINT16, "UINT"))
        for name in self.config.inputs:
            add(
                PLCVariable(
                    f"{p}bIn_{symbol(name)}", name == "estop_ok", constants.ADST_BIT, "BOOL"
                )
            )
        for name in self.config.outputs:
            add(PLCVariable(f"{p}bReq_{symbol(name)}", False, constants.ADST_BIT, "BOOL"))
            add(PLCVariable(f"{p}bOut_{symbol(name)}", False, constants.ADST_BIT, "BOOL"))
        for name in ("sInterlock", "sEstopReason"):
            add(PLCVariable(f"{p}{name}", _string(""), constants.ADST_STRING, "STRING(80)"))
        for name in ("bEstopRequest", "bEstop"):
            add(PLCVariable(f"{p}{name}", False, constants.ADST_BIT, "BOOL"))
        self.server = AdsTestServer(handler=self.handler, ip_address=self.ip_address, logging=False)
        self._stop = threading.Event()
        self._thread = threading.Thread(target=self._scan, name="plc program", daemon=True)
        self.scans = 0

    def var(self, name: str) -> PLCVariable:
        return self.handler.get_variable_by_name(self.config.prefix + name)

    def get(self, name: str) -> bool:
        return self.var(name).value != b"\x00"

    def set(self, name: str, value: bool | int | str) -> None:
        var = self.var(name)
        if isinstance(value, bool):
            data = b"\x01" if value else b"\x00"
        elif isinstance(value, int):
            data = struct.pack("<H" if var.size == 2 else "<I", value)
        else:
            data = _string(value)
        var.write(data)  # notifies the subscribed clients

    def set_input(self, name: str, value: bool) -> None:
        self.set(f"bIn_{symbol(name)}", value)

    def start(self) -> PlcProgram:
        # The test server binds at once but listens only when its thread runs: a driver
        # that connects before that is refused (on a loaded machine, it did). Listening
        # here queues it in the backlog instead.
        self.server.server.listen(5)
        self.server.start()
        self._thread.start()
        return self

    def stop(self) -> None:
        self._stop.set()
        self._thread.join(2.0)
        self.server.stop()

    def write_config(self, folder: Path) -> Path:
        path = folder / "ads.toml"
        path.write_text(
            f'[ads]\nams_net_id = "{self.config.ams_net_id}"\nip_address = "{self.ip_address}"\n'
        )
        return path

    def _scan(self) -> None:
        cycle = 0
        while not self._stop.wait(0.002):
            cycle += 1
            self.var("nCycle").value = struct.pack("<I", cycle)  # no notification per cycle
            chain_open = not self.get(f"bIn_{symbol('estop_ok')}")
            estop = self.get("bEstopRequest") or chain_open
            if estop != self.get("bEstop"):
                self.set("bEstop", estop)
            why = "" if not estop else "safety chain open" if chain_open else "requested"
            if self.var("sEstopReason").value != _string(why):
                self.set("sEstopReason", why)
            for name in self.config.outputs:
                wanted = self.get(f"bReq_{symbol(name)}") and not estop
                if wanted and name == "drill_feed":
                    spindle = self.get(f"bOut_{symbol('spindle_on')}")
                    pressure = self.get(f"bIn_{symbol('pre_pressure')}")
                    if not (spindle and pressure):
                        self.set("sInterlock", "drill feed needs the spindle on and pre-pressure")
                        wanted = False
                if wanted != self.get(f"bOut_{symbol(name)}"):
                    self.set(f"bOut_{symbol(name)}", wanted)
            self.scans += 1
