"""The Fremont Road network: where its files live and how netconvert builds it from the plain-XML sources."""

from __future__ import annotations

import os
import re
import subprocess
import tempfile
from pathlib import Path

import sumo_net

SUMO_NET_DIR = Path(sumo_net.__file__).resolve().parent  # package data: found in a checkout and in a wheel
NET_FILE = SUMO_NET_DIR / "fremont.net.xml"
SUMOCFG_FILE = SUMO_NET_DIR / "fremont.sumocfg"
VTYPES_FILE = SUMO_NET_DIR / "vtypes.add.xml"
SOURCES = ("fremont.nod.xml", "fremont.edg.xml", "fremont.con.xml")

# netconvert options (docs/scenarios.md): keep the study's absolute coordinates, an explicit 3 m prioritised crossing
# from the connections file, no U-turns, and opposite-lane links so SUMO cars can pass the parked vehicle.
NETCONVERT_OPTIONS = (
    "--offset.disable-normalization", "true",
    "--no-turnarounds", "true",
    "--opposites.guess", "true",
    "--output.street-names", "false",
)

# The header netconvert writes (time stamp, absolute paths) differs between builds of the same network.
_HEADER_RE = re.compile(r"<!-- generated on .*?-->\s*", re.DOTALL)


def sumo_binary(name: str) -> str:
    """Path of a SUMO binary shipped by the eclipse-sumo wheel (falls back to PATH / SUMO_HOME via sumolib)."""
    try:
        import sumo  # the eclipse-sumo wheel

        candidate = Path(sumo.SUMO_HOME) / "bin" / name
        if candidate.exists():
            return str(candidate)
    except ImportError:
        pass
    import sumolib

    return sumolib.checkBinary(name)


def build(out_file: Path) -> None:
    """Run netconvert on the plain-XML sources and write the network to ``out_file``."""
    cmd = [sumo_binary("netconvert"),
           "--node-files", SOURCES[0], "--edge-files", SOURCES[1], "--connection-files", SOURCES[2],
           *NETCONVERT_OPTIONS, "--output-file", str(Path(out_file).resolve())]
    proc = subprocess.run(cmd, cwd=SUMO_NET_DIR, capture_output=True, text=True)
    if proc.returncode != 0:
        raise RuntimeError(f"netconvert failed ({proc.returncode}): {proc.stderr.strip()}")


def comparable_text(net_file: Path) -> str:
    """The network file without netconvert's build header."""
    return _HEADER_RE.sub("", Path(net_file).read_text(), count=1)


def committed_matches_rebuild() -> bool:
    """True when the committed network equals a fresh netconvert build of the sources."""
    with tempfile.TemporaryDirectory() as tmp:
        rebuilt = Path(tmp) / "rebuilt.net.xml"
        build(rebuilt)
        return comparable_text(rebuilt) == comparable_text(NET_FILE)


def env_with_sumo_home() -> dict:
    env = dict(os.environ)
    try:
        import sumo

        env.setdefault("SUMO_HOME", sumo.SUMO_HOME)
    except ImportError:
        pass
    return env
