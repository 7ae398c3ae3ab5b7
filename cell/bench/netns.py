"""Linux network namespaces joined by veth pairs to a bridge: hosts of a plant network.

The router's namespace holds a bridge; each other namespace joins it by a veth pair with
an address on one private subnet, so every process reaches the router only by TCP to the
router's namespace address. Nothing is created in the caller's own namespace and no
traffic leaves the namespaces made here; `delete` removes every one of them. A link can
be cut (`cut`) and restored (`heal`) to partition one host from the rest. Needs root.
"""

from __future__ import annotations

import os
import random
import shutil
import subprocess
import sys
from collections.abc import Sequence
from dataclasses import dataclass, field

__all__ = ["LETTERS", "Network", "namespaces", "netns_available"]

LETTERS = {"router": "r", "tracker": "t", "robot": "b", "controller": "c"}  # for short names


def netns_available() -> str | None:
    """Why namespaces cannot be made here, or None when they can."""
    if sys.platform != "linux" or os.geteuid() != 0:
        return "network namespaces need Linux and root (ip netns)"
    if shutil.which("ip") is None:
        return "the ip command (iproute2) is not installed"
    return None


def _ip(*args: str) -> None:
    subprocess.run(["ip", *args], check=True, capture_output=True, text=True, timeout=30)


def namespaces() -> set[str]:
    listing = subprocess.run(["ip", "netns", "list"], capture_output=True, text=True, timeout=30)
    return {line.split()[0] for line in listing.stdout.splitlines() if line.strip()}


@dataclass
class Network:
    """Namespaces joined by veth pairs to a bridge in the router's namespace."""

    tag: str
    subnet: str  # the first three octets
    hosts: dict[str, str] = field(default_factory=dict)  # role -> namespace
    addresses: dict[str, str] = field(default_factory=dict)  # role -> IPv4 address

    @classmethod
    def make(cls) -> Network:
        """A network with a tag and a subnet of its own (nothing created yet)."""
        tag = f"{os.getpid() % 1000:03d}{random.randrange(16**3):03x}"
        return cls(tag, f"10.{random.randrange(200, 250)}.{random.randrange(1, 250)}")

    def namespace(self, role: str) -> str:
        return f"c{LETTERS[role]}{self.tag}"

    def create(self, roles: Sequence[str]) -> None:
        router = self.namespace("router")
        _ip("netns", "add", router)
        self.hosts["router"] = router
        bridge = f"br{self.tag}"
        _ip("-n", router, "link", "set", "lo", "up")
        _ip("-n", router, "link", "add", bridge, "type", "bridge")
        self.addresses["router"] = f"{self.subnet}.1"
        _ip("-n", router, "addr", "add", f"{self.subnet}.1/24", "dev", bridge)
        _ip("-n", router, "link", "set", bridge, "up")
        for number, role in enumerate(roles, start=2):
            host = self.namespace(role)
            _ip("netns", "add", host)
            self.hosts[role] = host
            near, far = self._veth(role)
            _ip("link", "add", near, "netns", router, "type", "veth", "peer", "name", far,
                "netns", host)  # fmt: skip
            _ip("-n", router, "link", "set", near, "master", bridge)
            _ip("-n", router, "link", "set", near, "up")
            self.addresses[role] = f"{self.subnet}.{number}"
            _ip("-n", host, "addr", "add", f"{self.subnet}.{number}/24", "dev", far)
            _ip("-n", host, "link", "set", far, "up")
            _ip("-n", host, "link", "set", "lo", "up")

    def _veth(self, role: str) -> tuple[str, str]:
        return f"v{LETTERS[role]}{self.tag}", f"e{LETTERS[role]}{self.tag}"

    def cut(self, role: str) -> None:
        """Partition ``role``'s host: its link to the bridge goes down, silently (no reset
        reaches either side, as when a cable is pulled or a switch fails)."""
        _ip("-n", self.hosts["router"], "link", "set", self._veth(role)[0], "down")

    def heal(self, role: str) -> None:
        _ip("-n", self.hosts["router"], "link", "set", self._veth(role)[0], "up")

    def delete(self) -> None:
        for host in self.hosts.values():
            subprocess.run(["ip", "netns", "delete", host], capture_output=True, timeout=30)

    def run_in(self, role: str, command: Sequence[str]) -> list[str]:
        return ["ip", "netns", "exec", self.hosts[role], *command]
