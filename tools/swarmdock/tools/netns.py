"""Separate hosts for the lossy-WiFi test and fault case: network namespaces joined to a
bridge by veth pairs, with nftables in each namespace dropping a share of its packets each way
(this kernel has no netem). Needs root and `nft` (``.ci/run`` installs nftables); the test and the case skip
with the reason otherwise."""

from __future__ import annotations

import os
import shutil
import subprocess


def why_not() -> str:
    """Why namespaces cannot be made here ("" when they can)."""
    if os.geteuid() != 0:
        return "network namespaces need root"
    for tool in ("ip", "nft"):
        if shutil.which(tool) is None:
            return f"`{tool}` is not installed (apt-get install nftables iproute2)"
    return ""


def _run(*argv: str) -> None:
    subprocess.run(argv, check=True, capture_output=True, timeout=20)


class Lan:
    """A bridge in the test's own namespace (it holds ``.254``) and hosts on it."""

    def __init__(self, tag: str, subnet: int) -> None:
        self.tag, self.subnet = tag, subnet
        self.bridge = f"br{tag}"[:15]
        self.gateway = f"10.{subnet // 256}.{subnet % 256}.254"
        self.hosts: list[Host] = []
        _run("ip", "link", "add", self.bridge, "type", "bridge")
        _run("ip", "addr", "add", f"{self.gateway}/24", "dev", self.bridge)
        _run("ip", "link", "set", self.bridge, "up")

    def host(self, name: str) -> Host:
        h = Host(self, name, len(self.hosts) + 1)
        self.hosts.append(h)
        return h

    def close(self) -> None:
        for h in self.hosts:
            h.close()
        subprocess.run(["ip", "link", "del", self.bridge], capture_output=True, timeout=20)


class Host:
    def __init__(self, lan: Lan, name: str, index: int) -> None:
        self.name = f"{lan.tag}{name}"[:15]
        self.ip = f"10.{lan.subnet // 256}.{lan.subnet % 256}.{index}"
        outside, inside = f"v{lan.tag}{index}o"[:15], f"v{lan.tag}{index}i"[:15]
        self.dev, self.outside = inside, outside
        _run("ip", "netns", "add", self.name)
        _run("ip", "link", "add", outside, "type", "veth", "peer", "name", inside)
        _run("ip", "link", "set", inside, "netns", self.name)
        _run("ip", "link", "set", outside, "master", lan.bridge, "up")
        self.exec("ip", "addr", "add", f"{self.ip}/24", "dev", inside)
        self.exec("ip", "link", "set", inside, "up")
        self.exec("ip", "link", "set", "lo", "up")
        self.loss_percent = 0

    def exec(self, *argv: str) -> None:
        _run("ip", "netns", "exec", self.name, *argv)

    def loss(self, percent: int) -> None:
        """Drop ``percent`` % of this host's packets on its link, each way (100: cut off)."""
        match = f"numgen random mod 100 < {percent} " if percent < 100 else ""
        script = (
            "flush ruleset\n"
            "table inet lossy {\n"
            "  chain rx {\n    type filter hook input priority 0; policy accept;\n"
            f'    iifname "{self.dev}" {match}drop\n  }}\n'
            "  chain tx {\n    type filter hook output priority 0; policy accept;\n"
            f'    oifname "{self.dev}" {match}drop\n  }}\n'
            "}\n"
        )
        subprocess.run(
            ["ip", "netns", "exec", self.name, "nft", "-f", "-"],
            input=script.encode(),
            check=True,
            capture_output=True,
            timeout=20,
        )
        self.loss_percent = percent

    @property
    def wrap(self) -> tuple[str, ...]:
        """What runs a command on this host."""
        return ("ip", "netns", "exec", self.name)

    def close(self) -> None:
        subprocess.run(["ip", "netns", "del", self.name], capture_output=True, timeout=20)
        # the pair goes with the namespace, once its last process is gone; do not wait for it
        subprocess.run(["ip", "link", "del", self.outside], capture_output=True, timeout=20)
